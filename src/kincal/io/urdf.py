"""URDF export of a Hayati/mDH model, and calibrated joint origins written into an existing URDF.

URDF joints move about (or along) an axis through the origin of their child frame, and each
joint's ``<origin>`` is the child frame at zero joint value in the parent link's frame, so the
transform across a joint is ``T_parent_child(q) = O Rot(axis, q)`` (``O Trans(axis q)`` for a
prismatic joint). The paper's link transform (eq. 8) is
``A_i(q_i) = Rz(q_i) K_i`` with the constant part
``K_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` (``Tz(q_i) K_i`` for a prismatic
joint, since ``Tz`` commutes with ``Rz(theta_i) Tz(d_i)``). Splitting every ``A_i`` there and
moving ``K_i`` into the next joint's origin realises eq. 6 exactly:

``T_base_tool(q) = T_base_0 [I Rz(q_1)] [K_1 Rz(q_2)] ... [K_(n-1) Rz(q_n)] [K_n T_n_tool]``.

:func:`urdf_from_robot` writes that chain (joint axes ``0 0 1``); :func:`update_urdf_joints`
rewrites the origins of named joints of an existing URDF whose joint axes need not be z (the
maker's ARIA URDF), with per-joint frame fix-ups described in :func:`plan_urdf_update` and in
``docs/export.md``. Origins carry ``xyz`` [m] and URDF's fixed-axis ``rpy``
(``R = Rz(y) Ry(p) Rx(r)``, the same as kincal's ``rpy_zyx``) printed with ``repr`` so that
every float survives the text round trip exactly.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._files import write_text
from kincal.errors import InputError
from kincal.io.provenance import provenance_record
from kincal.model import Robot
from kincal.spatial import (
    invert_transform,
    matrix_z_to_vector,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
    rpy_zyx_from_matrix,
    transform_from_xyz_rpy,
)

__all__ = [
    "UrdfJointUpdate",
    "constant_link_transforms",
    "plan_urdf_update",
    "update_urdf_file",
    "update_urdf_joints",
    "urdf_from_robot",
    "xyz_rpy_exact_from_transform",
]

Array = NDArray[np.float64]

_BASE_LINK = "base_link"
_TOOL_LINK = "tool"
_BASE_JOINT = "base_joint"
_TOOL_JOINT = "tool_joint"
_PROVENANCE_TAG = "kincal provenance"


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


def _num(v: float) -> str:
    """Exact decimal text of a float (``repr``), with ``-0.0`` written as ``0.0``."""
    return repr(float(v) + 0.0)


def _vec(v: ArrayLike) -> str:
    return " ".join(_num(x) for x in np.asarray(v, dtype=np.float64).ravel())


def _origin_values(T: ArrayLike) -> tuple[str, str]:
    xyz, rpy = xyz_rpy_exact_from_transform(T)
    return _vec(xyz), _vec(rpy)


def _comment_text(s: str) -> str:
    """Text safe inside an XML comment (no ``--``, no trailing ``-``)."""
    s = s.replace("--", "- -")
    while "--" in s:
        s = s.replace("--", "- -")
    return s + " " if s.endswith("-") else s


def _provenance_comment(provenance: Mapping[str, Any], indent: str = "") -> str:
    lines = [f"{indent}<!-- {_PROVENANCE_TAG}"]
    for k, v in provenance.items():
        shown = "none" if v is None else str(v)
        lines.append(f"{indent}     {_comment_text(str(k))}: {_comment_text(shown)}")
    lines.append(f"{indent}-->")
    return "\n".join(lines)


def _default_provenance(robot: Robot) -> dict[str, Any]:
    return provenance_record(robot)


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
    prov = _default_provenance(robot) if provenance is None else dict(provenance)
    K = constant_link_transforms(robot)
    n = robot.n_joints
    links = [_BASE_LINK] + [f"link_{i}" for i in range(n + 1)] + [_TOOL_LINK]
    out = ['<?xml version="1.0" encoding="utf-8"?>', _provenance_comment(prov)]
    out.append(
        "<!-- Hayati/mDH model exported by kincal (paper eq. 6-8): joint i turns about z of its\n"
        "     frame; its origin holds the constant part K_(i-1) = Rz(theta) Tz(d) Tx(a) Rx(alpha)\n"
        "     Ry(beta) of the previous link, the fixed tool_joint holds K_n T_n_tool. -->"
    )
    out.append(f"<robot name={quoteattr(robot.name)}>")
    for name in links:
        out.append(f"  <link name={quoteattr(name)}/>")

    def joint(name: str, jtype: str, parent: str, child: str, T: Array, extra: str = "") -> None:
        xyz, rpy = _origin_values(T)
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
            f'    <limit lower="{_num(lo)}" upper="{_num(hi)}" effort="0" velocity="0"/>'
        )
        joint(robot.joint_names[i], robot.joint_types[i], f"link_{i}", f"link_{i + 1}", origin,
              extra)  # fmt: skip
    joint(_TOOL_JOINT, "fixed", f"link_{n}", _TOOL_LINK, K[n - 1] @ robot.T_n_tool)
    out.append("</robot>")
    return "\n".join(out) + "\n"


# -- reading an existing URDF ---------------------------------------------------------------
@dataclass(frozen=True)
class _UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: Array  # (4, 4)
    axis: Array  # (3,), unit


def _parse_floats(text: str | None, default: str, size: int, where: str) -> Array:
    raw = default if text is None else text
    try:
        vals = np.array([float(t) for t in raw.split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"expected {size} numbers, got {raw!r}", key=where) from None
    if vals.shape != (size,) or not np.all(np.isfinite(vals)):
        raise InputError(f"expected {size} finite numbers, got {raw!r}", key=where)
    return vals


def _read_joints(urdf_text: str, file: str | None) -> dict[str, _UrdfJoint]:
    try:
        root = ET.fromstring(urdf_text.encode("utf-8"))
    except ET.ParseError as exc:
        raise InputError(f"not valid XML: {exc}", file=file) from None
    if root.tag != "robot":
        raise InputError(f"expected a <robot> root element, got <{root.tag}>", file=file)
    joints: dict[str, _UrdfJoint] = {}
    for el in root.findall("joint"):
        name = el.get("name")
        if name is None:
            raise InputError("a <joint> has no name attribute", file=file)
        where = f"joint {name!r}"
        parent, child = el.find("parent"), el.find("child")
        if (
            parent is None
            or child is None
            or "link" not in parent.attrib
            or ("link" not in child.attrib)
        ):
            raise InputError("needs <parent link=...> and <child link=...>", file=file, key=where)
        o = el.find("origin")
        xyz = _parse_floats(None if o is None else o.get("xyz"), "0 0 0", 3, f"{where} origin xyz")
        rpy = _parse_floats(None if o is None else o.get("rpy"), "0 0 0", 3, f"{where} origin rpy")
        a = el.find("axis")
        axis = _parse_floats(None if a is None else a.get("xyz"), "1 0 0", 3, f"{where} axis")
        jtype = el.get("type", "")
        norm = float(np.linalg.norm(axis))
        if jtype in ("revolute", "continuous", "prismatic") and norm < 1e-12:
            raise InputError(f"axis must be non-zero, got {axis.tolist()}", file=file, key=where)
        joints[name] = _UrdfJoint(
            name=name, type=jtype, parent=parent.attrib["link"], child=child.attrib["link"],
            origin=transform_from_xyz_rpy(xyz, rpy), axis=axis / norm if norm > 0 else axis,
        )  # fmt: skip
    return joints


# -- planning the rewrite -------------------------------------------------------------------
@dataclass(frozen=True)
class UrdfJointUpdate:
    """New origins for named joints of an existing URDF, and how its frames relate to kincal's.

    After the rewrite, with URDF joint values equal to kincal's ``q`` [rad, m], the URDF chain
    from the parent link ``P`` of the first named joint to the child link ``C`` of the last one
    is

    ``T_P_C(q) = T_parent_0 @ T_0_n(q) @ T_n_child``,

    where ``T_0_n(q) = A_1(q_1) ... A_n(q_n)`` is kincal's chain from frame 0 to frame n
    (``link_frames(robot, q)[:, -1]`` is ``T_base_0 @ T_0_n``).

    Attributes
    ----------
    joint_names : tuple of str
        The rewritten URDF joints, in chain order.
    origins : ndarray, shape (n, 4, 4)
        The new ``<origin>`` of each joint (child frame at zero in the parent link) [m].
    axes : ndarray, shape (n, 3)
        Each joint's (unchanged, normalised) ``<axis>`` in its own frame.
    T_parent_0 : ndarray, shape (4, 4)
        Kincal frame 0 in the parent link ``P`` (an input, identity by default).
    T_n_child : ndarray, shape (4, 4)
        The child link ``C`` in kincal frame n (the fix-up at the far end).
    link_offset_position : ndarray, shape (n,)
        How far each rewritten child link's frame sits from where the original URDF put it at
        zero joint values [m] (a measure of how much meshes and inertias move).
    link_offset_angle : ndarray, shape (n,)
        The same for the orientation [rad].
    """

    joint_names: tuple[str, ...]
    origins: Array
    axes: Array
    T_parent_0: Array
    T_n_child: Array
    link_offset_position: Array
    link_offset_angle: Array


def plan_urdf_update(
    urdf_text: str,
    robot: Robot,
    joint_names: Sequence[str],
    *,
    T_parent_0: ArrayLike | None = None,
    reference: Robot | None = None,
    file: str | None = None,
) -> UrdfJointUpdate:
    """New origins of ``joint_names`` so that the URDF chain realises ``robot``'s eq. 6-8.

    A URDF joint turns its child frame about its ``<axis>`` ``u`` through the child frame's
    origin. Kincal's joint i turns about z of frame i - 1, so the child link ``L_i`` of joint i
    is placed at

    ``T_0_Li(q) = T_0_(i-1)(q) Rz(q_i) C_i``,  ``C_i = Tz(s_i) Rz(g_i) M_i^T``

    (``Tz(q_i)`` and a free translation ``Trans(p_i)`` instead of ``Tz(s_i)`` for a prismatic
    joint), where ``M_i`` is a fixed rotation taking z to ``u``: then joint i's motion in its own
    frame is ``M_i^T Rz(q) M_i = Rot(u, q)``, exactly what the URDF does with the unchanged
    axis. The origin of joint i becomes ``O_i = C_(i-1)^-1 K_(i-1) C_i`` (``O_1 = T_parent_0
    C_1``), with ``K_i`` from :func:`constant_link_transforms`; the far end is fixed by
    ``T_n_child = K_n^-1 C_n``.

    The fix-ups ``s_i`` (or ``p_i``) and ``g_i`` only slide and turn each link frame along and
    about its own joint axis; they are chosen so that each link frame stays where the original
    URDF has it at zero joint values, measured in ``reference``'s link frame i (default: the
    robot itself), so that meshes, inertias and any child elements keep their place on the link.
    What cannot be matched is reported in ``link_offset_*``.

    Parameters
    ----------
    urdf_text : str
        The existing URDF.
    robot : Robot
        The (calibrated) model; its base and tool are not written.
    joint_names : sequence of str, length n
        URDF joints for kincal joints 1..n, in order; each joint's child link must be the next
        one's parent. Revolute/continuous URDF joints map to revolute kincal joints, prismatic to
        prismatic.
    T_parent_0 : array_like, shape (4, 4), optional
        Kincal frame 0 in the parent link of the first joint; default identity (the parent link
        is frame 0, as ``Link_0`` of the maker's ARIA URDF is). Pass ``robot.T_base_0`` if the
        parent link is the model's base (measurement) frame.
    reference : Robot, optional
        The model the original URDF was drawn from (the nominal one), for placing link frames.
    file : str, optional
        Name of the URDF for error messages.

    Raises
    ------
    InputError
        A joint is missing, of the wrong type, not chained, or its axis points against the
        model's joint axis (the URDF's joint value would be ``-q``).
    """
    joints = _read_joints(urdf_text, file)
    names = tuple(str(j) for j in joint_names)
    n = robot.n_joints
    if len(names) != n:
        raise ValueError(
            f"joint_names: expected {n} names (one per kincal joint), got {len(names)}"
        )
    if len(set(names)) != n:
        raise ValueError(f"joint_names: names must be distinct, got {list(names)}")
    ref = robot if reference is None else reference
    if ref.n_joints != n or ref.joint_types != robot.joint_types:
        raise ValueError("reference: expected a robot with the same joints as robot")
    T_P_0 = np.eye(4) if T_parent_0 is None else np.asarray(T_parent_0, dtype=np.float64)
    if T_P_0.shape != (4, 4) or not np.all(np.isfinite(T_P_0)):
        raise ValueError(f"T_parent_0: expected a finite (4, 4) transform, got {T_P_0.shape}")
    Rp = T_P_0[:3, :3]
    if not np.allclose(Rp.T @ Rp, np.eye(3), atol=1e-9) or np.linalg.det(Rp) < 0:
        raise ValueError("T_parent_0: the rotation part is not a proper rotation")
    sel: list[_UrdfJoint] = []
    for k, nm in enumerate(names):
        if nm not in joints:
            raise InputError(f"no joint named {nm!r}; joints are {', '.join(joints)}", file=file,
                             key=f"joint_names[{k}]")  # fmt: skip
        j = joints[nm]
        want = ("revolute", "continuous") if robot.joint_types[k] == "revolute" else ("prismatic",)
        if j.type not in want:
            raise InputError(
                f"URDF joint {nm!r} is {j.type!r} but kincal joint {k + 1} is "
                f"{robot.joint_types[k]}; expected type {' or '.join(want)}",
                file=file, key=f"joint_names[{k}]",
            )  # fmt: skip
        if sel and sel[-1].child != j.parent:
            raise InputError(
                f"joints are not a chain: {sel[-1].name!r} ends at link {sel[-1].child!r} but "
                f"{nm!r} starts at {j.parent!r}",
                file=file, key=f"joint_names[{k}]",
            )  # fmt: skip
        sel.append(j)

    K = constant_link_transforms(robot)
    K_ref = constant_link_transforms(ref)
    # original link frames at zero joint values, in the parent link P
    T_P_L_orig = np.zeros((n, 4, 4))
    acc = np.eye(4)
    for k, j in enumerate(sel):
        acc = acc @ j.origin
        T_P_L_orig[k] = acc
    origins = np.zeros((n, 4, 4))
    offs_p = np.zeros(n)
    offs_a = np.zeros(n)
    T_P_frame_ref = T_P_0.copy()  # reference frame k-1 in P at q = 0, then frame k
    prev = T_P_0.copy()  # C_(k-1)^-1 K_(k-1), or T_parent_0 for k = 0
    C = np.eye(4)
    for k, j in enumerate(sel):
        T_P_frame_ref = T_P_frame_ref @ K_ref[k]  # reference frame k at q = 0
        # the wanted C_k: the original link frame, seen from reference frame k, carried to this
        # robot's frame k and expressed relative to its frame k-1 turned by joint k (K_k)
        Y = K[k] @ invert_transform(T_P_frame_ref) @ T_P_L_orig[k]
        M = matrix_z_to_vector(j.axis)
        W = Y[:3, :3] @ M
        g = math.atan2(W[1, 0] - W[0, 1], W[0, 0] + W[1, 1])
        C = np.eye(4)
        C[:3, :3] = rot_z(g) @ M.T
        if robot.joint_types[k] == "revolute":
            C[2, 3] = Y[2, 3]
        else:
            C[:3, 3] = Y[:3, 3]
        angle = rotation_angle(C[:3, :3].T @ Y[:3, :3])
        if angle > 0.5 * np.pi:
            raise InputError(
                f"URDF joint {j.name!r} turns about {j.axis.tolist()} in its frame, which points "
                f"against kincal joint {k + 1}'s axis z{k} at zero joint values "
                f"({math.degrees(angle):.1f} deg > 90 deg apart): the URDF's joint value would be "
                "-q, or the URDF does not describe this model. Flip the <axis> or the model.",
                file=file, key=f"joint_names[{k}]",
            )  # fmt: skip
        offs_a[k] = angle
        offs_p[k] = float(np.linalg.norm(Y[:3, 3] - C[:3, 3]))
        origins[k] = prev @ C
        prev = invert_transform(C) @ K[k]
    return UrdfJointUpdate(
        joint_names=names, origins=origins, axes=np.array([j.axis for j in sel]),
        T_parent_0=T_P_0.copy(), T_n_child=invert_transform(K[n - 1]) @ C,
        link_offset_position=offs_p, link_offset_angle=offs_a,
    )  # fmt: skip


# -- surgical text edit ---------------------------------------------------------------------
_MASK_RE = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>|<!DOCTYPE(?:[^>\[]|\[.*?\])*>",
                      re.S)  # fmt: skip
_TAG_RE = re.compile(r"<(/?)([A-Za-z_][\w.:-]*)((?:[^>\"']|\"[^\"]*\"|'[^']*')*?)(/?)>")
_NAME_RE = re.compile(r"""\bname\s*=\s*(["'])(.*?)\1""", re.S)


def _masked(text: str) -> str:
    return _MASK_RE.sub(lambda m: " " * len(m.group(0)), text)


@dataclass
class _Span:
    start: int
    end: int


def _locate(text: str) -> tuple[int, dict[str, tuple[_Span, _Span | None]]]:
    """Start of ``<robot``, and for each top-level joint: its start tag and its direct origin."""
    masked = _masked(text)
    depth = 0
    robot_start = -1
    found: dict[str, tuple[_Span, _Span | None]] = {}
    current: str | None = None
    for m in _TAG_RE.finditer(masked):
        closing, tag, attrs, empty = m.group(1), m.group(2), m.group(3), m.group(4)
        if closing:
            depth -= 1
            if depth == 1 and tag == "joint":
                current = None
            continue
        if depth == 0 and tag == "robot":
            robot_start = m.start()
        if depth == 1 and tag == "joint":
            nm = _NAME_RE.search(attrs)
            if nm is not None:
                name = _unescape(nm.group(2))
                found[name] = (_Span(m.start(), m.end()), None)
                current = None if empty else name
        elif depth == 2 and tag == "origin" and current is not None:
            found[current] = (found[current][0], _Span(m.start(), m.end()))
        if not empty:
            depth += 1
    return robot_start, found


def _unescape(s: str) -> str:
    return (s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", '"')
            .replace("&apos;", "'").replace("&amp;", "&"))  # fmt: skip


def _set_attr(tag: str, name: str, value: str) -> str:
    pat = re.compile(rf"""(\s{name}\s*=\s*)(["'])(.*?)\2""", re.S)
    m = pat.search(tag)
    if m is not None:
        return tag[: m.start(3)] + value + tag[m.end(3) :]
    end = len(tag) - (2 if tag.endswith("/>") else 1)
    return f'{tag[:end].rstrip()} {name}="{value}"{tag[end:]}'


def update_urdf_joints(
    urdf_text: str,
    robot: Robot,
    joint_names: Sequence[str],
    *,
    T_parent_0: ArrayLike | None = None,
    reference: Robot | None = None,
    provenance: Mapping[str, Any] | None = None,
    file: str | None = None,
) -> str:
    """Rewrite the ``<origin>`` of the named joints of an existing URDF with ``robot``'s values.

    Only the ``xyz`` and ``rpy`` attributes of the named joints' own ``<origin>`` elements change
    (an origin is added to a joint that has none); every other byte of the file (links, meshes,
    inertias, axes, limits, other joints, formatting) is kept, and a
    ``<!-- kincal provenance -->`` comment is put before ``<robot>`` (replacing an earlier one).
    The new origins and the fixed transforms at both ends of the chain are those of
    :func:`plan_urdf_update`; see its documentation and ``docs/export.md``.

    Parameters
    ----------
    urdf_text : str
    robot : Robot
    joint_names : sequence of str
        The URDF joints of kincal joints 1..n, in order (``Joint_1 .. Joint_6`` for ARIA).
    T_parent_0, reference, file
        As in :func:`plan_urdf_update`.
    provenance : mapping, optional
        Default :func:`kincal.io.provenance.provenance_record` of the robot.

    Returns
    -------
    str
        The new URDF text.
    """
    plan = plan_urdf_update(urdf_text, robot, joint_names, T_parent_0=T_parent_0,
                            reference=reference, file=file)  # fmt: skip
    robot_start, located = _locate(urdf_text)
    if robot_start < 0:
        raise InputError("no <robot> element found", file=file)
    edits: list[tuple[int, int, str]] = []
    for k, name in enumerate(plan.joint_names):
        if name not in located:
            raise InputError(f"cannot locate the text of joint {name!r}", file=file)
        start_tag, origin = located[name]
        xyz, rpy = _origin_values(plan.origins[k])
        if origin is None:
            edits.append((start_tag.end, start_tag.end, f'<origin xyz="{xyz}" rpy="{rpy}"/>'))
        else:
            tag = urdf_text[origin.start : origin.end]
            tag = _set_attr(_set_attr(tag, "xyz", xyz), "rpy", rpy)
            edits.append((origin.start, origin.end, tag))
    prov = dict(_default_provenance(robot) if provenance is None else provenance)
    prov.setdefault("rewritten_joints", ", ".join(plan.joint_names))
    comment = _provenance_comment(prov)
    old = re.search(rf"<!-- {_PROVENANCE_TAG}\b.*?-->\n?", urdf_text, re.S)
    if old is not None:
        edits.append((old.start(), old.end(), comment + "\n"))
    else:
        edits.append((robot_start, robot_start, comment + "\n"))
    out = urdf_text
    for a, b, new in sorted(edits, key=lambda e: e[0], reverse=True):
        out = out[:a] + new + out[b:]
    return out


def update_urdf_file(
    path: str | os.PathLike[str],
    robot: Robot,
    joint_names: Sequence[str],
    *,
    out: str | os.PathLike[str] | None = None,
    T_parent_0: ArrayLike | None = None,
    reference: Robot | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> Path | None:
    """:func:`update_urdf_joints` on a file, written atomically.

    With ``out`` None (or equal to ``path``) the file is rewritten in place after its original
    text has been saved next to it as ``<name>.bak`` (``.bak.1``, ``.bak.2``, ... when that
    exists, so an earlier backup is never overwritten). Returns the backup's path, or None when
    writing to a different ``out``.
    """
    src = Path(path)
    try:
        # bytes decoded as they are: line endings (CRLF in the maker's file) are kept
        text = src.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read URDF: {exc.strerror}", file=str(src)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc.reason}", file=str(src)) from None
    new = update_urdf_joints(text, robot, joint_names, T_parent_0=T_parent_0, reference=reference,
                             provenance=provenance, file=str(src))  # fmt: skip
    dst = src if out is None else Path(out)
    if dst.resolve() != src.resolve():
        write_text(dst, new)
        return None
    backup = src.with_name(src.name + ".bak")
    k = 0
    while backup.exists():
        k += 1
        backup = src.with_name(f"{src.name}.bak.{k}")
    write_text(backup, text)
    write_text(src, new)
    return backup
