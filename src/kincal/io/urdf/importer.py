"""A serial chain of a URDF as an exact Hayati/mDH model (paper eq. 6-8).

The URDF chain from link ``base`` to link ``tip`` is

``T_base_tip(q) = P_1 J_1(q_1) P_2 J_2(q_2) ... P_n J_n(q_n) P_(n+1)``,

with ``J_k = Rot(u_k, q_k)`` (``Trans(u_k q_k)`` for a prismatic joint) about the axis ``u_k`` of
movable joint k in its own frame, and ``P_k`` the product of the fixed joints' origins before
joint k and joint k's own origin (fixed joints are folded in there). Each kincal frame k - 1 is
attached to the same link as URDF joint k's frame ``G_k``, by a constant ``C_k`` whose z axis is
``u_k`` and whose origin lies on the joint axis, so that ``J_k(q) = C_k Rz(q) C_k^-1``
(``C_k Tz(q) C_k^-1``). Then

``T_base_tip(q) = [P_1 C_1] Rz(q_1) [C_1^-1 P_2 C_2] Rz(q_2) ... Rz(q_n) [C_n^-1 P_(n+1)]``,

which is eq. 6 with ``T_base_0 = P_1 C_1``, ``K_k = C_k^-1 P_(k+1) C_(k+1)`` (the constant part
of ``A_k``) and ``K_n T_n_tool = C_n^-1 P_(n+1)``, where ``K_n`` is the rotation of the tip
(tool) link, so that frame n has its orientation and the tool frame is a pure translation. The frames ``C_k`` are chosen so that
every ``K_k`` is exactly of the form ``Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta)``: the common
normal of consecutive axes, or for (nearly) parallel axes the Hayati form with ``d = 0`` and the
tilt in ``alpha``/``beta``. The derivation is in ``docs/conventions.md`` ("From URDF to the
Hayati/mDH model"). Each ``C_(k+1)`` is computed from the *rounded* parameters of ``K_k``, so
rounding does not accumulate along the chain.

Masses (:func:`link_masses`): when the URDF gives ``<inertial>`` elements, kincal link ``k`` (the
body moved by joint ``k``) gets the mass of every URDF link it carries rigidly: the chain's links
from joint ``k``'s child up to joint ``k + 1``, and every side branch hanging from them (the
other arm and the head of a humanoid's torso), taken at zero values of the side branches' own
joints. Its centre of mass is the mass-weighted mean of the URDF centres of mass
(``<inertial><origin xyz>``, in each URDF link's own frame), moved into kincal frame ``k`` by
the constant transform between the two frames, both fixed in the same body. Links before
joint 1 (the base's own) load no joint and are left out.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kincal.errors import InputError
from kincal.io.urdf.export import constant_link_transforms, xyz_rpy_exact_from_transform
from kincal.io.urdf.parse import MOVABLE_TYPES, UrdfJoint, UrdfModel, parse_urdf, read_urdf_text
from kincal.model import PARALLEL_TOL_RAD, JointType, Robot, default_identify_mask
from kincal.spatial import invert_transform, matrix_z_to_vector

__all__ = [
    "CONTINUOUS_LIMIT_RAD",
    "PARALLEL_TOL_RAD",
    "UrdfChain",
    "import_urdf",
    "import_urdf_text",
    "link_masses",
    "urdf_chain",
]

Array = NDArray[np.float64]

#: the limits given to a ``continuous`` joint: +-2 pi [rad] (one full turn each way)
CONTINUOUS_LIMIT_RAD = 2.0 * math.pi


@dataclass(frozen=True)
class UrdfChain:
    """The movable joints between two links of a URDF, with the fixed transforms folded in.

    Attributes
    ----------
    joints : tuple of UrdfJoint
        The movable joints from ``base`` to ``tip``, in chain order.
    fixed : ndarray, shape (n + 1, 4, 4)
        ``P_1 .. P_(n+1)``: ``P_k`` is the constant transform from joint k - 1's frame (or the
        base link) to joint k's frame, joint k's origin included; ``P_(n+1)`` ends at the tip
        (or tool) link [m].
    links : tuple of str
        Every link of the chain from base to tip (or tool), in order.
    """

    joints: tuple[UrdfJoint, ...]
    fixed: Array
    links: tuple[str, ...]


def _link_list(model: UrdfModel, n: int = 12) -> str:
    names = sorted(set(model.links) | {j.child for j in model.joints.values()})
    shown = ", ".join(names[:n])
    return shown + (f", ... ({len(names)} links)" if len(names) > n else "")


def _path_up(
    model: UrdfModel, top: str, bottom: str, file: str | None, what: str
) -> list[UrdfJoint]:
    """The joints from link ``top`` down to link ``bottom`` (in order top -> bottom)."""
    by_child: dict[str, UrdfJoint] = {}
    for j in model.joints.values():
        if j.child in by_child:
            raise InputError(f"link {j.child!r} is the child of two joints "
                             f"({by_child[j.child].name!r}, {j.name!r}): not a tree", file=file)  # fmt: skip
        by_child[j.child] = j
    path: list[UrdfJoint] = []
    link = bottom
    seen = {link}
    while link != top:
        if link not in by_child:
            raise InputError(
                f"link {top!r} is not an ancestor of {what} link {bottom!r} (the chain from "
                f"{bottom!r} up ends at the root {link!r})", file=file, key=what,
            )  # fmt: skip
        j = by_child[link]
        path.append(j)
        link = j.parent
        if link in seen:
            raise InputError(f"the joints form a loop at link {link!r}", file=file)
        seen.add(link)
    return path[::-1]


def urdf_chain(
    model: UrdfModel, base: str, tip: str, tool: str | None = None, *, file: str | None = None
) -> UrdfChain:
    """The serial chain from link ``base`` to ``tip`` (and on to ``tool`` over fixed joints).

    Raises
    ------
    InputError
        An unknown link, ``base`` not an ancestor of ``tip`` (or ``tip`` of ``tool``), a
        movable joint between ``tip`` and ``tool``, a ``floating``/``planar``/unknown joint type
        or a mimic joint on the chain, or no movable joint at all (naming the link or joint).
    """
    known = (
        set(model.links)
        | {j.child for j in model.joints.values()}
        | {j.parent for j in model.joints.values()}
    )
    for key, link in (("base", base), ("tip", tip), ("tool", tool)):
        if link is not None and link not in known:
            raise InputError(f"no link named {link!r}; links are {_link_list(model)}", file=file,
                             key=key)  # fmt: skip
    path = _path_up(model, base, tip, file, "tip")
    tail: list[UrdfJoint] = []
    if tool is not None:
        tail = _path_up(model, tip, tool, file, "tool")
        moving = [j.name for j in tail if j.type != "fixed"]
        if moving:
            raise InputError(
                f"tool link {tool!r} must be fixed to tip link {tip!r}, but joint {moving[0]!r} "
                f"between them moves ({model.joints[moving[0]].type})", file=file, key="tool",
            )  # fmt: skip
    joints: list[UrdfJoint] = []
    fixed: list[Array] = []
    acc = np.eye(4)
    for j in [*path, *tail]:
        if j.type == "fixed":
            acc = acc @ j.origin
            continue
        if j.type not in MOVABLE_TYPES:
            raise InputError(
                f"joint {j.name!r} is {j.type!r}: a serial chain model takes revolute, "
                "continuous, prismatic and fixed joints only", file=file, key=f"joint {j.name!r}",
            )  # fmt: skip
        if j.mimic is not None:
            raise InputError(
                f"joint {j.name!r} mimics joint {j.mimic!r}: mimic joints are not supported on "
                "the chain (choose a tip link before it)", file=file, key=f"joint {j.name!r}",
            )  # fmt: skip
        fixed.append(acc @ j.origin)
        acc = np.eye(4)
        joints.append(j)
    fixed.append(acc)
    if not joints:
        raise InputError(f"no movable joint between links {base!r} and {tip!r}", file=file,
                         key="tip")  # fmt: skip
    links = (base, *(j.child for j in [*path, *tail]))
    return UrdfChain(joints=tuple(joints), fixed=np.array(fixed), links=links)


def _next_link(D: Array, tol: float) -> Array:
    """mDH parameters ``theta, d, a, alpha, beta`` of kincal frame k in frame k - 1.

    Frame k - 1's z axis is joint k's axis through its origin; joint k + 1's axis is the line
    through ``D[:3, 3]`` along ``D[:3, 2]`` (both in frame k - 1). Frame k is put on that line:
    at the foot of the common normal with x along it, or, for axes parallel within ``tol``
    [rad], where the line meets the plane z = 0 of frame k - 1 (``d = 0``, the tilt in
    ``alpha`` and ``beta``). See ``docs/conventions.md``.
    """
    p = D[:3, 3]
    w = D[:3, 2] / np.linalg.norm(D[:3, 2])
    cross = math.hypot(w[0], w[1])  # |e_z x w| = sin of the angle between the axes
    if cross >= math.sin(tol):
        # common normal between z_(k-1) = {t e_z} and the line {p + s w}
        # t - b s = p_z, b t - s = w . p (b = e_z . w); solved without the cancellation in
        # 1 - b^2 = |e_z x w|^2 and in p_z (1 - b^2): s = -(p_x w_x + p_y w_y) / cross^2
        b = float(w[2])
        s = -(float(p[0]) * w[0] + float(p[1]) * w[1]) / (cross * cross)
        t = float(p[2]) + b * s
        r = p + s * w - np.array([0.0, 0.0, t])
        nrm = np.array([-w[1], w[0], 0.0]) / cross  # e_z x w, unit
        x = nrm if float(r @ nrm) >= 0.0 else -nrm
        theta = math.atan2(x[1], x[0])
        a = float(r @ x)
        d = t
        alpha = math.atan2(float(np.cross([0.0, 0.0, 1.0], w) @ x), b)
        return np.array([theta, d, a, alpha, 0.0])
    # parallel within tol: Hayati, d = 0, origin where the line meets the plane z = 0
    s = -float(p[2]) / float(w[2])
    foot = p + s * w
    a = math.hypot(foot[0], foot[1])
    theta = math.atan2(foot[1], foot[0]) if a > 0.0 else 0.0
    c, sn = math.cos(theta), math.sin(theta)
    wx, wy = c * w[0] + sn * w[1], -sn * w[0] + c * w[1]  # w in Rz(theta)'s frame
    alpha = math.atan2(-wy, float(w[2]))
    beta = math.atan2(wx, math.hypot(wy, float(w[2])))
    return np.array([theta, 0.0, a, alpha, beta])


def _first_frame(P1: Array, u: Array) -> Array:
    """``C_1``: z along ``u`` through joint 1's origin, x chosen so the base has pitch 0.

    With ``R = R_P1 M Rz(g)`` (``M`` the smallest turn from z to ``u``), the base's pitch is
    ``-asin(R[2, 0])`` and ``R[2, 0] = v . (cos g, sin g, 0)`` with ``v = (R_P1 M)^T e_z``; the
    ``g`` nearest 0 that makes it zero keeps ``T_base_0``'s rpy away from gimbal lock (where
    ``base_rx`` and ``base_rz`` would be one rotation and base + tool not identifiable).
    """
    M = matrix_z_to_vector(u)
    v = (P1[:3, :3] @ M).T @ np.array([0.0, 0.0, 1.0])
    h = math.hypot(v[0], v[1])
    g = 0.0
    if h > 1e-12:
        c, s = -v[1] / h, v[0] / h
        if c < 0.0:
            c, s = -c, -s
        g = math.atan2(s, c)
    cg, sg = math.cos(g), math.sin(g)
    C = np.eye(4)
    C[:3, :3] = M @ np.array([[cg, -sg, 0.0], [sg, cg, 0.0], [0.0, 0.0, 1.0]])
    return C


def _last_link(R: Array) -> Array:
    """``theta, 0, 0, alpha, beta`` with ``Rz(theta) Rx(alpha) Ry(beta) = R`` (to rounding).

    Frame n then has the tip (tool) link's orientation and the tool frame is a translation.
    At ``alpha = +-pi/2`` (``theta`` and ``beta`` turn about one axis) ``beta = 0``.
    """
    alpha = math.atan2(R[2, 1], math.hypot(R[2, 0], R[2, 2]))
    if abs(math.cos(alpha)) < 1e-9:
        return np.array([math.atan2(R[1, 0], R[0, 0]), 0.0, 0.0, alpha, 0.0])
    out: Array = np.array(
        [math.atan2(-R[0, 1], R[1, 1]), 0.0, 0.0, alpha, math.atan2(-R[2, 0], R[2, 2])]
    )
    return out


def _constant_part(row: Array) -> Array:
    probe = Robot(links=row[None, :], joint_types=("revolute",), limits=np.zeros((1, 2)),
                  identify=np.zeros(17, dtype=bool))  # fmt: skip
    K: Array = constant_link_transforms(probe)[0]
    return K


def _limits(j: UrdfJoint, file: str | None) -> tuple[float, float]:
    if j.type == "continuous":
        return -CONTINUOUS_LIMIT_RAD, CONTINUOUS_LIMIT_RAD
    if j.lower is None or j.upper is None:
        raise InputError(f"joint {j.name!r} ({j.type}) needs <limit lower=... upper=...>",
                         file=file, key=f"joint {j.name!r}")  # fmt: skip
    if j.lower > j.upper:
        raise InputError(f"joint {j.name!r}: limit lower {j.lower} > upper {j.upper}", file=file,
                         key=f"joint {j.name!r}")  # fmt: skip
    return j.lower, j.upper


def _robot_from_chain(chain: UrdfChain, name: str, file: str | None, tol: float) -> Robot:
    n = len(chain.joints)
    P = chain.fixed
    links = np.zeros((n, 5))
    types: list[JointType] = [
        "prismatic" if j.type == "prismatic" else "revolute" for j in chain.joints
    ]
    C = _first_frame(P[0], chain.joints[0].axis)
    T_base_0 = P[0] @ C
    for k in range(n - 1):
        # joint k + 2's frame in kincal frame k (frame k is C, on joint k + 1's axis)
        D = invert_transform(C) @ P[k + 1]
        Dw = D.copy()
        Dw[:3, 2] = D[:3, :3] @ chain.joints[k + 1].axis
        links[k] = _next_link(Dw, tol)
        K = _constant_part(links[k])
        C = invert_transform(D) @ K  # from the rounded K: no drift along the chain
        # C's z is joint k + 2's axis and its origin on that axis, both to rounding
    T_n_tip = invert_transform(C) @ P[n]
    links[n - 1] = _last_link(T_n_tip[:3, :3])
    T_n_tool = invert_transform(_constant_part(links[n - 1])) @ T_n_tip
    limits = np.array([_limits(j, file) for j in chain.joints])
    bxyz, brpy = xyz_rpy_exact_from_transform(T_base_0)
    txyz, trpy = xyz_rpy_exact_from_transform(T_n_tool)
    robot = Robot(
        links=links, joint_types=tuple(types), limits=limits,
        base=np.concatenate([bxyz, brpy]), tool=np.concatenate([txyz, trpy]), name=name,
        joint_names=tuple(j.name for j in chain.joints),
    )  # fmt: skip
    return robot


def _inertials(urdf_text: str, file: str | None) -> dict[str, tuple[float, Array]]:
    """``link -> (mass [kg], centre of mass (3,) in the link frame [m])`` of each ``<inertial>``."""
    root = ET.fromstring(urdf_text.encode("utf-8"))  # parse_urdf has checked it
    out: dict[str, tuple[float, Array]] = {}
    for el in root.findall("link"):
        name, inertial = el.get("name"), el.find("inertial")
        if name is None or inertial is None:
            continue
        where = f"link {name!r} inertial"
        m_el = inertial.find("mass")
        if m_el is None:
            continue
        try:
            mass = float(m_el.get("value", ""))
        except ValueError:
            raise InputError(f"expected a mass, got {m_el.get('value')!r}", file=file,
                             key=f"{where} mass") from None  # fmt: skip
        if not (math.isfinite(mass) and mass >= 0.0):
            raise InputError(f"expected a finite mass >= 0 [kg], got {mass!r}", file=file,
                             key=f"{where} mass")  # fmt: skip
        o = inertial.find("origin")
        raw = "0 0 0" if o is None else o.get("xyz", "0 0 0")
        try:
            com = np.array([float(t) for t in raw.split()], dtype=np.float64)
        except ValueError:
            com = np.zeros(0)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputError(f"expected 3 finite numbers, got {raw!r}", file=file,
                             key=f"{where} origin xyz")  # fmt: skip
        out[name] = (mass, com)
    return out


def link_masses(
    robot: Robot, model: UrdfModel, chain: UrdfChain, inertials: dict[str, tuple[float, Array]]
) -> Robot:
    """``robot`` (imported from ``chain``) with the masses and centres of mass of the URDF.

    See the module docstring. A robot whose bodies carry no ``<inertial>`` mass is returned
    unchanged (no masses).
    """
    n = robot.n_joints
    body = {chain.links[0]: 0}  # URDF link -> kincal body (0: the base, loads no joint)
    k = 0
    movable = {j.name for j in chain.joints}
    chain_joints = {j.child: j for j in model.joints.values() if j.child in chain.links[1:]}
    for link in chain.links[1:]:
        if chain_joints[link].name in movable:
            k += 1
        body[link] = k
    # poses at zero joint values, from the base link down the whole subtree
    pose = {chain.links[0]: np.eye(4)}
    children: dict[str, list[UrdfJoint]] = {}
    for j in model.joints.values():
        children.setdefault(j.parent, []).append(j)
    stack = [chain.links[0]]
    while stack:
        parent = stack.pop()
        for j in children.get(parent, []):
            if j.child in pose:
                continue
            pose[j.child] = pose[parent] @ j.origin
            body.setdefault(j.child, body[parent])  # a side branch rides on its parent's body
            stack.append(j.child)
    M = np.zeros(n)
    S = np.zeros((n, 3))
    for link, (mass, com) in inertials.items():
        b = body.get(link, 0)
        if b == 0 or link not in pose:
            continue
        M[b - 1] += mass
        S[b - 1] += mass * (pose[link][:3, :3] @ com + pose[link][:3, 3])
    if not np.any(M > 0.0):
        return robot
    # kincal frames at q = 0 in the base link's frame (the model's base frame)
    F = np.empty((n + 1, 4, 4))
    F[0] = robot.T_base_0
    for i in range(n):
        F[i + 1] = F[i] @ _constant_part(robot.links[i])
    coms = np.zeros((n, 3))
    for b in range(n):
        if M[b] > 0.0:
            p = S[b] / M[b]
            coms[b] = F[b + 1][:3, :3].T @ (p - F[b + 1][:3, 3])
    return dataclasses.replace(robot, masses=M, coms=coms)


def import_urdf_text(
    urdf_text: str,
    *,
    base: str,
    tip: str,
    tool: str | None = None,
    name: str | None = None,
    file: str | None = None,
    parallel_tol: float = PARALLEL_TOL_RAD,
    masses: bool = False,
) -> Robot:
    """The chain ``base`` -> ``tip`` (-> ``tool``) of a URDF text as an exact Hayati/mDH model.

    Revolute, continuous and prismatic joints with any axis; fixed joints are folded into the
    neighbouring constant transforms; ``package://`` meshes are not read. The model's
    ``T_base_tool(q)`` equals the URDF's ``T_base_tip(q)`` (``T_base_tool``) for every ``q``
    to rounding (1e-15 m in practice); the module docstring and ``docs/conventions.md`` give
    the construction.

    Parameters
    ----------
    urdf_text : str
    base, tip : str
        Link names: the model's base frame is ``base``, its tool frame ``tip``.
    tool : str, optional
        A link fixed to ``tip`` (over fixed joints only) used as the tool frame instead.
    name : str, optional
        The model's name; default the URDF's robot name.
    file : str, optional
        Shown in error messages and recorded in ``metadata``.
    parallel_tol : float
        Axes closer than this angle [rad] are parallel (Hayati's ``beta``); default
        :data:`kincal.model.PARALLEL_TOL_RAD` (1e-4), the default identify mask's too.
    masses : bool
        Also take link masses and centres of mass from the ``<inertial>`` elements when there
        are any (module docstring; gravity ``(0, 0, -9.81)`` in the base link's frame,
        compliances 0 and not identified); default False, the geometry only (``kincal import
        urdf`` passes True).

    Returns
    -------
    Robot
        Joint names are the URDF's; limits are the URDF's (``continuous``: +-2 pi); the
        identify mask is :func:`kincal.model.default_identify_mask` with ``parallel_tol``; ``base``
        is ``base`` -> frame 0, ``tool`` frame n -> ``tip``/``tool``; ``metadata["urdf"]``
        records the source file and its sha256, the links and the URDF joint names.

    Raises
    ------
    InputError
        Bad XML, an unknown or unconnected link, a mimic/floating/planar joint on the chain,
        a missing limit (naming the file, link or joint).
    """
    if not (isinstance(parallel_tol, float | int) and 0.0 < float(parallel_tol) < 0.1):
        raise ValueError(f"parallel_tol: expected a number in (0, 0.1) [rad], got {parallel_tol!r}")
    model = parse_urdf(urdf_text, file)
    chain = urdf_chain(model, base, tip, tool, file=file)
    robot = _robot_from_chain(chain, model.name if name is None else name, file,
                                 float(parallel_tol))  # fmt: skip
    meta = {
        "urdf": {
            "file": "" if file is None else str(file),
            "sha256": hashlib.sha256(urdf_text.encode("utf-8")).hexdigest(),
            "robot": model.name,
            "base_link": base,
            "tip_link": tip,
            "tool_link": tip if tool is None else tool,
            "joints": [j.name for j in chain.joints],
            "joint_types": [j.type for j in chain.joints],
            "parallel_tol_rad": float(parallel_tol),
        }
    }
    mask = default_identify_mask(robot.links, robot.joint_types, parallel_tol=float(parallel_tol))
    robot = Robot(
        links=robot.links, joint_types=robot.joint_types, limits=robot.limits, base=robot.base,
        tool=robot.tool, identify=mask, name=robot.name, joint_names=robot.joint_names,
        metadata=meta,
    )  # fmt: skip
    if masses:
        robot = link_masses(robot, model, chain, _inertials(urdf_text, file))
    return robot


def import_urdf(
    path_or_text: str | os.PathLike[str],
    *,
    base: str,
    tip: str,
    tool: str | None = None,
    name: str | None = None,
    parallel_tol: float = PARALLEL_TOL_RAD,
    masses: bool = False,
) -> Robot:
    """:func:`import_urdf_text` of a URDF file (a ``str`` starting with ``<`` is URDF text)."""
    if isinstance(path_or_text, str) and path_or_text.lstrip().startswith("<"):
        return import_urdf_text(path_or_text, base=base, tip=tip, tool=tool, name=name,
                                parallel_tol=parallel_tol, masses=masses)  # fmt: skip
    src = Path(path_or_text)
    text = read_urdf_text(src)
    return import_urdf_text(text, base=base, tip=tip, tool=tool, name=name, file=str(src),
                            parallel_tol=parallel_tol, masses=masses)  # fmt: skip
