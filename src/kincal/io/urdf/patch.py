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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._files import write_text
from kincal.errors import InputError
from kincal.io.provenance import provenance_record
from kincal.io.urdf.export import (
    PROVENANCE_TAG,
    constant_link_transforms,
    origin_text,
    provenance_comment,
)
from kincal.io.urdf.parse import UrdfJoint, read_joints
from kincal.model import Robot
from kincal.spatial import (
    invert_transform,
    matrix_z_to_vector,
    rot_z,
    rotation_angle,
)

__all__ = ["UrdfJointUpdate", "plan_urdf_update", "update_urdf_file", "update_urdf_joints"]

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
    T_P_0 = np.eye(4) if T_parent_0 is None else np.asarray(T_parent_0, dtype=np.float64)
    if T_P_0.shape != (4, 4) or not np.all(np.isfinite(T_P_0)):
        raise ValueError(f"T_parent_0: expected a finite (4, 4) transform, got {T_P_0.shape}")
    Rp = T_P_0[:3, :3]
    if not np.allclose(Rp.T @ Rp, np.eye(3), atol=1e-9) or np.linalg.det(Rp) < 0:
        raise ValueError("T_parent_0: the rotation part is not a proper rotation")
    sel: list[UrdfJoint] = []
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
        xyz, rpy = origin_text(plan.origins[k])
        if origin is None:
            edits.append((start_tag.end, start_tag.end, f'<origin xyz="{xyz}" rpy="{rpy}"/>'))
        else:
            tag = urdf_text[origin.start : origin.end]
            tag = _set_attr(_set_attr(tag, "xyz", xyz), "rpy", rpy)
            edits.append((origin.start, origin.end, tag))
    prov = dict(provenance_record(robot) if provenance is None else provenance)
    prov.setdefault("rewritten_joints", ", ".join(plan.joint_names))
    comment = provenance_comment(prov)
    old = re.search(rf"<!-- {PROVENANCE_TAG}\b.*?-->\n?", urdf_text, re.S)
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
