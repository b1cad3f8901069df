"""Round trip: a virtual ARIA recorded by Motive -> CSV -> dataset -> calibration -> the robot.

A virtual ARIA (``perturbed_aria``) reaches the ten slots of the paper's Table 2 fixture
(sec. 4.3) and holds each for 2 s, moving between them in 1 s (minimum-jerk in joint
space). Motive records the base and probe rigid bodies at 100 Hz in its Y-up world, which
sits at an arbitrary pose relative to the robot base (paper sec. 5.1, Fig. 9). The take is
written with ``write_motive_csv``, imported with ``import_motive`` (library and CLI) and the
resulting dataset is calibrated with ``identify``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from conftest import perturbed_aria
from kincal.cli import app
from kincal.dataset import Dataset, read_csv
from kincal.fixture import aria_table2, reach
from kincal.identification import CalibrationResult, identify
from kincal.io.motive import (
    R_ZUP_YUP,
    MotiveImport,
    MotiveRigidBody,
    MotiveTake,
    import_motive,
    write_motive_csv,
)
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.robots import aria

RATE_HZ = 100.0
HOLD_S = 2.0
MOVE_S = 1.0
#: Motive jitter of the probe body, per axis: 0.05 mm and 0.01 deg.
PROBE_SIGMA_POS_M = 5e-5
PROBE_SIGMA_ROT_RAD = float(np.deg2rad(0.01))
#: The static base body jitters ten times less.
BASE_SIGMA_POS_M = 5e-6
BASE_SIGMA_ROT_RAD = float(np.deg2rad(0.001))
#: Encoder noise of the timed joint log [rad].
JOINT_SIGMA_RAD = 2e-6
#: Recovered parameters must lie within this many standard errors of the truth.
K_SE = 4.0


@dataclass(frozen=True)
class Session:
    """A simulated calibration run and its Motive take (Y-up world, SI units)."""

    robot: Robot  # the virtual (true) ARIA
    q_slots: np.ndarray  # (10, 6) joint values at the slots [rad]
    T_slots: np.ndarray  # (10, 4, 4) true tool poses in the base at the slots [m]
    holds: np.ndarray  # (10, 2) start and end of each hold on the take's clock [s]
    take: MotiveTake
    T_probe_ee: np.ndarray  # (4, 4) tool frame in the probe body frame [m]
    noise: bool

    @property
    def x_true(self) -> np.ndarray:
        return self.robot.parameters[self.robot.identify_mask]


def _quat_wxyz(rot: Rotation) -> np.ndarray:
    xyzw = rot.as_quat()
    return np.c_[xyzw[:, 3], xyzw[:, :3]]


def _transform(rot: Rotation, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = p
    return T


def _joint_trajectory(q_slots: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Joint values at times ``t`` [s]: hold slot k on [3k, 3k + 2), minimum-jerk move to k+1
    on [3k + 2, 3k + 3); slot 0 before 0 and the last slot after the last hold starts."""
    m = q_slots.shape[0]
    period = HOLD_S + MOVE_S
    k = np.clip(np.floor(t / period).astype(int), 0, m - 1)
    u = np.clip((t - k * period - HOLD_S) / MOVE_S, 0.0, 1.0)
    u = np.where(k == m - 1, 0.0, u)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    nxt = np.minimum(k + 1, m - 1)
    return q_slots[k] + s[:, None] * (q_slots[nxt] - q_slots[k])


def _simulate(seed: int, *, noise: bool, with_probe_offset: bool = True) -> Session:
    """The virtual robot, its run through the Table 2 slots, and the Motive take."""
    rng = np.random.default_rng(seed)
    robot = perturbed_aria(rng)
    ik = reach(robot, aria_table2())
    assert ik.all_success, "the virtual ARIA must reach every Table 2 slot"
    q_slots = ik.q
    m = q_slots.shape[0]
    duration = m * HOLD_S + (m - 1) * MOVE_S
    t = np.arange(round(duration * RATE_HZ)) / RATE_HZ
    F = t.size
    T_base_tool = forward_kinematics(robot, _joint_trajectory(q_slots, t))

    # Motive's world is Y-up: the robot stands upright in it, yawed, slightly tilted, away.
    R_mocap_base = (
        Rotation.from_matrix(R_ZUP_YUP.T)
        * Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
        * Rotation.from_rotvec(np.deg2rad(2.0) * np.array([0.6, 0.8, 0.0]))
    )
    T_mocap_base = _transform(R_mocap_base, rng.uniform([-2, 0.3, -2], [2, 1.2, 2]))
    if with_probe_offset:
        T_probe_ee = _transform(
            Rotation.from_euler("xyz", [20.0, -35.0, 50.0], degrees=True),
            np.array([0.012, -0.031, 0.058]),
        )
    else:
        T_probe_ee = np.eye(4)
    T_mocap_probe = T_mocap_base @ T_base_tool @ np.linalg.inv(T_probe_ee)

    def body(name: str, T: np.ndarray, sigma_pos: float, sigma_rot: float) -> MotiveRigidBody:
        rot = Rotation.from_matrix(T[:, :3, :3])
        pos = T[:, :3, 3].copy()
        if noise:
            rot = Rotation.from_rotvec(rng.normal(0.0, sigma_rot, (F, 3))) * rot
            pos += rng.normal(0.0, sigma_pos, (F, 3))
        quat = _quat_wxyz(rot)
        quat *= rng.choice([-1.0, 1.0], size=(F, 1))  # q and -q: both are the same rotation
        return MotiveRigidBody(name=name, positions=pos, quat_wxyz=quat)

    base = body(
        "robot_base",
        np.repeat(T_mocap_base[None], F, axis=0),
        BASE_SIGMA_POS_M,
        BASE_SIGMA_ROT_RAD,
    )
    probe = body("probe_cross", T_mocap_probe, PROBE_SIGMA_POS_M, PROBE_SIGMA_ROT_RAD)
    # occlusions (empty cells): short runs inside holds (bridged, <= 0.1 s), a long one in a
    # move, a few frames of the base
    period = round((HOLD_S + MOVE_S) * RATE_HZ)
    hold = round(HOLD_S * RATE_HZ)
    probe_pos, probe_quat = np.array(probe.positions), np.array(probe.quat_wxyz)
    for start, length in (
        (1 * period + 90, 1),
        (3 * period + 100, 3),
        (4 * period + 60, 8),
        (6 * period + 120, 5),
        (7 * period + hold + 30, 40),
        (9 * period + 110, 2),
    ):
        probe_pos[start : start + length] = np.nan
        probe_quat[start : start + length] = np.nan
    base_pos, base_quat = np.array(base.positions), np.array(base.quat_wxyz)
    base_pos[[5, 1700, 1701]] = np.nan
    base_quat[[5, 1700, 1701]] = np.nan
    other = Rotation.random(F, random_state=rng)
    take = MotiveTake(
        time=t,
        rigid_bodies=(
            MotiveRigidBody(name="robot_base", positions=base_pos, quat_wxyz=base_quat),
            MotiveRigidBody(name="probe_cross", positions=probe_pos, quat_wxyz=probe_quat),
            MotiveRigidBody(
                name="wand", positions=rng.uniform(-1, 1, (F, 3)), quat_wxyz=_quat_wxyz(other)
            ),
        ),
        frame_rate=RATE_HZ,
        metadata={"Take Name": f"aria_table2_seed{seed}"},
    )
    starts = np.arange(m) * (HOLD_S + MOVE_S)
    return Session(
        robot=robot,
        q_slots=q_slots,
        T_slots=forward_kinematics(robot, q_slots),
        holds=np.c_[starts, starts + HOLD_S],
        take=take,
        T_probe_ee=T_probe_ee,
        noise=noise,
    )


def _write_rows(path: Path, header: list[str], rows: np.ndarray, ids: list[str] | None) -> Path:
    lines = [",".join((["id"] if ids else []) + header)]
    for k, r in enumerate(rows):
        lines.append(",".join(([ids[k]] if ids else []) + [repr(float(x)) for x in r]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _ordered_joints(
    session: Session, path: Path, *, degrees: bool = False, ids: list[str] | None = None
) -> Path:
    """One row per commanded pose, in the order visited, no time column."""
    unit = "deg" if degrees else "rad"
    q = np.rad2deg(session.q_slots) if degrees else session.q_slots
    return _write_rows(path, [f"q{j}_{unit}" for j in range(1, 7)], q, ids)


def _timed_joints(session: Session, path: Path, *, clock_ahead_s: float, seed: int) -> Path:
    """A continuous joint log at 50 Hz on a clock ``clock_ahead_s`` ahead of the take's,
    starting 1.5 s before the take and ending 1 s after it."""
    rng = np.random.default_rng(seed)
    t_take = np.arange(-1.5, session.take.time[-1] + 1.0, 0.02)
    q = _joint_trajectory(session.q_slots, t_take)
    if session.noise:
        q = q + rng.normal(0.0, JOINT_SIGMA_RAD, q.shape)
    header = ["t_s"] + [f"q{j}_rad" for j in range(1, 7)]
    return _write_rows(path, header, np.c_[t_take + clock_ahead_s, q], None)


def _import(
    session: Session, take: Path, joints: Path, *, up_axis: str = "z", **kw: object
) -> MotiveImport:
    """import_motive on the simulated files. ``up_axis="z"`` keeps the file's (Y-up) axes: the
    world cancels in inv(T_mocap_base) T_mocap_probe, so no axis change is needed, and the
    default ``"y"`` re-defines the body frames (see ``test_up_axis_does_not_change_dataset``)."""
    return import_motive(
        take,
        base="robot_base",
        probe="probe_cross",
        joints_path=joints,
        T_probe_ee=session.T_probe_ee,
        up_axis=up_axis,  # type: ignore[arg-type]
        **kw,  # type: ignore[arg-type]
    )


def _check_plateaus(session: Session, res: MotiveImport) -> None:
    """Ten plateaus, one per slot, each inside its hold and long enough to average."""
    assert len(res.plateaus) == 10
    np.testing.assert_array_equal(res.matched, np.arange(10))
    assert np.all(res.plateaus.t_start >= session.holds[:, 0])
    assert np.all(res.plateaus.t_end <= session.holds[:, 1])
    assert np.all(res.plateaus.duration > 1.0)
    assert np.all(res.poses.n_samples >= 100)
    occluded = ~np.isfinite(res.take.rigid_body("probe_cross").positions[:, 0])
    assert occluded.sum() == 59 and not np.any(res.plateaus.used[occluded])


def _pose_errors(session: Session, ds: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """Position errors (10, 3) [m] and rotation angles (10,) [rad] of the averaged poses."""
    dp = ds.T[:, :3, 3] - session.T_slots[:, :3, 3]
    R_err = np.swapaxes(session.T_slots[:, :3, :3], 1, 2) @ ds.T[:, :3, :3]
    return dp, Rotation.from_matrix(R_err).magnitude()


def _check_noisy_poses(session: Session, res: MotiveImport) -> None:
    """Averaged poses within 5 sigma of the truth, sigma from the per-frame jitter and the
    number of samples averaged (the probe rotation jitter moves the tool point by up to
    sigma_rot * |t_probe_ee|)."""
    dp, ang = _pose_errors(session, res.dataset)
    n = res.poses.n_samples[:, None].astype(float)
    lever = np.linalg.norm(session.T_probe_ee[:3, 3])
    sigma_p = np.hypot(PROBE_SIGMA_POS_M, PROBE_SIGMA_ROT_RAD * lever) / np.sqrt(n)
    assert np.all(np.abs(dp) < 5.0 * sigma_p + 1e-6)
    # the angle is the norm of 3 components of sigma / sqrt(n) each
    assert np.all(ang < 5.0 * PROBE_SIGMA_ROT_RAD / np.sqrt(n[:, 0]) + 1e-6)
    assert res.base_spread_m < 10 * BASE_SIGMA_POS_M


def _identify_noisy(session: Session, res: MotiveImport) -> CalibrationResult:
    """OLS with the declared noise of the averaged poses (so the variance factor is ~1)."""
    n = float(np.mean(res.poses.n_samples))
    lever = np.linalg.norm(session.T_probe_ee[:3, 3])
    return identify(
        aria(),
        res.dataset,
        "ols",
        sigma_pos=float(np.hypot(PROBE_SIGMA_POS_M, PROBE_SIGMA_ROT_RAD * lever) / np.sqrt(n)),
        sigma_rot=PROBE_SIGMA_ROT_RAD / np.sqrt(n),
    )


def _check_recovered(session: Session, cal: CalibrationResult) -> np.ndarray:
    """All 24 parameters within K_SE standard errors of the truth; returns errors / SE."""
    assert cal.success, cal.message
    assert cal.names == session.robot.identified_names and len(cal.names) == 24
    err = cal.x - session.x_true
    z = err / cal.standard_errors
    assert np.all(np.abs(z) < K_SE), dict(zip(cal.names, np.round(z, 2), strict=True))
    assert 0.2 < cal.variance_factor < 3.0
    # far better than the nominal model (the virtual ARIA is off by up to 5 mm / 5 deg)
    assert np.max(np.abs(err[session.robot.is_length[session.robot.identify_mask]])) < 2e-4
    assert np.max(np.abs(err[~session.robot.is_length[session.robot.identify_mask]])) < 2e-3
    return z


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("units", ["Millimeters", "Meters"])
def test_noise_free_take_recovers_the_robot_exactly(tmp_path: Path, units: str) -> None:
    """Without noise, the imported dataset holds the true slot poses and q to round-off, and
    OLS recovers the 24 true parameters to 1e-9, for a take written in mm and in m."""
    session = _simulate(11, noise=False)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take, length_units=units)
    assert f"Length Units,{units}" in take.read_text(encoding="utf-8").splitlines()[0]
    joints = _ordered_joints(session, tmp_path / "joints.csv")
    res = _import(session, take, joints)
    _check_plateaus(session, res)
    ds = res.dataset
    np.testing.assert_allclose(ds.q, session.q_slots, rtol=0, atol=1e-15)
    dp, ang = _pose_errors(session, ds)
    assert np.max(np.abs(dp)) < 1e-12 and np.max(ang) < 1e-12
    assert ds.ids == tuple(f"p{k}" for k in range(10))
    cal = identify(aria(), ds, "ols")
    assert cal.success, cal.message
    np.testing.assert_allclose(cal.x, session.x_true, rtol=0, atol=1e-9)


def test_noisy_take_with_ordered_joints_recovers_the_robot(tmp_path: Path) -> None:
    """0.05 mm / 0.01 deg probe jitter, occlusions, one joints row per pose (degrees, ids):
    10 plateaus, averaged poses within noise of the truth, and OLS recovers the 24 true
    parameters within a few of its standard errors."""
    session = _simulate(12, noise=True)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take, length_units="Millimeters", decimals=6)
    ids = [f"slot{k + 1}" for k in range(10)]
    joints = _ordered_joints(session, tmp_path / "joints.csv", degrees=True, ids=ids)
    out = tmp_path / "dataset.csv"
    res = _import(session, take, joints, out_path=out)
    _check_plateaus(session, res)
    _check_noisy_poses(session, res)
    ds = res.dataset
    assert ds.ids == tuple(ids)
    np.testing.assert_allclose(ds.q, session.q_slots, rtol=0, atol=1e-12)
    back = read_csv(out, aria())
    np.testing.assert_allclose(back.T, ds.T, rtol=0, atol=1e-12)
    _check_recovered(session, _identify_noisy(session, res))


@pytest.mark.parametrize("clock_ahead_s", [0.0, 1000.37])
def test_noisy_take_with_timed_joint_log_recovers_the_robot(
    tmp_path: Path, clock_ahead_s: float
) -> None:
    """A continuous 50 Hz joint log (t_s, with encoder noise) on the take's clock or on one
    1000.37 s ahead, undone by time_offset_s: every slot is matched by time overlap, q is the
    joint-plateau mean, and OLS recovers the 24 true parameters within a few standard errors."""
    session = _simulate(13, noise=True)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take, length_units="Meters")
    joints = _timed_joints(
        session, tmp_path / "joints_log.csv", clock_ahead_s=clock_ahead_s, seed=130
    )
    res = _import(session, take, joints, time_offset_s=-clock_ahead_s)
    _check_plateaus(session, res)
    _check_noisy_poses(session, res)
    np.testing.assert_array_equal(res.joint_rows, np.arange(10))
    np.testing.assert_allclose(res.dataset.q, session.q_slots, rtol=0, atol=3 * JOINT_SIGMA_RAD)
    _check_recovered(session, _identify_noisy(session, res))


def test_noise_free_timed_joint_log_recovers_the_robot_exactly(tmp_path: Path) -> None:
    """Noise-free timed joint log on a clock 1000.37 s ahead: q equals the slot values and OLS
    recovers the true parameters to 1e-9."""
    session = _simulate(14, noise=False)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take, length_units="Millimeters")
    joints = _timed_joints(session, tmp_path / "joints_log.csv", clock_ahead_s=1000.37, seed=0)
    res = _import(session, take, joints, time_offset_s=-1000.37)
    _check_plateaus(session, res)
    np.testing.assert_allclose(res.dataset.q, session.q_slots, rtol=0, atol=1e-12)
    cal = identify(aria(), res.dataset, "ols")
    assert cal.success, cal.message
    np.testing.assert_allclose(cal.x, session.x_true, rtol=0, atol=1e-9)


def test_cli_import_then_calibrate_recovers_the_robot(tmp_path: Path) -> None:
    """`kincal import motive` writes the same dataset as import_motive (probe frame = tool
    frame, as the CLI has no probe offset option; --up-axis z, see
    test_up_axis_does_not_change_dataset), and `kincal calibrate` on it exits 0 with every
    parameter of OLS, OPT1 and OPT2 within a few standard errors of the truth."""
    session = _simulate(15, noise=True, with_probe_offset=False)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take, length_units="Millimeters", decimals=6)
    joints = _ordered_joints(session, tmp_path / "joints.csv")
    out = tmp_path / "dataset.csv"
    runner = CliRunner()
    args = ["import", "motive", str(take), "--base", "robot_base", "--probe", "probe_cross"]
    args += ["--joints", str(joints), "--out", str(out), "--robot", "aria", "--up-axis", "z"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote 10 static poses" in result.output
    ds = read_csv(out, aria())
    lib = _import(session, take, joints)
    np.testing.assert_allclose(ds.q, lib.dataset.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ds.T, lib.dataset.T, rtol=0, atol=1e-12)
    _check_noisy_poses(session, lib)

    n = float(np.mean(lib.poses.n_samples))
    sigma_pos_mm = PROBE_SIGMA_POS_M / np.sqrt(n) * 1e3
    sigma_rot_deg = np.rad2deg(PROBE_SIGMA_ROT_RAD / np.sqrt(n))
    cal_dir = tmp_path / "cal"
    args = ["calibrate", str(out), "--robot", "aria", "--sigma-pos-mm", repr(float(sigma_pos_mm))]
    args += ["--sigma-rot-deg", repr(float(sigma_rot_deg)), "--out-dir", str(cal_dir)]
    result = runner.invoke(app, args)  # all three methods
    assert result.exit_code == 0, result.output
    record = json.loads((cal_dir / "calibration.json").read_text(encoding="utf-8"))
    assert set(record["results"]) == {"ols", "opt1", "opt2"}
    for method, res in record["results"].items():
        params = res["parameters"]
        assert res["success"], method
        assert [p["name"] for p in params] == list(session.robot.identified_names)
        x = np.array([p["identified"] for p in params])
        se = np.array([p["standard_error"] for p in params])
        assert np.all(np.abs(x - session.x_true) < K_SE * se), method
    assert (cal_dir / "model.yaml").exists()


def test_up_axis_does_not_change_dataset(tmp_path: Path) -> None:
    """The default up_axis="y" gives the same dataset as keeping the file's axes (documented:
    "the base frame cancels the world frame, so this only changes the frame of take, not the
    dataset"): the true slot poses to round-off."""
    session = _simulate(16, noise=False)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take)
    joints = _ordered_joints(session, tmp_path / "joints.csv")
    z = _import(session, take, joints, up_axis="z").dataset
    y = _import(session, take, joints, up_axis="y").dataset
    np.testing.assert_allclose(z.T, session.T_slots, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y.T, z.T, rtol=0, atol=1e-12)


def test_cli_default_up_axis_gives_true_poses(tmp_path: Path) -> None:
    """`kincal import motive` with its default --up-axis y on a Y-up take writes the true slot
    poses (probe frame = tool frame)."""
    session = _simulate(17, noise=False, with_probe_offset=False)
    take = tmp_path / "take.csv"
    write_motive_csv(take, session.take)
    joints = _ordered_joints(session, tmp_path / "joints.csv")
    out = tmp_path / "dataset.csv"
    args = ["import", "motive", str(take), "--base", "robot_base", "--probe", "probe_cross"]
    args += ["--robot", "aria"]  # required (issue 11)
    result = CliRunner().invoke(app, [*args, "--joints", str(joints), "--out", str(out)])
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose(read_csv(out, aria()).T, session.T_slots, rtol=0, atol=1e-12)
