"""Reading URDF XML: joints (type, parent and child links, origin, axis, limits, mimic) and links.

Only what kinematics needs is read; meshes (``package://`` references), inertias, collision and
visual elements are ignored, so a URDF loads without its mesh files. Numbers are read as
written (``float()`` of the attribute text: ``1.57079632679`` stays that number, it is not
snapped to pi/2). Origins are ``T_parent_child = Trans(xyz) Rz(y) Ry(p) Rx(r)`` (URDF's
fixed-axis ``rpy``, kincal's ``rpy_zyx``); axes are normalised, default ``1 0 0``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kincal.errors import InputError
from kincal.spatial import transform_from_xyz_rpy

__all__ = [
    "MOVABLE_TYPES",
    "UrdfJoint",
    "UrdfModel",
    "parse_urdf",
    "read_joints",
    "read_urdf_text",
]

Array = NDArray[np.float64]

#: joint types that move (one degree of freedom); ``fixed`` does not, ``floating``/``planar``
#: have several and cannot be part of a serial chain model
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` of a URDF.

    Attributes
    ----------
    name, type, parent, child : str
        The joint's name, type and its parent and child link names.
    origin : ndarray, shape (4, 4)
        ``T_parent_child`` at zero joint value [m].
    axis : ndarray, shape (3,)
        The unit joint axis in the child (joint) frame (zero for fixed joints given ``0 0 0``).
    lower, upper : float or None
        ``<limit lower= upper=>`` [rad or m], None when absent.
    mimic : str or None
        The joint this one mimics (``<mimic joint=...>``), None when it is independent.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: Array
    axis: Array
    lower: float | None = None
    upper: float | None = None
    mimic: str | None = None


@dataclass(frozen=True)
class UrdfModel:
    """The kinematic content of a URDF: its name, its links and its joints (by name, in file order)."""

    name: str
    links: tuple[str, ...]
    joints: dict[str, UrdfJoint]


def _parse_floats(text: str | None, default: str, size: int, where: str, file: str | None) -> Array:
    raw = default if text is None else text
    try:
        vals = np.array([float(t) for t in raw.split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"expected {size} numbers, got {raw!r}", file=file, key=where) from None
    if vals.shape != (size,) or not np.all(np.isfinite(vals)):
        raise InputError(f"expected {size} finite numbers, got {raw!r}", file=file, key=where)
    return vals


def _parse_limit(text: str | None, where: str, file: str | None) -> float | None:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"expected a number, got {text!r}", file=file, key=where) from None
    if not np.isfinite(v):
        raise InputError(f"expected a finite number, got {text!r}", file=file, key=where)
    return v


def parse_urdf(urdf_text: str, file: str | None = None) -> UrdfModel:
    """The links and joints of a URDF text.

    Raises
    ------
    InputError
        Not XML, no ``<robot>`` root, a joint without name, parent or child, a malformed
        number, or a zero axis on a movable joint (naming the joint and ``file``).
    """
    try:
        root = ET.fromstring(urdf_text.encode("utf-8"))
    except ET.ParseError as exc:
        raise InputError(f"not valid XML: {exc}", file=file) from None
    if root.tag != "robot":
        raise InputError(f"expected a <robot> root element, got <{root.tag}>", file=file)
    links = tuple(str(el.get("name")) for el in root.findall("link") if el.get("name"))
    joints: dict[str, UrdfJoint] = {}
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
        xyz = _parse_floats(None if o is None else o.get("xyz"), "0 0 0", 3,
                            f"{where} origin xyz", file)  # fmt: skip
        rpy = _parse_floats(None if o is None else o.get("rpy"), "0 0 0", 3,
                            f"{where} origin rpy", file)  # fmt: skip
        a = el.find("axis")
        axis = _parse_floats(None if a is None else a.get("xyz"), "1 0 0", 3, f"{where} axis", file)
        jtype = el.get("type", "")
        norm = float(np.linalg.norm(axis))
        if jtype in MOVABLE_TYPES and norm < 1e-12:
            raise InputError(f"axis must be non-zero, got {axis.tolist()}", file=file, key=where)
        lim = el.find("limit")
        lower = _parse_limit(
            None if lim is None else lim.get("lower"), f"{where} limit lower", file
        )
        upper = _parse_limit(
            None if lim is None else lim.get("upper"), f"{where} limit upper", file
        )
        mim = el.find("mimic")
        joints[name] = UrdfJoint(
            name=name, type=jtype, parent=parent.attrib["link"], child=child.attrib["link"],
            origin=transform_from_xyz_rpy(xyz, rpy), axis=axis / norm if norm > 0 else axis,
            lower=lower, upper=upper,
            mimic=None if mim is None else str(mim.get("joint", "")),
        )  # fmt: skip
    return UrdfModel(name=str(root.get("name", "robot")), links=links, joints=joints)


def read_joints(urdf_text: str, file: str | None = None) -> dict[str, UrdfJoint]:
    """The joints of a URDF text by name (see :func:`parse_urdf`)."""
    return parse_urdf(urdf_text, file).joints


def read_urdf_text(path: str | os.PathLike[str]) -> str:
    """A URDF file's text, bytes decoded as they are (line endings such as CRLF are kept)."""
    src = Path(path)
    try:
        return src.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read URDF: {exc.strerror}", file=str(src)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc.reason}", file=str(src)) from None
