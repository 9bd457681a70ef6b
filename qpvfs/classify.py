"""Seed 000 Table I, measured: Jacobian classes, activation sweeps, continuity verdicts.

A law is swept by moving the activation h of one feature row from 1 down to 0 (on a
geometric grid down to 1e-12, then exactly 0) with the other rows fully active. Its
*rate* is the largest ||delta qdot|| / delta h between consecutive grid points, for a
unit-norm error and unit-norm Jacobian rows. A bounded rate (at most
:data:`CONTINUITY_THRESHOLD`) means continuous; a discontinuity at h = 0 shows as a rate
of about ||jump|| / 1e-12, and the damped inverse (19) as about 1 / eta.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from qpvfs.errors import DomainError
from qpvfs.laws import get_law
from qpvfs.validation import (
    as_activation,
    as_jacobian,
    as_matrix,
    as_vector,
    check_count,
    check_nonnegative,
    check_positive,
)

__all__ = [
    "CONTINUITY_THRESHOLD",
    "JACOBIAN_CLASSES",
    "SWEEP",
    "TABLE_I",
    "TABLE_I_LAWS",
    "activation_sweep",
    "classify",
    "command_sweep",
    "decoupled",
    "fully_redundant",
    "max_rate",
    "non_redundant",
    "redundant",
    "verdict",
]

#: Activations of the swept row: 1 down to 1e-12 geometrically (20 points a decade), then 0.
SWEEP = np.concatenate([np.logspace(0.0, -12.0, 241), [0.0]])
#: Largest rate (||delta qdot|| / delta h, unit-norm data) still called continuous.
CONTINUITY_THRESHOLD = 1e3

#: The laws of Table I with their parameters (eta = 1e-6 for (19), as in the paper).
TABLE_I_LAWS: dict[str, dict] = {
    "full_approx": {},
    "no_approx": {},
    "dls": {"eta": 1e-6},
    "approx_jacobian": {},
    "continuous": {},
}
#: Seed 000 Table I (plus (43), continuous everywhere by Theorem 5.1), per Jacobian class.
TABLE_I: dict[str, dict[str, str]] = {
    "full_approx": dict.fromkeys(("non_redundant", "decoupled", "redundant", "fully_redundant"), "discontinuous"),
    "no_approx": {"non_redundant": "discontinuous", "decoupled": "discontinuous", "redundant": "discontinuous", "fully_redundant": "continuous"},
    "dls": {"non_redundant": "discontinuous", "decoupled": "discontinuous", "redundant": "discontinuous", "fully_redundant": "continuous"},
    "approx_jacobian": {"non_redundant": "discontinuous", "decoupled": "continuous", "redundant": "discontinuous", "fully_redundant": "discontinuous"},
    "continuous": dict.fromkeys(("non_redundant", "decoupled", "redundant", "fully_redundant"), "continuous"),
}


def _unit_rows(J: np.ndarray) -> np.ndarray:
    return J / np.linalg.norm(J, axis=1, keepdims=True)


def non_redundant(rng: np.random.Generator, n: int = 6) -> tuple[np.ndarray, int]:
    """A full-row-rank 4 x n Jacobian (Def. 3.3); the swept row is the last."""
    return _unit_rows(rng.standard_normal((4, n))), 3


def decoupled(rng: np.random.Generator, n: int = 6) -> tuple[np.ndarray, int]:
    """A 4 x n full-row-rank Jacobian whose last row is decoupled from the others (Def. 3.7).

    The last row lies in the null space of the first three, so J_2 J_1^+ = 0 and
    J_1 J_2^+ = 0 (Corollary 3.2).
    """
    J1 = rng.standard_normal((3, n))
    J2 = rng.standard_normal(n)
    J2 -= np.linalg.pinv(J1) @ (J1 @ J2)
    return _unit_rows(np.vstack([J1, J2])), 3


def redundant(rng: np.random.Generator, n: int = 6) -> tuple[np.ndarray, int]:
    """[J_B; chi_B J_B; J_A] (eq. (11)): redundant, not fully redundant; the swept row is J_A.

    J_B is 3 x n, chi_B J_B adds two combinations of its rows, J_A is one independent row.
    """
    JB = rng.standard_normal((3, n))
    chi = rng.standard_normal((2, 3))
    JA = rng.standard_normal((1, n))
    return _unit_rows(np.vstack([JB, chi @ JB, JA])), 5


def fully_redundant(rng: np.random.Generator, n: int = 6) -> tuple[np.ndarray, int]:
    """A generic (n + 2) x n Jacobian: every row combines the others (Corollary 3.1)."""
    return _unit_rows(rng.standard_normal((n + 2, n))), n + 1


JACOBIAN_CLASSES: dict[str, Callable[[np.random.Generator], tuple[np.ndarray, int]]] = {
    "non_redundant": non_redundant,
    "decoupled": decoupled,
    "redundant": redundant,
    "fully_redundant": fully_redundant,
}


def activation_sweep(law, J: np.ndarray, e: np.ndarray, row: int, hs=SWEEP) -> np.ndarray:
    """The commands (len(hs), n) of ``law`` as the activation of ``row`` takes each value of hs."""
    J = as_jacobian("J", J)
    k = J.shape[0]
    row = check_count("row", row)
    if row >= k:
        raise DomainError(f"row must index a row of J (0 <= row < {k}); got {row}")
    h = np.ones(k)

    def command(value: float) -> np.ndarray:
        h[row] = value
        return law(J, e, h)

    return command_sweep(command, hs)


def command_sweep(command: Callable[[float], np.ndarray], hs=SWEEP) -> np.ndarray:
    """The commands (len(hs), n) ``command(h)`` for each activation h of hs (values in [0, 1]):
    the sweep of :func:`activation_sweep` for any activation (a stack's row or level)."""
    if not callable(command):
        raise DomainError(f"command must be a callable of one activation returning a command; got {command!r}")
    hs = as_activation("hs", hs, as_vector("hs", hs).size)
    return np.array([command(value) for value in hs])


def max_rate(hs, qdots: np.ndarray) -> float:
    """Largest ||qdot_{i+1} - qdot_i|| / |h_{i+1} - h_i| along a sweep (at least 2 distinct
    consecutive activations; ``qdots`` has one row per activation)."""
    hs = as_vector("hs", hs)
    qdots = as_matrix("qdots", qdots, rows=hs.size)
    dh = np.abs(np.diff(hs))
    if not (dh.size and dh.min() > 0.0):
        raise DomainError(f"hs must hold at least 2 values, each different from the previous; got {hs}")
    return float(np.max(np.linalg.norm(np.diff(qdots, axis=0), axis=1) / dh))


def verdict(rate: float, threshold: float = CONTINUITY_THRESHOLD) -> str:
    """'continuous' when the sweep's rate is at most ``threshold``, else 'discontinuous'."""
    return "continuous" if check_nonnegative("rate", rate) <= check_positive("threshold", threshold) else "discontinuous"


def classify(
    laws: Mapping[str, dict] = TABLE_I_LAWS,
    seed: int = 0,
    n: int = 6,
    formulation: str = "closed_form",
    backend: str | None = None,
) -> dict[str, dict[str, float]]:
    """The measured rate of each law (name -> params) on each Jacobian class, seeded;
    ``formulation`` and ``backend`` as in :func:`qpvfs.laws.get_law`; n >= 4 joints."""
    rng = np.random.default_rng(check_count("seed", seed))
    n = check_count("n", n, 4)
    cases = {}
    for cls_name, make in JACOBIAN_CLASSES.items():
        J, row = make(rng, n)
        e = rng.standard_normal(J.shape[0])
        cases[cls_name] = (J, e / np.linalg.norm(e), row)
    return {
        law_name: {
            cls_name: max_rate(
                SWEEP,
                activation_sweep(get_law(law_name, formulation, backend, **params), J, e, row),
            )
            for cls_name, (J, e, row) in cases.items()
        }
        for law_name, params in laws.items()
    }
