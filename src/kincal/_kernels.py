"""Compiled (numba) kernels of forward kinematics and the identification Jacobian.

Private: the public, validated entry points are in :mod:`kincal.kinematics` and
:mod:`kincal.jacobian`. Every kernel loops over the batch with scalar arithmetic, so one code
path serves one pose and a million. Link ``i`` is ``A_i = Rz(phi_i) K_i`` with
``phi_i = theta_i (+ q_i)`` and the constant ``K_i = Tz(d_i (+ q_i)) Tx(a_i) Rx(alpha_i) Ry(beta_i)``
(paper eq. 8). The caches live next to this file (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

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


@_JIT
def fk_kernel(q, theta, d, a, Kr, rev, Tb, Tt, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """End-effector transforms ``out[k] = Tb A_1 ... A_n Tt`` for every row of ``q``.

    The link product is written out in scalars here on purpose rather than shared with
    :func:`_pose_frames`: factoring the joint-angle step into an inlined helper measured 30 %
    slower (4.7 vs 6.8 M poses/s, ``benchmarks/bench_kinematics.py``).
    """
    N, n = q.shape
    for k in range(N):
        r00 = Tb[0, 0]
        r01 = Tb[0, 1]
        r02 = Tb[0, 2]
        r10 = Tb[1, 0]
        r11 = Tb[1, 1]
        r12 = Tb[1, 2]
        r20 = Tb[2, 0]
        r21 = Tb[2, 1]
        r22 = Tb[2, 2]
        px = Tb[0, 3]
        py = Tb[1, 3]
        pz = Tb[2, 3]
        for i in range(n):
            if rev[i]:
                phi = theta[i] + q[k, i]
                dz = d[i]
            else:
                phi = theta[i]
                dz = d[i] + q[k, i]
            s, c = sincos(phi)
            # rotation of A_i: rows (c K0 - s K1, s K0 + c K1, K2) with K = Rx(alpha) Ry(beta)
            a00 = c * Kr[i, 0, 0] - s * Kr[i, 1, 0]
            a01 = c * Kr[i, 0, 1] - s * Kr[i, 1, 1]
            a02 = c * Kr[i, 0, 2] - s * Kr[i, 1, 2]
            a10 = s * Kr[i, 0, 0] + c * Kr[i, 1, 0]
            a11 = s * Kr[i, 0, 1] + c * Kr[i, 1, 1]
            a12 = s * Kr[i, 0, 2] + c * Kr[i, 1, 2]
            a20 = Kr[i, 2, 0]
            a21 = Kr[i, 2, 1]
            a22 = Kr[i, 2, 2]
            tx = a[i] * c
            ty = a[i] * s
            tz = dz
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
        # tool
        tx = Tt[0, 3]
        ty = Tt[1, 3]
        tz = Tt[2, 3]
        out[k, 0, 3] = px + r00 * tx + r01 * ty + r02 * tz
        out[k, 1, 3] = py + r10 * tx + r11 * ty + r12 * tz
        out[k, 2, 3] = pz + r20 * tx + r21 * ty + r22 * tz
        for j in range(3):
            out[k, 0, j] = r00 * Tt[0, j] + r01 * Tt[1, j] + r02 * Tt[2, j]
            out[k, 1, j] = r10 * Tt[0, j] + r11 * Tt[1, j] + r12 * Tt[2, j]
            out[k, 2, j] = r20 * Tt[0, j] + r21 * Tt[1, j] + r22 * Tt[2, j]
        out[k, 3, 0] = 0.0
        out[k, 3, 1] = 0.0
        out[k, 3, 2] = 0.0
        out[k, 3, 3] = 1.0


@numba.njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def _pose_frames(q, k, theta, d, a, Kr, rev, Tb, F, A):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Link frames of pose ``k`` into ``F`` (n + 1, 4, 4); ``A`` is a (4, 4) work array."""
    n = q.shape[1]
    for r in range(4):
        for c_ in range(4):
            F[0, r, c_] = Tb[r, c_]
    for i in range(n):
        if rev[i]:
            phi = theta[i] + q[k, i]
            dz = d[i]
        else:
            phi = theta[i]
            dz = d[i] + q[k, i]
        s, c = sincos(phi)
        for j in range(3):
            A[0, j] = c * Kr[i, 0, j] - s * Kr[i, 1, j]
            A[1, j] = s * Kr[i, 0, j] + c * Kr[i, 1, j]
            A[2, j] = Kr[i, 2, j]
        A[0, 3] = a[i] * c
        A[1, 3] = a[i] * s
        A[2, 3] = dz
        for r in range(3):
            for c_ in range(4):
                F[i + 1, r, c_] = (
                    F[i, r, 0] * A[0, c_]
                    + F[i, r, 1] * A[1, c_]
                    + F[i, r, 2] * A[2, c_]
                    + F[i, r, 3] * A[3, c_]
                )
        F[i + 1, 3, 0] = 0.0
        F[i + 1, 3, 1] = 0.0
        F[i + 1, 3, 2] = 0.0
        F[i + 1, 3, 3] = 1.0


@_JIT
def frames_kernel(q, theta, d, a, Kr, rev, Tb, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Link frames ``out[k, i] = Tb A_1 ... A_i`` for i = 0..n (frame 0 is the base transform)."""
    A = np.zeros((4, 4))
    A[3, 3] = 1.0
    for k in range(q.shape[0]):
        _pose_frames(q, k, theta, d, a, Kr, rev, Tb, out[k], A)


@_JIT
def _cross_into(u0, u1, u2, v0, v1, v2, J, row, col):  # type: ignore[no-untyped-def]  # pragma: no cover
    J[row, col] = u1 * v2 - u2 * v1
    J[row + 1, col] = u2 * v0 - u0 * v2
    J[row + 2, col] = u0 * v1 - u1 * v0


@_JIT
def jacobian_kernel(q, theta, d, a, beta, Kr, rev, Tb, Tt, base_rpy, tool_rpy, cols, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Identification Jacobian (N, 6, len(cols)) of the tool pose w.r.t. the named parameters.

    Rows are ``(dp, dphi)``: the change of the tool position and the spatial rotation vector
    of the tool orientation (both in the base frame) per unit change of each parameter.
    Exact for any ``beta`` (see ``docs/conventions.md``).
    """
    N, n = q.shape
    P = 5 * n + 12
    F = np.zeros((n + 1, 4, 4))
    Jbuf = np.zeros((6, P))
    A = np.zeros((4, 4))
    A[3, 3] = 1.0
    cbz = math.cos(base_rpy[2])
    sbz = math.sin(base_rpy[2])
    cby = math.cos(base_rpy[1])
    sby = math.sin(base_rpy[1])
    # base rotation axes: rz -> e_z, ry -> Rz e_y, rx -> Rz Ry e_x
    wbz0, wbz1, wbz2 = 0.0, 0.0, 1.0
    wby0, wby1, wby2 = -sbz, cbz, 0.0
    wbx0, wbx1, wbx2 = cbz * cby, sbz * cby, -sby
    ctz = math.cos(tool_rpy[2])
    stz = math.sin(tool_rpy[2])
    cty = math.cos(tool_rpy[1])
    sty = math.sin(tool_rpy[1])
    # tool rotation axes in the flange frame
    lty0, lty1, lty2 = -stz, ctz, 0.0
    ltx0, ltx1, ltx2 = ctz * cty, stz * cty, -sty
    # all columns in vector order: write each pose's Jacobian in place, no gather
    identity = cols.shape[0] == P
    for j in range(cols.shape[0]):
        if cols[j] != j:
            identity = False
    for k in range(N):
        Jf = out[k] if identity else Jbuf
        _pose_frames(q, k, theta, d, a, Kr, rev, Tb, F, A)
        # tool point
        Fn = F[n]
        pe0 = Fn[0, 3] + Fn[0, 0] * Tt[0, 3] + Fn[0, 1] * Tt[1, 3] + Fn[0, 2] * Tt[2, 3]
        pe1 = Fn[1, 3] + Fn[1, 0] * Tt[0, 3] + Fn[1, 1] * Tt[1, 3] + Fn[1, 2] * Tt[2, 3]
        pe2 = Fn[2, 3] + Fn[2, 0] * Tt[0, 3] + Fn[2, 1] * Tt[1, 3] + Fn[2, 2] * Tt[2, 3]
        for i in range(n):
            Fp = F[i]
            Fi = F[i + 1]
            col = 5 * i
            # theta_i: rotation about z_{i-1} through o_{i-1}
            z0 = Fp[0, 2]
            z1 = Fp[1, 2]
            z2 = Fp[2, 2]
            _cross_into(z0, z1, z2, pe0 - Fp[0, 3], pe1 - Fp[1, 3], pe2 - Fp[2, 3], Jf, 0, col)
            Jf[3, col] = z0
            Jf[4, col] = z1
            Jf[5, col] = z2
            # d_i: translation along z_{i-1}
            Jf[0, col + 1] = z0
            Jf[1, col + 1] = z1
            Jf[2, col + 1] = z2
            Jf[3, col + 1] = 0.0
            Jf[4, col + 1] = 0.0
            Jf[5, col + 1] = 0.0
            # a_i: translation along x'_i = cos(beta) x_i + sin(beta) z_i (x before Ry(beta))
            cb = math.cos(beta[i])
            sb = math.sin(beta[i])
            x0 = cb * Fi[0, 0] + sb * Fi[0, 2]
            x1 = cb * Fi[1, 0] + sb * Fi[1, 2]
            x2 = cb * Fi[2, 0] + sb * Fi[2, 2]
            Jf[0, col + 2] = x0
            Jf[1, col + 2] = x1
            Jf[2, col + 2] = x2
            Jf[3, col + 2] = 0.0
            Jf[4, col + 2] = 0.0
            Jf[5, col + 2] = 0.0
            # alpha_i: rotation about x'_i through o_i
            r0 = pe0 - Fi[0, 3]
            r1 = pe1 - Fi[1, 3]
            r2 = pe2 - Fi[2, 3]
            _cross_into(x0, x1, x2, r0, r1, r2, Jf, 0, col + 3)
            Jf[3, col + 3] = x0
            Jf[4, col + 3] = x1
            Jf[5, col + 3] = x2
            # beta_i: rotation about y_i through o_i
            y0 = Fi[0, 1]
            y1 = Fi[1, 1]
            y2 = Fi[2, 1]
            _cross_into(y0, y1, y2, r0, r1, r2, Jf, 0, col + 4)
            Jf[3, col + 4] = y0
            Jf[4, col + 4] = y1
            Jf[5, col + 4] = y2
        # base: translations along the base-frame axes, rotations about the rpy axes through b
        cb_ = 5 * n
        for j in range(3):
            for r in range(6):
                Jf[r, cb_ + j] = 0.0
            Jf[j, cb_ + j] = 1.0
        rb0 = pe0 - Tb[0, 3]
        rb1 = pe1 - Tb[1, 3]
        rb2 = pe2 - Tb[2, 3]
        _cross_into(wbx0, wbx1, wbx2, rb0, rb1, rb2, Jf, 0, cb_ + 3)
        Jf[3, cb_ + 3] = wbx0
        Jf[4, cb_ + 3] = wbx1
        Jf[5, cb_ + 3] = wbx2
        _cross_into(wby0, wby1, wby2, rb0, rb1, rb2, Jf, 0, cb_ + 4)
        Jf[3, cb_ + 4] = wby0
        Jf[4, cb_ + 4] = wby1
        Jf[5, cb_ + 4] = wby2
        _cross_into(wbz0, wbz1, wbz2, rb0, rb1, rb2, Jf, 0, cb_ + 5)
        Jf[3, cb_ + 5] = wbz0
        Jf[4, cb_ + 5] = wbz1
        Jf[5, cb_ + 5] = wbz2
        # tool: translations along the flange axes, rotations about axes through the tool point
        ct_ = 5 * n + 6
        for j in range(3):
            for r in range(3):
                Jf[r, ct_ + j] = Fn[r, j]
                Jf[r + 3, ct_ + j] = 0.0
        for r in range(3):
            Jf[r, ct_ + 3] = 0.0
            Jf[r, ct_ + 4] = 0.0
            Jf[r, ct_ + 5] = 0.0
            Jf[r + 3, ct_ + 3] = Fn[r, 0] * ltx0 + Fn[r, 1] * ltx1 + Fn[r, 2] * ltx2
            Jf[r + 3, ct_ + 4] = Fn[r, 0] * lty0 + Fn[r, 1] * lty1 + Fn[r, 2] * lty2
            Jf[r + 3, ct_ + 5] = Fn[r, 2]
        if not identity:
            for j in range(cols.shape[0]):
                cj = cols[j]
                for r in range(6):
                    out[k, r, j] = Jf[r, cj]
