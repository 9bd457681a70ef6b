"""A Table I of the stack: the continuity of every method and formulation of
:mod:`qpvfs.hierarchy` when a row of level 1 or 2, or a whole level, is activated.

Measured as :mod:`qpvfs.classify` measures seed 000's Table I (:func:`~qpvfs.classify.command_sweep`,
:func:`~qpvfs.classify.max_rate`, :data:`~qpvfs.classify.CONTINUITY_THRESHOLD`), on two-level
stacks with unit-norm rows and a unit-norm error per level, the other activations at 1. The
grid is :data:`STACK_SWEEP`: a stack's jump may sit at 0 (the swept activation leaves 0) or
at 1 (a level below loses rank as the swept one reaches 1, docs/hierarchy.md).

The class of a swept row is the class (seed 000 Defs. 3.3-3.6) of that row in its level's
projected Jacobian J~_i = J_i P_{i-1}, the levels above fully active: its combinations are
taken modulo the row space of the levels above. A level *conflicts* with the one above when
their row spaces intersect (rank [J_1; J_2] < rank J_1 + rank J_2), else it is *compatible*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpvfs.classify import SWEEP, _unit_rows, command_sweep, max_rate, verdict
from qpvfs.errors import DomainError, SolverError, UnknownNameError
from qpvfs.hierarchy.level import Level
from qpvfs.hierarchy.stack import Stack, get_stack
from qpvfs.validation import check_count

__all__ = [
    "STACK_CASES",
    "STACK_ETA",
    "STACK_FORMULATIONS",
    "STACK_METHODS",
    "STACK_SWEEP",
    "STACK_THEORY",
    "StackCase",
    "case_rate",
    "case_sweep",
    "stack_cases",
    "stack_table",
]

#: Activations of the swept row or level: 1 down to 0, geometric to 1e-12 at both ends.
STACK_SWEEP = np.unique(np.concatenate([SWEEP, 1.0 - SWEEP]))[::-1]
#: The damped variants' eta, seed 000 Table I's for (19).
STACK_ETA = 1e-6

_CLASSES = ("non_redundant", "redundant", "fully_redundant")
#: case -> what is swept, with the class of the row (or the level's relation to the other).
STACK_CASES: dict[str, str] = {
    **{f"level1_row.{c}": f"a {c.replace('_', '-')} row of level 1, level 2 compatible" for c in _CLASSES},
    "level1_row.conflicting": "a non-redundant row of level 1, level 2 conflicting with it",
    **{f"level2_row.{c}": f"a {c.replace('_', '-')} row of level 2 (modulo level 1)" for c in _CLASSES},
    **{f"level{i}_inserted.{r}": f"level {i}'s activation, level 2 {r} with level 1"
       for i in (1, 2) for r in ("compatible", "conflicting")},
}

#: label -> (method, parameters): each method with eta = 0 and its damped variant.
STACK_METHODS: dict[str, tuple[str, dict]] = {
    "classical": ("classical", {}),
    f"classical, eta={STACK_ETA:g}": ("classical", {"eta": STACK_ETA}),
    "continuous": ("continuous", {}),
    f"continuous, eta={STACK_ETA:g}": ("continuous", {"eta": STACK_ETA}),
    "intermediate": ("intermediate", {}),
    f"intermediate, eta={STACK_ETA:g}": ("intermediate", {"eta": STACK_ETA}),
    "weighted": ("weighted", {}),
}
_UNDAMPED = ("classical", "continuous", "intermediate")
#: key -> (formulation, backend, method labels run): every formulation of docs/hierarchy.md;
#: the damped variants are not run on hqp/proxsuite (their QPs' ridge eta^2 = 1e-12 is below
#: proxsuite's 100 eps_abs = 1e-7: the answers would be its tolerance); wls on the exact numpy
#: backend and on proxsuite.
STACK_FORMULATIONS: dict[str, tuple[str, str | None, tuple[str, ...]]] = {
    "closed_form": ("closed_form", None, tuple(STACK_METHODS)),
    "hqp/proxsuite": ("hqp", "proxsuite", _UNDAMPED),
    "hqp/daqp": ("hqp", "daqp", ("classical",)),
    "wls/numpy": ("wls", "numpy", ("weighted",)),
    "wls/proxsuite": ("wls", "proxsuite", ("weighted",)),
}


def _theory(method: str) -> dict[str, str]:
    """The predicted verdicts: classical is law (18) on J~_i (Table I) and jumps at any level
    insertion (Theorem 4.1); continuous, the multilinear blend of classical's solutions at
    the binary activations (40), is continuous in every activation; intermediate depends on
    no activation through J~_i."""
    jumps = {"classical": {c for c in STACK_CASES if not c.endswith("fully_redundant")},
             "continuous": set(), "intermediate": set()}[method]
    return {c: "discontinuous" if c in jumps else "continuous" for c in STACK_CASES}


#: label -> case -> predicted verdict (the damped variants as theirs without damping: seed 000
#: Sec. IV-D, the damping smooths a band of h of width about eta); weighted has none.
STACK_THEORY: dict[str, dict[str, str]] = {
    label: _theory(method) for label, (method, _) in STACK_METHODS.items() if method in _UNDAMPED
}


@dataclass(frozen=True, eq=False)
class StackCase:
    """The levels (J_i, e_i) in decreasing priority (stored as checked float64 arrays) and the
    activation swept: row ``row`` of level ``level`` (0-based), or that level's whole
    activation when ``row`` is None."""

    levels: tuple[tuple[np.ndarray, np.ndarray], ...]
    level: int
    row: int | None

    def __post_init__(self):
        if not (isinstance(self.levels, tuple) and self.levels
                and all(isinstance(pair, tuple) and len(pair) == 2 for pair in self.levels)):
            raise DomainError(f"levels must be a non-empty tuple of (J, e) pairs; got {self.levels!r}")
        checked = [Level(J, e) for J, e in self.levels]  # each (J, e) checked as a Level's
        object.__setattr__(self, "levels", tuple((level.J, level.e) for level in checked))
        if check_count("level", self.level) >= len(checked):
            raise DomainError(f"level must index a level (0 <= level < {len(checked)}); got {self.level}")
        k = checked[self.level].J.shape[0]
        if self.row is not None and check_count("row", self.row) >= k:
            raise DomainError(f"row must index a row of level {self.level} (0 <= row < {k}) or be None; got {self.row}")

    def at(self, value: float) -> list[Level]:
        """The levels with the swept activation at ``value``."""
        out = []
        for i, (J, e) in enumerate(self.levels):
            h, activation = np.ones(J.shape[0]), 1.0
            if i == self.level and self.row is None:
                activation = value
            elif i == self.level:
                h[self.row] = value
            out.append(Level(J, e, h, activation))
        return out


def _combine(rng, rows: int, *bases: np.ndarray) -> np.ndarray:
    """``rows`` generic combinations of the rows of ``bases`` (every one used)."""
    basis = np.vstack(bases)
    return rng.standard_normal((rows, basis.shape[0])) @ basis


def stack_cases(seed: int = 0, n: int = 7) -> dict[str, StackCase]:
    """The cases of :data:`STACK_CASES`, seeded, on n >= 6 joints (every row unit-norm)."""
    rng = np.random.default_rng(check_count("seed", seed))
    n = check_count("n", n, 6)

    def generic(k):
        return rng.standard_normal((k, n))

    def case(J1, J2, level, row):
        es = (rng.standard_normal(len(J1)), rng.standard_normal(len(J2)))
        return StackCase(tuple((_unit_rows(J), e / np.linalg.norm(e)) for J, e in zip((J1, J2), es)), level, row)

    JB, J1 = generic(2), generic(3)
    top = generic(2)
    JB2 = generic(2)
    compatible, conflicting = generic(2), np.vstack([_combine(rng, 1, top), generic(1)])
    return {
        "level1_row.non_redundant": case(J1, generic(2), 0, 2),
        "level1_row.redundant": case(np.vstack([JB, _combine(rng, 1, JB), generic(1)]), generic(2), 0, 3),  # (11)
        "level1_row.fully_redundant": case(_combine(rng, 5, generic(3)), generic(2), 0, 4),  # Cor. 3.1
        "level1_row.conflicting": case(J1, np.vstack([_combine(rng, 1, J1), generic(1)]), 0, 2),
        "level2_row.non_redundant": case(top, generic(3), 1, 2),
        "level2_row.redundant": case(top, np.vstack([JB2, _combine(rng, 1, JB2, top), generic(1)]), 1, 3),
        "level2_row.fully_redundant": case(top, _combine(rng, 4, generic(2), top), 1, 3),
        "level1_inserted.compatible": case(top, compatible, 0, None),
        "level1_inserted.conflicting": case(top, conflicting, 0, None),
        "level2_inserted.compatible": case(top, compatible, 1, None),
        "level2_inserted.conflicting": case(top, conflicting, 1, None),
    }


def case_sweep(stack: Stack, case: StackCase, hs=STACK_SWEEP) -> np.ndarray:
    """The commands (len(hs), n) of ``stack`` as the case's activation takes each value of hs."""
    if not isinstance(stack, Stack):
        raise DomainError(f"stack must be a qpvfs.hierarchy.Stack (get_stack(...)); got {stack!r}")
    if not isinstance(case, StackCase):
        raise DomainError(f"case must be a qpvfs.hierarchy.StackCase (stack_cases()[name]); got {case!r}")
    return command_sweep(lambda value: stack(case.at(value)), hs)


def case_rate(stack: Stack, case: StackCase, hs=STACK_SWEEP) -> float:
    """The largest ||delta qdot|| / delta activation of ``stack`` along the case's sweep."""
    return max_rate(hs, case_sweep(stack, case, hs))


def stack_table(formulations=STACK_FORMULATIONS, seed: int = 0, n: int = 7, gain: float = 0.5) -> dict:
    """{formulation key: {method label: {case: cell}}} for the pairs of ``formulations`` (key ->
    (formulation, backend, labels of :data:`STACK_METHODS`)), on :func:`stack_cases` (seed, n)
    with ``gain`` (1/s). A cell is {"rate", "verdict", "theory", "deviation"}, or {"error",
    "theory"} when the formulation fails on the sweep (a SolverError): "theory" is
    :data:`STACK_THEORY`'s verdict (None for weighted), "deviation" the largest
    ||qdot - qdot_closed_form|| along the sweep (rad/s; None for the closed form itself)."""
    if not isinstance(formulations, dict):
        raise DomainError(f"formulations must be a dict key -> (formulation, backend, method labels); "
                          f"got {formulations!r}")
    cases = stack_cases(seed, n)
    closed: dict[tuple[str, str], np.ndarray] = {}  # (label, case) -> the closed form's sweep

    def reference(label: str, name: str) -> np.ndarray:
        if (label, name) not in closed:
            method, params = STACK_METHODS[label]
            closed[label, name] = case_sweep(get_stack(method, "closed_form", None, gain, **params), cases[name])
        return closed[label, name]

    table = {}
    for key, entry in formulations.items():
        formulation, backend, labels = _entry(key, entry)
        table[key] = {}
        for label in labels:
            method, params = STACK_METHODS[label]
            stack = get_stack(method, formulation, backend, gain, **params)
            theory = STACK_THEORY.get(label, {})
            row = table[key][label] = {}
            for name, case in cases.items():
                try:
                    qdots = case_sweep(stack, case)
                except SolverError as err:
                    row[name] = {"error": str(err), "theory": theory.get(name)}
                    continue
                if formulation == "closed_form":
                    closed[label, name], deviation = qdots, None
                else:
                    deviation = float(np.linalg.norm(qdots - reference(label, name), axis=1).max())
                rate = max_rate(STACK_SWEEP, qdots)
                row[name] = {"rate": rate, "verdict": verdict(rate), "theory": theory.get(name),
                             "deviation": deviation}
    return table


def _entry(key, entry) -> tuple[str, str | None, tuple[str, ...]]:
    """A ``formulations`` entry (formulation, backend, method labels), checked."""
    if not (isinstance(entry, tuple) and len(entry) == 3 and isinstance(entry[2], tuple)):
        raise DomainError(f"formulations[{key!r}] must be a tuple (formulation, backend, method labels); "
                          f"got {entry!r}")
    unknown = [label for label in entry[2] if label not in STACK_METHODS]
    if unknown:
        raise UnknownNameError(f"formulations[{key!r}] names an unknown method label {unknown[0]!r}; "
                               f"the labels are {list(STACK_METHODS)}")
    return entry
