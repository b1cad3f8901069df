"""Rotations and rigid transforms, batch-first.

Conventions (see ``docs/conventions.md``):

* ``rpy_zyx = (roll, pitch, yaw)`` means ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, the paper's
  RPY/zyx (Table 2).
* quaternions are scalar-first, ``quat_wxyz``.
* the pose error of paper eq. 15-16 is ``(p_meas - p_model, log(R_meas @ R_model.T))``, a spatial
  (base-frame) rotation vector; the paper's first-order skew form is ``method="skew"``.

All functions take arrays with any leading batch shape and return float64 arrays.

scipy's ``Rotation`` is imported by the three functions that use it (``exp_so3`` and the
quaternion conversions), not with the module: ``scipy.spatial`` brings ``scipy.linalg``,
``sparse`` and ``special``, 0.15-0.3 s, and would be most of ``import kincal.kinematics``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "exp_so3",
    "invert_transform",
    "log_so3",
    "matrix_from_quat_wxyz",
    "matrix_from_rpy_zyx",
    "matrix_z_to_vector",
    "pose_error",
    "quat_wxyz_from_matrix",
    "right_jacobian_inv_so3",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_angle",
    "rpy_zyx_from_matrix",
    "skew",
    "transform_from_rotation_translation",
    "transform_from_xyz_rpy",
    "vee",
    "xyz_rpy_from_transform",
]

Array = NDArray[np.float64]


def _as_vectors(x: ArrayLike, name: str, size: int = 3) -> Array:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {arr.shape}")
    return arr


def _as_matrices(x: ArrayLike, name: str, size: int) -> Array:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (size, size):
        raise ValueError(f"{name}: expected shape (..., {size}, {size}), got {arr.shape}")
    return arr


def skew(v: ArrayLike) -> Array:
    """Skew-symmetric matrices ``S(v)`` with ``S(v) @ w == cross(v, w)``; shape (..., 3, 3)."""
    v = _as_vectors(v, "v")
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def vee(S: ArrayLike) -> Array:
    """Vector of the skew-symmetric part of ``S``: ``vee(skew(v)) == v``; shape (..., 3)."""
    S = _as_matrices(S, "S", 3)
    return 0.5 * np.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def _elementary(angle: ArrayLike, axis: int) -> Array:
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle: ArrayLike) -> Array:
    """Rotation matrices about x by ``angle`` [rad]; shape (..., 3, 3)."""
    return _elementary(angle, 0)


def rot_y(angle: ArrayLike) -> Array:
    """Rotation matrices about y by ``angle`` [rad]; shape (..., 3, 3)."""
    return _elementary(angle, 1)


def rot_z(angle: ArrayLike) -> Array:
    """Rotation matrices about z by ``angle`` [rad]; shape (..., 3, 3)."""
    return _elementary(angle, 2)


def exp_so3(phi: ArrayLike) -> Array:
    """Rotation matrices ``exp(S(phi))`` of rotation vectors ``phi`` [rad]; shape (..., 3, 3)."""
    from scipy.spatial.transform import Rotation  # where used: see the module docstring

    phi = _as_vectors(phi, "phi")
    flat = phi.reshape(-1, 3)
    out: Array = Rotation.from_rotvec(flat).as_matrix().reshape(*phi.shape[:-1], 3, 3)
    return out


def log_so3(R: ArrayLike) -> Array:
    """Rotation vectors [rad] of rotation matrices, exact for angles up to pi; shape (..., 3).

    Vectorised numpy (no per-call ``scipy.spatial.transform.Rotation``, the hot path of
    :func:`pose_error`): the unit quaternion by Shepperd's method (the largest of ``w, x, y, z``
    solved first, as scipy's ``Rotation.from_matrix``), then ``2 atan2(|v|, w) v / |v|`` with
    ``w >= 0`` and a series below 1e-3 rad, as ``Rotation.as_rotvec``; equal to scipy's to
    rounding (tests: 1e-13).
    """
    R = _as_matrices(R, "R", 3)
    flat = R.reshape(-1, 3, 3)
    r00, r11, r22 = flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]
    tr = r00 + r11 + r22
    which = np.argmax(np.stack([r00, r11, r22, tr], axis=1), axis=1)
    # quaternion (x, y, z, w) unnormalised; the case w largest first (small rotations)
    q = np.empty((flat.shape[0], 4))
    q[:, 0] = flat[:, 2, 1] - flat[:, 1, 2]
    q[:, 1] = flat[:, 0, 2] - flat[:, 2, 0]
    q[:, 2] = flat[:, 1, 0] - flat[:, 0, 1]
    q[:, 3] = 1.0 + tr
    for i in range(3):
        sel = np.flatnonzero(which == i)
        if sel.size:
            j, k = (i + 1) % 3, (i + 2) % 3
            Rs = flat[sel]
            q[sel, i] = 1.0 - tr[sel] + 2.0 * Rs[:, i, i]
            q[sel, j] = Rs[:, j, i] + Rs[:, i, j]
            q[sel, k] = Rs[:, k, i] + Rs[:, i, k]
            q[sel, 3] = Rs[:, k, j] - Rs[:, j, k]
    q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    q *= np.where(q[:, 3:] < 0.0, -1.0, 1.0)
    v = q[:, :3]
    angle = 2.0 * np.arctan2(np.sqrt(np.einsum("ij,ij->i", v, v)), q[:, 3])
    small = angle <= 1e-3
    a2 = angle * angle
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(small, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.sin(0.5 * angle))
    out: Array = (f[:, None] * v).reshape(*R.shape[:-2], 3)
    return out


def right_jacobian_inv_so3(phi: ArrayLike) -> Array:
    """Inverse of the right Jacobian of SO(3) at ``phi``; shape (..., 3, 3).

    ``log(exp(phi) @ exp(d)) = phi + Jr^-1(phi) @ d`` to first order in ``d``.
    """
    phi = _as_vectors(phi, "phi")
    theta = np.linalg.norm(phi, axis=-1)
    S = skew(phi)
    small = theta < 1e-6
    th = np.where(small, 1.0, theta)
    coef = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        (1.0 / th**2) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(np.where(small, 1.0, th))),
    )
    eye = np.broadcast_to(np.eye(3), S.shape)
    out: Array = eye + 0.5 * S + coef[..., None, None] * (S @ S)
    return out


def matrix_from_rpy_zyx(rpy: ArrayLike) -> Array:
    """Rotation matrices ``Rz(yaw) Ry(pitch) Rx(roll)`` from ``(roll, pitch, yaw)`` [rad]."""
    rpy = _as_vectors(rpy, "rpy")
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def rpy_zyx_from_matrix(R: ArrayLike) -> Array:
    """``(roll, pitch, yaw)`` [rad] with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, pitch in [-pi/2, pi/2].

    Accurate to rounding everywhere, also next to gimbal lock: yaw is taken first, then pitch
    and roll are read off ``Rz(-yaw) R`` with ``atan2``, so the three angles always reproduce
    ``R`` (an ``arcsin`` of ``R[2, 0]`` loses half the digits of pitch near +-pi/2). At
    pitch = +-pi/2 exactly, roll and yaw are not separable and yaw carries the rotation.
    """
    R = _as_matrices(R, "R", 3)
    cp = np.hypot(R[..., 0, 0], R[..., 1, 0])
    locked = cp < 1e-15
    yaw = np.where(
        locked, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0])
    )
    cy, sy = np.cos(yaw), np.sin(yaw)
    pitch = np.arctan2(-R[..., 2, 0], cy * R[..., 0, 0] + sy * R[..., 1, 0])
    roll = np.where(
        locked,
        0.0,
        np.arctan2(sy * R[..., 0, 2] - cy * R[..., 1, 2], cy * R[..., 1, 1] - sy * R[..., 0, 1]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


def matrix_from_quat_wxyz(quat_wxyz: ArrayLike) -> Array:
    """Rotation matrices from unit quaternions ``(w, x, y, z)``; they are normalised first."""
    from scipy.spatial.transform import Rotation  # where used: see the module docstring

    q = _as_vectors(quat_wxyz, "quat_wxyz", 4)
    flat = q.reshape(-1, 4)
    xyzw = flat[:, [1, 2, 3, 0]]
    out: Array = Rotation.from_quat(xyzw).as_matrix().reshape(*q.shape[:-1], 3, 3)
    return out


def quat_wxyz_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices."""
    from scipy.spatial.transform import Rotation  # where used: see the module docstring

    R = _as_matrices(R, "R", 3)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    wxyz = xyzw[:, [3, 0, 1, 2]]
    wxyz *= np.where(wxyz[:, :1] < 0.0, -1.0, 1.0)
    out: Array = wxyz.reshape(*R.shape[:-2], 4)
    return out


def transform_from_rotation_translation(R: ArrayLike, p: ArrayLike) -> Array:
    """Homogeneous transforms (..., 4, 4) from rotations (..., 3, 3) and translations (..., 3)."""
    R = _as_matrices(R, "R", 3)
    p = _as_vectors(p, "p")
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def transform_from_xyz_rpy(xyz: ArrayLike, rpy: ArrayLike) -> Array:
    """Transforms ``Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``; xyz [m], rpy [rad]."""
    return transform_from_rotation_translation(matrix_from_rpy_zyx(rpy), xyz)


def xyz_rpy_from_transform(T: ArrayLike) -> tuple[Array, Array]:
    """Translation [m] and ``rpy_zyx`` [rad] of transforms (..., 4, 4)."""
    T = _as_matrices(T, "T", 4)
    return T[..., :3, 3].copy(), rpy_zyx_from_matrix(T[..., :3, :3])


def invert_transform(T: ArrayLike) -> Array:
    """Inverse of rigid transforms (..., 4, 4), using the transpose of the rotation."""
    T = _as_matrices(T, "T", 4)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return transform_from_rotation_translation(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def pose_error(
    T_meas: ArrayLike, T_model: ArrayLike, *, method: Literal["log", "skew"] = "log"
) -> Array:
    """Pose error of paper eq. 15-16, ``(dp, dphi)``, shape (..., 6) [m, rad].

    ``dp = p_meas - p_model`` (eq. 15). With ``method="log"`` (default)
    ``dphi = log(R_meas @ R_model.T)``, the exact rotation vector taking the model's orientation
    to the measured one in the base frame. With ``method="skew"`` ``dphi`` is read off the
    skew-symmetric part of ``(R_meas - R_model) @ R_model.T`` (eq. 16), which agrees with the
    log map to second order in the error.
    """
    T_meas = _as_matrices(T_meas, "T_meas", 4)
    T_model = _as_matrices(T_model, "T_model", 4)
    dp = T_meas[..., :3, 3] - T_model[..., :3, 3]
    R_err = T_meas[..., :3, :3] @ np.swapaxes(T_model[..., :3, :3], -1, -2)
    if method == "log":
        dphi = log_so3(R_err)
    elif method == "skew":
        dphi = vee(R_err - np.eye(3))
    else:
        raise ValueError(f"method: expected 'log' or 'skew', got {method!r}")
    return np.concatenate([dp, dphi], axis=-1)


def matrix_z_to_vector(u: ArrayLike) -> Array:
    """The smallest rotation taking z to the unit vector ``u`` (``Rx(pi)`` for -z); (3, 3)."""
    u = np.asarray(u, dtype=np.float64)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ u)
    v = np.cross(z, u)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3) if c > 0 else rot_x(np.pi)
    k = v / s
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    angle = math.atan2(s, c)
    out: Array = np.eye(3) + math.sin(angle) * Kx + (1.0 - math.cos(angle)) * (Kx @ Kx)
    return out


def rotation_angle(R: ArrayLike) -> float:
    """Angle [rad] of one rotation matrix, in [0, pi], accurate near 0 and pi (atan2)."""
    R = np.asarray(R, dtype=np.float64)
    return math.atan2(
        0.5 * float(np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])),
        0.5 * (float(np.trace(R)) - 1.0),
    )
