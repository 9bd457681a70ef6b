"""A run's outcome and its trajectory file.

A trajectory file ``DIR/<label>.npz`` (:func:`save_trajectory`, :func:`load_trajectory`)
holds, one row per iteration:

- ``t`` (N,) s; ``qdot`` (N, n) the command; ``qdot_applied`` (N, n) the velocity the
  robot applied (an arm scales qdot down to its velocity limits and stops at its position
  limits; the free camera applies qdot); ``secondary`` (N, n) the command's part due to g;
  ``g`` (N, n) the secondary motion given to the law (zeros without one);
  ``projector_rank`` (N,) rank of the matrix applied to g (when the law gives that
  matrix); ``law_us`` (N,) the law's
  wall time, µs;
- ``e``, ``s``, ``h`` (N, k); ``error_norm`` (N,); ``behind`` (N, p) bool, points at or
  behind the camera plane;
- ``v`` (N, 6) camera twist of the command, in the camera frame (m/s, rad/s);
- ``pose`` (N, 6) object pose in the camera frame (t m, theta-u rad); ``q`` (N, nq) joint
  positions (rad), arms only;
- perturbed runs only (:class:`qpvfs.simulate.Perturbation`): ``s_measured``,
  ``e_measured`` (N, k) the law's measured s and e (``s``, ``e`` stay the true ones);
  ``qdot_sent`` (N, n) the command sent to the robot (``qdot`` one period late with a delay);
- stack runs only (:class:`qpvfs.simulate.StackLoop`): ``e_X``, ``h_X`` (N, k_X) and ``activation_X``
  (N,) of every level X, ``weights`` (N, K) every row's activation x h;

and, not one row per iteration (:data:`CONSTANT_KEYS`): ``q_lower``, ``q_upper`` (nq,) the
arm's joint position limits (rad), arms only; ``level_names``, ``level_kinds`` (L,) str,
stack runs only; ``label``, ``law``, ``params`` (JSON), ``status``, ``dt``: the run's
metadata.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qpvfs.errors import DomainError
from qpvfs.output import inside, out_folder, write_atomic

if TYPE_CHECKING:
    from qpvfs.scenario import RunSpec

__all__ = ["CONSTANT_KEYS", "RunResult", "load_trajectory", "save_trajectory"]

CONSTANT_KEYS = ("q_lower", "q_upper", "level_names", "level_kinds")
"""The arrays of a trajectory that are not one row per iteration (besides the metadata)."""


@dataclass
class RunResult:
    """Outcome of one run: ``status`` is "converged", "max_iterations" or "diverged"."""

    label: str
    law: str
    status: str
    iterations: int
    final_error: float
    message: str = ""
    trajectory: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    path: Path | None = None

    @property
    def converged(self) -> bool:
        """True when ||e|| reached the scenario's tolerance."""
        return self.status == "converged"


def save_trajectory(result: RunResult, run: RunSpec, dt: float, out_dir) -> Path:
    """Write ``out_dir/<label>.npz`` (arrays and metadata) and return its path; an
    ``out_dir`` that is a file or cannot be written to is a :class:`DomainError`."""
    out = out_folder(out_dir, "out_dir")
    metadata = {"label": result.label, "law": result.law, "params": json.dumps(run.params, default=_jsonable),
                "status": result.status, "dt": dt}
    path = write_atomic(inside(out, f"{result.label}.npz"),
                        lambda file: np.savez(file, **result.trajectory, **metadata))
    result.path = path
    return path


def _jsonable(value):
    return value.tolist() if isinstance(value, (np.ndarray, np.generic)) else repr(value)


def load_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a trajectory file (``.npz``, as written by ``qpvfs run``), loaded into
    memory; a file that is missing or not such an archive is a :class:`DomainError` naming it."""
    if not isinstance(path, (str, PathLike)):
        raise DomainError(f"path must be the path of a trajectory (.npz) file; got {path!r}")
    try:
        if not Path(path).is_file():
            raise ValueError("no such file (missing, or a folder)")
        if not zipfile.is_zipfile(path):
            raise ValueError("not an .npz (zip) archive")
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else err
        raise DomainError(f"{str(path)!r}: not a readable trajectory (.npz) file ({reason})") from None
