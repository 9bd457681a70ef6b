"""The ``[sweep]`` table of a comparison file: what a Monte-Carlo sweep perturbs.

::

    [sweep]
    samples = 100              # N, default of --samples
    seed = 0                   # S, default of --seed
    iterations = 400           # optional: horizon (default: the comparison's)
    tolerance = 1e-3           # optional: convergence tolerance on ||e|| (default: the scenario's)
    runs = ["no_approx", "continuous"]   # optional: labels of the runs swept (default: all)
    pixel_noise = 0.5          # px: std of the Gaussian noise on each measured image coordinate, every iteration
    depth_error = 0.1          # relative: each point's depth in L scaled by 1 + U(-a, a), once per sample
    intrinsics_error = 0.02    # relative: px, py, u0, v0 of the law's camera each scaled by 1 + U(-a, a), once per sample
    delay = false              # one-period command delay

    [sweep.initial]            # half-widths of uniform offsets added to the initial pose (t, theta-u)
    translation = [0.02, 0.02, 0.05]   # m
    rotation = [5.0, 5.0, 10.0]        # in rotation_unit
    rotation_unit = "deg"              # "deg" or "rad"; required with rotation

Every invalid value is a :class:`~qpvfs.errors.ScenarioError` naming the file, the key
(``sweep.initial.translation``), what was expected and what was found.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from qpvfs.errors import ScenarioError
from qpvfs.robots import POSE_MAX_TRANSLATION
from qpvfs.scenario.toml import TomlTable, is_number

__all__ = ["LOOP_PERTURBATIONS", "MAX_PIXEL_NOISE", "MAX_SAMPLES", "SweepSpec", "parse_sweep"]

MAX_SAMPLES = 1_000_000
"""Most samples of one sweep."""
MAX_PIXEL_NOISE = 100.0
"""Largest pixel-noise standard deviation, px (more hides the target in noise)."""
LOOP_PERTURBATIONS = ("pixel_noise", "depth_error", "intrinsics_error", "delay")
"""The perturbations applied inside the closed loop (the others build the scenario)."""


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class SweepSpec:
    """A parsed ``[sweep]`` table; angles in rad, ``initial`` the six half-widths
    (tx, ty, tz m, theta-u x, y, z rad) of the uniform initial-pose offsets."""

    samples: int = 100
    seed: int = 0
    iterations: int | None = None
    tolerance: float | None = None
    runs: tuple[str, ...] | None = None
    initial: tuple[float, ...] = (0.0,) * 6
    pixel_noise: float = 0.0
    depth_error: float = 0.0
    intrinsics_error: float = 0.0
    delay: bool = False

    @property
    def loop_perturbations(self) -> tuple[str, ...]:
        """The keys of the perturbations inside the closed loop this sweep asks for."""
        return tuple(key for key in LOOP_PERTURBATIONS if getattr(self, key))

    def as_dict(self) -> dict:
        """JSON-ready fields (the sweep's manifest)."""
        out = asdict(self)
        out["runs"] = None if self.runs is None else list(self.runs)
        out["initial"] = list(self.initial)
        return out


def _initial(table: TomlTable) -> tuple[float, ...]:
    table.check_keys({"translation", "rotation", "rotation_unit"})
    translation = table.vector("translation", 3, (0.0,) * 3)
    rotation = table.vector("rotation", 3, None)
    if rotation is not None:
        unit = table.string("rotation_unit", ("deg", "rad"))
        rotation = np.deg2rad(rotation) if unit == "deg" else np.array(rotation)
    elif "rotation_unit" in table.data:
        raise table.fail("rotation_unit", "no rotation_unit without rotation", table.data["rotation_unit"])
    if not all(0.0 <= x <= POSE_MAX_TRANSLATION for x in translation):
        raise table.fail("translation", f"3 half-widths in [0, {POSE_MAX_TRANSLATION:g}] m", list(translation))
    if rotation is not None and not all(0.0 <= x <= np.pi for x in rotation):
        raise table.fail("rotation", "3 half-widths in [0, 180] deg ([0, pi] rad)", table.data["rotation"])
    return (*translation, *(0.0,) * 3) if rotation is None else (*translation, *map(float, rotation))


def parse_sweep(data, source: str = "<dict>") -> SweepSpec:
    """The ``[sweep]`` table ``data`` (a dict) as a :class:`SweepSpec`; ``source`` names
    the file in errors. A table perturbing nothing is refused."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: key 'sweep': expected a table; found {data!r}")
    table = TomlTable(data, "sweep.", source)
    table.check_keys({"samples", "seed", "iterations", "tolerance", "runs", "initial", *LOOP_PERTURBATIONS})
    runs = table.get("runs", "a non-empty list of distinct run labels",
                     lambda v: isinstance(v, list) and v and all(isinstance(x, str) for x in v)
                     and len(set(v)) == len(v), None)
    spec = SweepSpec(
        samples=table.get("samples", f"an integer in [1, {MAX_SAMPLES}]", lambda v: _is_int(v) and 1 <= v <= MAX_SAMPLES, 100),
        seed=table.get("seed", "an integer >= 0", lambda v: _is_int(v) and v >= 0, 0),
        iterations=table.get("iterations", "an integer >= 1", lambda v: _is_int(v) and v >= 1, None),
        tolerance=table.get("tolerance", "a number > 0", lambda v: is_number(v) and v > 0, None),
        runs=None if runs is None else tuple(runs),
        initial=_initial(table.table("initial", {})),
        pixel_noise=table.number("pixel_noise", 0.0, 0.0, maximum=MAX_PIXEL_NOISE),
        depth_error=_relative(table, "depth_error"),
        intrinsics_error=_relative(table, "intrinsics_error"),
        delay=table.get("delay", "a boolean", lambda v: isinstance(v, bool), False),
    )
    if not (any(spec.initial) or spec.loop_perturbations):
        raise ScenarioError(f"{source}: table 'sweep': expected at least one perturbation (initial, "
                            f"{', '.join(LOOP_PERTURBATIONS)}); found none (every sample would be the same run)")
    return spec


def _relative(table: TomlTable, key: str) -> float:
    """A relative error half-width a in [0, 1): the factor 1 + U(-a, a) stays positive."""
    return float(table.get(key, "a relative error in [0, 1)",
                           lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v < 1.0, 0.0))
