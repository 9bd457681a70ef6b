"""numba kernels of the closed loop around the law: one call before it, one after.

:func:`observe` (:func:`observe_arm`) projects the target at the current pose, forms s, the
activation h of seed 000 eq. (48), L (of the interaction mode), J = L cVe eJe and e = s - s*,
and writes them into the iteration's row of the log. The law runs in Python. :func:`advance`
(:func:`advance_arm`) writes the command into the row and integrates it: the free camera's
pose with the SE(3) exponential (:func:`exp6`, as ``pinocchio.exp6``), an arm's joint
positions within its limits (its kinematics stay Pinocchio's).

Few arguments on purpose, numba's dispatch costing ~70 ns per array: the constants and work
buffers are one vector (:func:`buffers`), the log one float array of rows (the columns of
:func:`qpvfs.simulate.log_columns`), the ``behind`` flags and the rows of the projector and
cMo. The sums follow the numpy reference's rounding where it feeds back into the servo:
OpenBLAS's FMA chains for the matrix products (projection, L cJc) and Eigen's order for
Pinocchio's 3x3 products, so that the bundled runs are bitwise equal to the reference on
this machine; the kernels are tested equal to it to 1e-12 (tests/test_kernels_loop.py).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from qpvfs.camera import Z_MIN
from qpvfs.compiled import jit

__all__ = ["advance", "advance_arm", "buffers", "exp6", "observe", "observe_arm", "work_views"]

_HEAD = 12  # p, mode, center (2), half (2), bounds (4), eps (2)
_MODES = {"current": 0, "desired": 1, "mean": 2}
_TAYLOR = np.finfo(float).eps ** 0.25  # pinocchio's TaylorSeriesExpansion precision<3>
_EPS2 = np.finfo(float).eps ** 2


@jit
def _columns(n, k):
    """Start columns of qdot, secondary, g, qdot_applied, e, s, h, error_norm, law_us, v and
    q in a row of the float log (as :func:`qpvfs.simulate.log_columns`; q of an arm has n
    entries here)."""
    e = 4 * n
    return 0, n, 2 * n, 3 * n, e, e + k, e + 2 * k, e + 3 * k, e + 3 * k + 1, e + 3 * k + 2, e + 3 * k + 8


def buffers(features, n: int, wMo=None) -> np.ndarray:
    """The kernels' constants and work buffers in one vector.

    Constants: p, the interaction mode of ``features`` (:class:`~qpvfs.camera.PointFeatures`),
    its full-activation area (|s - center| <= half), the image bounds and buffer widths of
    (48), the points (p, 3) in the object frame, s*, L* and, for an arm (n joints), the object
    pose wMo (4, 4) in the world. Work (zeros): s, h, e (2p,), depth (p,), L (2p, 6), J (2p, n)
    and an arm's cMo (4, 4).
    """
    camera, p = features.camera, features.points.shape[0]
    head = [p, _MODES[features.mode], *features._center[:2], *features._half[:2], *camera.bounds, *camera.eps]
    parts = [np.array(head, dtype=float), features.points.ravel(), features.s_star, features.L_star.ravel()]
    if wMo is not None:
        parts.append(wMo.ravel())
    return np.concatenate([*parts, np.zeros(19 * p + 2 * p * n + 16)])


def work_views(buffers: np.ndarray, p: int, n: int, joint_space: bool):
    """The views (s, h, e, J) of :func:`buffers` that the law reads; J is L for the free camera."""
    k, at = 2 * p, _work_start(p, joint_space)
    s, h, e = buffers[at:at + k], buffers[at + k:at + 2 * k], buffers[at + 2 * k:at + 3 * k]
    at += 3 * k + p + (6 * k if joint_space else 0)
    return s, h, e, buffers[at:at + k * n].reshape(k, n)


@jit
def _work_start(p, joint_space):
    return _HEAD + 17 * p + (16 if joint_space else 0)


@intrinsic
def _fma(typingctx, a, b, c):
    """a b + c rounded once (LLVM's fma): the sums of OpenBLAS's FMA kernels, which the numpy
    reference's matrix products (projection, L cJc) and dot products go through."""
    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(double, [double] * 3), "llvm.fma.f64")
        return builder.call(fma, args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@jit
def _transient(x, eps):
    """f_eps of eq. (48) as :func:`qpvfs.activation._transient` (the logistic form)."""
    if x > 1e-100 * eps and x < eps:
        return 1.0 / (1.0 + math.exp(-(2.0 * (eps / x - 1.0 / (1.0 - x / eps)))))
    return 1.0 if x < eps else 0.0


@jit
def _observe(i, rows, behind_log, derived, const, M, cJc, joint_space):
    """Shared body of :func:`observe` and :func:`observe_arm`: M (4, 4) is cMo, ``const``
    the vector of :func:`buffers`."""
    p = int(const[0])
    work = const[_work_start(p, joint_space):]
    k = 2 * p
    mode = int(const[1])
    n = cJc.shape[1] if joint_space else 6
    s, h, e = work[0:k], work[k:2 * k], work[2 * k:3 * k]
    depth = work[3 * k:3 * k + p]
    L = work[3 * k + p:3 * k + p + 6 * k].reshape((k, 6))
    P = const[_HEAD:_HEAD + 3 * p]
    s_star = const[_HEAD + 3 * p:_HEAD + 3 * p + k]
    L_star = const[_HEAD + 3 * p + k:_HEAD + 3 * p + 7 * k].reshape((k, 6))
    hidden = False
    for j in range(p):  # P = cMo [X; 1], s = (X/Z, Y/Z) with Z clamped to Z_MIN, behind
        X, Y, Z = P[3 * j], P[3 * j + 1], P[3 * j + 2]
        x = _fma(Z, M[0, 2], _fma(Y, M[0, 1], X * M[0, 0])) + M[0, 3]
        y = _fma(Z, M[1, 2], _fma(Y, M[1, 1], X * M[1, 0])) + M[1, 3]
        z = _fma(Z, M[2, 2], _fma(Y, M[2, 1], X * M[2, 0])) + M[2, 3]
        behind = z <= Z_MIN
        behind_log[i, j] = behind
        depth[j] = Z_MIN if z < Z_MIN else z  # NaN stays NaN, as np.maximum
        s[2 * j], s[2 * j + 1] = x / depth[j], y / depth[j]
        hidden |= behind
        for c in range(2):
            hidden |= abs(s[2 * j + c] - const[2 + c]) > const[4 + c]
    for j in range(p):  # h of (48): 1 unless a point is behind or out of the full-activation area
        value = 1.0
        if hidden and behind_log[i, j]:
            value = 0.0
        elif hidden:
            for c in range(2):
                low, high, eps = const[6 + 2 * c], const[7 + 2 * c], const[10 + c]
                into = max(s[2 * j + c] - (high - eps), (low + eps) - s[2 * j + c])
                value = min(value, _transient(into, eps))
        h[2 * j] = h[2 * j + 1] = value
    for j in range(p):  # L of the point, entries as the products of a = (1, x, y, 1/Z)
        x, y, inv = s[2 * j], s[2 * j + 1], 1.0 / depth[j]
        Lx, Ly = L[2 * j], L[2 * j + 1]
        Lx[0], Lx[1], Lx[2], Lx[3], Lx[4], Lx[5] = -inv, 0.0, x * inv, x * y, -1.0 - x * x, y
        Ly[0], Ly[1], Ly[2], Ly[3], Ly[4], Ly[5] = 0.0, -inv, y * inv, 1.0 + y * y, -(x * y), -x
    if mode == 1:
        L[:] = L_star
    elif mode == 2:
        for r in range(k):
            for c in range(6):
                L[r, c] = (L[r, c] + L_star[r, c]) * 0.5
    if joint_space:
        J = work[3 * k + p + 6 * k:3 * k + p + 6 * k + k * n].reshape((k, n))
        for r in range(k):
            for c in range(n):
                acc = L[r, 0] * cJc[0, c]
                for m in range(1, 6):
                    acc = _fma(L[r, m], cJc[m, c], acc)
                J[r, c] = acc
    cols, row = _columns(n, k), rows[i]
    norm2 = 0.0
    for r in range(k):
        e[r] = s[r] - s_star[r]
        norm2 = _fma(e[r], e[r], norm2)
        row[cols[4] + r], row[cols[5] + r], row[cols[6] + r] = e[r], s[r], h[r]
    row[cols[7]] = norm = math.sqrt(norm2)
    for r in range(4):
        for c in range(4):
            derived[i, n * n + 4 * r + c] = M[r, c]
    return norm


@jit
def observe(i, rows, behind_log, derived, buffers, M):
    """Free camera, iteration i at the object pose M = cMo (4, 4): fill s, h, e, depth and
    L (= J) in ``buffers``; write e, s, h, ||e|| into row i of ``rows``, the points behind
    into ``behind_log`` and cMo into ``derived``; returns ||e||."""
    return _observe(i, rows, behind_log, derived, buffers, M, M, False)  # M: no cJc


@jit
def observe_arm(i, rows, behind_log, derived, buffers, oR, ot, cJc):
    """Arm, iteration i with the camera frame at (oR, ot) in the world and its LOCAL
    Jacobian cJc (6, n): as :func:`observe` with cMo = oMc^-1 wMo and J = L cJc."""
    p = int(buffers[0])
    wMo = buffers[_HEAD + 17 * p:_HEAD + 17 * p + 16].reshape((4, 4))
    M = buffers[buffers.size - 16:].reshape((4, 4))  # oMc.actInv(wMo) = (R^T wR, R^T (wt - t))
    for r in range(3):
        for c in range(3):
            M[r, c] = oR[0, r] * wMo[0, c] + oR[1, r] * wMo[1, c] + oR[2, r] * wMo[2, c]
        M[r, 3] = oR[0, r] * (wMo[0, 3] - ot[0]) + oR[1, r] * (wMo[1, 3] - ot[1]) + oR[2, r] * (wMo[2, 3] - ot[2])
    M[3, :3] = 0.0
    M[3, 3] = 1.0
    return _observe(i, rows, behind_log, derived, buffers, M, cJc, True)


def exp6(nu) -> np.ndarray:
    """SE(3) exponential (4, 4) of the twist nu = (v, omega) (6,), as ``pinocchio.exp6``."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22, t0, t1, t2 = _exp6(*np.asarray(nu, dtype=float))
    return np.array([[R00, R01, R02, t0], [R10, R11, R12, t1], [R20, R21, R22, t2], [0.0, 0.0, 0.0, 1.0]])


@jit
def _exp6(v0, v1, v2, w0, w1, w2):
    """exp6 of (v, omega) as the rotation's entries row by row and the translation: the
    formulas and Taylor thresholds of pinocchio/spatial/explog.hxx, no allocation."""
    t2 = w0 * w0 + w1 * w1 + w2 * w2 + _EPS2
    t = math.sqrt(t2)
    st, ct = math.sin(t), math.cos(t)
    inv_t2 = 1.0 / t2
    if t < _TAYLOR:
        a_wxv, a_v, a_w, d = 0.5 - t2 / 24, 1.0 - t2 / 6, 1.0 / 6 - t2 / 120, 1.0 - t2 / 2
    else:
        a_wxv, a_v, d = (1.0 - ct) * inv_t2, st / t, ct
        a_w = (1.0 - a_v) * inv_t2
    wv = a_w * (w0 * v0 + w1 * v1 + w2 * v2)
    c0, c1, c2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0
    a0, a1, a2 = a_wxv * w0, a_wxv * w1, a_wxv * w2
    return (a0 * w0 + d, a0 * w1 - a_v * w2, a0 * w2 + a_v * w1,
            a1 * w0 + a_v * w2, a1 * w1 + d, a1 * w2 - a_v * w0,
            a2 * w0 - a_v * w1, a2 * w1 + a_v * w0, a2 * w2 + d,
            a_v * v0 + wv * w0 + a_wxv * c0, a_v * v1 + wv * w1 + a_wxv * c1, a_v * v2 + wv * w2 + a_wxv * c2)


@jit
def _log_command(i, row, derived, cols, qdot, projector, g, secondary, law_us):
    n = qdot.size
    for c in range(n):
        row[cols[0] + c] = qdot[c]
        for m in range(n):
            derived[i, n * c + m] = projector[c, m]
    if g is not None:  # else the rows stay zero
        for c in range(n):
            row[cols[2] + c], row[cols[1] + c] = g[c], secondary[c]
    row[cols[8]] = law_us


@jit
def advance(i, rows, derived, qdot, projector, g, secondary, law_us, dt, M):
    """Free camera: log the command of iteration i (qdot, its projector, g and the secondary
    part unless g is None, law_us, qdot_applied = qdot) and move: cMo <- exp6(-dt qdot) cMo
    in place in M (4, 4)."""
    cols, row = _columns(6, (rows.shape[1] - 26) // 3), rows[i]  # width 4 n + 3 k + 2
    _log_command(i, row, derived, cols, qdot, projector, g, secondary, law_us)
    for c in range(6):
        row[cols[3] + c] = qdot[c]
    R00, R01, R02, R10, R11, R12, R20, R21, R22, t0, t1, t2 = _exp6(
        -dt * qdot[0], -dt * qdot[1], -dt * qdot[2], -dt * qdot[3], -dt * qdot[4], -dt * qdot[5])
    for c in range(4):  # exp6 * cMo column by column, in place: (E_R R, E_R t + E_t), in
        x, y, z = M[0, c], M[1, c], M[2, c]  # the order of the sums of Eigen's 3x3 product
        M[0, c] = (R00 * x + R01 * y) + R02 * z
        M[1, c] = (R10 * x + R11 * y) + R12 * z
        M[2, c] = R20 * x + (R21 * y + R22 * z)
    M[0, 3] = t0 + M[0, 3]
    M[1, 3] = t1 + M[1, 3]
    M[2, 3] = t2 + M[2, 3]


@jit
def advance_arm(i, rows, derived, qdot, projector, g, secondary, law_us, dt, cJc, q, limits):
    """Arm whose configuration space is R^n (q + dq integrates): log the command of
    iteration i, its camera twist cJc qdot and q, then integrate q in place as
    :meth:`qpvfs.robots.Arm.step`: qdot scaled by 1 / max(1, max_i |qdot_i| / vmax_i), q
    clamped to [lower, upper] (the rows of ``limits``: 1/vmax or 0, lower, upper); logs
    the velocity applied (q_after - q_before) / dt."""
    n = qdot.size
    cols, row = _columns(n, (rows.shape[1] - 5 * n - 8) // 3), rows[i]  # width 5 n + 3 k + 8
    _log_command(i, row, derived, cols, qdot, projector, g, secondary, law_us)
    for c in range(6):
        acc = 0.0
        for m in range(n):
            acc += cJc[c, m] * qdot[m]
        row[cols[9] + c] = acc
    ratio = 0.0
    for m in range(n):
        row[cols[10] + m] = q[m]
        ratio = max(ratio, abs(qdot[m]) * limits[0, m])
    scale = dt / max(1.0, ratio)
    for m in range(n):
        before = q[m]
        q[m] = min(max(before + scale * qdot[m], limits[1, m]), limits[2, m])
        row[cols[3] + m] = (q[m] - before) / dt
