"""QP solver backends behind one protocol.

>>> from qpvfs.backends import QP, get_backend
>>> import numpy as np
>>> sol = get_backend("numpy").solve(QP(np.eye(2), np.array([1.0, -2.0])))
>>> sol.x
array([-1.,  2.])

Names: ``numpy`` (reference), ``proxsuite``, ``osqp``, ``qpsolvers:<solver>``,
``casadi:<plugin>``; :func:`available_backends` lists the installed ones that pass the
equivalence tests (``casadi:highs`` does not: :data:`qpvfs.backends.casadi_.WITHDRAWN`).
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache

from qpvfs.backends.base import QP, Backend, Solution
from qpvfs.errors import BackendError, UnknownNameError

__all__ = ["QP", "Backend", "Solution", "available_backends", "get_backend"]

# name -> (module with the class, class name, PyPI package giving the solver)
_PERSISTENT = {
    "numpy": ("qpvfs.backends.numpy_", "NumpyBackend", "numpy"),
    "osqp": ("qpvfs.backends.osqp_", "OsqpBackend", "osqp"),
    "proxsuite": ("qpvfs.backends.proxsuite_", "ProxsuiteBackend", "proxsuite"),
}
_FAMILIES = {"casadi": "casadi", "qpsolvers": "qpsolvers"}


@lru_cache(maxsize=1)
def _available() -> tuple[str, ...]:
    from qpvfs.backends.casadi_ import casadi_names
    from qpvfs.backends.qpsolvers_ import qpsolvers_names

    names = [name for name, (_, _, pkg) in _PERSISTENT.items() if _installed(pkg)]
    return tuple(sorted(names + qpsolvers_names() + casadi_names()))


def available_backends() -> list[str]:
    """Sorted names of the backends whose solver is installed."""
    return list(_available())


def get_backend(name: str, **settings) -> Backend:
    """A new backend ``name`` (e.g. ``"proxsuite"``, ``"qpsolvers:daqp"``) with ``settings``.

    Raises :class:`UnknownNameError` for a name qpvfs does not know and
    :class:`BackendError` for a known one whose solver is not installed; both list the
    available names; a ``name`` that is not a str, :class:`BackendError`.
    """
    if not isinstance(name, str):
        raise BackendError(f"backend must be a name (str) among {', '.join(_available())}; "
                           f"got {name!r} ({type(name).__name__})")
    if name not in _available():
        raise _lookup_error(name)
    family, _, solver = name.partition(":")
    if family == "qpsolvers":
        from qpvfs.backends.qpsolvers_ import QpsolversBackend

        return QpsolversBackend(solver, **settings)
    if family == "casadi":
        from qpvfs.backends.casadi_ import CasadiBackend

        return CasadiBackend(solver, **settings)
    module, cls, _ = _PERSISTENT[name]
    return getattr(importlib.import_module(module), cls)(**settings)


def _installed(package: str) -> bool:
    return importlib.util.find_spec(package) is not None


def _lookup_error(name: str) -> Exception:
    from qpvfs.backends.casadi_ import WITHDRAWN

    family, colon, solver = name.partition(":")
    available = f"available backends: {', '.join(_available())}"
    if name in _PERSISTENT:
        package = _PERSISTENT[name][2]
    else:
        package = _FAMILIES.get(family) if colon else None
    if package is None:
        return UnknownNameError(f"unknown backend {name!r}; {available}")
    if family == "casadi" and solver in WITHDRAWN:
        return BackendError(f"backend {name!r} is not offered: {WITHDRAWN[solver]}; {available}")
    if not _installed(package):
        return BackendError(f"backend {name!r} needs the package {package!r}: "
                            f"pip install 'qpvfs[{family}]'; {available}")
    return BackendError(f"{family} finds no solver {solver!r} (install it or pick another); "
                        f"{available}")
