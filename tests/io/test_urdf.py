"""Tests of kincal.io.urdf: URDF export and calibrated origins in an existing URDF (yourdfpy FK)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import REAL_DATA, random_joints, yourdfpy_fk
from kincal.errors import InputError
from kincal.io.urdf import (
    constant_link_transforms,
    plan_urdf_update,
    update_urdf_file,
    update_urdf_joints,
    urdf_from_robot,
    xyz_rpy_exact_from_transform,
)
from kincal.kinematics import forward_kinematics, link_frames
from kincal.model import Robot
from kincal.robots import aria
from kincal.spatial import matrix_from_rpy_zyx

yourdfpy = pytest.importorskip("yourdfpy")

MAKER = REAL_DATA / "aria_ros_urdf" / "aria_v2.urdf"
if not MAKER.exists():  # the repository may live elsewhere; the data folder is a sibling
    MAKER = Path("/work/shared/data/real/aria_ros_urdf/aria_v2.urdf")
needs_maker = pytest.mark.skipif(not MAKER.exists(), reason="maker's ARIA URDF not available")
MAKER_JOINTS = [f"Joint_{i}" for i in range(1, 7)]

#: the largest FK deviation seen per case, printed by test_report_max_deviation (-s)
MAX_DEV: dict[str, float] = {}


def _perturbed_aria_all(rng: np.random.Generator) -> Robot:
    """ARIA with every link parameter (beta too) perturbed and a non-identity base and tool."""
    r = aria()
    links = r.links.copy()
    links[:, [0, 3, 4]] += rng.uniform(-1, 1, size=(6, 3)) * np.deg2rad(5)
    links[:, [1, 2]] += rng.uniform(-1, 1, size=(6, 2)) * 5e-3
    base = np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-np.pi, np.pi, 3)]
    tool = np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3)]
    return r.with_parameters(np.r_[links.ravel(), base, tool])


def _prismatic_robot() -> Robot:
    """A 4-joint arm with a prismatic second joint, non-zero beta, base and tool."""
    links = np.array([
        [0.1, 0.3, 0.05, np.pi / 2, 0.0],
        [0.2, 0.1, 0.02, -np.pi / 2, 0.03],
        [-0.3, 0.05, 0.25, 0.1, -0.02],
        [0.0, 0.1, 0.0, np.pi / 2, 0.01],
    ])  # fmt: skip
    limits = np.array([[-3.0, 3.0], [0.0, 0.4], [-2.0, 2.0], [-3.0, 3.0]])
    return Robot(
        links=links, joint_types=("revolute", "prismatic", "revolute", "revolute"), limits=limits,
        base=np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6]),
        tool=np.array([0.01, 0.02, 0.15, -0.3, 0.2, 1.0]),
        name="rpr-test", joint_names=("j1", "slide", "j3", "j4"),
    )  # fmt: skip


@pytest.mark.parametrize("case", ["aria", "aria_perturbed", "prismatic"])
def test_urdf_fk_equals_kincal_fk(case: str) -> None:
    """yourdfpy FK (base_link -> tool) of the exported URDF equals forward_kinematics to 1e-12."""
    rng = np.random.default_rng(20240601)
    robot = {"aria": aria, "prismatic": _prismatic_robot}.get(case, lambda: None)()
    if robot is None:
        robot = _perturbed_aria_all(rng)
    q = random_joints(robot, rng, 200)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    q = np.clip(q, lo, hi)
    text = urdf_from_robot(robot)
    T_urdf = yourdfpy_fk(text, list(robot.joint_names or ()), q, "base_link", "tool")
    dev = float(np.abs(T_urdf - forward_kinematics(robot, q)).max())
    MAX_DEV[f"urdf_from_robot[{case}]"] = dev
    assert dev < 1e-12


def test_urdf_link_frames_are_turned_kincal_frames() -> None:
    """URDF link_i is kincal frame i-1 turned by joint i: T_base_(i-1) Rz(q_i) (docstring)."""
    rng = np.random.default_rng(7)
    robot = _perturbed_aria_all(rng)
    q = random_joints(robot, rng, 20)
    F = link_frames(robot, q)
    text = urdf_from_robot(robot)
    for i in (1, 3, 6):
        T = yourdfpy_fk(text, list(robot.joint_names or ()), q, "base_link", f"link_{i}")
        Rz = np.zeros((q.shape[0], 4, 4))
        c, s = np.cos(q[:, i - 1]), np.sin(q[:, i - 1])
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
        np.testing.assert_allclose(T, F[:, i - 1] @ Rz, rtol=0, atol=1e-12)


def test_urdf_structure_limits_types_and_provenance() -> None:
    """Joint names, types, z axes and limits are the model's; the provenance comment is there."""
    robot = _prismatic_robot()
    prov = {"kincal_version": "9.9", "source_model": "x.yaml",
            "calibration_input_sha256": "ab" * 32, "date": "2026-01-02T03:04:05Z"}  # fmt: skip
    text = urdf_from_robot(robot, provenance=prov)
    m = re.search(r"<!-- kincal provenance(.*?)-->", text, re.S)
    assert m is not None
    for k, v in prov.items():
        assert f"{k}: {v}" in m.group(1)
    root = ET.fromstring(text.encode())
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert list(joints) == ["base_joint", "j1", "slide", "j3", "j4", "tool_joint"]
    for i, name in enumerate(robot.joint_names or ()):
        j = joints[name]
        assert j.get("type") == robot.joint_types[i]
        assert j.find("axis").get("xyz") == "0 0 1"  # type: ignore[union-attr]
        lim = j.find("limit")
        assert lim is not None
        assert float(lim.get("lower", "nan")) == robot.limits[i, 0]
        assert float(lim.get("upper", "nan")) == robot.limits[i, 1]
    assert joints["base_joint"].get("type") == joints["tool_joint"].get("type") == "fixed"
    assert root.get("name") == "rpr-test"


def test_urdf_origins_are_exact_text_of_the_link_constants() -> None:
    """Joint 2's origin text parses back to K_1 to rounding (repr floats, exact rpy)."""
    robot = aria()
    root = ET.fromstring(urdf_from_robot(robot).encode())
    o = root.find("joint[@name='arm_joint_2']/origin")
    assert o is not None
    xyz = np.array(o.get("xyz", "").split(), dtype=float)
    rpy = np.array(o.get("rpy", "").split(), dtype=float)
    K1 = constant_link_transforms(robot)[0]
    np.testing.assert_array_equal(xyz, K1[:3, 3])
    np.testing.assert_allclose(matrix_from_rpy_zyx(rpy), K1[:3, :3], rtol=0, atol=1e-16)


def test_reserved_joint_name_is_refused() -> None:
    """A model joint called 'tool_joint' would clash with the export's fixed joint."""
    r = aria()
    names = list(r.joint_names or ())
    names[5] = "tool_joint"
    import dataclasses

    with pytest.raises(ValueError, match="tool_joint"):
        urdf_from_robot(dataclasses.replace(r, joint_names=tuple(names)))


@pytest.mark.parametrize("pitch_off", [0.0, 1e-13, 1e-9, 1e-6, -1e-7])
def test_rpy_exact_near_gimbal_lock(pitch_off: float) -> None:
    """rpy of rotations at and near pitch = +-pi/2 reproduce the matrix to 1e-15."""
    rng = np.random.default_rng(3)
    for sign in (1.0, -1.0):
        for _ in range(20):
            rpy = np.array([rng.uniform(-3, 3), sign * (np.pi / 2 - abs(pitch_off)),
                            rng.uniform(-3, 3)])  # fmt: skip
            T = np.eye(4)
            T[:3, :3] = matrix_from_rpy_zyx(rpy)
            _, back = xyz_rpy_exact_from_transform(T)
            np.testing.assert_allclose(matrix_from_rpy_zyx(back), T[:3, :3], rtol=0, atol=1e-15)


# -- the maker's URDF -----------------------------------------------------------------------
def _tree_differences(a: ET.Element, b: ET.Element, path: str = "") -> list[str]:
    here = f"{path}/{a.tag}" + (f"[{a.get('name')}]" if a.get("name") else "")
    out: list[str] = []
    if a.tag != b.tag:
        return [f"{here}: tag {a.tag} != {b.tag}"]
    if a.attrib != b.attrib:
        out.append(f"{here}: attributes")
    if (a.text or "").strip() != (b.text or "").strip():
        out.append(f"{here}: text")
    ca, cb = list(a), list(b)
    if len(ca) != len(cb):
        return [*out, f"{here}: {len(ca)} != {len(cb)} children"]
    for x, y in zip(ca, cb, strict=True):
        out += _tree_differences(x, y, here)
    return out


@needs_maker
@pytest.mark.parametrize("case", ["nominal", "perturbed"])
def test_update_maker_urdf_reproduces_kincal_fk(case: str) -> None:
    """After rewriting Joint_1..6, Link_0 -> Link_6 is T_parent_0 T_0_6(q) T_n_child to 1e-12.

    The maker's axes are z, -y, -y, x, -y, x; the fix-ups rotate each link frame so its axis
    is the model's z. T_0_6(q) = T_base_0^-1 link_frames(q)[-1] (the base is not written).
    """
    rng = np.random.default_rng(99)
    robot = aria() if case == "nominal" else _perturbed_aria_all(rng)
    text = MAKER.read_text(encoding="utf-8")
    new = update_urdf_joints(text, robot, MAKER_JOINTS)
    plan = plan_urdf_update(text, robot, MAKER_JOINTS)
    q = np.clip(random_joints(robot, rng, 200), robot.limits[:, 0], robot.limits[:, 1])
    T_urdf = yourdfpy_fk(new, MAKER_JOINTS, q, "Link_0", "Link_6")
    T_0_6 = np.linalg.inv(robot.T_base_0) @ link_frames(robot, q)[:, -1]
    dev = float(np.abs(T_urdf - plan.T_parent_0 @ T_0_6 @ plan.T_n_child).max())
    MAX_DEV[f"update_urdf_joints[maker, {case}]"] = dev
    assert dev < 1e-12
    # the tool: eef_link keeps its fixed offset from Link_6
    T_eef = yourdfpy_fk(new, MAKER_JOINTS, q[:3], "Link_6", "eef_link")
    T_eef0 = yourdfpy_fk(text, MAKER_JOINTS, q[:3], "Link_6", "eef_link")
    np.testing.assert_allclose(T_eef, T_eef0, rtol=0, atol=1e-15)


@needs_maker
def test_update_maker_urdf_changes_only_named_origins() -> None:
    """The XML trees differ only in the named joints' <origin>; every other line is unchanged."""
    rng = np.random.default_rng(5)
    robot = _perturbed_aria_all(rng)
    text = MAKER.read_text(encoding="utf-8")
    new = update_urdf_joints(text, robot, MAKER_JOINTS, provenance={"source_model": "test"})
    a, b = ET.fromstring(text.encode()), ET.fromstring(new.encode())
    diffs = _tree_differences(a, b)
    assert sorted(diffs) == sorted(f"/robot[aria_v2_arm]/joint[{j}]/origin: attributes"
                                   for j in MAKER_JOINTS)  # fmt: skip
    for j in MAKER_JOINTS:
        oa = a.find(f"joint[@name='{j}']/origin")
        ob = b.find(f"joint[@name='{j}']/origin")
        assert oa is not None and ob is not None
        assert set(oa.attrib) == set(ob.attrib) == {"xyz", "rpy"}
    # text outside the rewritten xyz/rpy lines and the provenance comment is byte-identical
    strip = re.compile(r"<!-- kincal provenance.*?-->\n|\s*(xyz|rpy)=\"[^\"]*\"", re.S)
    assert strip.sub("", text) == strip.sub("", new)
    assert new.count("kincal provenance") == 1


@needs_maker
def test_nominal_aria_matches_maker_urdf_frames() -> None:
    """Nominal ARIA (Table 1) puts every maker link frame back within 1 mm and 1e-9 rad.

    The maker's joint offsets differ from Table 1 by fractions of a millimetre (Joint_2 at
    y = 0.25 mm; link 5 at 0.01475 + 0.03475 = 49.5 mm against d5 = -49 mm).
    """
    plan = plan_urdf_update(MAKER.read_text(encoding="utf-8"), aria(), MAKER_JOINTS)
    assert np.all(plan.link_offset_position < 1e-3)
    assert np.all(plan.link_offset_angle < 1e-9)
    np.testing.assert_allclose(plan.axes, [[0, 0, 1], [0, -1, 0], [0, -1, 0], [1, 0, 0],
                                           [0, -1, 0], [1, 0, 0]])  # fmt: skip


@needs_maker
def test_update_is_idempotent_and_replaces_provenance() -> None:
    """Rewriting twice with the same robot gives the same origins and a single provenance."""
    rng = np.random.default_rng(11)
    robot = _perturbed_aria_all(rng)
    text = MAKER.read_text(encoding="utf-8")
    prov = {"date": "2026-01-01T00:00:00Z"}
    once = update_urdf_joints(text, robot, MAKER_JOINTS, reference=aria(), provenance=prov)
    twice = update_urdf_joints(once, robot, MAKER_JOINTS, reference=robot, provenance=prov)
    a, b = ET.fromstring(once.encode()), ET.fromstring(twice.encode())
    for j in MAKER_JOINTS:
        for attr in ("xyz", "rpy"):
            va = np.array(a.find(f"joint[@name='{j}']/origin").get(attr).split(), float)  # type: ignore[union-attr]
            vb = np.array(b.find(f"joint[@name='{j}']/origin").get(attr).split(), float)  # type: ignore[union-attr]
            np.testing.assert_allclose(va, vb, rtol=0, atol=1e-14)
    assert twice.count("kincal provenance") == 1


@needs_maker
def test_update_errors_name_the_joint() -> None:
    """Missing, unchained, mistyped and axis-flipped joints are refused with the joint's name."""
    text = MAKER.read_text(encoding="utf-8")
    r = aria()
    with pytest.raises(InputError, match="Joint_9"):
        update_urdf_joints(text, r, [*MAKER_JOINTS[:5], "Joint_9"])
    with pytest.raises(ValueError, match="expected 6 names"):
        update_urdf_joints(text, r, MAKER_JOINTS[:5])
    with pytest.raises(InputError, match="not a chain"):
        update_urdf_joints(text, r, [MAKER_JOINTS[0], MAKER_JOINTS[2], MAKER_JOINTS[1],
                                     *MAKER_JOINTS[3:]])  # fmt: skip
    with pytest.raises(InputError, match="eef_joint"):
        update_urdf_joints(text, r, [*MAKER_JOINTS[:5], "eef_joint"])
    flipped = re.sub(r'(name="Joint_3".*?<axis\s+xyz=")0 -1 0', r"\g<1>0 1 0", text, count=1,
                     flags=re.S)  # fmt: skip
    assert flipped != text
    with pytest.raises(InputError, match=r"Joint_3.*against"):
        update_urdf_joints(flipped, r, MAKER_JOINTS)


@needs_maker
def test_update_urdf_file_backs_up_and_writes_atomically(tmp_path: Path) -> None:
    """In place: .bak holds the original, a second run keeps it and writes .bak.1; --out: none."""
    target = tmp_path / "aria_v2.urdf"
    original = MAKER.read_text(encoding="utf-8")
    target.write_text(original, encoding="utf-8")
    robot = _perturbed_aria_all(np.random.default_rng(2))
    bak = update_urdf_file(target, robot, MAKER_JOINTS)
    assert bak == tmp_path / "aria_v2.urdf.bak"
    assert bak.read_text(encoding="utf-8") == original
    first = target.read_text(encoding="utf-8")
    assert first != original
    bak2 = update_urdf_file(target, robot, MAKER_JOINTS)
    assert bak2 == tmp_path / "aria_v2.urdf.bak.1"
    assert bak.read_text(encoding="utf-8") == original
    other = tmp_path / "calibrated.urdf"
    assert update_urdf_file(target, robot, MAKER_JOINTS, out=other) is None
    assert other.exists()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["aria_v2.urdf", "aria_v2.urdf.bak", "aria_v2.urdf.bak.1", "calibrated.urdf"]


# -- other URDFs ----------------------------------------------------------------------------
def test_update_kincal_urdf_with_another_model() -> None:
    """A URDF exported from nominal ARIA, rewritten for a perturbed one, has the new FK."""
    rng = np.random.default_rng(4)
    robot = _perturbed_aria_all(rng)
    names = list(aria().joint_names or ())
    new = update_urdf_joints(urdf_from_robot(aria()), robot, names)
    plan = plan_urdf_update(urdf_from_robot(aria()), robot, names)
    q = random_joints(robot, rng, 50)
    T = yourdfpy_fk(new, names, q, "link_0", "link_6")
    T_0_6 = np.linalg.inv(robot.T_base_0) @ link_frames(robot, q)[:, -1]
    np.testing.assert_allclose(T, plan.T_parent_0 @ T_0_6 @ plan.T_n_child, rtol=0, atol=1e-12)
    # and the same robot gives back its own origins (the fix-ups are the identity)
    same = plan_urdf_update(urdf_from_robot(robot), robot, list(robot.joint_names or ()))
    np.testing.assert_allclose(same.origins[1:], constant_link_transforms(robot)[:-1], atol=1e-15)


_SMALL = """<?xml version="1.0"?>
<!-- a comment with <joint name="a"><origin xyz="9 9 9"/></joint> inside -->
<robot name='small'>
  <link name="p"/><link name="m"/><link name="c"/>
  <joint name='a' type='revolute'>
    <parent link="p"/><child link="m"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="b" type="prismatic">
    <origin rpy="0 0 0.3"/>
    <parent link="m"/><child link="c"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="0" upper="0.2" effort="1" velocity="1"/>
  </joint>
  <transmission name="t"><joint name="a"><origin xyz="1 2 3"/></joint></transmission>
</robot>
"""


def test_update_inserts_missing_origin_and_ignores_comments_and_transmissions() -> None:
    """A joint without <origin> gets one; attributes missing from an origin are added; the
    commented-out and transmission <joint> elements are left alone; FK matches (prismatic)."""
    robot = Robot(
        links=np.array([[0.1, 0.2, 0.3, 0.4, 0.05], [0.2, 0.1, 0.05, -0.3, 0.0]]),
        joint_types=("revolute", "prismatic"), limits=np.array([[-1.0, 1.0], [0.0, 0.2]]),
    )  # fmt: skip
    new = update_urdf_joints(_SMALL, robot, ["a", "b"])
    assert '<origin xyz="9 9 9"/></joint> inside -->' in new
    assert '<transmission name="t"><joint name="a"><origin xyz="1 2 3"/></joint>' in new
    root = ET.fromstring(new.encode())
    assert root.find("joint[@name='a']/origin") is not None
    ob = root.find("joint[@name='b']/origin")
    assert ob is not None and set(ob.attrib) == {"xyz", "rpy"}
    plan = plan_urdf_update(_SMALL, robot, ["a", "b"])
    q = np.array([[0.3, 0.1], [-0.7, 0.05], [0.9, 0.19]])
    T = yourdfpy_fk(new, ["a", "b"], q, "p", "c")
    T_0_n = link_frames(robot, q)[:, -1]
    np.testing.assert_allclose(T, plan.T_parent_0 @ T_0_n @ plan.T_n_child, rtol=0, atol=1e-12)


def test_report_max_deviation(capsys: pytest.CaptureFixture[str]) -> None:
    """Print the largest FK deviations measured above (run with -s to see them)."""
    with capsys.disabled():
        for k, v in MAX_DEV.items():
            print(f"\n  max |T_urdf - T_kincal| {k}: {v:.3g}")
