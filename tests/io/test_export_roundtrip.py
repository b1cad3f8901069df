"""Round trips URDF -> import -> perturbed parameters -> ``export --into`` -> patched URDF FK.

Every FK of a patched URDF is computed by yourdfpy, an independent URDF implementation, from the
base link to the tool link of the import, and compared with ``forward_kinematics`` of the
perturbed model (link parameters, base and tool) over random joint values within the limits:
1e-12 m / 1e-12 (rotation matrix entries).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import REAL_URDF_CHAINS, joints_within_limits, real_urdf, yourdfpy_fk
from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text
from kincal.errors import InputError
from kincal.io.model_file import load_robot, save_robot
from kincal.io.urdf import import_urdf, import_urdf_text, update_urdf_joints, urdf_from_robot
from kincal.io.urdf.export import ExportCheckError, fk_deviation
from kincal.io.urdf.patch import plan_urdf_update
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.robots import aria
from kincal.simulation import perturb_parameters

yourdfpy = pytest.importorskip("yourdfpy")

TOL = 1e-12
REAL_CHAINS = REAL_URDF_CHAINS
IDS = [c[0].split(".")[0] for c in REAL_CHAINS]

#: the largest deviations measured, printed by test_report_round_trip_deviation (-s)
MAX_DEV: dict[str, float] = {}


def _perturbed(robot: Robot, rng: np.random.Generator, *, tool: bool = True) -> Robot:
    """Every identified link parameter perturbed (5 mm / 5 deg), and the base and the tool."""
    r = perturb_parameters(robot, rng=rng)
    p = r.parameters.copy()
    nb = 5 * robot.n_joints
    p[nb : nb + 3] += rng.uniform(-0.05, 0.05, 3)
    p[nb + 3 : nb + 6] += rng.uniform(-0.1, 0.1, 3)
    if tool:
        p[nb + 6 : nb + 9] += rng.uniform(-0.02, 0.02, 3)
        p[nb + 9 : nb + 12] += rng.uniform(-0.1, 0.1, 3)
    return r.with_parameters(p)


@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS, ids=IDS)
def test_round_trip_patched_urdf_equals_perturbed_model(
    file: str, base: str, tip: str, tool: str | None
) -> None:
    """URDF -> import -> perturb (links, base, tool) -> rewrite -> yourdfpy FK base -> tool link
    equals the perturbed model's FK to 1e-12; the nominal model rewrites the file's own FK."""
    path = real_urdf(file)
    rng = np.random.default_rng(zlib.crc32(file.encode()))
    text = path.read_text(encoding="utf-8")
    nominal = import_urdf(path, base=base, tip=tip, tool=tool)
    tool_link = tool if tool is not None else tip
    names = tuple(nominal.joint_names or ())
    for case, robot in (("nominal", nominal), ("perturbed", _perturbed(nominal, rng))):
        new = update_urdf_joints(text, robot, file=str(path))
        q = joints_within_limits(robot, rng, 100)
        T = yourdfpy_fk(new, names, q, base, tool_link)
        dev = float(np.abs(T - forward_kinematics(robot, q)).max())
        MAX_DEV[f"{IDS[[c[0] for c in REAL_CHAINS].index(file)]}, {case}"] = dev
        assert dev < TOL, case
        # and the rewritten file imports back to the same FK
        back = import_urdf_text(new, base=base, tip=tip, tool=tool)
        np.testing.assert_allclose(forward_kinematics(back, q), forward_kinematics(robot, q),
                                   rtol=0, atol=TOL)  # fmt: skip


@pytest.mark.parametrize(("file", "base", "tip", "tool"), REAL_CHAINS, ids=IDS)
def test_nominal_rewrite_keeps_every_link_frame(
    file: str, base: str, tip: str, tool: str | None
) -> None:
    """Rewriting a URDF with its own imported model keeps every link frame in place (1e-12):
    the metadata-driven reference puts meshes back where the maker drew them."""
    path = real_urdf(file)
    text = path.read_text(encoding="utf-8")
    nominal = import_urdf(path, base=base, tip=tip, tool=tool)
    plan = plan_urdf_update(text, nominal, file=str(path))
    assert plan.writes_base and plan.writes_tool
    assert plan.base_link == base and plan.tool_link == (tool or tip)
    assert float(plan.link_offset_position.max()) < TOL
    assert float(plan.link_offset_angle.max()) < TOL


def test_base_link_not_frame_0_parent_through_cli(tmp_path: Path) -> None:
    """UR5 imported from link 'world' (a fixed joint, then the shoulder 89 mm up): frame 0 is
    not the first joint's parent link; ``kincal import urdf`` -> perturb -> ``export --into``
    writes the base and the tool, and yourdfpy FK world -> tool0 is the model's to 1e-12."""
    src = real_urdf("ur5_robot.urdf")
    target = tmp_path / "ur5.urdf"
    shutil.copy(src, target)
    model = tmp_path / "ur5.yaml"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "urdf", str(target), "--base", "world", "--tip",
                              "wrist_3_link", "--tool", "tool0", "--out", str(model)])  # fmt: skip
    assert res.exit_code == 0, res.output
    nominal = load_robot(model)
    # the old assumption (frame 0 = parent link of the first joint) would be this far off
    assert float(np.linalg.norm(nominal.T_base_0[:3, 3])) > 0.05
    robot = _perturbed(nominal, np.random.default_rng(31))
    save_robot(robot, model)
    res = runner.invoke(app, ["export", "--robot", str(model), "--into", str(target)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "ur5.urdf.bak").read_bytes() == src.read_bytes()
    q = joints_within_limits(robot, np.random.default_rng(32), 100)
    new = target.read_text(encoding="utf-8")
    T = yourdfpy_fk(new, tuple(robot.joint_names or ()), q, "world", "tool0")
    dev = float(np.abs(T - forward_kinematics(robot, q)).max())
    MAX_DEV["ur5 via CLI"] = dev
    assert dev < TOL
    assert "wrist_3_link-tool0_fixed_joint" in res.output


def test_tool_without_fixed_joint_is_refused_or_exact() -> None:
    """UR5 with tip wrist_3_link and no tool link: the child link of the last joint is the tool
    frame; a model whose tool still lies on it is written exactly, a moved tool is refused."""
    path = real_urdf("ur5_robot.urdf")
    text = path.read_text(encoding="utf-8")
    nominal = import_urdf(path, base="world", tip="wrist_3_link")
    rng = np.random.default_rng(41)
    p = nominal.parameters.copy()
    n = nominal.n_joints
    keep = np.zeros(p.size, dtype=bool)
    keep[: 5 * (n - 1)] = True  # links 1..n-1
    keep[5 * (n - 1) : 5 * (n - 1) + 2] = True  # theta_n, d_n slide/turn along the last axis
    keep[5 * n : 5 * n + 6] = True  # the base
    p[keep] += rng.uniform(-1, 1, int(keep.sum())) * 0.01
    on_axis = nominal.with_parameters(p)
    new = update_urdf_joints(text, on_axis)
    q = joints_within_limits(on_axis, rng, 50)
    T = yourdfpy_fk(new, tuple(on_axis.joint_names or ()), q, "world", "wrist_3_link")
    assert float(np.abs(T - forward_kinematics(on_axis, q)).max()) < TOL
    moved = on_axis.with_parameters(
        np.r_[p[:-6], p[-6:] + np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])]
    )
    with pytest.raises(InputError, match="fixed tool joint"):
        update_urdf_joints(text, moved)
    turned = on_axis.with_parameters(  # a tool turned by 2 rad about x: not an axis flip
        np.r_[p[:-6], p[-6:] + np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0])]
    )
    with pytest.raises(InputError, match="fixed tool joint"):
        update_urdf_joints(text, turned)


def test_mismatched_joint_override_is_refused() -> None:
    """--joints naming joints off the imported base -> tool chain is refused, not half written."""
    path = real_urdf("panda.urdf")
    text = path.read_text(encoding="utf-8")
    robot = import_urdf(path, base="panda_link0", tip="panda_link8", tool="panda_hand_tcp")
    names = list(robot.joint_names or ())
    with pytest.raises(InputError, match="not a chain"):
        update_urdf_joints(text, robot, [names[0], names[2], names[1], *names[3:]])
    with pytest.raises(InputError, match="base link"):
        update_urdf_joints(text, robot, names, base_link="panda_link3")


def test_self_check_catches_a_wrong_rewrite(monkeypatch: pytest.MonkeyPatch) -> None:
    """A plan whose joint 3 origin is off by 1 um is caught by the read-back check."""
    import kincal.io.urdf.patch as patch

    path = real_urdf("talos_full_v2.urdf")
    text = path.read_text(encoding="utf-8")
    robot = import_urdf(path, base="base_link", tip="arm_left_7_link",
                        tool="wrist_left_ft_tool_link")  # fmt: skip
    real_plan = patch.plan_urdf_update

    def off(*args: object, **kwargs: object) -> patch.UrdfJointUpdate:
        plan = real_plan(*args, **kwargs)  # type: ignore[arg-type]
        plan.origins[2, 0, 3] += 1e-6
        return plan

    monkeypatch.setattr(patch, "plan_urdf_update", off)
    with pytest.raises(ExportCheckError, match="self-check failed"):
        update_urdf_joints(text, robot)


def _calibrated_model_dir(tmp_path: Path, model: Path, true: Robot, seed: int) -> Path:
    """``kincal calibrate`` on noise-free data of ``true`` at 40 random poses; returns DIR."""
    q = joints_within_limits(true, np.random.default_rng(seed), 40)
    data = tmp_path / "data.csv"
    data.write_text(dataset_to_csv_text(Dataset.simulate(true, q), true), encoding="utf-8")
    out = tmp_path / "cal"
    res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", str(model), "--out",
                                   str(out), "--method", "ols"])  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def test_calibrate_then_every_export_carries_the_input_sha256(tmp_path: Path) -> None:
    """``kincal import urdf`` (the maker's ARIA URDF) -> ``kincal calibrate DATA.csv --robot
    MODEL.yaml --out DIR`` -> ``kincal export --robot DIR/model.yaml`` as urdf, yaml, json,
    table and ``--into`` a copy of the URDF: each output names the sha256 of DATA.csv, and the
    patched URDF's FK (yourdfpy) is the calibrated model's to 1e-12."""
    src = real_urdf("aria_v2.urdf")
    runner = CliRunner()
    model = tmp_path / "aria_import.yaml"
    res = runner.invoke(app, ["import", "urdf", str(src), "--base", "Link_0", "--tip", "Link_6",
                              "--tool", "eef_link", "--out", str(model)])  # fmt: skip
    assert res.exit_code == 0, res.output
    true = perturb_parameters(load_robot(model), rng=np.random.default_rng(51))
    cal = _calibrated_model_dir(tmp_path, model, true, 52)
    sha = hashlib.sha256((tmp_path / "data.csv").read_bytes()).hexdigest()
    for fmt in ("urdf", "yaml", "json", "table"):
        out = tmp_path / f"export.{fmt}"
        res = runner.invoke(app, ["export", "--robot", str(cal / "model.yaml"), "--format", fmt,
                                  "--out", str(out)])  # fmt: skip
        assert res.exit_code == 0, res.output
        text = out.read_text(encoding="utf-8")
        assert sha in text, fmt
        if fmt == "yaml":
            assert load_robot(out).metadata["provenance"]["calibration_input_sha256"] == sha
        if fmt == "json":
            assert json.loads(text)["metadata"]["provenance"]["calibration_input_sha256"] == sha
    target = tmp_path / "aria_v2.urdf"
    shutil.copy(src, target)
    res = runner.invoke(app, ["export", "--robot", str(cal / "model.yaml"), "--into", str(target)])
    assert res.exit_code == 0, res.output
    new = target.read_text(encoding="utf-8")
    assert f"calibration_input_sha256: {sha}" in new
    robot = load_robot(cal / "model.yaml")
    q = joints_within_limits(robot, np.random.default_rng(53), 50)
    T = yourdfpy_fk(new, tuple(robot.joint_names or ()), q, "Link_0", "eef_link")
    assert float(np.abs(T - forward_kinematics(robot, q)).max()) < TOL


def test_calibrate_then_export_sha256_without_real_data(tmp_path: Path) -> None:
    """The data-free twin: built-in ARIA as MODEL.yaml -> calibrate -> every ``--format`` and
    ``--into`` a kincal-exported URDF (``--joints``) name the sha256 of DATA.csv."""
    model = tmp_path / "aria.yaml"
    save_robot(aria(), model)
    cal = _calibrated_model_dir(tmp_path, model, perturb_parameters(aria(), rng=71), 72)
    sha = hashlib.sha256((tmp_path / "data.csv").read_bytes()).hexdigest()
    runner = CliRunner()
    for fmt in ("urdf", "yaml", "json", "table"):
        res = runner.invoke(app, ["export", "--robot", str(cal / "model.yaml"), "--format", fmt])
        assert res.exit_code == 0, res.output
        assert sha in res.stdout, fmt
    target = tmp_path / "aria.urdf"
    target.write_text(urdf_from_robot(aria()), encoding="utf-8")
    joints = ",".join(aria().joint_names or ())
    res = runner.invoke(app, ["export", "--robot", str(cal / "model.yaml"), "--into", str(target),
                              "--joints", joints])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert f"calibration_input_sha256: {sha}" in target.read_text(encoding="utf-8")


def test_into_refuses_a_corrupted_rewrite_and_leaves_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A writer that corrupts one origin of the rewritten URDF by 1 um: ``export --into`` exits
    2 naming the self-check, the target is byte-identical and no .bak is written."""
    import kincal.io.urdf.patch as patch

    src = real_urdf("panda.urdf")
    target = tmp_path / "panda.urdf"
    shutil.copy(src, target)
    model = tmp_path / "panda.yaml"
    robot = _perturbed(import_urdf(target, base="panda_link0", tip="panda_link8",
                                   tool="panda_hand_tcp"), np.random.default_rng(61))  # fmt: skip
    save_robot(robot, model)
    real = patch.update_urdf_joints

    def corrupt(*args: Any, **kwargs: Any) -> str:
        text = real(*args, **kwargs)
        m = re.search(r'name="panda_joint4".*?xyz="([^ "]+)', text, re.S)
        assert m is not None
        return text[: m.start(1)] + repr(float(m.group(1)) + 1e-6) + text[m.end(1) :]

    monkeypatch.setattr(patch, "update_urdf_joints", corrupt)
    res = CliRunner().invoke(app, ["export", "--robot", str(model), "--into", str(target)])
    assert res.exit_code == 2, res.output
    assert "self-check failed" in res.output and "nothing written" in res.output
    assert target.read_bytes() == src.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panda.urdf", "panda.yaml"]
    monkeypatch.setattr(patch, "update_urdf_joints", real)
    res = CliRunner().invoke(app, ["export", "--robot", str(model), "--into", str(target)])
    assert res.exit_code == 0, res.output


def test_export_format_refuses_a_corrupted_output_through_cli(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``kincal export --format urdf --out F`` with a writer that corrupts the URDF: exit 2,
    F not created (the data-free twin of the --into refusal)."""
    import kincal.io.export as export_mod

    render = export_mod._render

    def corrupt(robot: Robot, fmt: str, prov: Any, mark: bool) -> str:
        return render(robot, fmt, prov, mark).replace('rpy="0.0 0.0 0.0"', 'rpy="0.0 0.0 1e-6"', 1)

    monkeypatch.setattr(export_mod, "_render", corrupt)
    out = tmp_path / "aria.urdf"
    res = CliRunner().invoke(app, ["export", "--robot", "aria", "--format", "urdf", "--out",
                                   str(out)])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "self-check failed" in res.output and not out.exists()


def test_fk_deviation_measures_small_angles_exactly() -> None:
    """fk_deviation reads a 1e-11 rad turn as 1e-11 (no arccos loss) and a 2 um shift as 2e-6."""
    T = np.tile(np.eye(4), (3, 1, 1))
    U = T.copy()
    a = 1e-11
    U[1, :3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    U[2, :3, 3] = [0.0, 2e-6, 0.0]
    dp, dr = fk_deviation(T, U)
    assert dp == pytest.approx(2e-6, rel=1e-12)
    assert dr == pytest.approx(a, rel=1e-6)


def test_report_round_trip_deviation(capsys: pytest.CaptureFixture[str]) -> None:
    """Print the largest FK deviations measured above (run with -s to see them)."""
    with capsys.disabled():
        for k, v in MAX_DEV.items():
            print(f"\n  max |T_yourdfpy(patched) - T_model| {k}: {v:.3g}")
