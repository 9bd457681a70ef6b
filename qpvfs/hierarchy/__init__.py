"""Stacks of prioritised tasks whose features and whole tasks come and go (issue 14).

>>> import numpy as np
>>> from qpvfs.hierarchy import Level, get_stack
>>> top = Level(np.array([[1.0, 0.0, 0.0]]), np.array([1.0]))
>>> below = Level(np.array([[1.0, 1.0, 0.0]]), np.array([-1.0]), activation=0.5)
>>> get_stack("continuous")([top, below])
array([-0.5,  0.5,  0. ])

:class:`Level` is one task (J, e, per-row h, whole-task activation, own gain, hard rows);
:func:`get_stack` builds a resolver from a method (:mod:`qpvfs.hierarchy.methods`:
``classical``, ``continuous``, ``intermediate``, ``weighted``) and a formulation
(:mod:`qpvfs.hierarchy.solvers`: closed form, ``hqp`` cascade or daqp's native hierarchy,
``wls``). :mod:`qpvfs.hierarchy.table_i` measures a Table I of the stack (continuity when a row
or a level is activated). docs/hierarchy.md has the equations and the choices.
"""

from qpvfs.hierarchy.level import Level
from qpvfs.hierarchy.methods import METHODS, Classical, Continuous, Intermediate, Method, Weighted
from qpvfs.hierarchy.stack import NATIVE_BACKEND, Stack, get_stack, valid_pairs
from qpvfs.hierarchy.table_i import (
    STACK_CASES,
    STACK_FORMULATIONS,
    STACK_METHODS,
    STACK_SWEEP,
    STACK_THEORY,
    StackCase,
    case_rate,
    case_sweep,
    stack_cases,
    stack_table,
)

__all__ = [
    "METHODS",
    "NATIVE_BACKEND",
    "STACK_CASES",
    "STACK_FORMULATIONS",
    "STACK_METHODS",
    "STACK_SWEEP",
    "STACK_THEORY",
    "Classical",
    "Continuous",
    "Intermediate",
    "Level",
    "Method",
    "Stack",
    "StackCase",
    "Weighted",
    "case_rate",
    "case_sweep",
    "get_stack",
    "stack_cases",
    "stack_table",
    "valid_pairs",
]
