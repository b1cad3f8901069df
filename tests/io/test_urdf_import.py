"""Tests of kincal.io.urdf.importer: a URDF chain as an exact Hayati/mDH model (yourdfpy FK).

Every FK comparison is against yourdfpy, an independent URDF implementation, over random joint
values within the limits; the tolerance is 1e-12 m / 1e-12 (rotation matrix entries).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import REAL_URDF_CHAINS, joints_within_limits, real_urdf, yourdfpy_fk
from kincal.cli import app
from kincal.dataset import Dataset
from kincal.errors import InputError
from kincal.identification import analyze_identifiability
from kincal.io.model_file import load_robot
from kincal.io.urdf import CONTINUOUS_LIMIT_RAD, import_urdf, import_urdf_text
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, default_identify_mask, identify_mask_from_spec

yourdfpy = pytest.importorskip("yourdfpy")

TOL = 1e-12
REAL_CHAINS = REAL_URDF_CHAINS


def _assert_fk_equal(T_a: np.ndarray, T_b: np.ndarray) -> None:
    dp = float(np.abs(T_a[:, :3, 3] - T_b[:, :3, 3]).max())
    dR = float(np.abs(T_a[:, :3, :3] - T_b[:, :3, :3]).max())
    assert dp < TOL and dR < TOL, (dp, dR)


# -- the real URDFs --------------------------------------------------------------------------
@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS)
def test_real_urdf_fk_equals_yourdfpy(file: str, base: str, tip: str, tool: str | None) -> None:
    """The imported model's FK equals yourdfpy's base -> tip/tool transform to 1e-12 (50 q)."""
    path = real_urdf(file)
    robot = import_urdf(path, base=base, tip=tip, tool=tool)
    q = joints_within_limits(robot, np.random.default_rng(10), 50)
    _assert_fk_equal(
        forward_kinematics(robot, q),
        yourdfpy_fk(path, robot.joint_names or (), q, base, tool or tip),
    )


@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS)
def test_real_urdf_names_limits_metadata(file: str, base: str, tip: str, tool: str | None) -> None:
    """Joint names and limits are the URDF's; metadata records file, sha256, links and joints."""
    import xml.etree.ElementTree as ET

    path = real_urdf(file)
    robot = import_urdf(path, base=base, tip=tip, tool=tool)
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    meta = robot.metadata["urdf"]
    assert meta["file"] == str(path) and len(meta["sha256"]) == 64
    assert (meta["base_link"], meta["tip_link"], meta["tool_link"]) == (base, tip, tool or tip)
    assert tuple(meta["joints"]) == robot.joint_names
    for k, name in enumerate(robot.joint_names or ()):
        el = joints[name]
        if el.get("type") == "continuous":
            assert tuple(robot.limits[k]) == (-CONTINUOUS_LIMIT_RAD, CONTINUOUS_LIMIT_RAD)
        else:
            lim = el.find("limit")
            assert lim is not None
            assert tuple(robot.limits[k]) == (float(lim.get("lower")), float(lim.get("upper")))


@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS)
def test_real_urdf_model_file_round_trip(
    tmp_path: Path, file: str, base: str, tip: str, tool: str | None
) -> None:
    """The imported model survives the model file bitwise (parameters, names, metadata)."""
    from kincal.io.model_file import save_robot

    robot = import_urdf(real_urdf(file), base=base, tip=tip, tool=tool)
    save_robot(robot, tmp_path / "m.yaml")
    back = load_robot(tmp_path / "m.yaml")
    assert back.equals(robot)


#: what position-only measurements cannot see, beyond 6-D default+base+tool: the tool
#: orientation, and where the tool point lies on the last joint axis and the last two axes
#: cross at right angles (UR, Panda, Kinova, ARIA), the line of the last axis: a and alpha of
#: link n - 1 (joint n does not move the point). TALOS's tool point is off its last axis.
POSITION_ONLY_LOST = {
    "ur5_robot.urdf": {"a5", "alpha5"},
    "ur10_robot.urdf": {"a5", "alpha5"},
    "panda.urdf": {"a6", "alpha6"},
    "kinova.urdf": {"a5", "alpha5"},
    "talos_full_v2.urdf": set(),
    "aria_v2.urdf": {"a5", "alpha5"},
}
TOOL_ROT = {"tool_rx", "tool_ry", "tool_rz"}


@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS)
@pytest.mark.parametrize("position_only", [False, True])
def test_real_urdf_default_base_tool_full_rank(
    file: str, base: str, tip: str, tool: str | None, position_only: bool
) -> None:
    """default+base+tool is full rank on random well-spread poses and maximal (4R + 2P + 6).

    6-D: rank = the number chosen = 4 R + 2 P + 6 (Everett's count), and all 5 n + 12
    parameters together span no more. Position-only: the mask computed for positions
    (``position_only=True``) drops exactly ``POSITION_ONLY_LOST`` and the tool orientation,
    and is full rank and maximal for positions too.
    """
    robot = import_urdf(real_urdf(file), base=base, tip=tip, tool=tool)
    mask = identify_mask_from_spec("default+base+tool", robot)
    n = robot.n_joints
    n_p = sum(t == "prismatic" for t in robot.joint_types)
    assert int(mask.sum()) == 4 * (n - n_p) + 2 * n_p + 6
    rng = np.random.default_rng(11)
    q = joints_within_limits(robot, rng, 60)
    ds = Dataset.simulate(robot, q)
    J = identification_jacobian(robot, q, "all")
    if position_only:
        pmask = default_identify_mask(robot.links, robot.joint_types, base=True, tool=True,
                                      position_only=True,
                                      frames=np.concatenate([robot.base, robot.tool]))  # fmt: skip
        names = robot.parameter_names
        lost = {names[i] for i in np.nonzero(mask & ~pmask)[0]}
        assert lost == POSITION_ONLY_LOST[file] | TOOL_ROT
        assert not (pmask & ~mask).any()
        mask = pmask
        ds = dataclasses.replace(ds, has_orientation=False)
        J = J[:, :3]
    info = analyze_identifiability(robot.with_identify(mask), ds)
    assert info.rank == int(mask.sum()) and not info.unidentifiable
    assert info.condition_number < 1e6
    # maximal: all 5 n + 12 parameters together span no more (analytic Jacobian)
    # (a column of rounding noise, e.g. theta_n when the point lies on the last axis, is no
    # direction: only columns above 1e-9 of the largest are normalised and counted)
    Jall = J.reshape(-1, robot.n_parameters)
    norms = np.linalg.norm(Jall, axis=0)
    seen = norms > 1e-9 * norms.max()
    Js = Jall[:, seen] / norms[seen]
    s = np.linalg.svd(Js, compute_uv=False)
    assert int((s > 1e-9 * s[0]).sum()) == int(mask.sum())


def test_talos_non_z_axes_present() -> None:
    """The TALOS torso + left arm chain has joint axes along x and y (not only z) in the URDF."""
    from kincal.io.urdf import parse_urdf

    path = real_urdf("talos_full_v2.urdf")
    model = parse_urdf(path.read_text(encoding="utf-8"))
    robot = import_urdf(path, base="base_link", tip="arm_left_7_link")
    axes = {tuple(np.round(model.joints[j].axis, 12)) for j in robot.joint_names or ()}
    assert (1.0, 0.0, 0.0) in axes and (0.0, 1.0, 0.0) in axes


# -- synthetic URDFs -------------------------------------------------------------------------
def _urdf(joints: list[dict[str, str]], name: str = "synthetic", extra: str = "") -> str:
    """A chain l0 -> l1 -> ... from joint dicts (type, xyz, rpy, axis, lower, upper, mimic)."""
    out = [f'<robot name="{name}">']
    out += [f'  <link name="l{i}"/>' for i in range(len(joints) + 1)]
    out.append(
        '  <link name="l1v"><visual><geometry><mesh filename="package://nowhere/m.stl"/>'
        "</geometry></visual></link>"
    )
    for i, j in enumerate(joints):
        t = j.get("type", "revolute")
        out.append(f'  <joint name="j{i + 1}" type="{t}">')
        out.append(f'    <parent link="l{i}"/><child link="l{i + 1}"/>')
        out.append(f'    <origin xyz="{j.get("xyz", "0 0 0")}" rpy="{j.get("rpy", "0 0 0")}"/>')
        if t != "fixed":
            out.append(f'    <axis xyz="{j.get("axis", "0 0 1")}"/>')
            out.append(f'    <limit lower="{j.get("lower", "-3")}" upper="{j.get("upper", "3")}" '
                       'effort="1" velocity="1"/>')  # fmt: skip
        if "mimic" in j:
            out.append(f'    <mimic joint="{j["mimic"]}"/>')
        out.append("  </joint>")
    out.append('  <joint name="jv" type="fixed"><parent link="l1"/><child link="l1v"/></joint>')
    out.append(extra)
    out.append("</robot>")
    return "\n".join(out)


def _check_synthetic(text: str, tip: str, seed: int, base: str = "l0") -> Robot:
    robot = import_urdf_text(text, base=base, tip=tip)
    q = joints_within_limits(robot, np.random.default_rng(seed), 40)
    _assert_fk_equal(
        forward_kinematics(robot, q), yourdfpy_fk(text, robot.joint_names or (), q, base, tip)
    )
    return robot


def test_synthetic_axes_parallel_within_1e9() -> None:
    """Axes parallel within 1e-9 rad (not exactly) use Hayati's beta: d = 0, tiny tilt, exact FK.

    The common normal of such axes would sit ~1e8 m away; the model keeps d2 = 0 and puts the
    1e-9 rad tilt into alpha2/beta2, and the default mask has beta2 instead of d2.
    """
    tilt = 1e-9
    text = _urdf([
        {"xyz": "0 0 0.3", "axis": "0 0 1"},
        {"xyz": "0.1 0 0.2", "rpy": "1.5707963267948966 0 0", "axis": "0 0 1"},
        {"xyz": "0.4 0.05 0.02", "rpy": f"{tilt} {-0.5 * tilt} 0", "axis": "0 0 1"},
        {"xyz": "0.35 0 0.1", "rpy": "0 1.5707963267948966 0", "axis": "0 0 1"},
        {"xyz": "0 0 0.12", "axis": "1 0 0"},
    ])  # fmt: skip
    robot = _check_synthetic(text, "l5", 1)
    al, be = robot.links[1, 3], robot.links[1, 4]
    angle = math.asin(math.hypot(math.sin(be), math.sin(al) * math.cos(be)))  # z1 vs z2
    assert 0.5 * tilt < angle < 2 * tilt
    assert robot.links[1, 1] == 0.0 and abs(robot.links[1, 2]) < 1.0
    names = robot.identified_names
    assert "beta2" in names and "d2" not in names


def test_synthetic_antiparallel_and_intersecting_wrist() -> None:
    """An axis flipped (alpha = pi) and a spherical wrist (three axes through one point): exact."""
    text = _urdf([
        {"xyz": "0 0 0.2", "axis": "0 0 1"},
        {"xyz": "0 0.1 0.3", "rpy": "3.141592653589793 0 0", "axis": "0 0 1"},
        {"xyz": "0.3 0 0", "rpy": "1.5707963267948966 0 0", "axis": "0 1 0"},
        {"xyz": "0 0 0.25", "axis": "1 0 0"},
        {"xyz": "0 0 0", "axis": "0 1 0"},
        {"xyz": "0 0 0", "axis": "0 0 1"},
        {"type": "fixed", "xyz": "0.01 0.02 0.08", "rpy": "0.1 0.2 0.3"},
    ])  # fmt: skip
    robot = _check_synthetic(text, "l7", 2)
    assert abs(abs(robot.links[0, 3]) - math.pi) < 1e-12 or abs(robot.links[0, 3]) < 1e-12
    # the wrist axes 4, 5, 6 meet in one point: a4 = a5 = 0
    assert abs(robot.links[3, 2]) < 1e-12 and abs(robot.links[4, 2]) < 1e-12


def test_synthetic_non_z_axes_and_oblique_axis() -> None:
    """Axes along x, y, -z and an oblique one, origins with rpy: FK equals the URDF's."""
    text = _urdf([
        {"xyz": "0.05 -0.02 0.3", "rpy": "0.2 -0.1 0.4", "axis": "1 0 0"},
        {"xyz": "0 0.1 0.3", "axis": "0 1 0"},
        {"xyz": "0.3 0 0.05", "rpy": "0 0 -0.7", "axis": "0 0 -1"},
        {"xyz": "0.2 0.1 0", "rpy": "-0.3 0.5 0.1", "axis": "0.3 -0.5 0.8"},
        {"xyz": "0 0 0.1", "axis": "0 -1 0"},
    ])  # fmt: skip
    _check_synthetic(text, "l5", 3)


def test_synthetic_prismatic_then_parallel_axis_gets_beta() -> None:
    """A prismatic joint followed by a parallel revolute axis: exact FK; the mask has beta, one d.

    (The 8-joint arm of issue 10: a vertical lift, then revolute joints, the first parallel to
    the lift.) The default identifies beta1 and not both d1 and d2; default+base+tool is full
    rank with 4 R + 2 P + 6 parameters.
    """
    text = _urdf([
        {"type": "prismatic", "xyz": "0 0 0.597", "axis": "0 0 1", "lower": "0", "upper": "0.35"},
        {"xyz": "0.1 0.02 0.15", "axis": "0 0 1"},
        {"xyz": "0.3 0 0", "rpy": "1.5707963267948966 0 0", "axis": "0 0 1"},
        {"xyz": "0.25 0 0.01", "axis": "0 0 1"},
        {"xyz": "0 0 0.1", "rpy": "0 1.5707963267948966 0", "axis": "0 0 1"},
    ])  # fmt: skip
    robot = _check_synthetic(text, "l5", 4)
    assert robot.joint_types[0] == "prismatic"
    names = robot.identified_names
    assert "beta1" in names and not {"d1", "d2"} <= set(names)
    mask = identify_mask_from_spec("default+base+tool", robot)
    assert int(mask.sum()) == 4 * 4 + 2 * 1 + 6
    q = joints_within_limits(robot, np.random.default_rng(5), 60)
    info = analyze_identifiability(robot.with_identify(mask), Dataset.simulate(robot, q))
    assert info.rank == int(mask.sum())


def test_synthetic_prismatic_not_z_in_the_middle() -> None:
    """A prismatic joint along an oblique axis between revolute joints: exact FK."""
    text = _urdf([
        {"xyz": "0 0 0.2", "axis": "0 0 1"},
        {"type": "prismatic", "xyz": "0.1 0 0.1", "rpy": "0.3 0 0", "axis": "0.6 0 0.8",
         "lower": "-0.2", "upper": "0.3"},
        {"xyz": "0.2 0.1 0", "axis": "0 1 0"},
        {"xyz": "0 0 0.3", "axis": "1 0 0"},
    ])  # fmt: skip
    _check_synthetic(text, "l4", 6)


def test_numbers_read_as_written_and_meshes_ignored() -> None:
    """``1.57079632679`` is that number, not pi/2; package:// meshes need no files; base offset.

    The base link sits 0.597 m below joint 1's frame (the issue's case): the model's base frame
    is the --base link and frame 0 is 0.597 m above it.
    """
    text = _urdf([
        {"xyz": "0 0 0.597", "axis": "0 0 1"},
        {"xyz": "0 0 0.1", "rpy": "1.57079632679 0 0", "axis": "0 0 1"},
    ])  # fmt: skip
    robot = _check_synthetic(text, "l2", 7)
    assert robot.base[2] == 0.597
    T = forward_kinematics(robot, np.zeros(2))[0]
    assert T[1, 1] == pytest.approx(math.cos(1.57079632679), abs=1e-16)  # 4.9e-12, not 6e-17
    assert abs(T[1, 1]) > 1e-12


def test_base_link_not_first_and_tool_link() -> None:
    """A chain between inner links (l1 -> l3) and a tool link fixed after the tip: exact FK."""
    text = _urdf([
        {"xyz": "0 0 0.2", "axis": "0 0 1"},
        {"xyz": "0.1 0 0.3", "rpy": "0 0.4 0", "axis": "0 1 0"},
        {"xyz": "0.3 0 0", "axis": "1 0 0"},
        {"type": "fixed", "xyz": "0 0 0.05", "rpy": "0 0 0.3"},
        {"type": "fixed", "xyz": "0.02 0 0.01"},
    ])  # fmt: skip
    robot = import_urdf_text(text, base="l1", tip="l3", tool="l5")
    assert robot.joint_names == ("j2", "j3")
    q = joints_within_limits(robot, np.random.default_rng(8), 30)
    _assert_fk_equal(
        forward_kinematics(robot, q), yourdfpy_fk(text, robot.joint_names or (), q, "l1", "l5")
    )


def test_continuous_joint_limits() -> None:
    """A continuous joint gets limits +-2 pi (documented choice)."""
    text = _urdf([{"type": "continuous", "axis": "0 0 1"}, {"xyz": "0.1 0 0", "axis": "0 1 0"}])
    robot = import_urdf_text(text, base="l0", tip="l2")
    assert tuple(robot.limits[0]) == (-2 * math.pi, 2 * math.pi)


# -- refusals --------------------------------------------------------------------------------
def test_mimic_joint_refused() -> None:
    """A mimic joint on the chain is refused with an InputError naming it and the file."""
    text = _urdf([{"axis": "0 0 1"}, {"xyz": "0.1 0 0", "axis": "0 0 1", "mimic": "j1"}])
    with pytest.raises(InputError, match=r"j2.*mimics joint 'j1'") as ei:
        import_urdf_text(text, base="l0", tip="l2", file="arm.urdf")
    assert "arm.urdf" in str(ei.value)
    import_urdf_text(text, base="l0", tip="l1")  # before the mimic joint: fine


@pytest.mark.parametrize(
    ("base", "tip", "tool", "match"),
    [
        ("l0", "nope", None, r"tip: no link named 'nope'"),
        ("nope", "l2", None, r"base: no link named 'nope'"),
        ("l2", "l1", None, r"'l2' is not an ancestor of tip link 'l1'"),
        ("l0", "l1", "l3", r"joint 'j2' between them moves"),
        ("l1", "l1", None, r"no movable joint"),
    ],
)
def test_bad_links_refused(base: str, tip: str, tool: str | None, match: str) -> None:
    """Unknown links, a base that is not an ancestor, a moving tool joint: InputError naming it."""
    text = _urdf([{"axis": "0 0 1"}, {"xyz": "0.1 0 0"}, {"xyz": "0.1 0 0"}])
    with pytest.raises(InputError, match=match):
        import_urdf_text(text, base=base, tip=tip, tool=tool)


def test_floating_joint_and_missing_limit_refused() -> None:
    """A floating joint on the chain and a revolute joint without limits are InputErrors."""
    text = _urdf([{"type": "floating"}, {"xyz": "0.1 0 0"}])
    with pytest.raises(InputError, match=r"joint 'j1' is 'floating'"):
        import_urdf_text(text, base="l0", tip="l2")
    bad = _urdf([{"axis": "0 0 1"}]).replace(
        '<limit lower="-3" upper="3" effort="1" velocity="1"/>', ""
    )
    with pytest.raises(InputError, match=r"joint 'j1' \(revolute\) needs <limit"):
        import_urdf_text(bad, base="l0", tip="l1")


# -- the command -----------------------------------------------------------------------------
def test_cli_import_urdf_writes_model(tmp_path: Path) -> None:
    """``kincal import urdf`` exits 0 and writes the model (equal to import_urdf's)."""
    src = tmp_path / "arm.urdf"
    src.write_text(_urdf([{"xyz": "0 0 0.3"}, {"xyz": "0.2 0 0.1", "axis": "0 1 0"}]),
                   encoding="utf-8")  # fmt: skip
    out = tmp_path / "arm.yaml"
    res = CliRunner().invoke(app, ["import", "urdf", str(src), "--base", "l0", "--tip", "l2",
                                   "--name", "arm", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert load_robot(out).equals(import_urdf(src, base="l0", tip="l2", name="arm"))


def test_cli_import_urdf_bad_link_exit_2(tmp_path: Path) -> None:
    """A bad link name: exit 2, the message names the link, and no output file is written."""
    src = tmp_path / "arm.urdf"
    src.write_text(_urdf([{"xyz": "0 0 0.3"}]), encoding="utf-8")
    out = tmp_path / "arm.yaml"
    res = CliRunner().invoke(app, ["import", "urdf", str(src), "--base", "l0", "--tip", "lX",
                                   "--out", str(out)])  # fmt: skip
    assert res.exit_code == 2
    assert "lX" in res.output and not out.exists()


def test_default_mask_is_the_robots_default() -> None:
    """An imported robot's identify mask is default_identify_mask of its links."""
    text = _urdf([{"xyz": "0 0 0.3"}, {"xyz": "0.2 0 0.1", "axis": "0 1 0"}])
    robot = import_urdf_text(text, base="l0", tip="l2")
    np.testing.assert_array_equal(robot.identify_mask,
                                  default_identify_mask(robot.links, robot.joint_types))  # fmt: skip


def test_cli_import_then_calibrate_default_base_tool(tmp_path: Path) -> None:
    """import urdf -> simulated data of a perturbed arm -> calibrate --identify default+base+tool.

    The spec reaches the calibration: the written model identifies exactly that mask, and the
    known perturbation (links, base and tool) is recovered to 1e-9 from noise-free data.
    """
    from kincal.dataset import write_csv

    src = tmp_path / "arm.urdf"
    src.write_text(_urdf([
        {"type": "prismatic", "xyz": "0 0 0.597", "axis": "0 0 1", "lower": "0", "upper": "0.35"},
        {"xyz": "0.1 0.02 0.15", "axis": "0 0 1"},
        {"xyz": "0.3 0 0", "rpy": "1.5707963267948966 0 0", "axis": "0 0 1"},
        {"xyz": "0.25 0 0.01", "axis": "0 0 1"},
        {"xyz": "0 0 0.1", "rpy": "0 1.5707963267948966 0", "axis": "0 0 1"},
        {"type": "fixed", "xyz": "0.02 0.01 0.08"},
    ]), encoding="utf-8")  # fmt: skip
    model = tmp_path / "arm.yaml"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "urdf", str(src), "--base", "l0", "--tip", "l6",
                              "--out", str(model)])  # fmt: skip
    assert res.exit_code == 0, res.output
    nominal = load_robot(model)
    spec = "default+base+tool"
    mask = identify_mask_from_spec(spec, nominal)
    rng = np.random.default_rng(12)
    p = nominal.parameters.copy()
    p[mask] += rng.normal(0.0, 1e-3, int(mask.sum()))
    true = nominal.with_parameters(p)
    q = joints_within_limits(nominal, rng, 60)
    data = tmp_path / "data.csv"
    write_csv(data, Dataset.simulate(true, q), true)
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(data), "--robot", str(model), "--method", "ols",
                              "--identify", spec, "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    cal = load_robot(out / "model.yaml")
    np.testing.assert_array_equal(cal.identify_mask, mask)
    np.testing.assert_allclose(cal.parameters[mask], true.parameters[mask], atol=1e-9, rtol=0)


@pytest.mark.parametrize("tilt", [1e-12, 1e-9, 2e-6, 5e-5, 0.99e-4, 1.01e-4, 3e-4, 1e-3, 0.1])
def test_near_parallel_band_exact(tilt: float) -> None:
    """Axes tilted by 1e-12 .. 0.1 rad (0.4 m apart): FK exact to 1e-12 on both sides of 1e-4.

    Below PARALLEL_TOL_RAD the Hayati form (d1 = 0, tilt in alpha1/beta1, beta1 identified);
    above it the common normal (d1 up to ~-740 m just above the tolerance, still 1e-13 exact).
    """
    from kincal.model import PARALLEL_TOL_RAD

    text = _urdf([
        {"xyz": "0 0 0.3"},
        {"xyz": "0.4 0.05 0.02", "rpy": f"{tilt} {tilt / 3} 0"},
        {"xyz": "0.35 0 0.1", "rpy": "0 1.5707963267948966 0"},
    ])  # fmt: skip
    robot = _check_synthetic(text, "l3", 9)
    angle = math.acos(math.cos(tilt) * math.cos(tilt / 3))
    hayati = angle < PARALLEL_TOL_RAD
    assert (robot.links[0, 1] == 0.0) == hayati
    assert ("beta1" in robot.identified_names) == hayati


def test_parallel_tol_option_reaches_the_mask() -> None:
    """parallel_tol=1e-2: a 1e-3 rad tilt is imported in Hayati form and its mask has beta1."""
    text = _urdf([
        {"xyz": "0 0 0.3"},
        {"xyz": "0.4 0.05 0.02", "rpy": "0.001 0 0"},
        {"xyz": "0.35 0 0.1", "rpy": "0 1.5707963267948966 0"},
    ])  # fmt: skip
    robot = import_urdf_text(text, base="l0", tip="l3", parallel_tol=1e-2)
    al, be = robot.links[0, 3], robot.links[0, 4]
    angle = math.asin(math.hypot(math.sin(be), math.sin(al) * math.cos(be)))
    assert robot.links[0, 1] == 0.0 and angle == pytest.approx(1e-3, rel=1e-9)
    assert "beta1" in robot.identified_names and "d1" not in robot.identified_names
    assert robot.metadata["urdf"]["parallel_tol_rad"] == 1e-2
    q = joints_within_limits(robot, np.random.default_rng(13), 20)
    _assert_fk_equal(
        forward_kinematics(robot, q), yourdfpy_fk(text, robot.joint_names or (), q, "l0", "l3")
    )
