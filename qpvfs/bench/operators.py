"""Cost of every operator and closed-form law at k = 8, n = 6, the continuous inverse's
scaling with k and b."""

from __future__ import annotations

import numpy as np

from qpvfs import operators
from qpvfs.activation import adaptive_gain, border_activation, switching_weight, transient
from qpvfs.laws import LAWS, get_law
from qpvfs.timing import time_call

__all__ = ["K", "N", "continuous_inverse_scaling", "law_bench", "operator_bench", "problem"]

#: Rows and columns of the task J of every timed call.
K, N = 8, 6


def problem(k: int = K, n: int = N, b: int = 2, seed: int = 0):
    """A seeded task: J (k, n), e (k,), h with b rows in the buffer, one row off, g (n,)."""
    rng = np.random.default_rng(seed)
    J, e, g = rng.standard_normal((k, n)), rng.standard_normal(k), rng.standard_normal(n)
    h = np.ones(k)
    h[:b] = np.linspace(0.2, 0.8, b)
    if b < k:
        h[-1] = 0.0
    return J, e, h, g


def operator_bench() -> list[dict]:
    """Every operator at k = 8, n = 6 (b = 2 for the activation-dependent ones)."""
    J, e, h, _ = problem()
    s = np.random.default_rng(1).uniform(-0.45, 0.45, K)
    cases = {
        "numpy.linalg.pinv": lambda: np.linalg.pinv(J),
        "pinv": lambda: operators.pinv(J),
        "damped_pinv": lambda: operators.damped_pinv(J, 1e-3),
        "continuous_inverse": lambda: operators.continuous_inverse(J, h),
        "continuous_inverse_reference": lambda: operators.continuous_inverse_reference(J, h),
        "projector": lambda: operators.projector(J),
        "norm_projector": lambda: operators.norm_projector(J, e),
        "switched_projector": lambda: operators.switched_projector(J, 0.3 * e / np.linalg.norm(e), 0.1, 0.5),
        "transient": lambda: transient(0.01, 0.05),
        "border_activation": lambda: border_activation(s, (-0.5, 0.5, -0.5, 0.5), 0.05),
        "switching_weight": lambda: switching_weight(0.3, 0.1, 0.5),
        "adaptive_gain": lambda: adaptive_gain(0.3, 0.1, 0.5),
    }
    return [{"name": name, **time_call(fn)} for name, fn in cases.items()]


def law_bench() -> list[dict]:
    """Every closed-form law at k = 8, n = 6, b = 2, with a secondary task g."""
    J, e, h, g = problem()
    rows = []
    for name in LAWS:
        law = get_law(name)
        rows.append({"name": f"law {name}", **time_call(lambda law=law: law(J, e, h, g))})
    return rows


def continuous_inverse_scaling(ks=range(4, 11), bs=range(0, 5)) -> list[dict]:
    """Fast and reference continuous inverse for each k in ``ks`` and buffer size b in ``bs``;
    rows carry ``k`` and ``b``."""
    rows = []
    for k in ks:
        for b in bs:
            J, _, h, _ = problem(k=k, b=b)
            for impl, fn in (
                ("fast", operators.continuous_inverse),
                ("reference", operators.continuous_inverse_reference),
            ):
                timing = time_call(lambda fn=fn: fn(J, h))
                rows.append({"name": f"continuous_inverse {impl} k={k} b={b}", "k": k, "b": b, **timing})
    return rows
