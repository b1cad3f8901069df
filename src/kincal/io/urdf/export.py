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

from collections.abc import Mapping
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.io.provenance import provenance_record
from kincal.model import Robot
from kincal.spatial import rot_x, rot_y, rot_z, rpy_zyx_from_matrix

__all__ = [
    "PROVENANCE_TAG",
    "constant_link_transforms",
    "number_text",
    "origin_text",
    "provenance_comment",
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
