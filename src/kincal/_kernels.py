"""Compiled (numba) kernels of forward kinematics and the identification Jacobian.

Private: the public, validated entry points are in :mod:`kincal.kinematics` and
:mod:`kincal.jacobian`. The batch kernels work on blocks of poses in two passes (all sines
and cosines of a block, then the chain, both vectorised across poses; see the block comment
below); ``fk_pose_kernel`` serves a handful of poses with the same expressions. Forward
kinematics, link frames, the Jacobian and the fused tool poses + Jacobian of the streamed
identification are one compiled kernel, ``chain_range``, with a mode (the two passes are the
same, so a first run compiles them once rather than once per kernel; ``fk_kernel``,
``frames_kernel``, ``jacobian_kernel`` and ``jacobian_pose_kernel`` are its plain-Python entry
points). The Jacobian's columns are computed in lanes across a block's poses like the chain
and written out by 8 x 8 register transposes (see the Jacobian comment). Link ``i`` is
``A_i = Rz(phi_i) K_i`` with
``phi_i = theta_i (+ q_i)`` and the constant ``K_i = Tz(d_i (+ q_i)) Tx(a_i) Rx(alpha_i) Ry(beta_i)``
(paper eq. 8). The caches live next to this file (``cache=True``).

``sincos`` is the scalar sine/cosine; the batch kernels use its branch-free twin
``_sincos_lanes`` so that LLVM vectorises across poses (see the block comment below).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

# "contract" lets LLVM fuse multiply-adds (FMA): ~17 % faster FK, results within 1e-15; no
# fast-math assumptions about NaN, inf or signed zeros
_JIT = numba.njit(cache=True, nogil=True, fastmath={"contract"})


# sin and cos together, by Cody-Waite reduction to |r| <= pi/4 and the Taylor series of sin
# and cos there (terms to r^15 and r^16: truncation below 5e-17); error within ~2 ulp of libm.
# pi/2 = _PIO2_HI + _PIO2_LO with _PIO2_HI on 33 bits, so fn * _PIO2_HI is exact for the
# |x| < 1e5 handled here; larger arguments go to libm.
_INV_PIO2 = 0.6366197723675814
_PIO2_HI = 1.5707963267341256
_PIO2_LO = 6.077100506506192e-11
_S1, _S2, _S3, _S4, _S5, _S6, _S7 = ((-1.0) ** k / math.factorial(2 * k + 1) for k in range(1, 8))
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8 = ((-1.0) ** k / math.factorial(2 * k) for k in range(1, 9))


@numba.njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def sincos(x):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``(sin(x), cos(x))``."""
    if not abs(x) < 1e5:  # also NaN
        return math.sin(x), math.cos(x)
    fn = math.floor(x * _INV_PIO2 + 0.5)
    r = (x - fn * _PIO2_HI) - fn * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * (_S6 + z * _S7))))))
    c = 1.0 + z * (
        _C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * (_C6 + z * (_C7 + z * _C8))))))
    )
    quadrant = int(fn) & 3
    if quadrant == 0:
        return s, c
    if quadrant == 1:
        return c, -s
    if quadrant == 2:
        return -s, -c
    return -c, s


# -- the two-pass block kernels ---------------------------------------------------------------
# Poses are processed in blocks of BLOCK in structure-of-arrays layout (row ``r`` of a work array
# holds one scalar of every pose of the block): pass 1 computes every sin/cos(theta_i + q_ki) of
# the block in a loop LLVM vectorises across poses (_sincos_lanes has no branch), pass 2 runs the
# chain link by link, again vectorised across poses, with the link's constants hoisted into
# scalars. Revolute/prismatic enters as a 0/1 weight, ``phi = theta + w q``, ``dz = d + (1 - w) q``
# (exact: ``w q`` is ``q`` or ``0``), so no loop branches on the joint type. The results are
# bitwise those of the per-pose scalar kernels this replaced (tests/test_kernels.py keeps them).
BLOCK = 128
# padding of the work rows: a row stride of 64 doubles would map the rows of a block onto the
# same L1 cache sets
PAD = 8
# (the n + 1 frames of a block, (n + 1) x 12 x (BLOCK + PAD) doubles, and the Jacobian lanes,
# 6 nc x (BLOCK + PAD), stay in L2; BLOCK 128 was 5-15 % faster than 64 for the Jacobian, FK within
# noise, on a Zen 5 with 48 KB L1 and 1 MB L2: the per-block loop set-up counts more than L1)
JBLOCK = BLOCK
# parallel kernels: one task per CHUNK poses (each with its own work arrays)
CHUNK = 16 * BLOCK

_INLINE = numba.njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
_PARALLEL = numba.njit(cache=True, nogil=True, fastmath={"contract"}, parallel=True)

# layout of the packed constants ``P`` (one float64 vector per robot, kincal.kinematics): offsets
# in units of n (the joint count), then the fixed-size tail
# theta, d, a, w (1 revolute / 0 prismatic), cos(beta), sin(beta): n each; Kr = Rx(alpha) Ry(beta)
# row-major: 9 n; T_base_0 and T_n_tool rows 0-2: 12 each; the base rotation axes (rx, ry, rz)
# written on frame 0's axes (``R0^T u``, R0 = T_base_0's rotation) and the tool rotation axes
# (rx, ry) in the flange frame: 3 each; the constants 0 and 1 (read through the column plans).
P_THETA, P_D, P_A, P_W, P_CB, P_SB, P_K = 0, 1, 2, 3, 4, 5, 6
P_TAIL = 15  # first entry after the per-joint ones: 15 n
P_TB, P_TT, P_WB, P_LT, P_ZERO, P_ONE = 0, 12, 24, 33, 39, 40
P_SIZE_TAIL = 41


@_INLINE
def _sincos_lanes(x):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``sincos(x)`` without branches (selects), for ``|x| < 1e5``: equal to it bit for bit."""
    fn = math.floor(x * _INV_PIO2 + 0.5)
    r = (x - fn * _PIO2_HI) - fn * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * (_S6 + z * _S7))))))
    c = 1.0 + z * (
        _C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * (_C6 + z * (_C7 + z * _C8))))))
    )
    # quadrant fn mod 4 in floating point (a packed double -> int64 conversion needs AVX-512)
    fq = fn - 4.0 * math.floor(fn * 0.25)
    odd = (fq == 1.0) | (fq == 3.0)
    ss = c if odd else s
    cc = s if odd else c
    sn = -ss if fq >= 2.0 else ss
    cs = -cc if (fq == 1.0) | (fq == 2.0) else cc
    return sn, cs


@_INLINE
def _trig_block(q, k0, m, P, S, C, Z):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Pass 1 for poses ``k0 .. k0 + m``: ``S[i, j], C[i, j] = sincos(phi)``, ``Z[i, j] = dz``.

    Returns the sum of ``q - q`` over the block: NaN when a joint value is not finite, else 0.
    """
    n = q.shape[1]
    chk = 0.0
    for j in range(m):
        for i in range(n):
            x = q[k0 + j, i]
            chk += x - x
            w = P[P_W * n + i]
            S[i, j] = P[P_THETA * n + i] + w * x
            Z[i, j] = P[P_D * n + i] + (1.0 - w) * x
    bad = 0
    for i in range(n):
        for j in range(m):
            phi = S[i, j]
            s, c = _sincos_lanes(phi)
            S[i, j] = s
            C[i, j] = c
            bad += not (abs(phi) < 1e5)
    if bad:  # huge or non-finite angles: libm
        for i in range(n):
            for j in range(m):
                phi = P[P_THETA * n + i] + P[P_W * n + i] * q[k0 + j, i]
                if not (abs(phi) < 1e5):
                    S[i, j] = math.sin(phi)
                    C[i, j] = math.cos(phi)
    return chk


@_INLINE
def _base_block(m, P, X):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``X`` (12, BLOCK) = rows 0-2 of ``T_base_0`` for every pose."""
    n = (P.shape[0] - P_SIZE_TAIL) // P_TAIL
    for r in range(12):
        v = P[P_TAIL * n + P_TB + r]
        for j in range(m):
            X[r, j] = v


@_INLINE
def _link_block(m, P, i, S, C, Z, X, Y):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Pass 2, link ``i``: ``Y = X A_i`` for every pose (X, Y: (12, BLOCK), rows 0-2 row-major).

    ``A_i`` has rotation rows ``(c K0 - s K1, s K0 + c K1, K2)`` with ``K = Rx(alpha) Ry(beta)``
    and translation ``(a c, a s, dz)``.
    """
    n = S.shape[0]
    o = P_K * n + 9 * i
    k00, k01, k02 = P[o], P[o + 1], P[o + 2]
    k10, k11, k12 = P[o + 3], P[o + 4], P[o + 5]
    a20, a21, a22 = P[o + 6], P[o + 7], P[o + 8]
    ai = P[P_A * n + i]
    for j in range(m):
        s = S[i, j]
        c = C[i, j]
        tz = Z[i, j]
        a00 = c * k00 - s * k10
        a01 = c * k01 - s * k11
        a02 = c * k02 - s * k12
        a10 = s * k00 + c * k10
        a11 = s * k01 + c * k11
        a12 = s * k02 + c * k12
        tx = ai * c
        ty = ai * s
        r00, r01, r02 = X[0, j], X[1, j], X[2, j]
        r10, r11, r12 = X[4, j], X[5, j], X[6, j]
        r20, r21, r22 = X[8, j], X[9, j], X[10, j]
        Y[3, j] = X[3, j] + r00 * tx + r01 * ty + r02 * tz
        Y[7, j] = X[7, j] + r10 * tx + r11 * ty + r12 * tz
        Y[11, j] = X[11, j] + r20 * tx + r21 * ty + r22 * tz
        Y[0, j] = r00 * a00 + r01 * a10 + r02 * a20
        Y[1, j] = r00 * a01 + r01 * a11 + r02 * a21
        Y[2, j] = r00 * a02 + r01 * a12 + r02 * a22
        Y[4, j] = r10 * a00 + r11 * a10 + r12 * a20
        Y[5, j] = r10 * a01 + r11 * a11 + r12 * a21
        Y[6, j] = r10 * a02 + r11 * a12 + r12 * a22
        Y[8, j] = r20 * a00 + r21 * a10 + r22 * a20
        Y[9, j] = r20 * a01 + r21 * a11 + r22 * a21
        Y[10, j] = r20 * a02 + r21 * a12 + r22 * a22


@_JIT
def fk_pose_kernel(q, P, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """:func:`fk_kernel` for a few poses: per pose, scalar, no work arrays.

    For one pose the block kernel's loop set-up (alias checks, epilogues) costs more than the
    arithmetic. The expressions are those of the block kernel, so every pose gets the same
    result bit for bit (tested).
    """
    N, n = q.shape
    ob = P_TAIL * n
    chk = 0.0
    for k in range(N):
        r00, r01, r02, px = P[ob], P[ob + 1], P[ob + 2], P[ob + 3]
        r10, r11, r12, py = P[ob + 4], P[ob + 5], P[ob + 6], P[ob + 7]
        r20, r21, r22, pz = P[ob + 8], P[ob + 9], P[ob + 10], P[ob + 11]
        for i in range(n):
            x = q[k, i]
            chk += x - x
            w = P[P_W * n + i]
            phi = P[P_THETA * n + i] + w * x
            tz = P[P_D * n + i] + (1.0 - w) * x
            if abs(phi) < 1e5:
                s, c = _sincos_lanes(phi)
            else:
                s, c = math.sin(phi), math.cos(phi)
            o = P_K * n + 9 * i
            a00 = c * P[o] - s * P[o + 3]
            a01 = c * P[o + 1] - s * P[o + 4]
            a02 = c * P[o + 2] - s * P[o + 5]
            a10 = s * P[o] + c * P[o + 3]
            a11 = s * P[o + 1] + c * P[o + 4]
            a12 = s * P[o + 2] + c * P[o + 5]
            a20, a21, a22 = P[o + 6], P[o + 7], P[o + 8]
            ai = P[P_A * n + i]
            tx = ai * c
            ty = ai * s
            px, py, pz = (
                px + r00 * tx + r01 * ty + r02 * tz,
                py + r10 * tx + r11 * ty + r12 * tz,
                pz + r20 * tx + r21 * ty + r22 * tz,
            )
            r00, r01, r02 = (
                r00 * a00 + r01 * a10 + r02 * a20,
                r00 * a01 + r01 * a11 + r02 * a21,
                r00 * a02 + r01 * a12 + r02 * a22,
            )
            r10, r11, r12 = (
                r10 * a00 + r11 * a10 + r12 * a20,
                r10 * a01 + r11 * a11 + r12 * a21,
                r10 * a02 + r11 * a12 + r12 * a22,
            )
            r20, r21, r22 = (
                r20 * a00 + r21 * a10 + r22 * a20,
                r20 * a01 + r21 * a11 + r22 * a21,
                r20 * a02 + r21 * a12 + r22 * a22,
            )
        o = ob + P_TT
        t00, t01, t02, t03 = P[o], P[o + 1], P[o + 2], P[o + 3]
        t10, t11, t12, t13 = P[o + 4], P[o + 5], P[o + 6], P[o + 7]
        t20, t21, t22, t23 = P[o + 8], P[o + 9], P[o + 10], P[o + 11]
        out[k, 0, 0] = r00 * t00 + r01 * t10 + r02 * t20
        out[k, 0, 1] = r00 * t01 + r01 * t11 + r02 * t21
        out[k, 0, 2] = r00 * t02 + r01 * t12 + r02 * t22
        out[k, 0, 3] = px + r00 * t03 + r01 * t13 + r02 * t23
        out[k, 1, 0] = r10 * t00 + r11 * t10 + r12 * t20
        out[k, 1, 1] = r10 * t01 + r11 * t11 + r12 * t21
        out[k, 1, 2] = r10 * t02 + r11 * t12 + r12 * t22
        out[k, 1, 3] = py + r10 * t03 + r11 * t13 + r12 * t23
        out[k, 2, 0] = r20 * t00 + r21 * t10 + r22 * t20
        out[k, 2, 1] = r20 * t01 + r21 * t11 + r22 * t21
        out[k, 2, 2] = r20 * t02 + r21 * t12 + r22 * t22
        out[k, 2, 3] = pz + r20 * t03 + r21 * t13 + r22 * t23
        out[k, 3, 0] = 0.0
        out[k, 3, 1] = 0.0
        out[k, 3, 2] = 0.0
        out[k, 3, 3] = 1.0
    return chk


@_INLINE
def _frames_block(q, k0, m, P, S, C, Z, F):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Link frames of ``k0 .. k0 + m``: ``F[i]`` (12, BLOCK) = frame i, rows 0-2; returns the check."""
    n = q.shape[1]
    chk = _trig_block(q, k0, m, P, S, C, Z)
    _base_block(m, P, F[0])
    for i in range(n):
        _link_block(m, P, i, S, C, Z, F[i], F[i + 1])
    return chk


# -- the Jacobian columns: a plan per column set, then lanes across poses ---------------------
# Per block, each requested column is one loop across the block's poses (vectorised like the
# chain) into the lanes G (row ``r nc + jj``: the output order), and the block is then written
# to the pose-major output by 8 x 8 transposes in registers. The output, 6 x nc doubles per
# pose, is what bounds the Jacobian: for 24 columns 1152 bytes per pose against FK's 128, and
# writing them costs more than the arithmetic (measured: frames 2.0, columns 3.0, write-out
# 5.0 ms per 100,000 poses, against 3.3 ms for all of FK and 3.7-4.0 ms for numpy's fill of
# the same 115 MB). Scalar stores (the per-pose kernel this replaced) took 12 ms there.
# Every column is ``(v, w)`` with an axis ``u = R_f c`` (a combination ``c`` of the axes of frame
# ``f``: one axis, x'_i = cos(beta) x_i + sin(beta) z_i, or a constant axis of the base frame
# written on frame 0's axes) and weights: ``v = a (u x (p_tool - o)) + b u``, ``w = c u`` with
# ``o`` the origin of frame ``fo``. A translation has (a, b, c) = (0, 1, 0), a rotation about the
# line along u through o (1, 0, 1), a pure rotation (0, 0, 1). The weights are 0 or 1, so each
# entry is exactly the one term it keeps (up to the sign of a zero), and one loop serves every
# kind of column.
#: a column's plan: the frame of its axis, the frame of its origin, then the indices into ``P``
#: of c0, c1, c2 and of the weights a, b, c (every one an entry of ``P``: the constants 0 and 1
#: are in its tail), so the plan depends on the column indices alone (``column_plan``)
PLAN_FRAME, PLAN_ORIGIN, PLAN_AXIS, PLAN_WEIGHTS, PLAN_SIZE = 0, 1, 2, 5, 8


def _plan_row(n: int, col: int) -> tuple[int, ...]:
    """The plan of column ``col`` of the full parameter vector of an ``n``-joint chain.

    theta_i, d_i: z_{i-1} (frame i), through o_{i-1}; a_i, alpha_i: x'_i = cos(beta_i) x_i +
    sin(beta_i) z_i, the x axis before Ry(beta_i) (frame i + 1), through o_i; beta_i: y_i; base
    translations: the base axes; base rotations: the rpy axes through the base origin (both
    written on frame 0's axes, ``R0^T u``, in ``P``); tool translations: the flange axes; tool
    rx, ry: the rpy axes in the flange frame; tool rz: the flange z axis.
    """
    ob = P_TAIL * n
    zero, one = ob + P_ZERO, ob + P_ONE
    trans, rot, pure = (zero, one, zero), (one, zero, one), (zero, zero, one)
    z_axis = (zero, zero, one)
    if 0 <= col < 5 * n:
        i, c = divmod(col, 5)
        if c <= 1:  # theta_i about z_{i-1} through o_{i-1}, d_i along z_{i-1}
            return (i, i, *z_axis, *(rot if c == 0 else trans))
        if c == 4:  # beta_i about y_i through o_i
            return (i + 1, i + 1, zero, one, zero, *rot)
        # a_i along x'_i, alpha_i about x'_i through o_i
        return (i + 1, i + 1, P_CB * n + i, zero, P_SB * n + i, *(trans if c == 2 else rot))
    k = col - 5 * n
    if 0 <= k < 3:  # base translations: R0^T e_k, row k of R0
        o = ob + P_TB + 4 * k
        return (0, 0, o, o + 1, o + 2, *trans)
    if 3 <= k < 6:  # base rotations about the base rpy axes
        o = ob + P_WB + 3 * (k - 3)
        return (0, 0, o, o + 1, o + 2, *rot)
    if 6 <= k < 9:  # tool translations along the flange axes
        axis = [zero, zero, zero]
        axis[k - 6] = one
        return (n, 0, *axis, *trans)
    if 9 <= k < 11:  # tool rx, ry: the flange-frame rpy axes
        o = ob + P_LT + 3 * (k - 9)
        return (n, 0, o, o + 1, o + 2, *pure)
    if k == 11:  # tool rz: the flange z axis
        return (n, 0, *z_axis, *pure)
    raise ValueError(f"column {col}: not a geometric parameter of a {n}-joint chain")


@functools.lru_cache(maxsize=64)
def _plan_of(n: int, cols: bytes) -> np.ndarray:
    plan = np.array(
        [_plan_row(n, int(c)) for c in np.frombuffer(cols, dtype=np.int64)], dtype=np.int64
    ).reshape(-1, PLAN_SIZE)
    plan.setflags(write=False)
    return plan


def column_plan(n: int, cols: np.ndarray) -> np.ndarray:
    """The read-only plan ``(len(cols), PLAN_SIZE)`` of the Jacobian columns ``cols`` (indices
    into the full parameter vector) of an ``n``-joint chain, computed once per column set: it
    holds indices into the packed constants, not their values, so every robot of that joint
    count shares it (the kernels read the values)."""
    return _plan_of(n, np.ascontiguousarray(cols, dtype=np.int64).tobytes())


@_INLINE
def _tool_point_lanes(m, n, P, F, PE):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``PE`` (3, BLOCK) = the tool point ``p_tool`` of every pose of the block."""
    ob = P_TAIL * n
    t03, t13, t23 = P[ob + P_TT + 3], P[ob + P_TT + 7], P[ob + P_TT + 11]
    for j in range(m):
        PE[0, j] = F[n, 3, j] + F[n, 0, j] * t03 + F[n, 1, j] * t13 + F[n, 2, j] * t23
        PE[1, j] = F[n, 7, j] + F[n, 4, j] * t03 + F[n, 5, j] * t13 + F[n, 6, j] * t23
        PE[2, j] = F[n, 11, j] + F[n, 8, j] * t03 + F[n, 9, j] * t13 + F[n, 10, j] * t23


@_INLINE
def _column_lanes(m, nc, jj, plan, P, F, PE, G):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Column ``jj`` of every pose of the block: ``G[r * nc + jj, j]`` for the rows r = 0..5 (the
    output order, so that G's rows e .. e + 8 are 8 neighbouring entries of a pose's output).

    One loop across poses (vectorised), the same for every kind of column (plan above)."""
    g0, g1, g2 = jj, nc + jj, 2 * nc + jj
    h0, h1, h2 = 3 * nc + jj, 4 * nc + jj, 5 * nc + jj
    f, fo = plan[jj, PLAN_FRAME], plan[jj, PLAN_ORIGIN]
    c0, c1, c2 = P[plan[jj, PLAN_AXIS]], P[plan[jj, PLAN_AXIS + 1]], P[plan[jj, PLAN_AXIS + 2]]
    wa, wb, wc = (
        P[plan[jj, PLAN_WEIGHTS]],
        P[plan[jj, PLAN_WEIGHTS + 1]],
        P[plan[jj, PLAN_WEIGHTS + 2]],
    )
    for j in range(m):
        u0 = c0 * F[f, 0, j] + c1 * F[f, 1, j] + c2 * F[f, 2, j]
        u1 = c0 * F[f, 4, j] + c1 * F[f, 5, j] + c2 * F[f, 6, j]
        u2 = c0 * F[f, 8, j] + c1 * F[f, 9, j] + c2 * F[f, 10, j]
        r0 = PE[0, j] - F[fo, 3, j]
        r1 = PE[1, j] - F[fo, 7, j]
        r2 = PE[2, j] - F[fo, 11, j]
        G[g0, j] = wa * (u1 * r2 - u2 * r1) + wb * u0
        G[g1, j] = wa * (u2 * r0 - u0 * r2) + wb * u1
        G[g2, j] = wa * (u0 * r1 - u1 * r0) + wb * u2
        G[h0, j] = wc * u0
        G[h1, j] = wc * u1
        G[h2, j] = wc * u2


_LANES8 = ir.VectorType(ir.DoubleType(), 8)
_MASK8 = ir.VectorType(ir.IntType(32), 8)


def _shuffle(builder: Any, a: Any, b: Any, mask: list[int]) -> Any:
    """The lanes ``mask`` (0-7: of ``a``, 8-15: of ``b``) of two 8-double vectors."""
    return builder.shuffle_vector(a, b, ir.Constant(_MASK8, mask))


def _lanes_ptr(builder: Any, data: Any, offset: Any) -> Any:
    """Pointer to the 8 doubles at ``data + offset``."""
    return builder.bitcast(builder.gep(data, [offset]), _LANES8.as_pointer())


@intrinsic
def _store_transposed8(typingctx, G, e0, j0, out, base, E):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[base + j E + t] = G[e0 + t, j0 + j]`` for t, j = 0..7: an 8 x 8 transpose in
    registers (8 vector loads, 24 shuffles, 8 vector stores of 8 neighbouring doubles).

    Numba writes a transposed copy as 64 scalar stores; with 6 x 24 doubles per pose those
    stores, not the arithmetic, bounded the Jacobian (1.5x the time of this).
    """
    sig = types.void(G, e0, j0, out, base, E)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        g, e0v, j0v, o, basev, ev = args
        ga = context.make_array(signature.args[0])(context, builder, g)
        oa = context.make_array(signature.args[3])(context, builder, o)
        ld = builder.extract_value(ga.shape, 1)  # G's row length
        rows = []
        for t in range(8):
            off = builder.add(builder.mul(builder.add(e0v, ir.Constant(ld.type, t)), ld), j0v)
            rows.append(builder.load(_lanes_ptr(builder, ga.data, off), align=8))
        lo, hi = [0, 8, 2, 10, 4, 12, 6, 14], [1, 9, 3, 11, 5, 13, 7, 15]
        pairs = []  # rows t, t + 1 interleaved: the even lanes, then the odd ones
        for t in range(0, 8, 2):
            pairs += [_shuffle(builder, rows[t], rows[t + 1], m) for m in (lo, hi)]
        lo, hi = [0, 1, 8, 9, 4, 5, 12, 13], [2, 3, 10, 11, 6, 7, 14, 15]
        quads = [None] * 8  # rows h .. h + 3 of lanes (0, 4), (1, 5), (2, 6), (3, 7)
        for h in (0, 4):
            for p, k in ((0, 0), (1, 1)):
                quads[h + k] = _shuffle(builder, pairs[h + p], pairs[h + p + 2], lo)
                quads[h + k + 2] = _shuffle(builder, pairs[h + p], pairs[h + p + 2], hi)
        lo, hi = [0, 1, 2, 3, 8, 9, 10, 11], [4, 5, 6, 7, 12, 13, 14, 15]
        for k in range(4):
            for j, mask in ((k, lo), (k + 4, hi)):
                lane = _shuffle(builder, quads[k], quads[k + 4], mask)  # lane j of rows 0..7
                off = builder.add(basev, builder.mul(ir.Constant(ev.type, j), ev))
                builder.store(lane, _lanes_ptr(builder, oa.data, off), align=8)
        return context.get_dummy_value()

    return sig, codegen


@_INLINE
def _store_rows(k0, m, E, G, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[(k0 + j) E + e] = G[e, j]``: the block's lanes into the flat pose-major output, by
    8 x 8 transposes (the remainder rows and poses one by one)."""
    E8 = E - E % 8
    m8 = m - m % 8
    for j0 in range(0, m8, 8):
        b = (k0 + j0) * E
        for e0 in range(0, E8, 8):
            _store_transposed8(G, e0, j0, out, b + e0, E)  # type: ignore[call-arg]
        for e in range(E8, E):
            for j in range(8):
                out[b + j * E + e] = G[e, j0 + j]
    for j in range(m8, m):
        b = (k0 + j) * E
        for e in range(E):
            out[b + e] = G[e, j]


@_INLINE
def _jacobian_block(k0, m, n, P, plan, F, PE, G, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The planned columns of the identification Jacobian of poses ``k0 .. k0 + m`` from the
    block's frames ``F``, into the flat (N * 6 * nc) ``out``: each column in lanes across the
    block's poses (``G``), then the block transposed into ``out``."""
    nc = plan.shape[0]
    _tool_point_lanes(m, n, P, F, PE)
    for jj in range(nc):
        _column_lanes(m, nc, jj, plan, P, F, PE, G)
    _store_rows(k0, m, 6 * nc, G, out)


@_INLINE
def _tool_block(k0, m, n, P, R, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Tool poses ``R T_n_tool`` of poses ``k0 .. k0 + m`` into the flat (N * 16) ``out``."""
    o = P_TAIL * n + P_TT
    t00, t01, t02, t03 = P[o], P[o + 1], P[o + 2], P[o + 3]
    t10, t11, t12, t13 = P[o + 4], P[o + 5], P[o + 6], P[o + 7]
    t20, t21, t22, t23 = P[o + 8], P[o + 9], P[o + 10], P[o + 11]
    for j in range(m):
        b = 16 * (k0 + j)
        r00, r01, r02 = R[0, j], R[1, j], R[2, j]
        r10, r11, r12 = R[4, j], R[5, j], R[6, j]
        r20, r21, r22 = R[8, j], R[9, j], R[10, j]
        out[b] = r00 * t00 + r01 * t10 + r02 * t20
        out[b + 1] = r00 * t01 + r01 * t11 + r02 * t21
        out[b + 2] = r00 * t02 + r01 * t12 + r02 * t22
        out[b + 3] = R[3, j] + r00 * t03 + r01 * t13 + r02 * t23
        out[b + 4] = r10 * t00 + r11 * t10 + r12 * t20
        out[b + 5] = r10 * t01 + r11 * t11 + r12 * t21
        out[b + 6] = r10 * t02 + r11 * t12 + r12 * t22
        out[b + 7] = R[7, j] + r10 * t03 + r11 * t13 + r12 * t23
        out[b + 8] = r20 * t00 + r21 * t10 + r22 * t20
        out[b + 9] = r20 * t01 + r21 * t11 + r22 * t21
        out[b + 10] = r20 * t02 + r21 * t12 + r22 * t22
        out[b + 11] = R[11, j] + r20 * t03 + r21 * t13 + r22 * t23
        out[b + 12] = 0.0
        out[b + 13] = 0.0
        out[b + 14] = 0.0
        out[b + 15] = 1.0


@_INLINE
def _copy_frames(k0, m, n, F, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Link frames 0..n of poses ``k0 .. k0 + m`` into the flat (N * (n + 1) * 16) ``out``."""
    for j in range(m):
        for i in range(n + 1):
            b = 16 * ((k0 + j) * (n + 1) + i)
            for r in range(12):
                out[b + r] = F[i, r, j]
            out[b + 12] = 0.0
            out[b + 13] = 0.0
            out[b + 14] = 0.0
            out[b + 15] = 1.0


@_INLINE
def _workspace(n, nc):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The work arrays of one block of poses for an ``n``-joint chain and ``nc`` Jacobian
    columns: sines, cosines and ``Z`` of the first pass, the link frames ``F`` (n + 1, 12) of
    the second, the tool points ``PE`` (3) and the Jacobian lanes ``G`` (6 nc)."""
    S = np.empty((n, BLOCK + PAD))
    C = np.empty((n, BLOCK + PAD))
    Z = np.empty((n, BLOCK + PAD))
    F = np.empty((n + 1, 12, BLOCK + PAD))
    PE = np.empty((3, BLOCK + PAD))
    G = np.empty((6 * nc, BLOCK + PAD))
    return S, C, Z, F, PE, G


# what chain_range writes; MODE_JACOBIAN_POSE: the Jacobian and the tool poses (second output)
MODE_FK, MODE_FRAMES, MODE_JACOBIAN, MODE_JACOBIAN_POSE = 0, 1, 2, 3
#: the ``plan`` argument of the FK and frames modes
NO_PLAN = np.zeros((0, PLAN_SIZE), dtype=np.int64)
NO_PLAN.setflags(write=False)


@_JIT
def chain_range(q, P, plan, mode, out, T, start, end):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Tool poses, link frames or Jacobian columns of the rows ``start .. end`` of ``q``, by
    ``mode``: block by block, the two passes (frames into ``F``), then the mode's output.

    ``out`` is the flat C-order view of the (N, 4, 4), (N, n + 1, 4, 4) or (N, 6, len(plan))
    result; MODE_JACOBIAN_POSE also writes the tool poses into the flat (N * 16) ``T`` from the
    same block frames (the other modes never touch ``T``: pass ``out``). ``plan`` is the
    :func:`column_plan` of the Jacobian's columns, ``NO_PLAN`` for FK and frames. Returns 0.0, or NaN when a joint value is not
    finite (the caller raises; ``out`` then holds garbage).

    The one compiled kernel: every entry point (the Python ones below, the prange twin) calls
    it, so a first run compiles it once for all modes (each compiled caller would cost its own
    machine-code generation of it). The work arrays are allocated here, so their strides are
    constants. The column plan is made in Python (:func:`column_plan`, once per column set):
    compiled into this kernel it cost 0.6 s of every cold first run.
    """
    n = q.shape[1]
    S, C, Z, F, PE, G = _workspace(n, plan.shape[0])
    chk = 0.0
    for k0 in range(start, end, BLOCK):
        m = min(BLOCK, end - k0)
        chk += _frames_block(q, k0, m, P, S, C, Z, F)
        if mode == MODE_FRAMES:
            _copy_frames(k0, m, n, F, out)
        elif mode != MODE_FK:
            _jacobian_block(k0, m, n, P, plan, F, PE, G, out)
        if mode == MODE_FK or mode == MODE_JACOBIAN_POSE:  # one inlined copy for both
            _tool_block(k0, m, n, P, F[n], out if mode == MODE_FK else T)
    return chk


@_PARALLEL
def chain_kernel_parallel(q, P, plan, mode, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """:func:`chain_range` over every row of ``q`` on numba's threads, one task per CHUNK poses
    (compiled on first use, that is only with more than one thread)."""
    N = q.shape[0]
    n_chunks = (N + CHUNK - 1) // CHUNK
    chk = 0.0
    for t in numba.prange(n_chunks):
        chk += chain_range(q, P, plan, mode, out, out, t * CHUNK, min(N, (t + 1) * CHUNK))
    return chk


def _flat(out: np.ndarray) -> np.ndarray:
    """The flat view of a C-contiguous output (never a copy: the kernel writes through it)."""
    if not out.flags.c_contiguous:
        raise ValueError("out: expected a C-contiguous array")
    return out.reshape(-1)


def fk_kernel(q: np.ndarray, P: np.ndarray, out: np.ndarray) -> float:
    """End-effector transforms ``out[k] = Tb A_1 ... A_n Tt`` (N, 4, 4) for every row of ``q``.

    ``P`` is the robot's packed constants (layout above). Returns 0.0, or NaN when a joint
    value is not finite (the caller raises; ``out`` then holds garbage).
    """
    f = _flat(out)
    return float(chain_range(q, P, NO_PLAN, MODE_FK, f, f, 0, q.shape[0]))


def frames_kernel(q: np.ndarray, P: np.ndarray, out: np.ndarray) -> float:
    """Link frames ``out[k, i] = Tb A_1 ... A_i`` (N, n + 1, 4, 4), i = 0..n (frame 0 is the
    base transform). Returns 0.0, or NaN when a joint value is not finite."""
    f = _flat(out)
    return float(chain_range(q, P, NO_PLAN, MODE_FRAMES, f, f, 0, q.shape[0]))


def jacobian_kernel(q: np.ndarray, P: np.ndarray, plan: np.ndarray, out: np.ndarray) -> float:
    """Identification Jacobian (N, 6, len(plan)) of the tool pose w.r.t. the planned parameters.

    Rows are ``(dp, dphi)``: the change of the tool position and the spatial rotation vector
    of the tool orientation (both in the base frame) per unit change of each parameter.
    Exact for any ``beta`` (see ``docs/conventions.md``). ``plan`` is the :func:`column_plan`
    of the columns, indices into the full parameter vector (5 n link parameters, then base and
    tool). Returns 0.0, or NaN when a joint value is not finite.
    """
    f = _flat(out)
    return float(chain_range(q, P, plan, MODE_JACOBIAN, f, f, 0, q.shape[0]))


def fk_kernel_parallel(q: np.ndarray, P: np.ndarray, out: np.ndarray) -> float:
    """:func:`fk_kernel` on numba's threads."""
    return float(chain_kernel_parallel(q, P, NO_PLAN, MODE_FK, _flat(out)))


def jacobian_kernel_parallel(
    q: np.ndarray, P: np.ndarray, plan: np.ndarray, out: np.ndarray
) -> float:
    """:func:`jacobian_kernel` on numba's threads."""
    return float(chain_kernel_parallel(q, P, plan, MODE_JACOBIAN, _flat(out)))


def jacobian_pose_kernel(
    q: np.ndarray, P: np.ndarray, plan: np.ndarray, out: np.ndarray, T: np.ndarray
) -> float:
    """:func:`jacobian_kernel` that also writes the tool poses ``T`` (N, 4, 4) from the flange
    frames it has computed (the same poses as :func:`fk_kernel`, bit for bit), for the
    streamed identification, which needs both per chunk of poses."""
    n = q.shape[0]
    return float(chain_range(q, P, plan, MODE_JACOBIAN_POSE, _flat(out), _flat(T), 0, n))
