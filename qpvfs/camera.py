"""Pinhole camera, image-point features and their interaction matrix.

Features are normalised image coordinates s = (x_1, y_1, ..., x_p, y_p) with
x = X/Z, y = Y/Z for a point P = (X, Y, Z) in the camera frame (metres); pixels appear
only at the camera boundary (intrinsics, image size, buffer width). A point at or
behind the camera plane (Z <= :data:`Z_MIN`) is flagged *behind*: its depth is clamped
to Z_MIN so that s and L stay finite, and its activation is forced to 0.

The interaction matrix of a point, ds/dt = L v with v = (v, omega) the camera twist in
the camera frame, is the classical one of seed 000 Sec. VI-A (Chaumette-Hutchinson):

    L_x = [-1/Z,    0, x/Z,   x y, -(1 + x^2),  y]
    L_y = [   0, -1/Z, y/Z, 1 + y^2,     -x y, -x]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpvfs.activation import border_activation
from qpvfs.errors import DomainError, ShapeError, UnknownNameError
from qpvfs.validation import as_mask, as_matrix, as_vector, check_positive, check_real

__all__ = [
    "INTERACTION_MODES",
    "Z_MIN",
    "Camera",
    "PointFeatures",
    "interaction_matrix",
    "point_interaction_matrix",
    "project",
]

Z_MIN = 1e-3
"""Smallest depth (m) of a visible point; nearer points are flagged behind the camera."""

INTERACTION_MODES = ("current", "desired", "mean")
"""Choices of the interaction matrix used by the law: L, L* or (L + L*)/2."""


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: intrinsics and image size in pixels, activation buffer (48).

    Parameters
    ----------
    px, py : float
        Focal lengths in pixels (> 0).
    u0, v0 : float
        Principal point in pixels.
    width, height : float
        Image size in pixels (> 0); the image spans [0, width] x [0, height].
    buffer_px : float
        Width eps of the activation buffer of eq. (48) along the border, in pixels.
    """

    px: float = 800.0
    py: float = 800.0
    u0: float = 320.0
    v0: float = 240.0
    width: float = 640.0
    height: float = 480.0
    buffer_px: float = 40.0

    def __post_init__(self):
        for name in ("px", "py", "width", "height", "buffer_px"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("u0", "v0"):
            object.__setattr__(self, name, check_real(name, getattr(self, name)))
        if 2 * self.buffer_px > min(self.width, self.height):
            raise DomainError(
                f"buffer_px must be at most half the image size ({min(self.width, self.height) / 2}); "
                f"got {self.buffer_px}"
            )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Image range (x_min, x_max, y_min, y_max) in normalised coordinates."""
        return (
            -self.u0 / self.px,
            (self.width - self.u0) / self.px,
            -self.v0 / self.py,
            (self.height - self.v0) / self.py,
        )

    @property
    def eps(self) -> tuple[float, float]:
        """Buffer widths (eps_x, eps_y) of eq. (48) in normalised coordinates."""
        return self.buffer_px / self.px, self.buffer_px / self.py

    def to_pixels(self, s) -> np.ndarray:
        """Interleaved normalised (x, y) -> interleaved pixel (u, v)."""
        uv = as_vector("s", s).copy()
        uv[0::2] = self.u0 + self.px * uv[0::2]
        uv[1::2] = self.v0 + self.py * uv[1::2]
        return uv

    def activation(self, s, behind) -> np.ndarray:
        """Activation h (2p,) of eq. (48) from the image border, 0 where ``behind`` (p,) bool."""
        h = border_activation(s, self.bounds, self.eps)
        h[np.repeat(as_mask("behind", behind, h.size // 2), 2)] = 0.0
        return h


# L of one point is linear in the products a_i a_j of its factors a = (1, x, y, 1/Z): the
# rows (L_x, L_y) flattened are vec(a a^T) @ _PRODUCTS_TO_L (16, 12).
_PRODUCTS_TO_L = np.zeros((16, 12))
for (_i, _j), _col, _value in [
    ((0, 3), 0, -1), ((1, 3), 2, 1), ((1, 2), 3, 1), ((0, 0), 4, -1), ((1, 1), 4, -1), ((0, 2), 5, 1),  # L_x
    ((0, 3), 7, -1), ((2, 3), 8, 1), ((0, 0), 9, 1), ((2, 2), 9, 1), ((1, 2), 10, -1), ((0, 1), 11, -1),  # L_y
]:
    _PRODUCTS_TO_L[4 * _i + _j, _col] = _value


class _PointImage:
    """Buffers and in-place kernels for the image of p points: no allocation per call.

    Fill ``P`` (p, 3) with the points in the camera frame (m), call :meth:`project`, then
    :meth:`interaction`. The views used by the kernels are made once, here.
    """

    def __init__(self, p: int):
        self.P = np.empty((p, 3))
        self.s, self.depth, self.behind = np.empty(2 * p), np.empty(p), np.empty(p, dtype=bool)
        self.L = np.empty((2 * p, 6))
        self._a = np.empty((p, 4))  # per point (1, x, y, 1/Z)
        self._a[:, 0] = 1.0
        self._products = np.empty((p, 4, 4))
        self._Z, self._XY, self._xy = self.P[:, 2], self.P[:, :2], self.s.reshape(p, 2)
        self._depth_col, self._a_xy, self._inv_depth = self.depth[:, None], self._a[:, 1:3], self._a[:, 3]
        self._a_col, self._a_row = self._a[:, :, None], self._a[:, None, :]
        self._products_flat, self._L_flat = self._products.reshape(p, 16), self.L.reshape(p, 12)

    def project(self) -> None:
        """s, depth (Z clamped to :data:`Z_MIN`) and behind from ``P``."""
        np.less_equal(self._Z, Z_MIN, out=self.behind)
        np.maximum(self._Z, Z_MIN, out=self.depth)
        np.divide(self._XY, self._depth_col, out=self._xy)
        self._factors()

    def set_features(self, s: np.ndarray, depth: np.ndarray) -> None:
        """s (2p,) and depth (p,) given directly, for :meth:`interaction`."""
        self.s[:], self.depth[:] = s, depth
        self._factors()

    def _factors(self) -> None:
        np.copyto(self._a_xy, self._xy)
        np.divide(1.0, self.depth, out=self._inv_depth)

    def interaction(self) -> np.ndarray:
        """L (2p, 6) at the last projection, into the buffer ``L``."""
        np.multiply(self._a_col, self._a_row, out=self._products)
        np.matmul(self._products_flat, _PRODUCTS_TO_L, out=self._L_flat)
        return self.L


def project(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised projection of points given in the camera frame.

    Parameters
    ----------
    points : array (p, 3)
        Points (X, Y, Z) in the camera frame, metres.

    Returns
    -------
    s : array (2p,)
        Interleaved (x_i, y_i), with Z clamped to :data:`Z_MIN`: finite, at most
        MAX_MAGNITUDE / Z_MIN in magnitude (|X|, |Y|, |Z| <= MAX_MAGNITUDE, qpvfs.validation).
    depth : array (p,)
        The clamped depths max(Z, Z_MIN), metres.
    behind : array (p,) of bool
        True where Z <= Z_MIN.
    """
    P = as_matrix("points", points, cols=3)
    image = _PointImage(P.shape[0])
    image.P[:] = P
    image.project()
    return image.s, image.depth, image.behind


def point_interaction_matrix(s, depth) -> np.ndarray:
    """Stacked classical interaction matrix (2p, 6) of p image points.

    Parameters
    ----------
    s : array (2p,)
        Interleaved normalised coordinates.
    depth : array (p,)
        Depths Z >= :data:`Z_MIN` of the points in the camera frame, metres (as
        :func:`project` returns them); with |s|, Z <= MAX_MAGNITUDE every entry is finite.
    """
    s = as_vector("s", s)
    if s.size % 2:
        raise ShapeError(f"s must interleave (x, y) pairs, so have even length; got {s.size}")
    depth = as_vector("depth", depth, s.size // 2)
    if np.any(depth < Z_MIN):
        raise DomainError(f"every depth must be >= Z_MIN = {Z_MIN} m (the nearest visible point); "
                          f"got {depth.min()}")
    image = _PointImage(depth.size)
    image.set_features(s, depth)
    return image.interaction()


def interaction_matrix(s, depth, mode: str = "current", desired=None) -> np.ndarray:
    """Interaction matrix used by the law, by ``mode``.

    ``current``: L(s, Z); ``desired``: the constant L* (``desired``, computed once at the
    desired pose); ``mean``: (L(s, Z) + L*) / 2. Shapes (2p, 6).
    """
    if not (isinstance(mode, str) and mode in INTERACTION_MODES):
        raise UnknownNameError(f"interaction mode must be one of {INTERACTION_MODES}; got {mode!r}")
    if mode == "current":
        return point_interaction_matrix(s, depth)
    L_star = as_matrix("desired", desired, as_vector("s", s).size, 6)
    if mode == "desired":
        return L_star
    return 0.5 * (point_interaction_matrix(s, depth) + L_star)


class PointFeatures:
    """The image of a rigid point target seen by a camera, with buffers reused per call.

    Validates once at construction; :meth:`observe` then runs without allocation-heavy
    checks (the closed loop's hot path). After ``observe(cMo)`` the attributes hold:
    ``s`` (2p,) features, ``depth`` (p,) m, ``behind`` (p,) bool, ``h`` (2p,) activation
    of eq. (48), and :meth:`interaction` fills L (2p, 6) of the chosen ``mode``; ``s_star``,
    ``depth_star`` (m) and ``L_star`` are those at the desired pose.

    Parameters
    ----------
    camera : Camera
    points : array (p, 3)
        Target points in the object frame, metres.
    desired : pinocchio.SE3
        Desired object pose in the camera frame: gives s* and L*.
    mode : str
        One of :data:`INTERACTION_MODES`.
    """

    def __init__(self, camera: Camera, points, desired, mode: str = "current"):
        if not (isinstance(mode, str) and mode in INTERACTION_MODES):
            raise UnknownNameError(f"interaction mode must be one of {INTERACTION_MODES}; got {mode!r}")
        if not isinstance(camera, Camera):
            raise DomainError(f"camera must be a qpvfs.camera.Camera; got {camera!r}")
        self.camera, self.mode = camera, mode
        self.points = as_matrix("points", points, cols=3)
        p = self.points.shape[0]
        self._Ph = np.hstack([self.points, np.ones((p, 1))])  # homogeneous coordinates
        self._image = _PointImage(p)
        self.s, self.depth, self.behind = self._image.s, self._image.depth, self._image.behind
        self.h = np.ones(2 * p)
        try:
            rotation, translation = desired.rotation, desired.translation
        except AttributeError:
            raise DomainError(f"desired must be a pinocchio.SE3 (the desired object pose); got {desired!r}") from None
        rotation, translation = as_matrix("desired.rotation", rotation, 3, 3), as_vector("desired.translation", translation, 3)
        self.s_star, self.depth_star, behind_star = project(self.points @ rotation.T + translation)
        if behind_star.any():
            raise DomainError(f"every target point must be in front of the camera at the desired pose; "
                              f"points {np.flatnonzero(behind_star).tolist()} are not")
        self.L_star = point_interaction_matrix(self.s_star, self.depth_star)
        self._L_mean = np.empty_like(self.L_star)
        # full-activation area of eq. (48) as |s - center| <= half, row by row
        x_min, x_max, y_min, y_max = camera.bounds
        eps_x, eps_y = camera.eps
        self._center = np.tile([(x_min + x_max) / 2, (y_min + y_max) / 2], p)
        self._half = np.tile([(x_max - x_min) / 2 - eps_x, (y_max - y_min) / 2 - eps_y], p)
        self._offset, self._outside = np.empty(2 * p), np.empty(2 * p, dtype=bool)

    def observe(self, cMo) -> None:
        """Project the target at object pose ``cMo`` (``pinocchio.SE3``); update s, depth, behind, h."""
        np.matmul(self._Ph, cMo.homogeneous[:3].T, out=self._image.P)
        self._image.project()
        self._activate()

    def measure(self, s: np.ndarray, depth: np.ndarray, behind: np.ndarray) -> None:
        """Set s (2p,), depth (p,) m and behind (p,) as measured instead of observed (the
        law's view of a perturbed loop, :class:`qpvfs.simulate.Perturbation`); update h.
        No checks: the caller passes finite arrays of these shapes, depths > 0."""
        self._image.set_features(s, depth)
        self.behind[:] = behind
        self._activate()

    def set_desired(self, s_star: np.ndarray, depth_star: np.ndarray) -> None:
        """Replace s* (2p,) and the desired depths (p,) m, and L* with them (as :meth:`measure`)."""
        self.s_star, self.depth_star = s_star, depth_star
        image = _PointImage(depth_star.size)
        image.set_features(s_star, depth_star)
        self.L_star = image.interaction()

    def _activate(self) -> None:
        """h of eq. (48) from s and behind."""
        np.subtract(self.s, self._center, out=self._offset)
        np.abs(self._offset, out=self._offset)
        np.greater(self._offset, self._half, out=self._outside)
        if np.count_nonzero(self.behind) or np.count_nonzero(self._outside):
            self.h[:] = self.camera.activation(self.s, self.behind)
        else:  # every point in the full-activation area: h = 1, no tanh to evaluate
            self.h.fill(1.0)

    def interaction(self) -> np.ndarray:
        """L (2p, 6) of ``mode`` at the last observation (a buffer, overwritten next call)."""
        if self.mode == "desired":
            return self.L_star
        L = self._image.interaction()
        if self.mode == "current":
            return L
        np.add(L, self.L_star, out=self._L_mean)
        self._L_mean *= 0.5
        return self._L_mean
