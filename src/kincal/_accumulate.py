"""Compiled (numba) kernels of the streamed identification: pose errors and weighted rows.

Private: :mod:`kincal.identification` calls them on chunks of poses, after the tool poses and
the identification Jacobian of the same chunk (``kincal._kernels.jacobian_pose_kernel``, or the
public functions for a robot with masses), to build the weighted residual rows and
residual-Jacobian rows of the chunk (paper eq. 15-16, 19) without materialising the ``6 m x P``
matrix of all poses.

:func:`split_weighted_rows` writes the same rows as two blocks, the position rows and the
rotation rows of only the columns where the rotation rows can be non-zero (a length parameter
translates the chain after it, so its rotation rows are exact zeros): the normal equations of
the two blocks sum to those of all the rows with a third fewer products (paper's ARIA: 11 of
24 columns are lengths).

The pose error is ``(p_meas - p_model, log(R_meas R_model^T))`` (:func:`kincal.spatial.
pose_error`); the log map goes through the unit quaternion by Shepperd's method, as
``scipy.spatial.transform.Rotation`` does, and equals it to rounding (tests: 1e-13); up to
0.1 rad (calibration residuals) its angle factor comes from a series, as does the coefficient
of ``Jr^-1`` below 0.01 rad, so the common path has no trigonometric call. The residual
Jacobian of the rotation rows is ``-Jr^-1(dphi) J_rot`` (the inverse right Jacobian of SO(3),
:func:`kincal.spatial.right_jacobian_inv_so3`). Every pose is read by scalar indexing (an
array view per pose costs a reference count). Caches next to this file (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "deleted_residuals",
    "pose_errors",
    "split_weighted_rows",
    "weighted_rows",
]

_JIT = numba.njit(cache=True, nogil=True, fastmath={"contract"})
_INLINE = numba.njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")


#: a unit quaternion ``(v, w)``, ``w >= 0``, with ``|v| = sin(angle / 2)`` at most this (angles up
#: to 0.1 rad) gets its rotation vector from the series of ``asin`` (no trigonometry)
ASIN_SERIES_BELOW = 0.05
#: below this rotation angle [rad] the coefficient of ``Jr^-1`` comes from its series (no
#: trigonometry, no cancellation): terms to ``theta^6``, truncation below 3e-23 relative
JR_SERIES_BELOW = 1e-2


@_INLINE
def _log_so3(r00, r01, r02, r10, r11, r12, r20, r21, r22):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Rotation vector of one 3 x 3 rotation (Shepperd quaternion, then as_rotvec).

    ``f v`` with ``f = angle / sin(angle / 2)``, ``angle = 2 atan2(|v|, w)``; up to 0.1 rad (the
    calibration residuals) ``f = 2 asin(s) / s`` by its series in ``s = |v|``, which equals
    scipy's ``atan2`` form and its own series below 1e-3 rad to rounding.
    """
    tr = r00 + r11 + r22
    qx = r21 - r12
    qy = r02 - r20
    qz = r10 - r01
    qw = 1.0 + tr
    # the largest of (r00, r11, r22, tr), first one on ties (numpy.argmax)
    big = tr
    which = 3
    if r22 >= big:
        big, which = r22, 2
    if r11 >= big:
        big, which = r11, 1
    if r00 >= big:
        which = 0
    if which == 0:
        qx = 1.0 - tr + 2.0 * r00
        qy = r10 + r01
        qz = r20 + r02
        qw = r21 - r12
    elif which == 1:
        qy = 1.0 - tr + 2.0 * r11
        qz = r21 + r12
        qx = r01 + r10
        qw = r02 - r20
    elif which == 2:
        qz = 1.0 - tr + 2.0 * r22
        qx = r02 + r20
        qy = r12 + r21
        qw = r10 - r01
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if qw < 0.0:
        n = -n
    inv = 1.0 / n
    qx *= inv
    qy *= inv
    qz *= inv
    qw *= inv
    s2 = qx * qx + qy * qy + qz * qz
    if s2 <= ASIN_SERIES_BELOW * ASIN_SERIES_BELOW:
        # angle / sin(angle / 2) = 2 asin(s) / s, s = |v|: terms to s^10 (truncation 5e-18)
        f = 2.0 + s2 * (1.0 / 3.0 + s2 * (3.0 / 20.0 + s2 * (5.0 / 56.0 + s2 * (
            35.0 / 576.0 + s2 * (63.0 / 1408.0)))))  # fmt: skip
    else:
        angle = 2.0 * math.atan2(math.sqrt(s2), qw)
        f = angle / math.sin(0.5 * angle)
    return f * qx, f * qy, f * qz


@_INLINE
def _jr_inv_coefficient(px, py, pz):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``(theta^2, c)`` of ``Jr^-1(phi) = I + S/2 + c S^2``, ``c = 1/theta^2 - (1 + cos theta) /
    (2 theta sin theta)`` (:func:`kincal.spatial.right_jacobian_inv_so3`); below
    :data:`JR_SERIES_BELOW` its series ``1/12 + theta^2/720 + theta^4/30240 + theta^6/1209600``,
    where the closed form cancels (its two terms are ``1/theta^2`` each)."""
    th2 = px * px + py * py + pz * pz
    if th2 < JR_SERIES_BELOW * JR_SERIES_BELOW:
        c = 1.0 / 12.0 + th2 * (1.0 / 720.0 + th2 * (1.0 / 30240.0 + th2 * (1.0 / 1209600.0)))
    else:
        th = math.sqrt(th2)
        c = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    return th2, c


@_INLINE
def _weighted_jr_inv(px, py, pz, w3, w4, w5):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The rows of ``Jr^-1(p)`` scaled by ``w3, w4, w5``, row-major:
    ``Jr^-1 = I + S/2 + c S^2`` with ``S^2 = p p^T - theta^2 I`` (:func:`_jr_inv_coefficient`)."""
    th2, c = _jr_inv_coefficient(px, py, pz)
    return (
        (1.0 + c * (px * px - th2)) * w3,
        (-0.5 * pz + c * px * py) * w3,
        (0.5 * py + c * px * pz) * w3,
        (0.5 * pz + c * px * py) * w4,
        (1.0 + c * (py * py - th2)) * w4,
        (-0.5 * px + c * py * pz) * w4,
        (-0.5 * py + c * px * pz) * w5,
        (0.5 * px + c * py * pz) * w5,
        (1.0 + c * (pz * pz - th2)) * w5,
    )


@_INLINE
def _error(Tm, Tk, k):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``(p_meas - p_model, log(R_meas R_model^T))`` of pose ``k`` as six scalars (scalar
    indexing throughout: an array view per pose costs a reference count)."""
    m00, m01, m02 = Tm[k, 0, 0], Tm[k, 0, 1], Tm[k, 0, 2]
    m10, m11, m12 = Tm[k, 1, 0], Tm[k, 1, 1], Tm[k, 1, 2]
    m20, m21, m22 = Tm[k, 2, 0], Tm[k, 2, 1], Tm[k, 2, 2]
    c00, c01, c02 = Tk[k, 0, 0], Tk[k, 0, 1], Tk[k, 0, 2]
    c10, c11, c12 = Tk[k, 1, 0], Tk[k, 1, 1], Tk[k, 1, 2]
    c20, c21, c22 = Tk[k, 2, 0], Tk[k, 2, 1], Tk[k, 2, 2]
    px, py, pz = _log_so3(
        m00 * c00 + m01 * c01 + m02 * c02,
        m00 * c10 + m01 * c11 + m02 * c12,
        m00 * c20 + m01 * c21 + m02 * c22,
        m10 * c00 + m11 * c01 + m12 * c02,
        m10 * c10 + m11 * c11 + m12 * c12,
        m10 * c20 + m11 * c21 + m12 * c22,
        m20 * c00 + m21 * c01 + m22 * c02,
        m20 * c10 + m21 * c11 + m22 * c12,
        m20 * c20 + m21 * c21 + m22 * c22,
    )
    return (
        Tm[k, 0, 3] - Tk[k, 0, 3],
        Tm[k, 1, 3] - Tk[k, 1, 3],
        Tm[k, 2, 3] - Tk[k, 2, 3],
        px,
        py,
        pz,
    )


@_JIT
def pose_errors(T_meas, T_model, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[k] = (p_meas - p_model, log(R_meas R_model^T))`` for every pose ``k`` (N, 6)."""
    for k in range(T_meas.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4], out[k, 5] = _error(
            T_meas, T_model, k
        )


@_JIT
def weighted_rows(T_meas, T_model, J, w, sw, rows, A, offset, e):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Weighted residuals and residual-Jacobian rows of a chunk of poses.

    For pose ``k`` and row ``i < rows`` (``rows`` = 6, or 3 for position-only data) with the
    pose error ``e_k`` and the identification Jacobian ``J_k`` (6 x P):
    ``A[offset + rows k + i, :P] = -w_i sw_k (M_k J_k)[i]`` and
    ``A[offset + rows k + i, P] = w_i sw_k e_k[i]``, where ``M_k = diag(I, Jr^-1(dphi_k))``;
    ``A`` is ``(M, P + 1)``, C-ordered (each row written contiguously). ``e`` receives the
    unweighted errors (chunk, 6).
    """
    P = J.shape[2]
    for k in range(T_meas.shape[0]):
        ex, ey, ez, px, py, pz = _error(T_meas, T_model, k)
        e[k, 0], e[k, 1], e[k, 2], e[k, 3], e[k, 4], e[k, 5] = ex, ey, ez, px, py, pz
        b = offset + rows * k
        s = sw[k]
        w0, w1, w2 = w[0] * s, w[1] * s, w[2] * s
        for j in range(P):
            A[b, j] = -J[k, 0, j] * w0
            A[b + 1, j] = -J[k, 1, j] * w1
            A[b + 2, j] = -J[k, 2, j] * w2
        A[b, P] = ex * w0
        A[b + 1, P] = ey * w1
        A[b + 2, P] = ez * w2
        if rows == 6:
            # Jr^-1 = I + S/2 + c S^2, S^2 = p p^T - th2 I; row i scaled by -w_i sw_k
            w3, w4, w5 = -w[3] * s, -w[4] * s, -w[5] * s
            m00, m01, m02, m10, m11, m12, m20, m21, m22 = _weighted_jr_inv(px, py, pz, w3, w4, w5)
            for j in range(P):
                u, v, t = J[k, 3, j], J[k, 4, j], J[k, 5, j]
                A[b + 3, j] = m00 * u + m01 * v + m02 * t
                A[b + 4, j] = m10 * u + m11 * v + m12 * t
                A[b + 5, j] = m20 * u + m21 * v + m22 * t
            A[b + 3, P] = -px * w3
            A[b + 4, P] = -py * w4
            A[b + 5, P] = -pz * w5


@_JIT
def split_weighted_rows(T_meas, T_model, J, w, sw, rot_cols, Ap, Ar, e):  # type: ignore[no-untyped-def]  # pragma: no cover
    """:func:`weighted_rows` of a chunk of poses with six rows each, as two blocks.

    ``Ap`` (3 n, P + 1) receives the position rows ``3 k + i`` and their residuals (last
    column), as ``A[6 k + i]`` of :func:`weighted_rows`; ``Ar`` (3 n, len(rot_cols) + 1) the
    rotation rows ``A[6 k + 3 + i]`` in the columns ``rot_cols`` only, then the residual. The
    caller vouches that the other columns of the rotation rows are zero (length parameters).
    """
    P = J.shape[2]
    Pr = rot_cols.size
    for k in range(T_meas.shape[0]):
        ex, ey, ez, px, py, pz = _error(T_meas, T_model, k)
        e[k, 0], e[k, 1], e[k, 2], e[k, 3], e[k, 4], e[k, 5] = ex, ey, ez, px, py, pz
        b = 3 * k
        s = sw[k]
        w0, w1, w2 = w[0] * s, w[1] * s, w[2] * s
        for j in range(P):
            Ap[b, j] = -J[k, 0, j] * w0
            Ap[b + 1, j] = -J[k, 1, j] * w1
            Ap[b + 2, j] = -J[k, 2, j] * w2
        Ap[b, P] = ex * w0
        Ap[b + 1, P] = ey * w1
        Ap[b + 2, P] = ez * w2
        # the rotation rows of weighted_rows, term for term (the same rounding)
        w3, w4, w5 = -w[3] * s, -w[4] * s, -w[5] * s
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = _weighted_jr_inv(px, py, pz, w3, w4, w5)
        for i in range(Pr):
            j = rot_cols[i]
            u, v, t = J[k, 3, j], J[k, 4, j], J[k, 5, j]
            Ar[b, i] = m00 * u + m01 * v + m02 * t
            Ar[b + 1, i] = m10 * u + m11 * v + m12 * t
            Ar[b + 2, i] = m20 * u + m21 * v + m22 * t
        Ar[b, Pr] = -px * w3
        Ar[b + 1, Pr] = -py * w4
        Ar[b + 2, Pr] = -pz * w5


@_INLINE
def _gram6(U, V, o, p, rank, M):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Lower triangle of ``M = I - U_p U_p^T`` for six rows, the first three ``U[p, 0:3]``,
    the others ``V[p, o:o + 3]``: the 21 sums in registers, side by side (one long chain of
    dependent additions each would wait on the adder's latency)."""
    s00 = s10 = s11 = s20 = s21 = s22 = 0.0
    s30 = s31 = s32 = s33 = s40 = s41 = s42 = s43 = s44 = 0.0
    s50 = s51 = s52 = s53 = s54 = s55 = 0.0
    for m in range(rank):
        u0, u1, u2 = U[p, 0, m], U[p, 1, m], U[p, 2, m]
        u3, u4, u5 = V[p, o, m], V[p, o + 1, m], V[p, o + 2, m]
        s00 += u0 * u0
        s10 += u1 * u0
        s11 += u1 * u1
        s20 += u2 * u0
        s21 += u2 * u1
        s22 += u2 * u2
        s30 += u3 * u0
        s31 += u3 * u1
        s32 += u3 * u2
        s33 += u3 * u3
        s40 += u4 * u0
        s41 += u4 * u1
        s42 += u4 * u2
        s43 += u4 * u3
        s44 += u4 * u4
        s50 += u5 * u0
        s51 += u5 * u1
        s52 += u5 * u2
        s53 += u5 * u3
        s54 += u5 * u4
        s55 += u5 * u5
    M[0, 0] = 1.0 - s00
    M[1, 0], M[1, 1] = -s10, 1.0 - s11
    M[2, 0], M[2, 1], M[2, 2] = -s20, -s21, 1.0 - s22
    M[3, 0], M[3, 1], M[3, 2], M[3, 3] = -s30, -s31, -s32, 1.0 - s33
    M[4, 0], M[4, 1], M[4, 2], M[4, 3], M[4, 4] = -s40, -s41, -s42, -s43, 1.0 - s44
    M[5, 0], M[5, 1], M[5, 2], M[5, 3], M[5, 4], M[5, 5] = -s50, -s51, -s52, -s53, -s54, 1.0 - s55


@_JIT
def deleted_residuals(r, U, V, o, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[k] = r_k^T (I - U_k U_k^T)^-1 r_k`` for residual blocks ``r`` (n, k) and the rows
    ``U_k`` (k, rank) of the left singular vectors (the diagonal blocks of the hat matrix).

    Six rows per pose (``k == 6``) come as two blocks: the first three rows of pose ``p`` are
    ``U[p, 0:3]``, the others ``V[p, o:o + 3]``. One block ``U`` (n, 6, rank): pass it twice
    with ``o = 3``; the position and rotation blocks of :func:`split_weighted_rows`' products
    ``Up``, ``Ur`` (n, 3, rank): ``(Up, Ur, 0)``. Other ``k`` read ``U`` only. One compiled
    kernel for both layouts (a cold compile costs 0.7 s CPU per kernel).

    By Cholesky factorisation of ``I - U_k U_k^T``; returns False, with ``out`` incomplete, when
    one is not positive definite (a pose of leverage 1), for the caller's pseudo-inverse.
    """
    n, k, rank = r.shape[0], r.shape[1], U.shape[2]
    M = np.empty((k, k))
    y = np.empty(k)
    for p in range(n):
        if k == 6:
            _gram6(U, V, o, p, rank, M)
        else:
            for i in range(k):
                for j in range(i + 1):
                    t = 1.0 if i == j else 0.0
                    for m in range(rank):
                        t -= U[p, i, m] * U[p, j, m]
                    M[i, j] = t
        # M = L L^T in place (lower triangle)
        for j in range(k):
            s = M[j, j]
            for m in range(j):
                s -= M[j, m] * M[j, m]
            if not s > 0.0:
                return False
            M[j, j] = math.sqrt(s)
            for i in range(j + 1, k):
                t = M[i, j]
                for m in range(j):
                    t -= M[i, m] * M[j, m]
                M[i, j] = t / M[j, j]
        # r^T M^-1 r = |L^-1 r|^2
        acc = 0.0
        for i in range(k):
            t = r[p, i]
            for m in range(i):
                t -= M[i, m] * y[m]
            y[i] = t / M[i, i]
            acc += y[i] * y[i]
        out[p] = acc
    return True
