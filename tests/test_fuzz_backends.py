"""Bad and borderline QPs through every installed backend (hypothesis, seeded).

Each example draws a backend (a parameter) and a QP of n <= 8 variables of one kind:
well posed (a KKT point built in, some rows active), infeasible, unbounded, rank
deficient, huge or tiny magnitudes, NaN, non-symmetric P, a wrong shape or type. What
must hold: only :class:`QpvfsError` subclasses escape; a returned x is finite and meets
the equalities and bounds to the verification's tolerance; a well-posed problem's x is
the numpy reference's.
"""

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qpvfs.backends import QP, available_backends, get_backend
from qpvfs.backends.base import ATOL_FACTOR, MAX_QP_MAGNITUDE, PRIMAL_RTOL
from qpvfs.errors import QpvfsError
from strategies import fuzz_settings, generators

#: the backends that need every inequality inactive at the optimum (a reference)
INACTIVE_ONLY = {"numpy"}
#: absolute tolerance on x of a well-posed problem (||x|| ~ 1, cond(P) <= ~100)
X_TOL = {"casadi:proxqp": 1e-5, "casadi:osqp": 1e-5,
         "casadi:qpoases": 1e-5}
KINDS = ["good", "infeasible", "unbounded", "rank_deficient", "huge", "tiny", "nan",
         "non_symmetric", "bad_shape", "bad_type"]


def well_posed(rng, n, n_eq, n_in, active):
    """A strictly convex QP and its solution x (rows of ``C`` in ``active`` tight)."""
    M = rng.standard_normal((n + 2, n))
    P = M.T @ M + 0.5 * np.eye(n)
    x = rng.standard_normal(n)
    A, C = rng.standard_normal((n_eq, n)), rng.standard_normal((n_in, n))
    y, z = rng.standard_normal(n_eq), np.zeros(n_in)
    Cx = C @ x
    l, u = Cx - 1.0, Cx + 1.0
    l[::3] = -np.inf
    for i in range(min(active, n_in)):
        u[i], z[i] = Cx[i], 1.0 + rng.random()
    q = -(P @ x + A.T @ y + C.T @ z)
    opt = lambda a: a if a.size else None  # noqa: E731 - no rows: no block
    qp = QP(P, q, opt(A), opt(A @ x), opt(C), opt(l) if n_in else None, opt(u) if n_in else None)
    return qp, x


@st.composite
def problems(draw):
    """(kind, QP, reference x or None)."""
    rng = draw(generators())
    kind = draw(st.sampled_from(KINDS))
    n = draw(st.integers(1, 8))
    n_eq = draw(st.integers(0, max(0, n - 1)))
    n_in = draw(st.integers(0, 4))
    active = draw(st.integers(0, 2))
    qp, x = well_posed(rng, n, n_eq, n_in, active)
    fields = dict(P=qp.P, q=qp.q, A=qp.A, b=qp.b, C=qp.C, l=qp.l, u=qp.u)
    if kind == "good":
        return kind, qp, x, active
    if kind == "infeasible":  # two parallel rows with crossed requirements
        row = rng.standard_normal(n)
        C = np.vstack([row, row])
        fields.update(C=C, l=np.array([1.0, -np.inf]), u=np.array([np.inf, 0.0]), A=None, b=None)
        if n_eq and draw(st.booleans()):  # or inconsistent equalities
            fields.update(A=np.vstack([row, 2 * row]), b=np.array([0.0, 1.0]), C=None, l=None, u=None)
    elif kind == "unbounded":  # a descent direction of a singular P, no row limiting it
        v = rng.standard_normal(n)
        fields.update(P=np.zeros((n, n)), q=v, A=None, b=None, C=None, l=None, u=None)
    elif kind == "rank_deficient":
        r = draw(st.integers(0, max(0, n - 1)))
        M = rng.standard_normal((r, n))
        fields.update(P=M.T @ M, q=-M.T @ rng.standard_normal(r))
    elif kind in ("huge", "tiny"):
        exponent = draw(st.sampled_from([100, 140, 149, 151, 200, 300]))
        scale = 10.0 ** (exponent if kind == "huge" else -exponent)
        field = draw(st.sampled_from(["P", "q", "A", "C"]))
        if fields[field] is not None:
            fields[field] = fields[field] * scale
    elif kind == "nan":
        field = draw(st.sampled_from(["P", "q", "A", "b", "C", "l", "u"]))
        if fields[field] is not None:
            a = fields[field].copy()
            bad = [np.nan] if field in "lu" else [np.nan, np.inf, -np.inf]  # l, u: inf is fine
            a.flat[rng.integers(a.size)] = draw(st.sampled_from(bad))
            fields[field] = a
    elif kind == "non_symmetric":
        P = fields["P"].copy()
        if n > 1:
            P[0, -1] += draw(st.sampled_from([1e-12, 1e-6, 1.0]))
        fields["P"] = P
    elif kind == "bad_shape":
        field = draw(st.sampled_from(["P", "q", "b", "l"]))
        if fields[field] is not None:
            fields[field] = draw(st.sampled_from([fields[field][..., :-1], fields[field][None],
                                                  np.zeros((0,) * fields[field].ndim)]))
    elif kind == "bad_type":
        field = draw(st.sampled_from(["P", "q", "A", "u"]))
        fields[field] = draw(st.sampled_from([
            None if field in ("P", "q") else fields[field],
            "x", 3.0, None if fields[field] is None else fields[field].tolist(),
            None if fields[field] is None else fields[field].astype(np.float32),
            None if fields[field] is None else fields[field] + 0j,
        ]))
    if all(fields[k] is getattr(qp, k) for k in fields):  # the drawn field is absent
        return "good", qp, x, active
    return kind, QP(**fields), None, active


def norm(a: np.ndarray) -> float:
    """The 2-norm (Frobenius) of ``a``, without overflow or underflow."""
    peak = np.abs(a).max(initial=0.0)
    return peak * np.linalg.norm(a / peak) if peak > 0 else 0.0


def satisfies_its_constraints(qp: QP, x: np.ndarray, atol: float) -> bool:
    """Whether x meets the equalities and bounds of ``qp`` within the verification's
    primal tolerance (base module docstring); norms at unit scale (x may be 1e200: the
    optimum of a QP with P ~ 1e-200)."""
    nx = norm(x)
    ok = True
    if qp.n_eq:
        tol = atol + PRIMAL_RTOL * (norm(qp.A) * nx + norm(qp.b))
        ok &= norm(qp.A @ x - qp.b) <= tol
    if qp.n_in:
        Cx = qp.C @ x
        base = atol + PRIMAL_RTOL * norm(qp.C) * nx
        with np.errstate(invalid="ignore"):
            ok &= bool(np.all(qp.l - Cx <= base + PRIMAL_RTOL * np.abs(qp.l)))
            ok &= bool(np.all(Cx - qp.u <= base + PRIMAL_RTOL * np.abs(qp.u)))
    return bool(ok)


@pytest.mark.fuzz
@pytest.mark.parametrize("name", available_backends())
@fuzz_settings
@given(problem=problems())
def test_bad_and_borderline_qps(name, problem):
    kind, qp, x_ref, active = problem
    backend = get_backend(name)
    try:
        with warnings.catch_warnings():  # no numpy warning escapes a check or a solve
            warnings.simplefilter("error", RuntimeWarning)
            sol = backend.solve(qp)
    except QpvfsError as err:
        assert kind != "good" or (name in INACTIVE_ONLY and active and qp.n_in), err
        return
    # anything else escaping fails the test; a returned x is finite and feasible
    x = sol.x
    assert x.shape == (qp.n,) and np.all(np.isfinite(x))
    assert satisfies_its_constraints(qp, x, ATOL_FACTOR * backend.atol)
    assert kind not in ("infeasible", "nan", "bad_shape", "bad_type", "unbounded")
    if kind == "huge":
        assert max(np.abs(a).max() for a in (qp.P, qp.q) if a.size) <= MAX_QP_MAGNITUDE
    if kind == "good":
        np.testing.assert_allclose(x, x_ref, atol=X_TOL.get(name, 1e-6) * (1 + np.linalg.norm(x_ref)))
