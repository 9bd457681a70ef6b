"""Convex reformulations of the laws: ``wls`` and ``hqp``, on any backend.

>>> import numpy as np
>>> from qpvfs.formulations import make_law
>>> law = make_law("classical", "hqp", "numpy", gain=0.5)
>>> J, e = np.eye(2), np.array([1.0, -2.0])
>>> law(J, e)
array([-0.5,  1. ])

:func:`make_law` is what :func:`qpvfs.laws.get_law` calls for any formulation but
``closed_form``. Every law of :data:`qpvfs.laws.LAWS` exists in both formulations (the
continuous law (43) as the blend of its 2^b subset problems); :data:`INEQUALITY_LAWS`
(``decrease``, ``visibility``, ``joint_limits``) exist only here.
"""

from __future__ import annotations

from qpvfs.backends import Backend, get_backend
from qpvfs.errors import DomainError, UnknownNameError
from qpvfs.formulations.constrained import INEQUALITY_LAWS
from qpvfs.formulations.hqp import Hqp
from qpvfs.formulations.law import Context, FormulatedLaw, TaskLaw
from qpvfs.formulations.wls import Wls
from qpvfs.laws import LAWS

__all__ = [
    "DEFAULT_BACKEND",
    "FORMULATIONS",
    "INEQUALITY_LAWS",
    "Context",
    "FormulatedLaw",
    "Hqp",
    "Wls",
    "law_names",
    "make_law",
]

FORMULATIONS = {"hqp": Hqp, "wls": Wls}
DEFAULT_BACKEND = "proxsuite"


#: A damping eps below this multiple of an iterative backend's eps_abs is not resolved: the
#: eps-weighted directions carry relative errors of about eps_abs / eps (docs/backends.md).
RESOLUTION_FACTOR = 100.0


def _check_damping(name: str, formulation: str, backend: Backend, own: dict, params: dict) -> None:
    """Refuse a damping the backend cannot resolve (it would return its warm start)."""
    if name == "dls":
        damping, what = params.get("eta", LAWS["dls"].defaults["eta"]) ** 2, "eta^2"
    elif formulation == "wls":
        damping, what = own.get("eps", Wls.defaults["eps"]), "eps"
    else:
        return
    floor = RESOLUTION_FACTOR * float(backend.settings.get("eps_abs", 0.0))
    if damping < floor:
        raise DomainError(
            f"{formulation} law {name!r} damps by {what} = {damping:g}, below what backend "
            f"{backend.name!r} resolves ({RESOLUTION_FACTOR:g} x eps_abs = {floor:g}): the solver "
            f"would stop at its warm start. Raise {what}, lower the backend's eps_abs, or use an "
            f"exact backend (numpy, qpsolvers:daqp, qpsolvers:quadprog)"
        )


def law_names() -> list[str]:
    """Every law name the formulations accept."""
    return [*LAWS, *INEQUALITY_LAWS]


def make_law(name: str, formulation: str, backend: str | Backend | None = None, **params):
    """Law ``name`` solved by ``formulation`` ("wls" or "hqp") on ``backend``.

    ``backend`` is a backend name (default ``"proxsuite"``) or a :class:`Backend` (to set
    its tolerances); each law built from a name owns its solver objects. ``params`` are
    the law's (gain, eta, e0, e1, ...) and the formulation's (``eps`` for wls; ``ridge``,
    ``rtol`` for hqp).
    """
    if not (isinstance(formulation, str) and formulation in FORMULATIONS):
        raise UnknownNameError(f"unknown formulation {formulation!r}; available: "
                               f"closed_form, {', '.join(FORMULATIONS)}")
    if not (isinstance(name, str) and (name in LAWS or name in INEQUALITY_LAWS)):
        raise UnknownNameError(f"unknown law {name!r}; available laws: {', '.join(law_names())}")
    if not (backend is None or isinstance(backend, (str, Backend))):
        raise DomainError(f"backend must be a backend name or a qpvfs.backends.Backend; got {backend!r}")
    cls = FORMULATIONS[formulation]
    given = {key: params.pop(key) for key in cls.defaults if key in params}
    if name == "dls" and "eps" in given:
        raise DomainError("law 'dls' sets eps = eta^2: pass eta, not eps")
    own = cls.check_params(**given)  # every parameter is checked before the backend is built
    law = LAWS[name](**params) if name in LAWS else None
    checked = INEQUALITY_LAWS[name].check_params(params) if law is None else law.params
    if not isinstance(backend, Backend):
        backend = get_backend(DEFAULT_BACKEND if backend is None else backend)
    _check_damping(name, formulation, backend, own, checked)
    solver = cls(backend, **own)
    if law is None:
        return INEQUALITY_LAWS[name](solver, **params)
    return TaskLaw(law, solver)
