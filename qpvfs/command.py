"""The output of every law and the per-iteration state some constraints read (a leaf module).

:class:`Command` is what every law returns (closed form or QP), :class:`Context` what the
closed loop passes beside (J, e, h, g), :func:`guarded_command` the one place a command is
built: a non-finite velocity is never returned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qpvfs.compiled import compiled
from qpvfs.errors import QpvfsError
from qpvfs.kernels.linalg import sum_into

__all__ = ["Command", "Context", "guarded_command"]


class Command:
    """One control output, read-only: ``qdot = main + secondary``.

    Attributes
    ----------
    qdot : (n,) command (joint or camera velocity).
    secondary : (n,) part of qdot due to g: ``projector @ g`` (zeros when g is None).
    projector : (n, n) matrix applied to g. A law may give it as a function of no
        argument, computed on first access only (the QP formulations: it costs an SVD or
        a pseudo-inverse beyond the command itself).
    """

    __slots__ = ("_projector", "_qdot", "_secondary")

    def __init__(self, qdot: np.ndarray, secondary: np.ndarray,
                 projector: np.ndarray | Callable[[], np.ndarray]):
        self._qdot, self._secondary, self._projector = qdot, secondary, projector

    def __repr__(self) -> str:
        return f"Command(qdot={self._qdot!r}, secondary={self._secondary!r})"

    @property
    def qdot(self) -> np.ndarray:
        """(n,) command."""
        return self._qdot

    @property
    def secondary(self) -> np.ndarray:
        """(n,) part of qdot due to g."""
        return self._secondary

    @property
    def projector(self) -> np.ndarray:
        """(n, n) matrix applied to g."""
        if callable(self._projector):
            self._projector = self._projector()
        return self._projector

    @property
    def main(self) -> np.ndarray:
        """(n,) part of qdot due to the main task."""
        return self.qdot - self.secondary


def guarded_command(law: str, main: np.ndarray, secondary: np.ndarray | None, projector) -> Command:
    """``Command(main + secondary, secondary, projector)``; ``secondary`` None means no g
    (zeros). A non-finite qdot raises :class:`QpvfsError` naming ``law``: never a NaN or
    inf velocity."""
    if secondary is None:
        qdot, secondary = main, np.zeros(main.shape[0])
        finite = np.isfinite(qdot).all()
    elif compiled() and main.shape == secondary.shape and main.dtype == secondary.dtype == np.float64:
        qdot = np.empty(main.shape[0])  # one kernel call, not three numpy ones
        finite = sum_into(main, secondary, qdot)
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is the error below, not a warning
            qdot = main + secondary
        finite = np.isfinite(qdot).all()
    if not finite:
        raise QpvfsError(f"law {law!r} produced a non-finite command {qdot}")
    return Command(qdot, secondary, projector)


@dataclass(frozen=True)
class Context:
    """Per-iteration state beyond (J, e, h, g), read by constraints only.

    Attributes
    ----------
    s : (k,) current features, interleaved normalised image coordinates (x1, y1, ...);
        read by :class:`qpvfs.constraints.Visibility` (rows of J are their Jacobian).
    q : (n,) joint positions, rad; read by :class:`qpvfs.constraints.JointLimits`.
    """

    s: np.ndarray | None = None
    q: np.ndarray | None = None
