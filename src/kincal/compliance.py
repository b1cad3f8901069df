"""Joint compliance under gravity: gravity torques, the deflection they cause, their derivatives.

A robot with masses (:class:`~kincal.model.Robot` ``masses``, ``coms``, ``payload_*``,
``gravity``) deflects each joint by ``dq_i = c_i tau_i(q)`` (elastostatic model, one compliance
per joint), where ``tau_i`` is the gravity torque about joint ``i`` [N m] (the force along it
[N] for a prismatic joint) of the bodies joint ``i`` moves, links ``i .. n`` and the payload::

    tau_i = z_(i-1) . sum_(k >= i) (p_k - o_(i-1)) x (m_k g)        (revolute)
    tau_i = z_(i-1) . sum_(k >= i) m_k g                              (prismatic)

with ``z_(i-1)``, ``o_(i-1)`` the axis and origin of frame ``i - 1`` (joint ``i``'s axis, eq. 8),
``p_k`` the centre of mass of link ``k`` (``coms[k]`` in frame ``k``) or of the payload
(``payload_com`` in the tool frame) and ``g`` the gravity vector in the base frame, all in the
base frame. A positive ``tau_i`` turns joint ``i`` in its positive direction, so a positive
``c_i`` deflects it that way (``k_i = 1 / c_i`` is the joint stiffness).

**The torque is evaluated at the commanded joint values** ``q``, not at the deflected ones:
the deflected pose is ``FK(q + c * tau(q))``. The difference from the fixed point
``q_d = q + c tau(q_d)``, ``c tau'(q) c tau(q)``, is second order in the compliance: about 1e-3
of the deflection for an ARIA-like arm (at most 3 um at the tool against a 2.4 mm deflection
over 2000 random poses; :class:`kincal.simulation.VirtualRobot` solves the fixed point). The
choice keeps the model explicit and its Jacobian exact.

The derivatives (:func:`torque_derivatives`) take the rigid motion a parameter (or a joint)
gives to the frames after it, as the tool twist of its identification Jacobian column, and
return ``d tau / d p`` exactly; ``kincal.jacobian`` and ``kincal.kinematics`` combine them with
the joint Jacobian at the deflected joint values.

Frames here are computed directly from eq. 8 in numpy (this module sits below
``kincal.kinematics``, whose forward kinematics deflects through it); the tests check them
against :func:`kincal.kinematics.link_frames`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.model import Robot
from kincal.spatial import rot_x, rot_y

__all__ = [
    "body_points",
    "coms_on_segments",
    "deflected_joints",
    "gravity_torques",
    "loaded_joints",
    "parameter_frames",
    "rigid_frames",
    "torque_derivatives",
]

Array = NDArray[np.float64]

#: a joint whose largest gravity torque over the sampled poses is below this fraction of the
#: largest torque of any joint carries no gravity load (:func:`loaded_joints`)
LOADED_RTOL = 1e-9
#: poses sampled inside the joint limits by :func:`loaded_joints`
_LOADED_POSES = 64
_LOADED_SEED = 20261216


def _need_masses(robot: Robot) -> tuple[Array, Array]:
    if robot.masses is None or robot.coms is None:
        raise ValueError(
            f"robot {robot.name!r} has no link masses: gravity torques need masses (and coms)"
        )
    return robot.masses, robot.coms


def rigid_frames(robot: Robot, q: ArrayLike) -> Array:
    """Rigid link frames ``T_base_i`` (i = 0..n) and the tool frame, shape (N, n + 2, 4, 4).

    Paper eq. 6-8 at the joint values ``q`` as given (no deflection), in the base frame [m].
    """
    qa = robot.check_joints(q)
    N, n = qa.shape
    L = robot.links
    out = np.empty((N, n + 2, 4, 4))
    T = np.broadcast_to(robot.T_base_0, (N, 4, 4)).copy()
    out[:, 0] = T
    Kr = rot_x(L[:, 3]) @ rot_y(L[:, 4])  # (n, 3, 3)
    for i in range(n):
        rev = robot.joint_types[i] == "revolute"
        th = L[i, 0] + (qa[:, i] if rev else 0.0)
        d = L[i, 1] + (0.0 if rev else qa[:, i])
        c, s = np.cos(th), np.sin(th)
        A = np.zeros((N, 4, 4))
        Rz = np.zeros((N, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
        A[:, :3, :3] = Rz @ Kr[i]
        A[:, 0, 3] = c * L[i, 2]
        A[:, 1, 3] = s * L[i, 2]
        A[:, 2, 3] = d
        A[:, 3, 3] = 1.0
        T = T @ A
        out[:, i + 1] = T
    out[:, n + 1] = T @ robot.T_n_tool
    return out


def body_points(robot: Robot, frames: Array) -> Array:
    """Centres of mass (N, n + 1, 3) in the base frame [m]: links 1..n, then the payload.

    ``frames`` are :func:`rigid_frames` (N, n + 2, 4, 4).
    """
    _, coms = _need_masses(robot)
    n = robot.n_joints
    R = frames[:, 1:, :3, :3]  # links 1..n and the tool
    t = frames[:, 1:, :3, 3]
    local = np.concatenate([coms, robot.payload_com[None, :]], axis=0)  # (n + 1, 3)
    pts: Array = np.einsum("nkij,kj->nki", R, local) + t
    assert pts.shape[1] == n + 1
    return pts


def _suffix(robot: Robot, frames: Array) -> tuple[Array, Array]:
    """Suffix sums over the bodies: mass ``M[k]`` (n + 2,) and first moment ``S[:, k]``.

    Index ``k`` = 1..n + 1 (link k, then the payload at n + 1) sums the bodies ``k ..``; index
    0 is unused (equal to 1) and ``n + 2`` is zero.
    """
    masses, _ = _need_masses(robot)
    m = np.concatenate([masses, [robot.payload_mass]])  # bodies 1..n+1
    pts = body_points(robot, frames)  # (N, n + 1, 3)
    N, n1 = pts.shape[0], m.size
    M = np.zeros(n1 + 2)
    M[1 : n1 + 1] = np.cumsum(m[::-1])[::-1]
    M[0] = M[1]
    S = np.zeros((N, n1 + 2, 3))
    S[:, 1 : n1 + 1] = np.cumsum((m[None, :, None] * pts)[:, ::-1], axis=1)[:, ::-1]
    S[:, 0] = S[:, 1]
    return M, S


def _torques_from_frames(robot: Robot, frames: Array) -> Array:
    n = robot.n_joints
    M, S = _suffix(robot, frames)
    g = robot.gravity
    z = frames[:, :n, :3, 2]  # joint i's axis: z of frame i - 1
    o = frames[:, :n, :3, 3]
    Mi = M[1 : n + 1]
    r = S[:, 1 : n + 1] - Mi[None, :, None] * o  # (N, n, 3)
    tau_rev = np.einsum("nki,nki->nk", z, np.cross(r, g))
    tau_pri = (z @ g) * Mi[None, :]
    out: Array = np.where(robot.revolute[None, :], tau_rev, tau_pri)
    return out


def gravity_torques(robot: Robot, q: ArrayLike) -> Array:
    """Gravity torque about every joint (N, n) [N m; N for a prismatic joint] at ``q``.

    The torque of the links beyond each joint and of the payload, evaluated at the joint
    values as given (the commanded ones; see the module docstring).

    Parameters
    ----------
    robot : Robot
        A robot with masses.
    q : array_like, shape (N, n) or (n,)
        Joint values [rad, m].
    """
    return _torques_from_frames(robot, rigid_frames(robot, q))


def deflected_joints(robot: Robot, q: ArrayLike) -> Array:
    """Joint values (N, n) the loaded arm really has at commanded ``q``: ``q + c * tau(q)``.

    A robot without masses (or with every ``c_i`` zero) returns ``q`` unchanged.
    """
    qa = robot.check_joints(q)
    if not robot.deflects:
        return qa.copy()
    out: Array = qa + robot.joint_compliance[None, :] * gravity_torques(robot, qa)
    return out


def parameter_frames(robot: Robot, columns: NDArray[np.int64]) -> NDArray[np.int64]:
    """First frame each parameter moves (k of the (n + 2) :func:`rigid_frames`; -1: none).

    Link ``l``'s parameters move frames ``l ..`` (and the tool), the base frame's move every
    frame (0), the tool frame's only the tool (``n + 1``), a compliance none.
    """
    n = robot.n_joints
    cols = np.asarray(columns, dtype=np.int64)
    out = np.where(cols < 5 * n, cols // 5 + 1, np.where(cols < 5 * n + 6, 0, n + 1))
    res: NDArray[np.int64] = np.where(cols >= 5 * n + 12, -1, out).astype(np.int64)
    return res


def torque_derivatives(
    robot: Robot, q: ArrayLike, twists: ArrayLike, first_frame: ArrayLike
) -> Array:
    """Exact derivatives ``d tau_i / d p_j`` (N, n, P) of the gravity torques at ``q``.

    Parameter (or joint) ``j`` moves the frames ``first_frame[j] ..`` of :func:`rigid_frames`
    rigidly (-1: moves nothing) by the motion whose tool twist is ``twists[:, :, j]``: the
    column of the identification Jacobian at ``q`` (rows ``(dp, dphi)``, the tool point's
    velocity and the spatial rotation vector, base frame). A point ``x`` of the moved frames
    then moves by ``v + w x x``, ``v = dp - w x p_tool``; the gravity vector does not move.
    """
    qa = robot.check_joints(q)
    tw = np.asarray(twists, dtype=np.float64)
    first = np.asarray(first_frame, dtype=np.int64)
    N, n = qa.shape
    P = first.size
    if tw.shape != (N, 6, P):
        raise ValueError(f"twists: expected shape ({N}, 6, {P}), got {tw.shape}")
    frames = rigid_frames(robot, qa)
    M, S = _suffix(robot, frames)
    g = robot.gravity
    p_tool = frames[:, n + 1, :3, 3]
    w = np.swapaxes(tw[:, 3:, :], 1, 2)  # (N, P, 3)
    v = np.swapaxes(tw[:, :3, :], 1, 2) - np.cross(w, p_tool[:, None, :])
    z = frames[:, :n, :3, 2]  # (N, n, 3)
    o = frames[:, :n, :3, 3]
    i = np.arange(1, n + 1)
    Mi = M[1 : n + 1]
    r = S[:, 1 : n + 1] - Mi[None, :, None] * o  # (N, n, 3)
    # bodies k >= max(i, s) move: their mass and first moment
    start = np.maximum(i[None, :], np.where(first < 0, n + 2, first)[:, None])  # (P, n)
    Ms = M[start]  # (P, n)
    Ss = S[:, start]  # (N, P, n, 3)
    wb = w[:, :, None, :]
    vb = v[:, :, None, :]
    dS = Ms[None, :, :, None] * vb + np.cross(wb, Ss)
    axis_moves = ((i[None, :] - 1) >= first[:, None]) & (first[:, None] >= 0)  # (P, n)
    am = axis_moves[None, :, :, None]
    zb = z[:, None]
    ob = o[:, None]
    dz = np.where(am, np.cross(wb, zb), 0.0)
    do = np.where(am, vb + np.cross(wb, ob), 0.0)
    r_x_g = np.cross(r, g)[:, None]  # (N, 1, n, 3)
    d_rev = np.einsum("npki,npki->npk", dz, np.broadcast_to(r_x_g, dz.shape)) + np.einsum(
        "npki,npki->npk",
        np.broadcast_to(zb, dz.shape),
        np.cross(dS - Mi[None, None, :, None] * do, g),
    )
    d_pri = (dz @ g) * Mi[None, None, :]
    out: Array = np.where(robot.revolute[None, None, :], d_rev, d_pri)  # (N, P, n)
    return np.ascontiguousarray(np.swapaxes(out, 1, 2))


def coms_on_segments(robot: Robot, fraction: ArrayLike, offset: ArrayLike | None = None) -> Array:
    """Centres of mass (n, 3) in the link frames for masses placed along the links' segments.

    Link ``i``'s centre of mass at ``fraction[i]`` of the way from the origin of frame ``i``
    (0) to that of frame ``i - 1`` (1), plus ``offset[i]`` in frame ``i`` [m]: the placement of
    :class:`kincal.simulation.Compliance`. Frame ``i - 1``'s origin lies on joint ``i``'s axis,
    so for a revolute joint it is fixed in link ``i``, at ``-(Rx(alpha) Ry(beta))^T (a, 0, d)``
    in frame ``i``; a prismatic joint moves it, and is refused.
    """
    L = robot.links
    n = robot.n_joints
    f = np.asarray(fraction, dtype=np.float64)
    if f.shape != (n,) or not np.all(np.isfinite(f)):
        raise ValueError(f"fraction: expected {n} finite numbers, got shape {f.shape}")
    off = np.zeros((n, 3)) if offset is None else np.asarray(offset, dtype=np.float64)
    if off.shape != (n, 3) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset: expected finite shape ({n}, 3), got {off.shape}")
    if not np.all(robot.revolute):
        raise ValueError("coms_on_segments: a prismatic joint's segment changes length")
    K = rot_x(L[:, 3]) @ rot_y(L[:, 4])  # (n, 3, 3)
    o_prev = -np.einsum("nji,nj->ni", K, np.column_stack([L[:, 2], np.zeros(n), L[:, 1]]))
    out: Array = f[:, None] * o_prev + off
    return out


def loaded_joints(robot: Robot, *, rtol: float = LOADED_RTOL) -> NDArray[np.bool_]:
    """Boolean (n,): joints carrying a non-zero gravity torque somewhere in their limits.

    Sampled at fixed, seeded joint values uniform inside the limits (a revolute range wider
    than a turn is sampled over its first turn). A joint whose largest ``|tau|`` is below ``rtol``
    times the largest of all joints carries none (a vertical first axis, a wrist joint whose
    links beyond have their centres of mass on its axis).
    """
    _need_masses(robot)
    rng = np.random.default_rng(_LOADED_SEED)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    rev = robot.revolute
    hi = np.where(rev, np.minimum(hi, lo + 2.0 * np.pi), hi)
    q = rng.uniform(lo, hi, size=(_LOADED_POSES, robot.n_joints))
    peak = np.max(np.abs(gravity_torques(robot, q)), axis=0)
    top = float(np.max(peak)) if peak.size else 0.0
    out: NDArray[np.bool_] = peak > rtol * top if top > 0.0 else np.zeros(peak.size, dtype=bool)
    return out
