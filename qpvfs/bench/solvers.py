"""Cost of every law on every formulation and backend, and the rows of the QP targets.

:func:`solver_bench` times one control iteration (``law.command``) at k = 8, n = 6 with the
error changing between calls (a cycle of 32 perturbed errors, so that warm starts do not
see the same problem twice). ``overhead_us`` is the median minus the raw solver time per
call (the solvers' update + solve, summed over the QPs of one command, its median over
further calls made after the timing): qpvfs's own cost.
"""

from __future__ import annotations

import itertools

import numpy as np

from qpvfs.backends import QP, available_backends, get_backend
from qpvfs.command import Context
from qpvfs.formulations.qp import task_qp
from qpvfs.laws import LAWS, SHORTHANDS, get_law
from qpvfs.task import Task
from qpvfs.timing import time_call

__all__ = ["DEFAULT_BACKENDS", "qp_rows", "solver_bench"]

K, N = 8, 6
#: the backends of the default grid (every persistent one, one per one-shot family)
DEFAULT_BACKENDS = ("numpy", "proxsuite", "osqp", "qpsolvers:proxqp", "qpsolvers:daqp",
                    "casadi:qpoases", "casadi:proxqp")
_PARAMS = {
    "dls": {"eta": 1e-2},  # eps = eta^2 = 1e-4: resolved by the iterative backends too
    "visibility": {"dt_s": 0.04},
    "joint_limits": {"q_min": -np.ones(N), "q_max": np.ones(N), "qdot_max": np.full(N, 2.0)},
}


def _inputs(seed: int = 0, b: int = 2):
    """Cycles of (J, e) with e perturbed at each call, the activation h (b buffer rows,
    one row off), g and the context of the inequality laws."""
    rng = np.random.default_rng(seed)
    J, e, g = rng.standard_normal((K, N)), rng.standard_normal(K), rng.standard_normal(N)
    errors = [e + 0.05 * rng.standard_normal(K) for _ in range(32)]
    h = np.ones(K)
    h[:b] = np.linspace(0.2, 0.8, b)
    h[-1] = 0.0
    context = Context(s=rng.uniform(-0.3, 0.3, K), q=np.zeros(N))
    return J, itertools.cycle(errors), h, g, context


def _raw_us(command, backend, calls: int = 64) -> float:
    """Median over ``calls`` commands of the raw solver time (update + solve, summed over the
    QPs of a command; a median as the rows', not a mean that one preemption of the process
    skews by its milliseconds), on the reference path (``_solve``) and the compiled one
    (``solve_task``, where it solves)."""
    times: list[float] = []
    solve, task = backend._solve, getattr(backend, "solve_task", None)

    def timed(qp):
        sol = solve(qp)
        times.append(sol.solve_time_us)
        return sol

    def timed_task(*args):
        count = len(times)
        x = task(*args)
        if x is not None and len(times) == count:  # solved on the compiled path itself
            times.append(backend.task_solve_us)
        return x

    backend._solve = timed
    if task is not None:
        backend.solve_task = timed_task
    totals = []
    try:
        for _ in range(calls):
            start = len(times)
            command()
            totals.append(sum(times[start:]))
    finally:
        del backend._solve
        if task is not None:
            del backend.solve_task
    return float(np.median(totals))


def _row(name: str, command, backend=None) -> dict:
    """Timing of ``command``; with its ``backend``, the raw solver time too (measured
    after the timing, so that the medians do not pay for the instrumentation)."""
    command()  # build the solver objects outside the timing
    row = {"name": name, **time_call(command)}
    if backend is not None:
        row["raw_us"] = _raw_us(command, backend)
        row["overhead_us"] = row["median_us"] - row["raw_us"]
    return row


def _closed_form_rows(J, errors, h, g) -> list[dict]:
    rows = []
    for name in LAWS:
        law = get_law(name, **_PARAMS.get(name, {}))
        rows.append(_row(f"closed_form {name}", lambda law=law: law(J, next(errors), h, g)))
    return rows


def solver_bench(backends=None, laws=None) -> list[dict]:
    """Median/p95 µs per command of each law x formulation x backend, and the targets' rows.

    ``backends`` defaults to :data:`DEFAULT_BACKENDS` (those installed); ``laws`` to every
    law of :data:`qpvfs.laws.LAWS` and the inequality laws. Rows are named
    ``"<formulation> <law> <backend>"`` (``"closed_form <law>"`` for the references).
    """
    backends = [b for b in (backends or DEFAULT_BACKENDS) if b in available_backends()]
    names = list(laws or [*LAWS, *SHORTHANDS])
    J, errors, h, g, context = _inputs()
    rows = _closed_form_rows(J, errors, h, g)
    for name, formulation, backend in itertools.product(names, ("wls", "hqp"), backends):
        if name in SHORTHANDS and backend == "numpy":
            continue  # the numpy reference needs inactive inequalities
        law = get_law(name, formulation, backend, **_PARAMS.get(name, {}))

        def command(law=law):
            return law(J, next(errors), h, g, context=context)

        rows.append(_row(f"{formulation} {name} {backend}", command, law.formulation.backend))
    return rows + _target_rows(J, errors, context) + qp_rows()


def qp_rows(sizes=(6, 12, 20)) -> list[dict]:
    """One backend call along a servo-like sequence of wls QPs with 2n bound rows (a few
    active), for n in ``sizes``: the persistent proxsuite object against one-shot
    qpsolvers:proxqp on the same sequence (each from its start). The medians time
    ``backend.solve`` alone; ``raw_us`` comes from further calls afterwards, with the
    solver call instrumented."""
    rows = []
    for n in sizes:
        qps = _servo_qps(n)
        for backend in ("proxsuite", "qpsolvers:proxqp"):
            if backend in available_backends():
                solver, cycle = get_backend(backend), itertools.cycle(qps)
                rows.append(_row(f"qp n={n} {backend}", lambda: solver.solve(next(cycle)), solver))
    return rows


def _servo_qps(n: int, count: int = 200) -> list[QP]:
    """QPs of a servo: the error decays by 2 % a call and drifts along a second direction."""
    rng = np.random.default_rng(n)
    J, e, drift = rng.standard_normal((n + 2, n)), rng.standard_normal(n + 2), rng.standard_normal(n + 2)
    C = 0.1 * rng.standard_normal((2 * n, n))
    bounds = (C, np.full(2 * n, -0.05), np.full(2 * n, 0.05))
    return [task_qp(Task(J, -0.5 * np.exp(-0.02 * i) * (e + 0.2 * np.sin(0.05 * i) * drift)), 1e-6, None, bounds)
            for i in range(count)]


def _target_rows(J, errors, context) -> list[dict]:
    """The QP targets' rows, the law as the loop calls it (``command_unchecked``; the QP's
    assembly and the result's verification included): ``classical`` wls on proxsuite and
    qpsolvers:proxqp at k = 8, n = 6 (h all ones, no g: one QP), and the two-level hqp
    cascade (task, then the secondary motion g) on a rank-6 task of n = 7 (a 7-DOF arm's
    L cJc), on the same backends, with the closed form on the same inputs."""
    ones = np.ones(K)
    rng = np.random.default_rng(7)
    J7, g7 = rng.standard_normal((K, 6)) @ rng.standard_normal((6, 7)), rng.standard_normal(7)
    rows = []
    for formulation, A, g in (("wls", J, None), ("hqp", J7, g7)):
        law = get_law("classical")
        rows.append(_row(f"law classical closed form, inputs of the {formulation} rows",
                         lambda law=law, A=A, g=g: law.command_unchecked(A, next(errors), ones, g)))
        for backend in ("proxsuite", "qpsolvers:proxqp"):
            if backend in available_backends():
                law = get_law("classical", formulation, backend)
                rows.append(_row(f"law {formulation} classical {backend}",
                                 lambda law=law, A=A, g=g: law.command_unchecked(A, next(errors), ones, g, context),
                                 law.formulation.backend))
    return rows
