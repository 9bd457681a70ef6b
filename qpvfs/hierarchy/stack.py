"""A stack of prioritised tasks resolved by one method in one formulation: :func:`get_stack`."""

from __future__ import annotations

import numpy as np

from qpvfs.backends import Backend, get_backend
from qpvfs.command import Command, Context, guarded_command
from qpvfs.constraints import stack as stack_rows
from qpvfs.errors import BackendError, DomainError, ShapeError, UnknownNameError
from qpvfs.formulations import DEFAULT_BACKEND, check_resolution
from qpvfs.hierarchy.level import Level
from qpvfs.hierarchy.methods import METHODS
from qpvfs.hierarchy.solvers import Blend, Cascade, DaqpNative, WeightedWls, closed_form, weighted_closed_form
from qpvfs.validation import as_vector, check_nonnegative, check_positive

__all__ = ["NATIVE_BACKEND", "Stack", "get_stack", "valid_pairs"]

#: the ``hqp`` backend name of daqp's native hierarchical QP (``classical`` only)
NATIVE_BACKEND = "daqp"
#: the parameters of each QP formulation of a stack, with their defaults
FORMULATION_DEFAULTS = {"closed_form": {}, "hqp": {"ridge": 1e-12}, "wls": {}}


def valid_pairs() -> str:
    """'classical: closed_form, hqp; ...': every method with its formulations."""
    return "; ".join(f"{name}: {', '.join(cls.formulations)}" for name, cls in METHODS.items())


class Stack:
    """``stack(levels, g=None, *, context=None) -> qdot``; :meth:`command` gives the
    :class:`~qpvfs.command.Command` (qdot, the part due to g, the matrix applied to g).

    ``levels`` are :class:`~qpvfs.hierarchy.Level` objects in decreasing priority, all with
    the same n; ``g`` (n,) is the secondary motion, projected in the null space the levels
    leave; ``context`` carries what the levels' constraints read (q, s). Stacks pickle.
    """

    def __init__(self, method, formulation: str, solver, gain: float, backend: str | None, params: dict):
        self.method, self.formulation, self._solver, self.gain = method, formulation, solver, gain
        self.backend = backend
        self.name = " ".join(filter(None, (method.name, formulation, backend)))
        self.params = {"gain": gain, **params}

    def __repr__(self) -> str:
        return f"Stack({self.name!r}, {self.params})"

    def __call__(self, levels, g=None, *, context: Context | None = None) -> np.ndarray:
        return self.command(levels, g, context=context).qdot

    def command(self, levels, g=None, *, context: Context | None = None) -> Command:
        """The stack's command; every input checked (each :class:`Level` checks its own)."""
        if not (isinstance(levels, (list, tuple)) and levels):
            raise DomainError(f"levels must be a non-empty list or tuple of qpvfs.hierarchy.Level; got {levels!r}")
        for i, level in enumerate(levels):
            if not isinstance(level, Level):
                raise DomainError(f"levels[{i}] must be a qpvfs.hierarchy.Level; got {level!r}")
            if level.J.shape[1] != levels[0].J.shape[1]:
                raise ShapeError(f"every level must have the same n; levels[0].J has n={levels[0].J.shape[1]} "
                                 f"columns, levels[{i}].J has n={level.J.shape[1]}")
            if level.constraints and self.formulation == "closed_form":
                raise DomainError(f"the closed_form formulation takes no constraint (levels[{i}] has "
                                  f"{[c.kind for c in level.constraints]}); use formulation="
                                  f"{self.method.formulations[1]!r}")
        n = levels[0].J.shape[1]
        g = None if g is None else as_vector("g", g, n)
        if not (context is None or isinstance(context, Context)):
            raise DomainError(f"context must be a qpvfs.command.Context or None; got {context!r}")
        return self.command_unchecked(levels, g, context)

    def command_unchecked(self, levels, g, context=None) -> Command:
        """:meth:`command` on inputs known valid; the output is still guarded."""
        gains = [self.gain if level.gain is None else level.gain for level in levels]
        hards = [stack_rows(level.constraints, level.J, level.e, level.h, context) for level in levels]
        parts = self._solver(self.method, levels, gains, g, hards, levels[0].J.shape[1])
        return guarded_command(self.name, *parts)


def _split(method_cls, formulation: str, params: dict) -> tuple[dict, dict]:
    """(method's, formulation's) parameters; an unknown one is a DomainError."""
    own = FORMULATION_DEFAULTS[formulation]
    unknown = sorted(set(params) - set(method_cls.defaults) - set(own))
    if unknown:
        raise DomainError(f"stack {method_cls.name!r} ({formulation}) has no parameter {unknown[0]!r}; its "
                          f"parameters are {sorted({'gain', *method_cls.defaults, *own})}")
    return ({k: v for k, v in params.items() if k in method_cls.defaults},
            {**own, **{k: v for k, v in params.items() if k in own}})


def get_stack(method: str, formulation: str = "closed_form", backend=None, gain: float = 0.5, **params) -> Stack:
    """The stack resolver ``method`` in ``formulation`` (see :func:`valid_pairs`).

    ``method``: "classical", "continuous", "intermediate" or "weighted"
    (:mod:`qpvfs.hierarchy.methods`); ``formulation``: "closed_form" (every method), "hqp"
    (the three recursive ones) or "wls" (weighted); ``backend``: a backend name of
    :func:`qpvfs.backends.available_backends` or a :class:`~qpvfs.backends.Backend`
    (default "proxsuite"), or "daqp" for daqp's native hierarchical QP (hqp ``classical``);
    ``gain`` (1/s, > 0) for the levels without their own; ``params``: the method's (eta,
    max_buffer, factor, damping) and the formulation's (hqp: ridge, relative to the
    level's scale: a fraction of max |M|^2, M its weighted projected rows; see :class:`~qpvfs.hierarchy.solvers.Cascade`).
    """
    if not (isinstance(method, str) and method in METHODS):
        raise UnknownNameError(f"unknown stack method {method!r}; available methods: {', '.join(METHODS)}")
    cls = METHODS[method]
    if not (isinstance(formulation, str) and formulation in cls.formulations):
        raise UnknownNameError(f"method {method!r} has no formulation {formulation!r}; the valid pairs are "
                               f"{valid_pairs()}")
    gain = check_positive("gain", gain)
    method_params, own = _split(cls, formulation, params)
    built = cls(**method_params)
    shown = {**built.params, **own}
    if formulation == "closed_form":
        if backend is not None:
            raise DomainError(f"the closed_form formulation takes no backend; got backend={backend!r}")
        solver = weighted_closed_form if method == "weighted" else _blended(method, closed_form)
        return Stack(built, formulation, solver, gain, None, shown)
    if formulation == "hqp":  # checked whatever the backend (daqp's native path does not read it)
        own["ridge"] = check_nonnegative("ridge", own["ridge"])
    if backend == NATIVE_BACKEND and formulation == "hqp":
        if method != "classical" or built.eta:
            raise UnknownNameError(f"backend {NATIVE_BACKEND!r} (daqp's native hierarchical QP) solves the "
                                   f"'classical' method without damping (eta = 0) only; got method {method!r}, "
                                   f"eta={built.eta}; the hqp cascade solves every method on any backend")
        return Stack(built, formulation, DaqpNative(), gain, NATIVE_BACKEND, {**shown, "backend": NATIVE_BACKEND})
    if not (backend is None or isinstance(backend, (str, Backend))):
        raise BackendError(f"backend must be a backend name or a qpvfs.backends.Backend; got {backend!r}")
    backend = backend if isinstance(backend, Backend) else get_backend(DEFAULT_BACKEND if backend is None else backend)
    shown["backend"] = backend.name
    if formulation == "wls":
        check_resolution(built.damping, backend, "weighted wls damps by damping")
        return Stack(built, formulation, WeightedWls(backend), gain, backend.name, shown)
    if built.eta:  # the damped QPs' ridge is eta^2
        check_resolution(built.eta ** 2, backend, f"hqp {method!r} damps by eta^2")
    return Stack(built, formulation, _blended(method, Cascade(backend, own["ridge"])), gain, backend.name, shown)


def _blended(method: str, solver):
    """``solver``, blended over the stack's binary patterns for ``continuous`` (:class:`Blend`)."""
    return Blend(solver) if method == "continuous" else solver
