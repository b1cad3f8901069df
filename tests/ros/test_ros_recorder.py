"""Tests of kincal.ros.recorder and kincal.ros.simulate without ROS: the acquire node's
logic fed with synthetic streams of a virtual ARIA at the fixture slots of paper Table 2."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from kincal.dataset import DatasetWarning, read_csv
from kincal.errors import InputError
from kincal.fixture import aria_table2
from kincal.kinematics import forward_kinematics, inverse_kinematics
from kincal.robots import aria
from kincal.ros.recorder import PROVENANCE_COLUMNS, AcquireSettings, NotReady, Recorder
from kincal.ros.simulate import Move, move_duration, sample_times, smooth_step, step_and_hold
from kincal.simulation import perturb_poses
from kincal.spatial import pose_error, transform_from_xyz_rpy

NAMES = [f"arm_joint_{i}" for i in range(1, 7)] + ["gripper"]


def _slot_q() -> np.ndarray:
    d = aria_table2()
    ik = inverse_kinematics(aria(), d.poses, d.seed, sequential=True)
    assert ik.success.all()
    return ik.q


def feed(
    rec: Recorder,
    rng: np.random.Generator,
    q_of_t,
    t0: float,
    t1: float,
    *,
    T_mocap_base: np.ndarray | None = None,
    pose_noise: float = 5e-5,
) -> None:
    """Joint states at 100 Hz and probe (and base) poses at 120 Hz over [t0, t1) [s]; the
    receive time is the stamp (a clock that follows the stamps)."""
    robot = aria()
    for t in sample_times(t0, t1, 100.0, rng=rng):
        q = q_of_t(np.array([t]))[0]
        rec.on_joints(t, NAMES, np.r_[q + rng.normal(0, 1e-5, 6), 0.0], received_s=t)
    Tb = np.eye(4) if T_mocap_base is None else T_mocap_base
    for t in sample_times(t0 + 0.004, t1, 120.0, rng=rng):
        T = Tb @ forward_kinematics(robot, q_of_t(np.array([t])))[0]
        Tn = perturb_poses(np.stack([T, Tb]), pose_noise, np.deg2rad(0.02), rng)
        rec.on_pose(t, Tn[0], received_s=t)
        if T_mocap_base is not None:
            rec.on_base(t, Tn[1], received_s=t)


def hold(q: np.ndarray):
    return lambda t: np.repeat(q[None], len(t), axis=0)


def test_smooth_step_and_moves():
    """The cosine profile starts and ends at rest; moves and step-and-hold hit their waypoints."""
    np.testing.assert_allclose(
        smooth_step([-1.0, 0.0, 0.5, 1.0, 2.0]), [0, 0, 0.5, 1, 1], atol=1e-15
    )
    qa, qb = np.zeros(6), np.full(6, 0.4)
    T = move_duration(qa, qb, joint_speed=0.5, min_move_s=0.1)
    assert T == pytest.approx(0.5 * np.pi * 0.4 / 0.5)
    m = Move(qa, qb, 10.0, T)
    np.testing.assert_allclose(m.position([9.0, 10.0, 10.0 + T, 99.0]),
                               [qa, qa, qb, qb], atol=1e-15)  # fmt: skip
    assert m.moving(10.0 + T / 2) and not m.moving(10.0 + T)
    # the fastest joint peaks at the requested speed
    t = np.linspace(10.0, 10.0 + T, 2001)
    v = np.gradient(m.position(t)[:, 0], t)
    assert v.max() == pytest.approx(0.5, rel=1e-4)
    traj = step_and_hold(np.array([qa, qb, qa]), hold_s=1.0, joint_speed=0.5, t_start=2.0)
    np.testing.assert_allclose(traj.position(traj.hold_start + 0.5), [qa, qb, qa], atol=1e-15)
    assert traj.duration == pytest.approx(2.0 + 3 * 1.0 + 2 * T)
    with pytest.raises(ValueError, match="jitter_s"):
        sample_times(0.0, 1.0, 100.0, jitter_s=0.01)
    ts = sample_times(0.0, 1.0, 100.0, jitter_s=0.004, rng=1)
    assert ts.size == 100 and np.all(np.diff(ts) > 0)


def test_records_a_still_slot_with_stamps_and_spreads(tmp_path: Path):
    """A still arm at slot 1 gives one row: mean joints, mean pose in the base (through the
    base body), stamps inside the window, spreads of the noise, the error to the target;
    the CSV holds it with the provenance columns and reads back as a dataset."""
    rng = np.random.default_rng(1)
    qs = _slot_q()
    out = tmp_path / "acq.csv"
    rec = Recorder(aria_table2(), out, robot=aria(), base=True)
    T_mb = transform_from_xyz_rpy([0.5, -0.2, 0.0], [0.0, 0.0, 0.4])
    feed(rec, rng, hold(qs[0]), 100.0, 102.0, T_mocap_base=T_mb)
    st = rec.status(now=102.0)
    assert st.ready, st.reason
    assert st.slot == 1 and st.n_slots == 10
    assert st.error is not None and np.linalg.norm(st.error[:3]) < 1e-3
    row = rec.record(now=102.0)
    assert row.slot == 1 and row.id == "s01"
    np.testing.assert_allclose(row.q, qs[0], atol=1e-5)
    err = pose_error(row.T, forward_kinematics(aria(), qs[0])[0])
    assert np.max(np.abs(err[:3])) < 5e-5
    assert 101.5 <= row.t_joints_s <= 102.0 and 101.5 <= row.t_pose_s <= 102.0
    assert row.n_joint_samples >= 45 and row.n_pose_samples >= 55
    assert 0 < row.joint_spread_max_rad < 1e-4
    assert 0 < row.position_spread_max_m < 5e-4
    assert row.target_position_error_m < 1e-4
    assert rec.slot == 2
    assert out.exists()
    header = out.read_text().splitlines()[0].split(",")
    assert header[:7] == ["id", "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad"]
    assert list(PROVENANCE_COLUMNS) == header[-len(PROVENANCE_COLUMNS) :]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        ds = read_csv(out, aria())
    np.testing.assert_allclose(ds.q[0], row.q, atol=1e-15)


def test_refuses_while_moving_and_while_silent(tmp_path: Path):
    """No data, a moving arm, a silent stream, a moving base: NotReady with the reason, and
    nothing is written."""
    rng = np.random.default_rng(2)
    qs = _slot_q()
    out = tmp_path / "acq.csv"
    rec = Recorder(aria_table2(), out, robot=aria(), base=True)
    with pytest.raises(NotReady, match="no joint states yet"):
        rec.record(now=0.0)
    T = move_duration(qs[0], qs[1], joint_speed=0.5)
    move = Move(qs[0], qs[1], 100.0, T)
    feed(rec, rng, move.position, 99.0, 100.0 + T / 2, T_mocap_base=np.eye(4))
    with pytest.raises(NotReady, match=r"the arm is moving \(joint speed .* rad/s > 0.001"):
        rec.record(now=100.0 + T / 2)
    assert not rec.status(now=100.0 + T / 2).ready
    assert "not recorded" in rec.status(now=100.0 + T / 2).message
    # after the move and a full window of rest: ready; 3 s later without data: silent
    feed(rec, rng, move.position, 100.0 + T / 2, 100.0 + T + 1.0, T_mocap_base=np.eye(4))
    assert rec.status(now=100.0 + T + 1.0).ready
    with pytest.raises(NotReady, match=r"no joint states for 2\.0 s"):
        rec.record(now=100.0 + T + 3.0)
    assert not out.exists()
    # a base body that jumps by 3 mm
    T_jump = transform_from_xyz_rpy([0.003, 0, 0], [0, 0, 0])
    feed(rec, rng, move.position, 100.0 + T + 1.0, 100.0 + T + 2.0, T_mocap_base=T_jump)
    with pytest.raises(NotReady, match="the base body moves"):
        rec.record(now=100.0 + T + 2.0)


def test_probe_rotation_counts_as_motion(tmp_path: Path):
    """A probe that only turns (position still) is moving: the lever points see it."""
    rec = Recorder(aria_table2(), tmp_path / "a.csv", robot=aria())
    t = np.arange(0.0, 1.0, 0.01)
    for ti in t:
        rec.on_joints(ti, NAMES, np.r_[_slot_q()[0], 0.0], received_s=ti)
        T = transform_from_xyz_rpy([0.5, 0.3, 0.2], [0.0, 0.0, 0.02 * ti])  # 20 mrad/s
        rec.on_pose(ti, T, received_s=ti)
    with pytest.raises(NotReady, match="probe speed"):
        rec.record(now=1.0)


def test_rows_accumulate_atomically_and_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Each row rewrites the whole CSV through os.replace; a failed write keeps the previous
    file and drops the row; an existing file needs resume, which continues after its last
    slot; the slot wraps after the last one (repeated ids)."""
    import os

    rng = np.random.default_rng(3)
    qs = _slot_q()
    out = tmp_path / "acq.csv"
    rec = Recorder(aria_table2(), out, robot=aria())
    replaced: list[str] = []
    real_replace = os.replace

    def spy(src: str, dst: str) -> None:
        replaced.append(str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    t = 0.0
    for k in range(3):
        feed(rec, rng, hold(qs[k]), t, t + 1.0)
        t += 1.0
        rec.record(now=t)
        assert len(out.read_text().splitlines()) == k + 2
    assert replaced == [str(out)] * 3

    def broken(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken)
    feed(rec, rng, hold(qs[3]), t, t + 1.0)
    t += 1.0
    with pytest.raises(OSError, match="disk full"):
        rec.record(now=t)
    assert len(rec.rows) == 3 and rec.slot == 4
    assert len(out.read_text().splitlines()) == 4
    monkeypatch.setattr(os, "replace", real_replace)
    assert not [p for p in tmp_path.iterdir() if p.name != "acq.csv"]  # no temp files left

    with pytest.raises(InputError, match="the dataset exists"):
        Recorder(aria_table2(), out, robot=aria())
    again = Recorder(aria_table2(), out, robot=aria(), resume=True)
    assert len(again.rows) == 3 and again.slot == 4
    np.testing.assert_allclose(again.rows[2].q, rec.rows[2].q, atol=1e-15)
    assert again.rows[1].n_pose_samples == rec.rows[1].n_pose_samples
    assert again.previous_slot() == 3 and again.next_slot() == 4
    for _ in range(7):
        again.next_slot()
    assert again.slot == 1


def test_joint_names_and_settings_are_checked(tmp_path: Path):
    """Unknown driver names are dropped and reported; bad settings and maps are InputErrors."""
    rec = Recorder(aria_table2(), tmp_path / "a.csv", robot=aria())
    rec.on_joints(0.0, ["a", "b"], [0.0, 0.0], received_s=0.0)
    st = rec.status(now=0.0)
    assert "unknown joint name(s) ['a', 'b']" in st.reason
    with pytest.raises(InputError, match="window_s"):
        AcquireSettings(window_s=0.0)
    with pytest.raises(InputError, match="min_samples"):
        AcquireSettings(min_samples=1)
    with pytest.raises(InputError, match="buffer_s"):
        AcquireSettings(window_s=2.0, buffer_s=1.0)
    with pytest.raises(InputError, match="joint_map"):
        Recorder(aria_table2(), tmp_path / "b.csv", robot=aria(), joint_map={"x": 1})
    with pytest.raises(InputError, match="pose_source"):
        Recorder(aria_table2(), tmp_path / "b.csv", robot=aria(), pose_source="guess")  # type: ignore[arg-type]


def test_target_pose_source_stores_the_slot(tmp_path: Path):
    """With pose_source='target' a row holds the slot's target pose (the fixture procedure)."""
    rng = np.random.default_rng(4)
    qs = _slot_q()
    rec = Recorder(aria_table2(), tmp_path / "a.csv", robot=aria(), pose_source="target")
    feed(rec, rng, hold(qs[0]), 0.0, 1.0)
    row = rec.record(now=1.0)
    np.testing.assert_array_equal(row.T, aria_table2().poses[0])
    assert row.target_position_error_m < 1e-4


def test_robot_line_is_written_kept_on_resume_and_another_model_refused(tmp_path: Path):
    """A Recorder given the robot line writes it first on every rewrite; resuming with the
    same model keeps the rows (line numbers after the robot line); resuming with a model
    whose sha256 differs is refused naming the key, and the file is left as it was."""
    from kincal.dataset import robot_comment
    from kincal.io.model_file import model_sha256

    rng = np.random.default_rng(5)
    qs = _slot_q()
    out = tmp_path / "acq.csv"
    line = robot_comment("ARIA", model_sha256(aria()), "aria")
    rec = Recorder(aria_table2(), out, robot=aria(), comment=line)
    t = 0.0
    for k in range(2):
        feed(rec, rng, hold(qs[k]), t, t + 1.0)
        t += 1.0
        rec.record(now=t)
        lines = out.read_text().splitlines()
        assert lines[0] == "# " + line and len(lines) == k + 3
    again = Recorder(aria_table2(), out, robot=aria(), resume=True, comment=line)
    assert len(again.rows) == 2 and again.slot == 3
    np.testing.assert_allclose(again.rows[1].q, rec.rows[1].q, atol=1e-15)
    before = out.read_bytes()
    other = aria().with_parameters(aria().parameters + 1e-3)
    with pytest.raises(InputError, match="another robot model") as exc:
        Recorder(aria_table2(), out, robot=other, resume=True,
                 comment=robot_comment("ARIA", model_sha256(other), "other.yaml"))  # fmt: skip
    assert exc.value.key == "robot"
    assert out.read_bytes() == before


def test_ros_acquire_main_requires_the_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    """``python -m kincal.ros.acquire`` without --robot exits 2 (argparse) naming --robot,
    before any ROS call and without writing the dataset."""
    from kincal.ros.acquire import main

    out = tmp_path / "acq.csv"
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(out), "--no-ui"])
    assert exc.value.code == 2
    assert "--robot" in capsys.readouterr().err
    assert not out.exists()


def test_kincal_acquire_passes_the_robot_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """``kincal acquire --robot aria`` hands run_acquire the robot line of robot_record (the
    node then writes it first, test above); no ROS is started (run_acquire is replaced)."""
    from typer.testing import CliRunner

    import kincal.ros.acquire
    from kincal.cli import app
    from kincal.cli._common import robot_record

    seen: dict[str, object] = {}

    def fake_run_acquire(out: object, **kw: object) -> int:
        seen.update(kw)
        return 0

    monkeypatch.setattr(kincal.ros.acquire, "run_acquire", fake_run_acquire)
    res = CliRunner().invoke(app, ["acquire", "--out", str(tmp_path / "a.csv"), "--robot",
                                   "aria", "--no-ui"])  # fmt: skip
    assert res.exit_code == 0, res.output
    sha = robot_record("aria", aria())["sha256"]
    assert seen["comment"] == f"robot: ARIA; model sha256 {sha}; source: aria"
