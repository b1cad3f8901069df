"""Compiled (numba) kernels of the streamed identification: pose errors and weighted rows.

Private: :mod:`kincal.identification` calls them on chunks of poses, after the public
:func:`kincal.kinematics.forward_kinematics` and :func:`kincal.jacobian.identification_jacobian`
of the same chunk, to build the weighted residual rows and residual-Jacobian rows of the chunk
(paper eq. 15-16, 19) without materialising the ``6 m x P`` matrix of all poses.

The pose error is ``(p_meas - p_model, log(R_meas R_model^T))`` (:func:`kincal.spatial.
pose_error`); the log map goes through the unit quaternion by Shepperd's method, as
``scipy.spatial.transform.Rotation`` does, and equals it to rounding (tests: 1e-13). The
residual Jacobian of the rotation rows is ``-Jr^-1(dphi) J_rot`` (the inverse right Jacobian
of SO(3), :func:`kincal.spatial.right_jacobian_inv_so3`). Caches next to this file
(``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["deleted_residuals", "pose_errors", "weighted_rows"]

_JIT = numba.njit(cache=True, nogil=True)


@numba.njit(cache=True, nogil=True, inline="always")
def _log_so3(R):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Rotation vector of one 3 x 3 rotation (Shepperd quaternion, then as_rotvec)."""
    r00, r11, r22 = R[0, 0], R[1, 1], R[2, 2]
    tr = r00 + r11 + r22
    qx = R[2, 1] - R[1, 2]
    qy = R[0, 2] - R[2, 0]
    qz = R[1, 0] - R[0, 1]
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
        qy = R[1, 0] + R[0, 1]
        qz = R[2, 0] + R[0, 2]
        qw = R[2, 1] - R[1, 2]
    elif which == 1:
        qy = 1.0 - tr + 2.0 * r11
        qz = R[2, 1] + R[1, 2]
        qx = R[0, 1] + R[1, 0]
        qw = R[0, 2] - R[2, 0]
    elif which == 2:
        qz = 1.0 - tr + 2.0 * r22
        qx = R[0, 2] + R[2, 0]
        qy = R[1, 2] + R[2, 1]
        qw = R[1, 0] - R[0, 1]
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if qw < 0.0:
        n = -n
    qx /= n
    qy /= n
    qz /= n
    qw /= n
    angle = 2.0 * math.atan2(math.sqrt(qx * qx + qy * qy + qz * qz), qw)
    if angle <= 1e-3:
        a2 = angle * angle
        f = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    else:
        f = angle / math.sin(0.5 * angle)
    return f * qx, f * qy, f * qz


@numba.njit(cache=True, nogil=True, inline="always")
def _error(Tm, Tk, e, R):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``e[:] = (p_meas - p_model, log(R_meas R_model^T))`` of one pose (``R``: 3 x 3 work)."""
    for i in range(3):
        for j in range(3):
            R[i, j] = Tm[i, 0] * Tk[j, 0] + Tm[i, 1] * Tk[j, 1] + Tm[i, 2] * Tk[j, 2]
        e[i] = Tm[i, 3] - Tk[i, 3]
    e[3], e[4], e[5] = _log_so3(R)


@_JIT
def pose_errors(T_meas, T_model, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[k] = (p_meas - p_model, log(R_meas R_model^T))`` for every pose ``k`` (N, 6)."""
    R = np.empty((3, 3))
    for k in range(T_meas.shape[0]):
        _error(T_meas[k], T_model[k], out[k], R)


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
    Jinv = np.empty((3, 3))
    R = np.empty((3, 3))
    for k in range(T_meas.shape[0]):
        ek = e[k]
        _error(T_meas[k], T_model[k], ek, R)
        base = offset + rows * k
        s = sw[k]
        for i in range(3):
            wi = w[i] * s
            A[base + i, P] = ek[i] * wi
            for j in range(P):
                A[base + i, j] = -J[k, i, j] * wi
        if rows == 6:
            # Jr^-1(phi) = I + S/2 + c S^2 (kincal.spatial.right_jacobian_inv_so3)
            px, py, pz = ek[3], ek[4], ek[5]
            th2 = px * px + py * py + pz * pz
            th = math.sqrt(th2)
            if th < 1e-6:
                c = 1.0 / 12.0 + th2 / 720.0
            else:
                c = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
            # S^2 = p p^T - th2 I
            Jinv[0, 0] = 1.0 + c * (px * px - th2)
            Jinv[1, 1] = 1.0 + c * (py * py - th2)
            Jinv[2, 2] = 1.0 + c * (pz * pz - th2)
            Jinv[0, 1] = -0.5 * pz + c * px * py
            Jinv[1, 0] = 0.5 * pz + c * px * py
            Jinv[0, 2] = 0.5 * py + c * px * pz
            Jinv[2, 0] = -0.5 * py + c * px * pz
            Jinv[1, 2] = -0.5 * px + c * py * pz
            Jinv[2, 1] = 0.5 * px + c * py * pz
            for i in range(3):
                wi = w[3 + i] * s
                A[base + 3 + i, P] = ek[3 + i] * wi
                for j in range(P):
                    A[base + 3 + i, j] = (
                        -(
                            Jinv[i, 0] * J[k, 3, j]
                            + Jinv[i, 1] * J[k, 4, j]
                            + Jinv[i, 2] * J[k, 5, j]
                        )
                        * wi
                    )


@_JIT
def deleted_residuals(r, U, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``out[k] = r_k^T (I - U_k U_k^T)^-1 r_k`` for residual blocks ``r`` (n, k) and the rows
    ``U`` (n, k, rank) of the left singular vectors (the diagonal blocks of the hat matrix).

    By Cholesky factorisation of ``I - U_k U_k^T``; returns False, with ``out`` incomplete, when
    one is not positive definite (a pose of leverage 1), for the caller's pseudo-inverse.
    """
    n, k, rank = U.shape
    M = np.empty((k, k))
    y = np.empty(k)
    for p in range(n):
        for i in range(k):
            for j in range(i + 1):
                s = 0.0
                for m in range(rank):
                    s += U[p, i, m] * U[p, j, m]
                M[i, j] = (1.0 if i == j else 0.0) - s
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
