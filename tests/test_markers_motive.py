"""``kincal import motive --markers``: a probe body's measured markers to the m1_x_m .. columns."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from conftest import random_joints
from kincal.cli import app
from kincal.dataset import read_csv
from kincal.errors import InputError
from kincal.io.model_file import save_robot
from kincal.io.motive import R_ZUP_YUP, MotiveRigidBody, MotiveTake, import_motive, write_motive_csv
from kincal.kinematics import forward_kinematics
from kincal.markers import identify_markers
from kincal.model import Robot, default_identify_mask
from kincal.robots import aria

RATE_HZ = 100.0
HOLD_S, MOVE_S = 2.0, 1.0
POSES = 20
#: marker points in the tool frame [m]; the probe body frame is the tool frame
MARKERS_TOOL = np.array([[0.0, 0.0, 0.0], [0.05, 0.02, -0.01], [-0.03, 0.045, 0.015]])
NAMES = ("Marker1", "Marker2", "Marker3")


def _nominal() -> Robot:
    r = aria()
    mask = default_identify_mask(r.links, r.joint_types, tool=True, position_only=True,
                                 frames=np.r_[r.base, r.tool])  # fmt: skip
    return r.with_identify(mask)


def _session(tmp_path: Path, seed: int) -> tuple[Robot, np.ndarray, Path, Path]:
    """A virtual ARIA holding 20 random poses, recorded by Motive (Y-up world, base body at an
    arbitrary pose); the probe body carries three labelled markers, marker 3 occluded during
    the 5th hold. Returns the true robot, the joint values, the take and the joints file."""
    rng = np.random.default_rng(seed)
    nom = _nominal()
    p = nom.parameters.copy()
    m = nom.identify_mask
    p[m] += rng.uniform(-1, 1, int(m.sum())) * np.where(nom.is_length, 4e-3, np.deg2rad(4))[m]
    true = nom.with_parameters(p).with_tool([0.01, -0.01, 0.08, 0, 0, 0])
    q_slots = random_joints(nom, rng, POSES)
    period = HOLD_S + MOVE_S
    t = np.arange(round((POSES * period - MOVE_S) * RATE_HZ)) / RATE_HZ
    k = np.clip(np.floor(t / period).astype(int), 0, POSES - 1)
    u = np.clip((t - k * period - HOLD_S) / MOVE_S, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    q = q_slots[k] + s[:, None] * (q_slots[np.minimum(k + 1, POSES - 1)] - q_slots[k])
    T_bt = forward_kinematics(true, q)
    T_mb = np.eye(4)
    T_mb[:3, :3] = (Rotation.from_matrix(R_ZUP_YUP.T) * Rotation.from_euler("z", 0.7)).as_matrix()
    T_mb[:3, 3] = [0.8, 0.9, -1.3]
    T_mp = T_mb @ T_bt
    pts = {n: T_mp[:, :3, 3] + T_mp[:, :3, :3] @ MARKERS_TOOL[i] for i, n in enumerate(NAMES)}
    n_period = round(period * RATE_HZ)
    pts["Marker3"][4 * n_period : 5 * n_period] = np.nan  # the whole 5th hold
    F = t.size

    def quat(T: np.ndarray) -> np.ndarray:
        xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        return np.c_[xyzw[:, 3], xyzw[:, :3]]

    take = MotiveTake(
        time=t,
        rigid_bodies=(
            MotiveRigidBody(name="robot_base", positions=np.repeat(T_mb[None, :3, 3], F, 0),
                            quat_wxyz=quat(np.repeat(T_mb[None], F, 0))),
            MotiveRigidBody(name="probe", positions=T_mp[:, :3, 3], quat_wxyz=quat(T_mp),
                            markers=pts),
        ),
        frame_rate=RATE_HZ,
    )  # fmt: skip
    take_path = tmp_path / "take.csv"
    write_motive_csv(take_path, take)
    joints = tmp_path / "joints.csv"
    joints.write_text("\n".join([",".join(f"q{j}_rad" for j in range(1, 7))]
                                + [",".join(repr(float(v)) for v in row) for row in q_slots])
                      + "\n")  # fmt: skip
    return true, q_slots, take_path, joints


def test_import_motive_markers_are_the_true_points_in_the_base(tmp_path: Path) -> None:
    """``import_motive(markers=True)`` writes each labelled marker of the probe, averaged per
    static pose, in the robot base frame (the Y-up axis change undone): equal to the true
    ``T_base_tool p_k`` to 1e-9 m; marker 3, hidden for a whole hold, is occluded in that row
    only; and the robot and every offset are recovered from the written CSV to 1e-8."""
    true, q_slots, take, joints = _session(tmp_path, 1)
    out = tmp_path / "markers.csv"
    res = import_motive(take, base="robot_base", probe="probe", joints_path=joints,
                        out_path=out, markers=True)  # fmt: skip
    assert res.marker_names == NAMES
    T = forward_kinematics(true, q_slots)
    want = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], MARKERS_TOOL)
    M = res.dataset.markers
    assert M is not None
    assert np.isnan(M[4, 2]).all() and np.isfinite(np.delete(M, 4, axis=0)).all()
    want[4, 2] = np.nan
    np.testing.assert_allclose(M, want, atol=1e-9)
    nom = _nominal()
    ds = read_csv(out, nom)
    fit = identify_markers(nom, ds, sigma_pos=1e-4)
    assert fit.success
    np.testing.assert_allclose(fit.offsets, MARKERS_TOOL, atol=1e-8)
    np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-8)


def test_import_motive_marker_names_and_errors(tmp_path: Path) -> None:
    """Named markers are written in the order given (the first is marker 1); an unknown name,
    a body without labelled markers, or a tool transform with markers is refused."""
    true, q_slots, take, joints = _session(tmp_path, 2)
    res = import_motive(take, base="robot_base", probe="probe", joints_path=joints,
                        markers=("Marker2", "Marker1"))  # fmt: skip
    T = forward_kinematics(true, q_slots)
    assert res.dataset.markers is not None
    np.testing.assert_allclose(res.dataset.markers[:, 1], T[:, :3, 3], atol=1e-9)
    with pytest.raises(InputError, match="Marker1, Marker2, Marker3"):
        import_motive(take, base="robot_base", probe="probe", joints_path=joints,
                      markers=("Marker9",))  # fmt: skip
    with pytest.raises(InputError, match="does not apply to markers"):
        import_motive(take, base="robot_base", probe="probe", joints_path=joints, markers=True,
                      T_probe_ee=np.diag([1.0, 1.0, 1.0, 1.0]) + np.eye(4, k=3) * 0.01)  # fmt: skip
    with pytest.raises(InputError, match="no labelled marker"):
        import_motive(take, base="probe", probe="robot_base", joints_path=joints, markers=True)


def test_cli_import_motive_markers_then_calibrate(tmp_path: Path) -> None:
    """``kincal import motive --markers all`` then ``kincal calibrate``: exit 0 both, the CSV
    has the m1..m3 columns and the calibration records three offsets equal to the truth."""
    _, _, take, joints = _session(tmp_path, 3)
    model = tmp_path / "nominal.yaml"
    save_robot(_nominal(), model)
    data = tmp_path / "m.csv"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "motive", str(take), "--base", "robot_base", "--probe",
                              "probe", "--joints", str(joints), "--out", str(data), "--robot",
                              str(model), "--markers", "all"])  # fmt: skip
    assert res.exit_code == 0, res.output
    first, header = data.read_text().splitlines()[:2]
    assert first.startswith("# robot: ")  # the robot line, then the header
    assert "m3_z_m" in header
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = runner.invoke(app, ["calibrate", str(data), "--robot", str(model), "--method",
                                  "ols", "--out-dir", str(tmp_path / "cal")])  # fmt: skip
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    offsets = np.array([m["offset_m"] for m in rec["results"]["ols"]["markers"]["offsets"]])
    np.testing.assert_allclose(offsets, MARKERS_TOOL, atol=1e-8)
