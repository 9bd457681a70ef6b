"""The perturbations of one sample, drawn from (S, sample index) alone.

Each perturbation of sample ``i`` has its own generator, seeded by
``SeedSequence(S, spawn_key=(i, stream))``: a sample's draws depend neither on the other
samples, nor on the order they run in, nor on the worker or scheduler that runs them, and
switching one perturbation on leaves the draws of the others unchanged. Every run of the
comparison sees the same sample (paired comparisons).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from qpvfs.robots import pose_to_se3, se3_to_pose
from qpvfs.scenario import Scenario
from qpvfs.sweep.spec import SweepSpec
from qpvfs.validation import check_count

__all__ = ["STREAMS", "Sample", "draw_sample", "sample_rng", "sample_scenario"]

STREAMS = ("initial", "depth_error", "intrinsics_error", "pixel_noise")
"""The random streams of a sample, by perturbation; the position is the spawn key's second entry."""


@dataclass(frozen=True)
class Sample:
    """One sample's perturbations.

    ``initial`` (6,): offsets added to the initial pose (t m, theta-u rad);
    ``depth_scale`` (p,): factors on each point's depth in L; ``intrinsics_scale`` (4,):
    factors on (px, py, u0, v0) of the camera the law uses; ``pixel_noise``
    (iterations, 2p): px added to the measured (u, v) of each point at each iteration
    (None without noise); ``delay``: periods between a command and its application.
    """

    index: int
    initial: np.ndarray
    depth_scale: np.ndarray
    intrinsics_scale: np.ndarray
    pixel_noise: np.ndarray | None
    delay: int


def sample_rng(seed: int, index: int, stream: str) -> np.random.Generator:
    """The generator of perturbation ``stream`` (one of :data:`STREAMS`) of sample ``index``."""
    return np.random.default_rng(np.random.SeedSequence(check_count("seed", seed),
                                                        spawn_key=(check_count("index", index), STREAMS.index(stream))))


def draw_sample(spec: SweepSpec, seed: int, index: int, points: int, iterations: int) -> Sample:
    """Sample ``index`` of the sweep ``spec`` seeded by ``seed``, for a target of ``points``
    points over a horizon of ``iterations``: uniform offsets and relative errors within the
    spec's half-widths, Gaussian pixel noise of std ``spec.pixel_noise``. The noise of a
    shorter horizon is the first rows of a longer one's."""
    p, n = check_count("points", points, 1), check_count("iterations", iterations, 1)

    def uniform(stream, size):
        return sample_rng(seed, index, stream).uniform(-1.0, 1.0, size)

    noise = None
    if spec.pixel_noise:
        noise = spec.pixel_noise * sample_rng(seed, index, "pixel_noise").standard_normal((n, 2 * p))
    return Sample(
        index=index,
        initial=np.asarray(spec.initial) * uniform("initial", 6),
        depth_scale=1.0 + spec.depth_error * uniform("depth_error", p),
        intrinsics_scale=1.0 + spec.intrinsics_error * uniform("intrinsics_error", 4),
        pixel_noise=noise,
        delay=int(spec.delay),
    )


def sample_scenario(scenario: Scenario, sample: Sample) -> Scenario:
    """``scenario`` with the sample's initial pose (itself without an initial offset); a
    pose out of range is a :class:`~qpvfs.errors.DomainError` naming the sample."""
    if not sample.initial.any():
        return scenario
    pose = se3_to_pose(scenario.initial) + sample.initial
    return replace(scenario, initial=pose_to_se3(pose, f"sample {sample.index}'s initial pose"))
