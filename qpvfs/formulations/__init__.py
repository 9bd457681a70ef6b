"""Formulations: the command of a law derived from its tasks, in closed form or as QPs.

>>> import numpy as np
>>> from qpvfs.laws import get_law
>>> law = get_law("classical", "hqp", "numpy", gain=0.5)
>>> J, e = np.eye(2), np.array([1.0, -2.0])
>>> law(J, e)
array([-0.5,  1. ])

:class:`~qpvfs.formulations.base.FormulatedLaw` derives the command of any law from its
terms (:mod:`qpvfs.formulations.base`); :class:`ClosedForm` solves each task by its
pseudo-inverse, :class:`Wls` as one weighted least-squares QP, :class:`Hqp` as a cascade of
QPs, the last two on any backend and within any constraints (:mod:`qpvfs.constraints`).
:func:`make_law` builds a formulated law from a law object; names are resolved by
:func:`qpvfs.laws.get_law`, which imports this package (never the reverse).
"""

from __future__ import annotations

from qpvfs.backends import Backend, get_backend
from qpvfs.command import Command, Context
from qpvfs.constraints import make_constraint
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.formulations.base import FormulatedLaw
from qpvfs.formulations.closed_form import ClosedForm
from qpvfs.formulations.hqp import Hqp
from qpvfs.formulations.wls import Wls
from qpvfs.peers import Pink

__all__ = [
    "DEFAULT_BACKEND",
    "RESOLUTION_FACTOR",
    "FORMULATIONS",
    "ClosedForm",
    "Command",
    "Context",
    "FormulatedLaw",
    "Hqp",
    "Wls",
    "check_resolution",
    "make_law",
]

#: the QP formulations by name; ``pink`` is a peer library solving the whole law (qpvfs.peers)
FORMULATIONS = {"hqp": Hqp, "wls": Wls, "pink": Pink}
DEFAULT_BACKEND = "proxsuite"

#: A damping eps below this multiple of an iterative backend's eps_abs is not resolved: the
#: eps-weighted directions carry relative errors of about eps_abs / eps (docs/backends.md).
RESOLUTION_FACTOR = 100.0


def _check_damping(name: str, law, formulation: str, backend: Backend, own: dict) -> None:
    """Refuse a damping the backend cannot resolve (it would return its warm start)."""
    if law.damping_param is not None:
        damping, what = getattr(law, law.damping_param) ** 2, f"{law.damping_param}^2"
    elif formulation == "wls":
        damping, what = own.get("eps", Wls.defaults["eps"]), "eps"
    else:
        return
    check_resolution(damping, backend, f"{formulation} law {name!r} damps by {what}")


def check_resolution(damping: float, backend: Backend, what: str) -> None:
    """Refuse a ``damping`` below :data:`RESOLUTION_FACTOR` times ``backend``'s eps_abs:
    the solver would stop at its warm start. ``what`` names it ("hqp law 'dls' damps by
    eta^2")."""
    floor = RESOLUTION_FACTOR * backend.eps_abs
    if damping < floor:
        raise DomainError(
            f"{what} = {damping:g}, below what backend {backend.name!r} resolves ({RESOLUTION_FACTOR:g} x "
            f"eps_abs = {floor:g}): the solver would stop at its warm start. Raise it, lower the backend's "
            f"eps_abs, or use an exact backend (numpy, qpsolvers:daqp, qpsolvers:quadprog)"
        )


def make_law(law, formulation: str, backend: str | Backend | None = None, *, constraints=(),
             name: str | None = None, shown_params: dict | None = None, **params):
    """The law object ``law`` solved by ``formulation`` ("wls" or "hqp") on ``backend``
    within ``constraints`` (use :func:`qpvfs.laws.get_law` for a law by name).

    ``law`` is a :class:`qpvfs.laws.Law` (anything with ``name``, ``equation``, ``params``,
    ``damping_param`` and ``terms``); ``params`` are the formulation's (``eps`` for wls;
    ``ridge``, ``rtol`` for hqp). ``backend`` is a backend name (default ``"proxsuite"``) or
    a :class:`Backend` (to set its tolerances). ``constraints`` are
    :class:`~qpvfs.constraints.Constraint` objects or dicts ``{"kind": ..., **params}``.
    ``name`` and ``shown_params`` name a shorthand (a law with constraints) and its own
    parameters. Every parameter is checked before the backend is built.
    """
    if not (isinstance(formulation, str) and formulation in FORMULATIONS):
        raise UnknownNameError(f"unknown formulation {formulation!r}; available: "
                               f"closed_form, {', '.join(FORMULATIONS)}")
    if not hasattr(law, "terms"):
        raise DomainError(f"law must be a law object (qpvfs.laws.Law; qpvfs.laws.get_law takes "
                          f"a name); got {law!r}")
    if not (backend is None or isinstance(backend, (str, Backend))):
        raise DomainError(f"backend must be a backend name or a qpvfs.backends.Backend; got {backend!r}")
    if not isinstance(constraints, (list, tuple)):
        raise DomainError(f"constraints must be a list or tuple of constraints; got {constraints!r}")
    cls = FORMULATIONS[formulation]
    unknown = sorted(set(params) - set(cls.defaults))
    if unknown:
        raise DomainError(f"formulation {formulation!r} has no parameter {unknown[0]!r}; its "
                          f"parameters are {sorted(cls.defaults)}")
    if law.damping_param is not None and "eps" in params:
        raise DomainError(f"law {law.name!r} sets eps = {law.damping_param}^2: pass {law.damping_param}, not eps")
    own = cls.check_params(**params)
    constraints = tuple(make_constraint(c) for c in constraints)
    if not isinstance(backend, Backend):
        backend = get_backend(DEFAULT_BACKEND if backend is None else backend)
    _check_damping(law.name if name is None else name, law, formulation, backend, own)
    if getattr(cls, "peer", False):
        return cls.law(law, backend, constraints, name=name, **own)
    return FormulatedLaw(law, cls(backend, **own), constraints, name=name, params=shown_params)
