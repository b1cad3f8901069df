"""URDF export of a Hayati/mDH model (paper eq. 6-8), and the exact text of URDF origins.

URDF joints move about (or along) an axis through the origin of their child frame, and each
joint's ``<origin>`` is the child frame at zero joint value in the parent link's frame, so the
transform across a joint is ``T_parent_child(q) = O Rot(axis, q)`` (``O Trans(axis q)`` for a
prismatic joint). The paper's link transform (eq. 8) is
``A_i(q_i) = Rz(q_i) K_i`` with the constant part
``K_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` (``Tz(q_i) K_i`` for a prismatic
joint, since ``Tz`` commutes with ``Rz(theta_i) Tz(d_i)``). Splitting every ``A_i`` there and
moving ``K_i`` into the next joint's origin realises eq. 6 exactly:

``T_base_tool(q) = T_base_0 [I Rz(q_1)] [K_1 Rz(q_2)] ... [K_(n-1) Rz(q_n)] [K_n T_n_tool]``.

:func:`urdf_from_robot` writes that chain (joint axes ``0 0 1``). Origins carry ``xyz`` [m] and
URDF's fixed-axis ``rpy`` (``R = Rz(y) Ry(p) Rx(r)``, the same as kincal's ``rpy_zyx``) printed
with ``repr`` so that every float survives the text round trip exactly
(:func:`origin_text`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError, KincalError
from kincal.io.provenance import provenance_record
from kincal.io.urdf.parse import MOVABLE_TYPES, UrdfJoint, parse_urdf
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.spatial import rot_x, rot_y, rot_z, rpy_zyx_from_matrix

__all__ = [
    "EXPORT_CHECK_TOL",
    "PROVENANCE_TAG",
    "ExportCheckError",
    "check_joint_values",
    "check_urdf_export",
    "constant_link_transforms",
    "fk_deviation",
    "number_text",
    "origin_text",
    "provenance_comment",
    "require_fk_match",
    "urdf_chain_poses",
    "urdf_from_robot",
    "xyz_rpy_exact_from_transform",
]

Array = NDArray[np.float64]

_BASE_LINK = "base_link"
_TOOL_LINK = "tool"
_BASE_JOINT = "base_joint"
_TOOL_JOINT = "tool_joint"
#: the first words of the provenance comment written into every URDF
PROVENANCE_TAG = "kincal provenance"
#: the largest deviation an export may show when its output is read back: position [m] and
#: rotation angle [rad] of ``T_base_tool`` over :func:`check_joint_values`
EXPORT_CHECK_TOL = 1e-9
#: how many random joint values (within the limits) each self-check adds to the corners
EXPORT_CHECK_COUNT = 64


class ExportCheckError(KincalError):
    """An export whose output, read back, does not reproduce the model: nothing was written.

    Raised by every export's self-check (``docs/export.md``, "Every export checks itself") when
    the forward kinematics of what it would write differ from the model's by more than
    :data:`EXPORT_CHECK_TOL`, or the output cannot be read back at all. The CLI exits 2.
    """


# -- the self-check: independent FK of written URDF text ---------------------------------------
def check_joint_values(robot: Robot, rng: np.random.Generator | int | None = 0,
                       count: int = EXPORT_CHECK_COUNT) -> Array:  # fmt: skip
    """Joint values for a self-check, (count + 3, n): zeros, both limits, random within them.

    Seeded (default ``rng=0``) so a check is reproducible; zero is clipped into the limits.
    """
    gen = np.random.default_rng(rng)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    corners = np.array([np.clip(np.zeros(robot.n_joints), lo, hi), lo, hi])
    q: Array = np.vstack([corners, gen.uniform(lo, hi, size=(count, robot.n_joints))])
    return q


def fk_deviation(T_a: ArrayLike, T_b: ArrayLike) -> tuple[float, float]:
    """Largest position [m] and rotation-angle [rad] difference of two batches of transforms.

    The angle is ``2 asin(||R_a - R_b||_F / (2 sqrt 2))``, exact to rounding for small angles
    (an ``arccos`` of the trace would lose half the digits at 1e-9).
    """
    A = np.asarray(T_a, dtype=np.float64).reshape(-1, 4, 4)
    B = np.asarray(T_b, dtype=np.float64).reshape(-1, 4, 4)
    if A.shape != B.shape:
        raise ValueError(f"T_a, T_b: expected equal shapes, got {A.shape} and {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return math.inf, math.inf
    dp = float(np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1).max(initial=0.0))
    fro = np.linalg.norm(A[:, :3, :3] - B[:, :3, :3], axis=(1, 2))
    dr = float((2.0 * np.arcsin(np.minimum(fro / (2.0 * math.sqrt(2.0)), 1.0))).max(initial=0.0))
    return dp, dr


def _joint_motion(j: UrdfJoint, q: Array) -> Array:
    """``Rot(axis, q)`` (Rodrigues) or ``Trans(axis q)`` of one URDF joint, (N, 4, 4)."""
    N = q.shape[0]
    T = np.tile(np.eye(4), (N, 1, 1))
    u = j.axis
    if j.type == "prismatic":
        T[:, :3, 3] = q[:, None] * u[None, :]
        return T
    Ku = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    T[:, :3, :3] = (np.eye(3)[None] + np.sin(q)[:, None, None] * Ku[None]
                    + (1.0 - np.cos(q))[:, None, None] * (Ku @ Ku)[None])  # fmt: skip
    return T


def urdf_chain_poses(
    urdf_text: str,
    frm: str,
    to: str,
    joint_values: Mapping[str, ArrayLike],
    *,
    file: str | None = None,
) -> Array:
    """``T_frm_to`` of a URDF text for batches of joint values, straight from its XML.

    Independent of how kincal built the text: every joint on the path from link ``frm`` down to
    link ``to`` contributes ``origin @ Rot(axis, q)`` (``origin @ Trans(axis q)``, ``origin`` for
    a fixed joint), as the URDF specification defines it.

    Parameters
    ----------
    urdf_text : str
    frm, to : str
        Link names; ``frm`` must be an ancestor of ``to``.
    joint_values : mapping of str to array_like, shape (N,)
        A value [rad, m] for every movable joint on the path.

    Returns
    -------
    ndarray, shape (N, 4, 4)

    Raises
    ------
    InputError
        Unreadable XML, no path from ``frm`` to ``to``, a movable joint on the path without a
        value, or a joint type that is not revolute, continuous, prismatic or fixed.
    """
    model = parse_urdf(urdf_text, file)
    by_child: dict[str, UrdfJoint] = {}
    for j in model.joints.values():
        by_child.setdefault(j.child, j)
    path: list[UrdfJoint] = []
    link = to
    while link != frm:
        if link not in by_child or len(path) > len(model.joints):
            raise InputError(f"link {frm!r} is not an ancestor of link {to!r}", file=file)
        path.append(by_child[link])
        link = by_child[link].parent
    values = {k: np.atleast_1d(np.asarray(v, dtype=np.float64)) for k, v in joint_values.items()}
    N = max((v.shape[0] for v in values.values()), default=1)
    T = np.tile(np.eye(4), (N, 1, 1))
    for j in reversed(path):
        if j.type == "fixed":
            T = T @ j.origin
            continue
        if j.type not in MOVABLE_TYPES or j.mimic is not None:
            raise InputError(f"joint {j.name!r} ({j.type}) cannot be on a serial chain",
                             file=file)  # fmt: skip
        if j.name not in values:
            raise InputError(f"movable joint {j.name!r} on the chain {frm!r} -> {to!r} has no "
                             "value", file=file)  # fmt: skip
        T = T @ j.origin @ _joint_motion(j, np.broadcast_to(values[j.name], (N,)))
    return T


def check_urdf_export(robot: Robot, urdf_text: str, *, frm: str = "base_link",
                      to: str = "tool") -> tuple[float, float]:  # fmt: skip
    """Read back a :func:`urdf_from_robot` text; raise unless its FK is the model's.

    Compares :func:`urdf_chain_poses` (``frm`` -> ``to``) with ``forward_kinematics`` on
    :func:`check_joint_values`. Returns the largest position [m] and angle [rad] deviation.

    Raises
    ------
    ExportCheckError
        A deviation above :data:`EXPORT_CHECK_TOL`, or a text that cannot be read back.
    """
    assert robot.joint_names is not None  # set by Robot.__post_init__
    q = check_joint_values(robot)
    try:
        T = urdf_chain_poses(urdf_text, frm, to, dict(zip(robot.joint_names, q.T, strict=True)))
    except InputError as exc:
        raise ExportCheckError(f"URDF self-check: the written text does not read back ({exc}); "
                               "nothing written") from None  # fmt: skip
    # a URDF carries the rigid geometry only (no joint compliance): compared undeflected
    T_model = forward_kinematics(robot, q, deflection=False)
    return require_fk_match("URDF", T, T_model, q.shape[0])


def require_fk_match(what: str, T_out: Array, T_model: Array, count: int) -> tuple[float, float]:
    """:func:`fk_deviation` of ``T_out`` from ``T_model``, or :class:`ExportCheckError` above
    :data:`EXPORT_CHECK_TOL` (``what`` names the export, ``count`` the joint values)."""
    dp, dr = fk_deviation(T_out, T_model)
    if not (dp <= EXPORT_CHECK_TOL and dr <= EXPORT_CHECK_TOL):
        raise ExportCheckError(
            f"{what} self-check failed: read back, the output's forward kinematics differ from "
            f"the model's by {dp:.3g} m / {dr:.3g} rad (allowed {EXPORT_CHECK_TOL:g}) over "
            f"{count} joint values; nothing written"
        )
    return dp, dr


# -- small numeric helpers ------------------------------------------------------------------
def constant_link_transforms(robot: Robot) -> Array:
    """The constant parts ``K_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)``, (n, 4, 4).

    With them the link transform of paper eq. 8 is ``A_i(q_i) = Rz(q_i) K_i`` for a revolute and
    ``Tz(q_i) K_i`` for a prismatic joint.
    """
    L = robot.links
    n = robot.n_joints
    K = np.zeros((n, 4, 4))
    K[:, :3, :3] = rot_z(L[:, 0]) @ rot_x(L[:, 3]) @ rot_y(L[:, 4])
    K[:, 0, 3] = L[:, 2] * np.cos(L[:, 0])
    K[:, 1, 3] = L[:, 2] * np.sin(L[:, 0])
    K[:, 2, 3] = L[:, 1]
    K[:, 3, 3] = 1.0
    return K


def xyz_rpy_exact_from_transform(T: ArrayLike) -> tuple[Array, Array]:
    """Translation [m] and URDF ``rpy`` [rad] of one transform, accurate to rounding everywhere.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Unlike an ``arcsin`` of ``R[2, 0]`` this stays exact near
    pitch = +-pi/2 (a joint axis along x needs exactly that): yaw is taken first, then pitch and
    roll are read off ``Rz(-yaw) R``, so the three angles always reproduce ``R``.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T: expected shape (4, 4), got {T.shape}")
    return T[:3, 3].copy(), rpy_zyx_from_matrix(T[:3, :3])


def number_text(v: float) -> str:
    """Exact decimal text of a float (``repr``), with ``-0.0`` written as ``0.0``."""
    return repr(float(v) + 0.0)


def _vec(v: ArrayLike) -> str:
    return " ".join(number_text(x) for x in np.asarray(v, dtype=np.float64).ravel())


def origin_text(T: ArrayLike) -> tuple[str, str]:
    """The ``xyz`` and ``rpy`` attribute texts of a URDF ``<origin>`` for transform ``T``, exact."""
    xyz, rpy = xyz_rpy_exact_from_transform(T)
    return _vec(xyz), _vec(rpy)


def _comment_text(s: str) -> str:
    """Text safe inside an XML comment (no ``--``, no trailing ``-``)."""
    s = s.replace("--", "- -")
    while "--" in s:
        s = s.replace("--", "- -")
    return s + " " if s.endswith("-") else s


def provenance_comment(provenance: Mapping[str, Any], indent: str = "") -> str:
    """The ``<!-- kincal provenance ... -->`` comment, one ``key: value`` line per entry."""
    lines = [f"{indent}<!-- {PROVENANCE_TAG}"]
    for k, v in provenance.items():
        shown = "none" if v is None else str(v)
        lines.append(f"{indent}     {_comment_text(str(k))}: {_comment_text(shown)}")
    lines.append(f"{indent}-->")
    return "\n".join(lines)


# -- urdf_from_robot ------------------------------------------------------------------------
def urdf_from_robot(robot: Robot, *, provenance: Mapping[str, Any] | None = None) -> str:
    """A URDF whose forward kinematics equal kincal's exactly (paper eq. 6-8).

    The chain is ``base_link`` (kincal's base frame) -> fixed ``base_joint`` (origin
    ``T_base_0``) -> ``link_0`` (frame 0) -> joint i (the model's joint name, axis ``0 0 1``,
    origin ``K_(i-1)``, identity for i = 1) -> ``link_i`` -> ... -> fixed ``tool_joint`` (origin
    ``K_n T_n_tool``) -> ``tool``. The frame of ``link_i`` is ``T_base_(i-1) Rz(q_i)``, the
    kincal frame i - 1 turned by joint i (its origin lies on joint axis i, as URDF requires);
    ``tool`` is kincal's tool frame. Limits are the model's [rad or m]; ``effort`` and
    ``velocity`` are written as 0 (unknown to a kinematic model).

    Parameters
    ----------
    robot : Robot
    provenance : mapping, optional
        Written as the ``<!-- kincal provenance -->`` comment; default
        :func:`kincal.io.provenance.provenance_record` of the robot.

    Returns
    -------
    str
        URDF text (UTF-8 XML).
    """
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected a kincal Robot, got {type(robot).__name__}")
    assert robot.joint_names is not None  # set by Robot.__post_init__
    reserved = {_BASE_JOINT, _TOOL_JOINT}
    clash = sorted(reserved & set(robot.joint_names))
    if clash:
        raise ValueError(
            f"robot.joint_names: {clash[0]!r} is reserved for a fixed joint of the export; "
            "rename the joint"
        )
    prov = provenance_record(robot) if provenance is None else dict(provenance)
    K = constant_link_transforms(robot)
    n = robot.n_joints
    links = [_BASE_LINK] + [f"link_{i}" for i in range(n + 1)] + [_TOOL_LINK]
    out = ['<?xml version="1.0" encoding="utf-8"?>', provenance_comment(prov)]
    out.append(
        "<!-- Hayati/mDH model exported by kincal (paper eq. 6-8): joint i turns about z of its\n"
        "     frame; its origin holds the constant part K_(i-1) = Rz(theta) Tz(d) Tx(a) Rx(alpha)\n"
        "     Ry(beta) of the previous link, the fixed tool_joint holds K_n T_n_tool. -->"
    )
    out.append(f"<robot name={quoteattr(robot.name)}>")
    for name in links:
        out.append(f"  <link name={quoteattr(name)}/>")

    def joint(name: str, jtype: str, parent: str, child: str, T: Array, extra: str = "") -> None:
        xyz, rpy = origin_text(T)
        out.append(f"  <joint name={quoteattr(name)} type={quoteattr(jtype)}>")
        out.append(f"    <parent link={quoteattr(parent)}/>")
        out.append(f"    <child link={quoteattr(child)}/>")
        out.append(f'    <origin xyz="{xyz}" rpy="{rpy}"/>')
        if extra:
            out.append(extra)
        out.append("  </joint>")

    joint(_BASE_JOINT, "fixed", _BASE_LINK, "link_0", robot.T_base_0)
    for i in range(n):
        origin = np.eye(4) if i == 0 else K[i - 1]
        lo, hi = robot.limits[i]
        extra = (
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{number_text(lo)}" upper="{number_text(hi)}" effort="0" velocity="0"/>'
        )
        joint(robot.joint_names[i], robot.joint_types[i], f"link_{i}", f"link_{i + 1}", origin,
              extra)  # fmt: skip
    joint(_TOOL_JOINT, "fixed", f"link_{n}", _TOOL_LINK, K[n - 1] @ robot.T_n_tool)
    out.append("</robot>")
    return "\n".join(out) + "\n"
