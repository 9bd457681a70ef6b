"""The control laws: ``LAWS`` (name -> law class), the shorthands and :func:`get_law`.

Every law is called as ``law(J, e, h=None, g=None) -> qdot`` (:mod:`qpvfs.laws.base`);
``law.command(...)`` returns a :class:`~qpvfs.command.Command` that also holds the part of
qdot due to g and the projector applied to it. The laws of seed 000 are in
:mod:`qpvfs.laws.seed000`, those of seed 003 in :mod:`qpvfs.laws.seed003`; a law defined
elsewhere joins them with :func:`~qpvfs.laws.registry.register_law` (docs/extending.md).
"""

from __future__ import annotations

from qpvfs.command import Command, Context, guarded_command
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.formulations import FORMULATIONS, make_law
from qpvfs.laws.base import Law
from qpvfs.laws.registry import LAWS, SHORTHANDS, SecondaryOnly, Shorthand, register_law, register_shorthand
from qpvfs.laws.seed000 import ApproxError, ApproxJacobian, Continuous, DampedLeastSquares, FullApprox, NoApprox
from qpvfs.laws.seed003 import Classical, LargeProjection, LargeProjectionAdaptive, Norm, NormSwitched

__all__ = [
    "LAWS",
    "SHORTHANDS",
    "ApproxError",
    "ApproxJacobian",
    "Classical",
    "Command",
    "Context",
    "Continuous",
    "DampedLeastSquares",
    "FullApprox",
    "LargeProjection",
    "LargeProjectionAdaptive",
    "Law",
    "NoApprox",
    "Norm",
    "NormSwitched",
    "SecondaryOnly",
    "Shorthand",
    "get_law",
    "law_names",
    "guarded_command",
    "register_law",
    "register_shorthand",
]


def law_names() -> list[str]:
    """Every law name of the QP formulations: the laws, then the shorthands."""
    return [*LAWS, *SHORTHANDS]


def get_law(name: str, formulation: str = "closed_form", backend=None, *, constraints=(), **params):
    """The law registered as ``name``, built with ``params`` (gain, eta, e0, e1, ...).

    ``formulation`` = "closed_form" (default) gives the papers' operators (a :class:`Law`;
    no backend, no constraint); "wls" or "hqp" solves the law's tasks as QPs on ``backend``
    (a name, default "proxsuite", or a :class:`qpvfs.backends.Backend`) within
    ``constraints`` (:class:`qpvfs.constraints.Constraint` objects or dicts
    ``{"kind": ..., **params}``), with the formulation's parameters among ``params``
    (:func:`qpvfs.formulations.make_law`). ``name`` may be a shorthand of :data:`SHORTHANDS`
    (QP formulations only).
    """
    if not (isinstance(formulation, str) and formulation in ("closed_form", *FORMULATIONS)):
        raise UnknownNameError(f"unknown formulation {formulation!r}; available: "
                               f"closed_form, {', '.join(FORMULATIONS)}")
    if not (isinstance(name, str) and (name in LAWS or name in SHORTHANDS)):
        shown = LAWS if formulation == "closed_form" else law_names()
        raise UnknownNameError(f"unknown law {name!r}; available laws: {', '.join(shown)}")
    if formulation != "closed_form":
        own = {key: params.pop(key) for key in FORMULATIONS[formulation].defaults if key in params}
        if name in SHORTHANDS:
            law, extra, shown = SHORTHANDS[name](**params)
            return make_law(law, formulation, backend, constraints=(*extra, *_sequence(constraints)),
                            name=name, shown_params=shown, **own)
        return make_law(LAWS[name](**params), formulation, backend, constraints=constraints, **own)
    if backend is not None:
        raise DomainError(f"the closed_form formulation takes no backend; got backend={backend!r}")
    if name in SHORTHANDS or not (isinstance(constraints, (list, tuple)) and not constraints):
        what = f"law {name!r} has constraints" if name in SHORTHANDS else f"constraints={constraints!r} given"
        raise DomainError(f"the closed_form formulation takes no constraint ({what}); use "
                          f"formulation='wls' or 'hqp'")
    return LAWS[name](**params)


def _sequence(constraints):
    """``constraints`` as a tuple (make_law checks each, and refuses a non-sequence)."""
    if not isinstance(constraints, (list, tuple)):
        raise DomainError(f"constraints must be a list or tuple of constraints; got {constraints!r}")
    return tuple(constraints)
