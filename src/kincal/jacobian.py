"""The identification Jacobian (paper eq. 11-13) and the joint Jacobian, analytic.

Rows are ``(dp, dphi)`` in the base frame: the change of the tool position [m] and the spatial
rotation vector of the tool orientation [rad] per unit change of a parameter (eq. 11-12).
The columns are paper eq. 13 with one correction: eq. 13c-13d use the final axis ``x_i``,
exact only for ``beta_i = 0``; the exact axis of ``a_i`` and ``alpha_i`` is ``x'_i``, the x
axis before ``Ry(beta_i)``, ``x'_i = cos(beta_i) x_i + sin(beta_i) z_i``. See
``docs/conventions.md``.

For a robot with masses (:mod:`kincal.compliance`) the pose is ``FK(p, q_d)`` at the deflected
joint values ``q_d = q + c * tau(p, q)``: a geometric column is the rigid column at ``q_d`` plus
``J_q(q_d) (c * d tau / d p)`` (the torques move with the geometry), and the column of ``c_i``
is ``J_q(q_d)[:, i] * tau_i(q)``, ``J_q`` the joint Jacobian in the same convention.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._checks import out_array
from kincal.compliance import (
    deflected_joints,
    gravity_torques,
    parameter_frames,
    torque_derivatives,
)
from kincal.kinematics import joint_parameter_columns, kernel_arguments, run_jacobian_kernel
from kincal.model import Robot

__all__ = ["identification_jacobian", "joint_jacobian", "parameter_columns"]

Array = NDArray[np.float64]


def parameter_columns(
    robot: Robot, parameters: str | Sequence[str] = "identified"
) -> NDArray[np.int64]:
    """Indices into the full parameter vector: ``"identified"``, ``"all"`` or a list of names."""
    if isinstance(parameters, str):
        if parameters == "identified":
            return np.nonzero(robot.identify_mask)[0].astype(np.int64)
        if parameters == "all":
            return np.arange(robot.n_parameters, dtype=np.int64)
        raise ValueError(
            f"parameters: expected 'identified', 'all' or a list of names, got {parameters!r}"
        )
    return np.array([robot.index(p) for p in parameters], dtype=np.int64)


def identification_jacobian(
    robot: Robot,
    q: ArrayLike,
    parameters: str | Sequence[str] = "identified",
    *,
    out: Array | None = None,
) -> Array:
    """Analytic Jacobian of the tool pose w.r.t. named model parameters (eq. 12-13).

    Parameters
    ----------
    robot : Robot
    q : array_like, shape (N, n)
        Joint values [rad, m].
    parameters : "identified", "all" or sequence of str
        Which columns, in this order (default: the robot's identify mask).
    out : ndarray, shape (N, 6, P), optional
        Where to write the result: a writeable C-contiguous float64 array (saves the
        allocation in a loop; for large N a fresh 115 MB output per 100,000 poses x 24 columns
        costs as much as the kernel).

    Returns
    -------
    J : ndarray, shape (N, 6, P)
        ``J[k, :3, j]`` [m per unit] and ``J[k, 3:, j]`` [rad per unit] of parameter ``j``.
    """
    qa = robot.check_joints(q)
    cols = parameter_columns(robot, parameters)
    if robot.has_masses:
        J = _compliant_jacobian(robot, qa, cols)
        if out is None:
            return J
        out = out_array(out, J.shape)
        out[...] = J
        return out
    return _rigid_jacobian(robot, qa, cols, out)


def _rigid_jacobian(
    robot: Robot, qa: Array, cols: NDArray[np.int64], out: Array | None = None
) -> Array:
    """The kernel's columns ``cols`` (geometric only) at joint values ``qa`` as given."""
    return run_jacobian_kernel(qa, kernel_arguments(robot), cols, out)


def _compliant_jacobian(robot: Robot, qa: Array, cols: NDArray[np.int64]) -> Array:
    """Columns ``cols`` of a robot with masses, at commanded ``qa`` (module docstring)."""
    n5 = 5 * robot.n_joints + 12
    geo, comp = cols[cols < n5], cols[cols >= n5] - n5
    qd = deflected_joints(robot, qa)
    Jq = _rigid_jacobian(robot, qd, joint_parameter_columns(robot))  # (N, 6, n) at q_d
    out = np.empty((qa.shape[0], 6, cols.size))
    if geo.size:
        J = _rigid_jacobian(robot, qd, geo)
        c = robot.joint_compliance
        if robot.deflects:
            twists = _rigid_jacobian(robot, qa, geo)
            D = torque_derivatives(robot, qa, twists, parameter_frames(robot, geo))
            J = J + Jq @ (c[None, :, None] * D)
        out[:, :, cols < n5] = J
    if comp.size:
        tau = gravity_torques(robot, qa)
        out[:, :, cols >= n5] = Jq[:, :, comp] * tau[:, None, comp]
    return out


def joint_jacobian(robot: Robot, q: ArrayLike) -> Array:
    """Geometric joint Jacobian (N, 6, n) of the tool point, rows ``(v, omega)`` in the base frame.

    Of the rigid arm at ``q`` as given (no deflection).
    """
    qa = robot.check_joints(q)
    return run_jacobian_kernel(qa, kernel_arguments(robot), joint_parameter_columns(robot))
