"""Calibrated joint origins written into an existing URDF (the maker's file), byte for byte.

:func:`update_urdf_joints` rewrites the origins of named joints of an existing URDF whose joint
axes need not be z (the maker's ARIA URDF), with per-joint frame fix-ups described in
:func:`plan_urdf_update` and in ``docs/export.md``; every other byte is kept. The constant parts
``K_i`` of paper eq. 8 are those of :func:`kincal.io.urdf.export.constant_link_transforms`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._files import write_files, write_text
from kincal.errors import InputError
from kincal.io.provenance import provenance_record
from kincal.io.urdf.export import (
    PROVENANCE_TAG,
    ExportCheckError,
    check_joint_values,
    constant_link_transforms,
    origin_text,
    provenance_comment,
    require_fk_match,
    urdf_chain_poses,
)
from kincal.io.urdf.importer import import_urdf_text
from kincal.io.urdf.parse import UrdfJoint, read_joints, read_urdf_text
from kincal.kinematics import forward_kinematics, link_frames
from kincal.model import Robot
from kincal.spatial import (
    invert_transform,
    matrix_z_to_vector,
    rot_z,
    rotation_angle,
)

__all__ = [
    "TOOL_ON_CHILD_TOL",
    "ImportedChain",
    "UrdfJointUpdate",
    "check_urdf_update",
    "imported_chain",
    "plan_urdf_update",
    "update_urdf_file",
    "update_urdf_joints",
]

Array = NDArray[np.float64]


# -- planning the rewrite -------------------------------------------------------------------
@dataclass(frozen=True)
class UrdfJointUpdate:
    """New origins for named joints of an existing URDF, and how its frames relate to kincal's.

    After the rewrite, with URDF joint values equal to kincal's ``q`` [rad, m], the URDF chain
    from the parent link ``P`` of the first named joint to the child link ``C`` of the last one
    is

    ``T_P_C(q) = T_parent_0 @ T_0_n(q) @ T_n_child``,

    where ``T_0_n(q) = A_1(q_1) ... A_n(q_n)`` is kincal's chain from frame 0 to frame n
    (``link_frames(robot, q)[:, -1]`` is ``T_base_0 @ T_0_n``). From ``base_link`` to
    ``tool_link`` it is ``T_link_0 @ T_0_n(q) @ T_n_child @ (fixed joints to tool_link)``, which
    is the model's ``T_base_tool(q)`` when the plan writes the base and the tool
    (``writes_base`` and ``tool_joint``).

    Attributes
    ----------
    joint_names : tuple of str
        The rewritten URDF joints, in chain order.
    origins : ndarray, shape (n, 4, 4)
        The new ``<origin>`` of each joint (child frame at zero in the parent link) [m].
    axes : ndarray, shape (n, 3)
        Each joint's (unchanged, normalised) ``<axis>`` in its own frame.
    T_parent_0 : ndarray, shape (4, 4)
        Kincal frame 0 in the parent link ``P``.
    T_n_child : ndarray, shape (4, 4)
        The child link ``C`` in kincal frame n (the fix-up at the far end).
    link_offset_position : ndarray, shape (n,)
        How far each rewritten child link's frame sits from where the original URDF put it at
        zero joint values [m] (a measure of how much meshes and inertias move).
    link_offset_angle : ndarray, shape (n,)
        The same for the orientation [rad].
    base_link : str
        The link the chain starts from (``P`` unless a ``base_link`` was given).
    T_link_0 : ndarray, shape (4, 4)
        Kincal frame 0 in ``base_link`` (``robot.T_base_0`` when the base is written).
    writes_base : bool
        True when ``base_link`` is the model's base frame (``T_link_0 = T_base_0``).
    tool_link : str
        The link the chain ends at (``C`` unless a ``tool_link`` was given).
    writes_tool : bool
        True when ``tool_link`` is the model's tool frame (``T_n_child`` and the fixed joints
        after it make ``T_n_tool``).
    tool_joint : str or None
        The fixed joint whose origin now holds the model's tool frame (the last fixed joint
        before ``tool_link``); None when the tool is not written or ``tool_link`` is ``C``.
    tool_origin : ndarray, shape (4, 4) or None
        Its new ``<origin>``.
    """

    joint_names: tuple[str, ...]
    origins: Array
    axes: Array
    T_parent_0: Array
    T_n_child: Array
    link_offset_position: Array
    link_offset_angle: Array
    base_link: str = ""
    T_link_0: Array = field(default_factory=lambda: np.eye(4))
    writes_base: bool = False
    tool_link: str = ""
    writes_tool: bool = False
    tool_joint: str | None = None
    tool_origin: Array | None = None

    @property
    def rewritten(self) -> tuple[str, ...]:
        """Every joint whose origin the rewrite changes (the tool joint last)."""
        return self.joint_names + (() if self.tool_joint is None else (self.tool_joint,))


#: how far [m, rad] the model's tool frame may be from the last joint's child link when no
#: fixed joint follows it to hold the tool
TOOL_ON_CHILD_TOL = 1e-12


def _fixed_path(joints: Mapping[str, UrdfJoint], top: str, bottom: str) -> list[UrdfJoint] | str:
    """The joints from link ``top`` down to link ``bottom`` if all are fixed, else a reason."""
    by_child: dict[str, UrdfJoint] = {}
    for j in joints.values():
        by_child.setdefault(j.child, j)
    path: list[UrdfJoint] = []
    link = bottom
    while link != top:
        if link not in by_child or len(path) > len(joints):
            return "no path"
        j = by_child[link]
        if j.type != "fixed":
            return f"movable joint {j.name!r} lies between them"
        path.append(j)
        link = j.parent
    return path[::-1]


def _product(path: Sequence[UrdfJoint]) -> Array:
    T = np.eye(4)
    for j in path:
        T = T @ j.origin
    return T


@dataclass(frozen=True)
class ImportedChain:
    """Where a model imported by :func:`kincal.io.urdf.import_urdf` sits in its URDF.

    Read from ``metadata["urdf"]``: the movable joints (kincal joints 1..n), the base link (the
    model's base frame), the tip link and the tool link (the model's tool frame).
    """

    joints: tuple[str, ...]
    base_link: str
    tip_link: str
    tool_link: str


def imported_chain(robot: Robot) -> ImportedChain | None:
    """The URDF chain ``robot`` was imported from (``metadata["urdf"]``), or None."""
    meta = robot.metadata.get("urdf")
    if not isinstance(meta, Mapping):
        return None
    joints = meta.get("joints")
    links = [meta.get(k) for k in ("base_link", "tip_link", "tool_link")]
    if not (isinstance(joints, Sequence) and not isinstance(joints, str)
            and all(isinstance(x, str) and x for x in [*joints, *links])):  # fmt: skip
        return None
    if len(joints) != robot.n_joints:
        return None
    return ImportedChain(tuple(str(j) for j in joints), *(str(x) for x in links))


def _resolve(
    urdf_text: str,
    robot: Robot,
    joint_names: Sequence[str] | None,
    T_parent_0: ArrayLike | None,
    base_link: str | None,
    tool_link: str | None,
    reference: Robot | None,
    file: str | None,
) -> tuple[Sequence[str], str | None, str | None, Robot | None]:
    """Joint names, base and tool links and reference, from the metadata where not given."""
    chain = imported_chain(robot)
    if chain is None or T_parent_0 is not None:
        if joint_names is None:
            raise ValueError(
                "joint_names: the model has no metadata.urdf (it was not made by kincal import "
                "urdf), so the URDF joints of kincal joints 1..n must be named"
            )
        return joint_names, base_link, tool_link, reference
    names = chain.joints if joint_names is None else joint_names
    base = chain.base_link if base_link is None else base_link
    tool = chain.tool_link if tool_link is None else tool_link
    if (reference is None and tuple(names) == chain.joints and base == chain.base_link
            and tool == chain.tool_link):  # fmt: skip
        # the nominal model of this very file: link frames keep their place on the links
        reference = import_urdf_text(urdf_text, base=base, tip=chain.tip_link, tool=tool,
                                     file=file)  # fmt: skip
        if reference.joint_types != robot.joint_types:
            reference = None
    return names, base, tool, reference


def plan_urdf_update(
    urdf_text: str,
    robot: Robot,
    joint_names: Sequence[str] | None = None,
    *,
    T_parent_0: ArrayLike | None = None,
    base_link: str | None = None,
    tool_link: str | None = None,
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
    axis. The origin of joint i becomes ``O_i = F_i^-1 C_(i-1)^-1 K_(i-1) C_i``
    (``O_1 = F_1^-1 T_link_0 C_1``), with ``K_i`` from :func:`constant_link_transforms` and
    ``F_i`` the (kept) fixed joints just before joint i; the far end is fixed by
    ``T_n_child = K_n^-1 C_n``. With ``tool_link``, the last fixed joint before it gets the
    origin that makes the chain end in the model's tool frame.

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
        The (calibrated) model.
    joint_names : sequence of str, length n, optional
        URDF joints for kincal joints 1..n, in order (default: those of ``metadata["urdf"]``
        of a model made by :func:`kincal.io.urdf.import_urdf`); between one joint's child link and the
        next one's parent there may only be fixed joints (kept as they are). Revolute/continuous
        URDF joints map to revolute kincal joints, prismatic to prismatic.
    T_parent_0 : array_like, shape (4, 4), optional
        Without ``base_link``: kincal frame 0 in the parent link of the first joint; default
        identity (the parent link is frame 0, as ``Link_0`` of the maker's ARIA URDF is).
    base_link : str, optional
        The link that is the model's base frame (``kincal import urdf --base``): frame 0 is put
        at ``robot.T_base_0`` in it, across any fixed joints before the first named joint. Not
        together with ``T_parent_0``.
    tool_link : str, optional
        The link that is the model's tool frame (``--tool``, else ``--tip``): reached from the
        last joint's child over fixed joints only, the last of which is rewritten to hold
        ``robot.T_n_tool``; with no fixed joint (``tool_link`` is that child) the tool frame must
        already lie there (:data:`TOOL_ON_CHILD_TOL`), the child link is placed on it.
    reference : Robot, optional
        The model the original URDF was drawn from (the nominal one), for placing link frames.
    file : str, optional
        Name of the URDF for error messages.

    For a model made by :func:`kincal.io.urdf.import_urdf` (``metadata["urdf"]``, see
    :func:`imported_chain`) and no ``T_parent_0``, the joints, ``base_link`` and ``tool_link``
    not given are the imported ones, and ``reference`` defaults to ``urdf_text`` imported again
    with the same links, so the base and the tool are written and every link frame keeps its
    place relative to its joint.

    Raises
    ------
    InputError
        A joint is missing, of the wrong type, not chained, or its axis points against the
        model's joint axis (the URDF's joint value would be ``-q``); ``base_link`` or
        ``tool_link`` not connected to the chain over fixed joints; a tool frame that cannot be
        written (no fixed joint and not on the last joint's child link).
    """
    joint_names, base_link, tool_link, reference = _resolve(
        urdf_text, robot, joint_names, T_parent_0, base_link, tool_link, reference, file
    )
    joints = read_joints(urdf_text, file)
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
    if base_link is not None and T_parent_0 is not None:
        raise ValueError("T_parent_0: not together with base_link (frame 0 is robot.T_base_0)")
    T_P_0 = np.eye(4) if T_parent_0 is None else np.asarray(T_parent_0, dtype=np.float64)
    if T_P_0.shape != (4, 4) or not np.all(np.isfinite(T_P_0)):
        raise ValueError(f"T_parent_0: expected a finite (4, 4) transform, got {T_P_0.shape}")
    Rp = T_P_0[:3, :3]
    if not np.allclose(Rp.T @ Rp, np.eye(3), atol=1e-9) or np.linalg.det(Rp) < 0:
        raise ValueError("T_parent_0: the rotation part is not a proper rotation")
    sel: list[UrdfJoint] = []
    fixed_before: list[Array] = []  # F_k: the fixed joints between joint k - 1 and joint k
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
        if sel:
            between = _fixed_path(joints, sel[-1].child, j.parent)
            if isinstance(between, str):
                raise InputError(
                    f"joints are not a chain: {sel[-1].name!r} ends at link {sel[-1].child!r} "
                    f"but {nm!r} starts at {j.parent!r} ({between})",
                    file=file, key=f"joint_names[{k}]",
                )  # fmt: skip
            fixed_before.append(_product(between))
        elif base_link is not None:
            head = _fixed_path(joints, base_link, j.parent)
            if isinstance(head, str):
                raise InputError(
                    f"base link {base_link!r} must lead to joint {nm!r}'s parent link "
                    f"{j.parent!r} over fixed joints only ({head})", file=file, key="base_link",
                )  # fmt: skip
            fixed_before.append(_product(head))
        else:
            fixed_before.append(np.eye(4))
        sel.append(j)
    tail: list[UrdfJoint] = []
    if tool_link is not None:
        found = _fixed_path(joints, sel[-1].child, tool_link)
        if isinstance(found, str):
            raise InputError(
                f"tool link {tool_link!r} must be reached from joint {sel[-1].name!r}'s child "
                f"link {sel[-1].child!r} over fixed joints only ({found})",
                file=file, key="tool_link",
            )  # fmt: skip
        tail = found

    # frame 0 in the first link of the chain: the model's base (written), or T_parent_0 in P
    T_B_0 = robot.T_base_0 if base_link is not None else T_P_0
    K = constant_link_transforms(robot)
    K_ref = constant_link_transforms(ref)
    # original link frames at zero joint values, in the first link of the chain
    T_B_L_orig = np.zeros((n, 4, 4))
    acc = np.eye(4)
    for k, j in enumerate(sel):
        acc = acc @ fixed_before[k] @ j.origin
        T_B_L_orig[k] = acc
    origins = np.zeros((n, 4, 4))
    offs_p = np.zeros(n)
    offs_a = np.zeros(n)
    # reference frame k-1 in the first link at q = 0, then frame k
    T_B_frame_ref = (ref.T_base_0 if base_link is not None else T_P_0).copy()
    prev = T_B_0.copy()  # C_(k-1)^-1 K_(k-1), or T_link_0 for k = 0
    C = np.eye(4)
    for k, j in enumerate(sel):
        T_B_frame_ref = T_B_frame_ref @ K_ref[k]  # reference frame k at q = 0
        # the wanted C_k: the original link frame, seen from reference frame k, carried to this
        # robot's frame k and expressed relative to its frame k-1 turned by joint k (K_k)
        Y = K[k] @ invert_transform(T_B_frame_ref) @ T_B_L_orig[k]
        tool_is_child = k == n - 1 and tool_link is not None and not tail
        if tool_is_child:
            # no fixed joint to hold the tool: the child link is the tool frame itself
            Y = K[k] @ robot.T_n_tool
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
        if angle > 0.5 * np.pi and not tool_is_child:  # (a tool off the axis: refused below)
            raise InputError(
                f"URDF joint {j.name!r} turns about {j.axis.tolist()} in its frame, which points "
                f"against kincal joint {k + 1}'s axis z{k} at zero joint values "
                f"({math.degrees(angle):.1f} deg > 90 deg apart): the URDF's joint value would be "
                "-q, or the URDF does not describe this model. Flip the <axis> or the model.",
                file=file, key=f"joint_names[{k}]",
            )  # fmt: skip
        offs_a[k] = angle
        offs_p[k] = float(np.linalg.norm(Y[:3, 3] - C[:3, 3]))
        origins[k] = invert_transform(fixed_before[k]) @ prev @ C
        prev = invert_transform(C) @ K[k]
    T_n_child = invert_transform(K[n - 1]) @ C
    tool_joint: str | None = None
    tool_origin: Array | None = None
    if tool_link is not None and tail:
        # T_n_child F_tail = T_n_tool, F_tail = (kept fixed joints) @ (the new last origin)
        tool_joint = tail[-1].name
        tool_origin = (invert_transform(_product(tail[:-1])) @ invert_transform(T_n_child)
                       @ robot.T_n_tool)  # fmt: skip
    elif tool_link is not None and (offs_p[-1] > TOOL_ON_CHILD_TOL
                                    or offs_a[-1] > TOOL_ON_CHILD_TOL):  # fmt: skip
        raise InputError(
            f"the model's tool frame is {offs_p[-1] * 1e3:.6g} mm / "
            f"{math.degrees(offs_a[-1]):.6g} deg away from joint {sel[-1].name!r}'s axis, and "
            f"tool link {tool_link!r} is that joint's child with no fixed joint after it to "
            "hold the tool: add a fixed tool joint to the URDF (or import with --tool LINK of a "
            "link fixed to the tip)", file=file, key="tool_link",
        )  # fmt: skip
    return UrdfJointUpdate(
        joint_names=names, origins=origins, axes=np.array([j.axis for j in sel]),
        T_parent_0=invert_transform(fixed_before[0]) @ T_B_0, T_n_child=T_n_child,
        link_offset_position=offs_p, link_offset_angle=offs_a,
        base_link=base_link if base_link is not None else sel[0].parent, T_link_0=T_B_0.copy(),
        writes_base=base_link is not None,
        tool_link=tool_link if tool_link is not None else sel[-1].child,
        writes_tool=tool_link is not None, tool_joint=tool_joint, tool_origin=tool_origin,
    )  # fmt: skip


def check_urdf_update(
    urdf_text: str, robot: Robot, plan: UrdfJointUpdate, *, file: str | None = None
) -> tuple[float, float]:
    """Read back a rewritten URDF; raise unless its chain is the model's.

    The chain ``plan.base_link`` -> ``plan.tool_link`` of ``urdf_text`` (read by
    :func:`kincal.io.urdf.export.urdf_chain_poses`, straight from the XML) is compared on
    :func:`~kincal.io.urdf.export.check_joint_values` with what the model says it is:
    ``T_link_0 T_base_0^-1 T_base_tool(q)`` when the tool is written (``T_base_tool(q)`` itself
    when the base is too), else ``T_link_0 T_0_n(q) T_n_child``. Returns the largest position
    [m] and angle [rad] deviation.

    Raises
    ------
    ExportCheckError
        A deviation above :data:`~kincal.io.urdf.export.EXPORT_CHECK_TOL`, or a text that does
        not read back.
    """
    q = check_joint_values(robot)
    try:
        T_out = urdf_chain_poses(urdf_text, plan.base_link, plan.tool_link,
                                 dict(zip(plan.joint_names, q.T, strict=True)), file=file)  # fmt: skip
    except InputError as exc:
        raise ExportCheckError(f"URDF self-check: the rewritten text does not read back ({exc}); "
                               "nothing written") from None  # fmt: skip
    T_0_base = invert_transform(robot.T_base_0)
    if plan.writes_tool:
        # the URDF carries the rigid geometry only (no joint compliance): undeflected
        T_model = plan.T_link_0 @ T_0_base @ forward_kinematics(robot, q, deflection=False)
    else:
        F = link_frames(robot, q, deflection=False)
        T_model = plan.T_link_0 @ T_0_base @ F[:, -1] @ plan.T_n_child
    return require_fk_match("URDF --into", T_out, T_model, q.shape[0])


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
    joint_names: Sequence[str] | None = None,
    *,
    T_parent_0: ArrayLike | None = None,
    base_link: str | None = None,
    tool_link: str | None = None,
    reference: Robot | None = None,
    provenance: Mapping[str, Any] | None = None,
    file: str | None = None,
    check: bool = True,
) -> str:
    """Rewrite the ``<origin>`` of the named joints of an existing URDF with ``robot``'s values.

    Only the ``xyz`` and ``rpy`` attributes of the named joints' own ``<origin>`` elements (and
    of the fixed tool joint, when the tool is written) change (an origin is added to a joint
    that has none); every other byte of the file (links, meshes, inertias, axes, limits, other
    joints, formatting) is kept, and a ``<!-- kincal provenance -->`` comment is put before
    ``<robot>`` (replacing an earlier one). The new origins and the fixed transforms at both
    ends of the chain are those of :func:`plan_urdf_update`; see its documentation and
    ``docs/export.md``.

    Parameters
    ----------
    urdf_text : str
    robot : Robot
    joint_names : sequence of str, optional
        The URDF joints of kincal joints 1..n, in order (``Joint_1 .. Joint_6`` for ARIA);
        default those of an imported model's ``metadata["urdf"]``.
    T_parent_0, base_link, tool_link, reference, file
        As in :func:`plan_urdf_update`.
    provenance : mapping, optional
        Default :func:`kincal.io.provenance.provenance_record` of the robot.
    check : bool
        Read the new text back and compare its FK with the model's
        (:func:`check_urdf_update`); :class:`~kincal.io.urdf.export.ExportCheckError` if
        they differ.

    Returns
    -------
    str
        The new URDF text.
    """
    plan = plan_urdf_update(urdf_text, robot, joint_names, T_parent_0=T_parent_0,
                            base_link=base_link, tool_link=tool_link, reference=reference,
                            file=file)  # fmt: skip
    robot_start, located = _locate(urdf_text)
    if robot_start < 0:
        raise InputError("no <robot> element found", file=file)
    new_origins = list(plan.origins)
    if plan.tool_origin is not None:
        new_origins.append(plan.tool_origin)
    edits: list[tuple[int, int, str]] = []
    for name, T in zip(plan.rewritten, new_origins, strict=True):
        if name not in located:
            raise InputError(f"cannot locate the text of joint {name!r}", file=file)
        start_tag, origin = located[name]
        xyz, rpy = origin_text(T)
        if origin is None:
            edits.append((start_tag.end, start_tag.end, f'<origin xyz="{xyz}" rpy="{rpy}"/>'))
        else:
            tag = urdf_text[origin.start : origin.end]
            tag = _set_attr(_set_attr(tag, "xyz", xyz), "rpy", rpy)
            edits.append((origin.start, origin.end, tag))
    prov = dict(provenance_record(robot) if provenance is None else provenance)
    prov.setdefault("rewritten_joints", ", ".join(plan.rewritten))
    if plan.writes_base:
        prov.setdefault("base_link", plan.base_link)
    if plan.writes_tool:
        prov.setdefault("tool_link", plan.tool_link)
    comment = provenance_comment(prov)
    old = re.search(rf"<!-- {PROVENANCE_TAG}\b.*?-->\n?", urdf_text, re.S)
    if old is not None:
        edits.append((old.start(), old.end(), comment + "\n"))
    else:
        edits.append((robot_start, robot_start, comment + "\n"))
    out = urdf_text
    for a, b, new in sorted(edits, key=lambda e: e[0], reverse=True):
        out = out[:a] + new + out[b:]
    if check:
        check_urdf_update(out, robot, plan, file=file)
    return out


def update_urdf_file(
    path: str | os.PathLike[str],
    robot: Robot,
    joint_names: Sequence[str] | None = None,
    *,
    out: str | os.PathLike[str] | None = None,
    T_parent_0: ArrayLike | None = None,
    base_link: str | None = None,
    tool_link: str | None = None,
    reference: Robot | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> Path | None:
    """:func:`update_urdf_joints` on a file, checked, then written atomically.

    The new text is read back (:func:`check_urdf_update`) before anything is written; if its FK
    differs from the model's, :class:`~kincal.io.urdf.export.ExportCheckError` is raised and
    no file is touched. With ``out`` None (or equal to ``path``) the file is rewritten in place
    and its original text saved next to it as ``<name>.bak`` (``.bak.1``, ``.bak.2``, ... when
    that exists, so an earlier backup is never overwritten), both as one set
    (:func:`kincal._files.write_files`: both new or, after an error, neither). Returns the
    backup's path, or None when writing to a different ``out``.
    """
    src = Path(path)
    text = read_urdf_text(src)  # line endings (CRLF in the maker's file) are kept
    kw: dict[str, Any] = {"T_parent_0": T_parent_0, "base_link": base_link,
                          "tool_link": tool_link, "reference": reference, "file": str(src)}  # fmt: skip
    new = update_urdf_joints(text, robot, joint_names, provenance=provenance, check=False, **kw)
    check_urdf_update(new, robot, plan_urdf_update(text, robot, joint_names, **kw), file=str(src))
    dst = src if out is None else Path(out)
    if dst.resolve() != src.resolve():
        write_text(dst, new)
        return None
    backup = src.with_name(src.name + ".bak")
    k = 0
    while backup.exists():
        k += 1
        backup = src.with_name(f"{src.name}.bak.{k}")
    write_files([(backup, text), (src, new)])
    return backup
