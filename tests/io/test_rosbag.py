"""Tests of kincal.io.rosbag: bags written here with rosbags' own writers (ROS 1 .bag, ROS 2
.db3 and .mcap) from a simulated step-and-hold run of ARIA through the fixture slots of paper
Table 2, joint states as the ARIA driver publishes them and probe / base poses as
mocap_optitrack does (paper sec. 5.1, Fig. 10)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="needs the 'bag' extra: pip install 'kincal[bag]'")

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from kincal.cli import app
from kincal.dataset import DatasetWarning, read_csv
from kincal.errors import InputError
from kincal.fixture import aria_table2, reach
from kincal.io.rosbag import (
    JOINTS_TOPIC,
    JointStates,
    PoseStream,
    default_joint_map,
    estimate_clock_offset,
    import_bag,
    load_joint_map,
    mocap_pose_topic,
    read_bag,
    synchronise,
)
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.robots import aria
from kincal.ros.simulate import sample_times, step_and_hold
from kincal.simulation import perturb_poses
from kincal.spatial import pose_error, quat_wxyz_from_matrix, transform_from_xyz_rpy

PROBE = mocap_pose_topic("probe")
BASE = mocap_pose_topic("aria_base")
EPOCH = 1.7e9  # stamps near today's, as ROS time is [s]


@dataclass
class Recording:
    """A simulated run: joint and pose samples, the truth behind them."""

    q_slots: np.ndarray  # (m, 6) joint values held [rad]
    T_slots: np.ndarray  # (m, 4, 4) true T_base_ee held [m]
    tj: np.ndarray  # joint stamps, joint clock [s]
    q: np.ndarray  # (F, 6) [rad]
    tp: np.ndarray  # pose stamps, pose clock [s]
    T_probe: np.ndarray  # (G, 4, 4) T_mocap_probe [m]
    T_base: np.ndarray  # (G, 4, 4) T_mocap_base samples [m]
    T_mocap_base: np.ndarray  # (4, 4) truth
    offset_s: float  # pose clock - joint clock [s]


_SLOTS: dict[str, np.ndarray] = {}


def _slots() -> np.ndarray:
    if "q" not in _SLOTS:
        ik = reach(aria(), aria_table2())
        assert ik.success.all()
        _SLOTS["q"] = ik.q
    return _SLOTS["q"]


def simulate(
    rng: np.random.Generator,
    *,
    robot: Robot | None = None,
    offset_s: float = 0.05,
    slots: int = 10,
    hold_s: float = 2.0,
    joint_rate_hz: float = 100.0,
    pose_rate_hz: float = 120.0,
    position_std: float = 5e-5,
    rotation_std: float = float(np.deg2rad(0.02)),
    joint_std: float = 1e-5,
) -> Recording:
    """Step-and-hold through the first ``slots`` fixture slots, sampled by both streams."""
    if robot is None:
        robot = aria()
        qs = _slots()[:slots]
    else:
        ik = reach(robot, aria_table2())
        assert ik.success.all()
        qs = ik.q[:slots]
    traj = step_and_hold(qs, hold_s=hold_s, joint_speed=0.5, t_start=1.0)
    end = traj.duration + 1.0
    tj = sample_times(0.0, end, joint_rate_hz, jitter_s=1e-3, rng=rng)
    q = traj.position(tj) + rng.normal(0.0, joint_std, (tj.size, 6))
    t_true = sample_times(0.003, end, pose_rate_hz, jitter_s=1e-3, rng=rng)
    T_mb = transform_from_xyz_rpy([1.2, -0.4, 0.05], [0.02, -0.03, 2.0])
    T_true = T_mb @ forward_kinematics(robot, traj.position(t_true))
    T_probe = perturb_poses(T_true, position_std, rotation_std, rng)
    T_base = perturb_poses(np.repeat(T_mb[None], t_true.size, 0), position_std, rotation_std, rng)
    return Recording(
        q_slots=qs,
        T_slots=forward_kinematics(robot, qs),
        tj=EPOCH + tj,
        q=q,
        tp=EPOCH + t_true + offset_s,
        T_probe=T_probe,
        T_base=T_base,
        T_mocap_base=T_mb,
        offset_s=offset_s,
    )


def _messages(kind: str):
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    types = ts.types
    Time = types["builtin_interfaces/msg/Time"]
    Header = types["std_msgs/msg/Header"]

    def header(k: int, t: float, frame: str):
        ns = round(t * 1e9)
        stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        if kind == "ros1":
            return Header(seq=k, stamp=stamp, frame_id=frame)
        return Header(stamp=stamp, frame_id=frame)

    def joint_state(k: int, t: float, names: list[str], pos: np.ndarray):
        return types["sensor_msgs/msg/JointState"](
            header=header(k, t, ""),
            name=names,
            position=np.asarray(pos, dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )

    def pose(k: int, t: float, T: np.ndarray):
        if np.all(np.isfinite(T)):
            xyz, wxyz = T[:3, 3], quat_wxyz_from_matrix(T[:3, :3])
        else:  # an untracked body: zeros
            xyz, wxyz = np.zeros(3), np.zeros(4)
        return types["geometry_msgs/msg/PoseStamped"](
            header=header(k, t, "world"),
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=wxyz[1], y=wxyz[2], z=wxyz[3], w=wxyz[0]
                ),
            ),
        )

    return ts, joint_state, pose


def write_bag(
    path: Path,
    rec: Recording,
    *,
    kind: str = "ros1",
    names: list[str] | None = None,
    extra_positions: list[float] | None = None,
    base: bool = True,
    stamp_override: dict[tuple[str, int], float] | None = None,
) -> Path:
    """Write ``rec`` as a bag: ``kind`` is ros1 (.bag), db3 or mcap (ROS 2 directories).

    Messages are written in receive order (stamp + a small transport delay); the joint
    messages carry ``names`` (default ``arm_joint_1..6`` plus ``gripper``).
    """
    ts, joint_state, pose = _messages(kind)
    if names is None:
        names = [f"arm_joint_{i}" for i in range(1, 7)] + ["gripper"]
    extra = [0.02] * (len(names) - 6) if extra_positions is None else extra_positions
    override = stamp_override or {}
    events = []
    for k in range(rec.tj.size):
        t = override.get(("joints", k), rec.tj[k])
        msg = joint_state(k, t, names, np.r_[rec.q[k], extra])
        events.append((rec.tj[k] + 0.002, JOINTS_TOPIC, msg))
    streams = [(PROBE, rec.T_probe)] + ([(BASE, rec.T_base)] if base else [])
    for topic, TT in streams:
        for k in range(rec.tp.size):
            t = override.get((topic, k), rec.tp[k])
            events.append((rec.tp[k] + 0.001, topic, pose(k, t, TT[k])))
    events.sort(key=lambda e: e[0])
    serialize = ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr
    if kind == "ros1":
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer as w:
        conns = {}
        for topic, typ in [
            (JOINTS_TOPIC, "sensor_msgs/msg/JointState"),
            *[(t, "geometry_msgs/msg/PoseStamped") for t, _ in streams],
        ]:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
        for t_recv, topic, msg in events:
            w.write(conns[topic], round(t_recv * 1e9), serialize(msg, msg.__msgtype__))
    return path


def _read_dataset(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)  # the provenance columns
        return read_csv(path, aria())


# ----------------------------------------------------------------------------------------
# joint map


def test_default_joint_map_is_aria_driver_names():
    """arm_joint_i maps to joint i (1-based) and the gripper is ignored."""
    m = default_joint_map()
    assert [m[f"arm_joint_{i}"] for i in range(1, 7)] == [1, 2, 3, 4, 5, 6]
    assert m["gripper"] is None
    with pytest.raises(InputError, match="n_joints"):
        default_joint_map(0)


def test_load_joint_map_round_trip(tmp_path: Path):
    """A YAML joint map, flat or under 'joints', loads to names -> numbers / None."""
    f = tmp_path / "map.yaml"
    f.write_text("j_a: 2\nj_b: 1\ntool: null\n")
    assert load_joint_map(f) == {"j_a": 2, "j_b": 1, "tool": None}
    f.write_text("joints:\n  j_a: 1\n")
    assert load_joint_map(f) == {"j_a": 1}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[1, 2]", "mapping"),
        ("a: 1\nb: 1\n", r"\[1\] given twice"),
        ("a: 1\nb: 3\n", r"\[2\] missing"),
        ("a: 0\n", "joint number >= 1"),
        ("a: one\n", "joint number >= 1"),
        ("a: true\n", "joint number >= 1"),
        ("a: null\n", "maps no name"),
        ("a: [1\n", "not valid YAML"),
    ],
)
def test_load_joint_map_rejects_bad_files(tmp_path: Path, text: str, match: str):
    """Each bad joint map is an InputError naming the file."""
    f = tmp_path / "map.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        load_joint_map(f)
    assert str(f) in str(exc.value)


def test_load_joint_map_missing_file(tmp_path: Path):
    """A missing joint-map file is an InputError naming it."""
    with pytest.raises(InputError, match="cannot read"):
        load_joint_map(tmp_path / "nope.yaml")


# ----------------------------------------------------------------------------------------
# import, end to end


def test_import_ros1_bag_recovers_the_slots(tmp_path: Path):
    """A ROS 1 bag of the ten Table 2 slots gives ten rows matching the truth: joints to
    1e-5 rad, poses in the base (through the base body) to 0.05 mm / 0.01 deg, the 50 ms
    clock offset to 5 ms, and a dataset CSV that reads back."""
    rng = np.random.default_rng(20)
    rec = simulate(rng)
    bag = write_bag(tmp_path / "run.bag", rec)
    out = tmp_path / "dataset.csv"
    res = import_bag(bag, pose_topic=PROBE, base_pose_topic=BASE, out_path=out)
    assert res.clock.method == "fk-speed"
    assert abs(res.clock.offset_s - 0.05) < 5e-3
    assert res.clock.correlation > 0.95
    assert len(res.dataset) == 10
    assert res.dataset.ids == tuple(f"p{k:03d}" for k in range(1, 11))
    np.testing.assert_allclose(res.q, rec.q_slots, atol=1e-5)
    err = pose_error(res.T_base_ee, rec.T_slots)
    assert np.max(np.abs(err[:, :3])) < 5e-5
    assert np.max(np.abs(err[:, 3:])) < np.deg2rad(0.01)
    np.testing.assert_allclose(res.T_mocap_base, rec.T_mocap_base, atol=1e-4)
    # stamps and spreads
    assert res.stamps.shape == (10,)
    assert np.all(np.diff(res.stamps) > 1.0)
    np.testing.assert_allclose(res.sync.t_pose - res.sync.t_joints, 0.05, atol=0.02)
    assert np.all(res.sync.joint_spread < 1e-4)
    assert np.all(res.sync.position_spread < 5e-4)
    assert np.all(res.sync.n_pose_samples > 100)
    assert res.sync.dropped == ()
    assert np.all(res.sync.max_stamp_gap <= 0.02)
    assert "clock offset +5" in res.summary()
    ds = _read_dataset(out)
    np.testing.assert_allclose(ds.q, res.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ds.T, res.T_base_ee, atol=1e-12)
    header = out.read_text().splitlines()[0].split(",")
    for column in ("t_joints_s", "t_pose_s", "position_spread_max_m", "rotation_spread_rad"):
        assert column in header


@pytest.mark.parametrize("kind", ["db3", "mcap"])
def test_import_ros2_bags(tmp_path: Path, kind: str):
    """ROS 2 bags, as a directory and as the single storage file, give the same rows."""
    rng = np.random.default_rng(21)
    rec = simulate(rng, slots=4, offset_s=-0.03)
    bag = write_bag(tmp_path / "run", rec, kind=kind)
    res_dir = import_bag(bag, pose_topic=PROBE, base_pose_topic=BASE)
    files = sorted(bag.glob(f"*.{kind}"))
    assert len(files) == 1
    res_file = import_bag(files[0], pose_topic=PROBE, base_pose_topic=BASE)
    for res in (res_dir, res_file):
        assert len(res.dataset) == 4
        assert abs(res.clock.offset_s + 0.03) < 5e-3
        np.testing.assert_allclose(res.q, rec.q_slots, atol=1e-5)
    np.testing.assert_array_equal(res_dir.q, res_file.q)


def test_import_without_base_topic_keeps_the_pose_frame(tmp_path: Path):
    """Without a base topic the poses stay in the mocap frame (T_mocap_base = identity)."""
    rng = np.random.default_rng(22)
    rec = simulate(rng, slots=3)
    bag = write_bag(tmp_path / "run.bag", rec, base=False)
    res = import_bag(bag, pose_topic=PROBE)
    np.testing.assert_array_equal(res.T_mocap_base, np.eye(4))
    err = pose_error(res.T_base_ee, rec.T_mocap_base @ rec.T_slots)
    assert np.max(np.abs(err[:, :3])) < 5e-5


def test_import_with_joint_map_file_and_given_offset(tmp_path: Path):
    """Other driver names, in another order, through a joint-map file; a given offset is used
    as is; T_probe_ee is applied on the right."""
    rng = np.random.default_rng(23)
    rec = simulate(rng, slots=3)
    names = ["j6", "j5", "j4", "j3", "j2", "j1"]
    rec.q = rec.q[:, ::-1].copy()
    bag = write_bag(tmp_path / "run.bag", rec, names=names, extra_positions=[])
    rec.q = rec.q[:, ::-1].copy()
    jmap = tmp_path / "map.yaml"
    jmap.write_text("".join(f"j{i}: {i}\n" for i in range(1, 7)))
    T_pe = transform_from_xyz_rpy([0.0, 0.0, 0.05], [0.0, 0.0, 0.0])
    res = import_bag(
        bag, pose_topic=PROBE, base_pose_topic=BASE, joint_map=jmap, clock_offset_s=0.05,
        T_probe_ee=T_pe,
    )  # fmt: skip
    assert res.clock.method == "given"
    assert res.clock.offset_s == 0.05
    assert res.streams.joints.names == tuple(f"j{i}" for i in range(1, 7))
    np.testing.assert_allclose(res.q, rec.q_slots, atol=1e-5)
    err = pose_error(res.T_base_ee, rec.T_slots @ T_pe)
    assert np.max(np.abs(err[:, :3])) < 5e-5


def test_import_bridges_untracked_frames(tmp_path: Path):
    """Probe messages with a zero quaternion (body not tracked) are skipped, not averaged."""
    rng = np.random.default_rng(24)
    rec = simulate(rng, slots=3)
    lost = rng.choice(rec.tp.size, size=rec.tp.size // 50, replace=False)
    rec.T_probe[lost] = np.nan
    bag = write_bag(tmp_path / "run.bag", rec)
    streams = read_bag(bag, pose_topic=PROBE, base_pose_topic=BASE)
    assert np.isnan(streams.pose.T[lost, 0, 0]).all()
    res = import_bag(bag, pose_topic=PROBE, base_pose_topic=BASE)
    assert len(res.dataset) == 3
    err = pose_error(res.T_base_ee, rec.T_slots)
    assert np.max(np.abs(err[:, :3])) < 5e-5


def test_import_writes_degrees_and_millimetres(tmp_path: Path):
    """degrees=True, mm=True write _deg / _mm columns that read back to the same values."""
    rng = np.random.default_rng(25)
    rec = simulate(rng, slots=3)
    bag = write_bag(tmp_path / "run.bag", rec)
    out = tmp_path / "ds.csv"
    res = import_bag(
        bag, pose_topic=PROBE, base_pose_topic=BASE, out_path=out, degrees=True, mm=True,
        provenance_columns=False,
    )  # fmt: skip
    header = out.read_text().splitlines()[0]
    assert header.startswith("id,q1_deg") and "x_mm" in header and "t_pose_s" not in header
    ds = read_csv(out, aria())
    np.testing.assert_allclose(ds.q, res.q, atol=1e-12)


# ----------------------------------------------------------------------------------------
# clock offset


@pytest.mark.parametrize("offset_s", [-0.2, -0.05, 0.0, 0.05, 0.12])
def test_clock_offset_fk_speed_within_5_ms(offset_s: float):
    """The model-based estimate recovers offsets of either sign within 5 ms (in fact ~1 ms)."""
    rng = np.random.default_rng(30)
    rec = simulate(rng, slots=6, offset_s=offset_s)
    joints = JointStates("j", rec.tj, rec.q, tuple("abcdef"), np.arange(rec.tj.size))
    pose = PoseStream("p", rec.tp, rec.T_probe, "world", np.arange(rec.tp.size))
    est = estimate_clock_offset(joints, pose, robot=aria())
    assert abs(est.offset_s - offset_s) < 2e-3
    assert est.lags_s.shape == est.scores.shape
    assert est.scores.max() == pytest.approx(est.correlation, abs=1e-3)


def test_clock_offset_without_model_within_5_ms():
    """Without a model (joint-speed norm against probe speed) a 50 ms offset is still found
    within 5 ms; the shape mismatch of the two profiles costs a few milliseconds."""
    rng = np.random.default_rng(31)
    rec = simulate(rng, offset_s=0.05)
    joints = JointStates("j", rec.tj, rec.q, tuple("abcdef"), np.arange(rec.tj.size))
    pose = PoseStream("p", rec.tp, rec.T_probe, "world", np.arange(rec.tp.size))
    est = estimate_clock_offset(joints, pose)
    assert est.method == "joint-speed"
    assert abs(est.offset_s - 0.05) < 5e-3


def test_clock_offset_rejects_still_or_short_streams():
    """No motion, or streams too short for the search range, are InputErrors."""
    t = EPOCH + np.arange(0.0, 20.0, 0.01)
    joints = JointStates("j", t, np.zeros((t.size, 6)), tuple("abcdef"), np.arange(t.size))
    pose = PoseStream("p", t, np.repeat(np.eye(4)[None], t.size, 0), "", np.arange(t.size))
    with pytest.raises(InputError, match="no motion"):
        estimate_clock_offset(joints, pose)
    with pytest.raises(InputError, match="too short"):
        estimate_clock_offset(joints, pose, max_offset_s=6.0)
    with pytest.raises(InputError, match="max_offset_s"):
        estimate_clock_offset(joints, pose, max_offset_s=0.0)


# ----------------------------------------------------------------------------------------
# synchronisation


def test_synchronise_pairs_nearest_stamps_on_plateaus():
    """Rows average only nearest-stamp pairs within the tolerance, on common plateaus; a
    joint stream sampled too sparsely for the tolerance drops every plateau, with reasons."""
    rng = np.random.default_rng(40)
    rec = simulate(rng, slots=3, offset_s=0.0)
    s = synchronise(rec.tj, rec.q, rec.tp, rec.T_probe, tolerance_s=0.005)
    assert len(s) == 3
    assert np.all(s.max_stamp_gap <= 0.005)
    np.testing.assert_allclose(s.q, rec.q_slots, atol=1e-5)
    assert np.all(s.t_start < s.t_pose) and np.all(s.t_pose < s.t_end)
    # 10 Hz joints: most pose samples have no joint sample within 4 ms, rows use fewer pairs
    sparse = slice(None, None, 10)
    s2 = synchronise(rec.tj[sparse], rec.q[sparse], rec.tp, rec.T_probe, tolerance_s=0.004)
    assert len(s2) == 3
    assert np.all(s2.n_pose_samples < 0.5 * s.n_pose_samples)
    assert np.all(s2.max_stamp_gap <= 0.004)
    with pytest.raises(InputError, match="no joint sample within 1e-09 s"):
        synchronise(rec.tj, rec.q, rec.tp, rec.T_probe, tolerance_s=1e-9)
    with pytest.raises(InputError, match="no static pose common"):
        synchronise(rec.tj, rec.q, rec.tp + 100.0, rec.T_probe)


def test_synchronise_rejects_bad_arguments():
    """Shape mismatches and bad tolerances name the argument."""
    t = np.arange(10.0)
    with pytest.raises(InputError, match=r"'q'|q:"):
        synchronise(t, np.zeros((9, 6)), t, np.zeros((10, 4, 4)))
    with pytest.raises(InputError, match="T"):
        synchronise(t, np.zeros((10, 6)), t, np.zeros((10, 3, 3)))
    with pytest.raises(InputError, match="tolerance_s"):
        synchronise(t, np.zeros((10, 6)), t, np.zeros((10, 4, 4)), tolerance_s=-1.0)


# ----------------------------------------------------------------------------------------
# errors


@pytest.fixture(scope="module")
def small_recording() -> Recording:
    return simulate(np.random.default_rng(50), slots=2)


def test_missing_topic_lists_the_available_ones(tmp_path: Path, small_recording: Recording):
    """A topic not in the bag is named, with the bag's topics and types."""
    bag = write_bag(tmp_path / "run.bag", small_recording)
    with pytest.raises(InputError, match="'/mocap_node/tool/pose' is not in the bag") as exc:
        import_bag(bag, pose_topic=mocap_pose_topic("tool"))
    assert "/mocap_node/probe/pose [geometry_msgs/msg/PoseStamped]" in str(exc.value)
    assert str(bag) in str(exc.value)
    with pytest.raises(InputError, match="holds geometry_msgs/msg/PoseStamped, expected sensor"):
        import_bag(bag, pose_topic=PROBE, joints_topic=BASE)
    with pytest.raises(InputError, match="is the joint-state topic"):
        read_bag(bag, pose_topic=JOINTS_TOPIC)
    with pytest.raises(InputError, match="also the probe pose topic"):
        read_bag(bag, pose_topic=PROBE, base_pose_topic=PROBE)


def test_zero_stamps_name_topic_and_message(tmp_path: Path, small_recording: Recording):
    """A message with a zero header stamp is reported by topic and index; receive times work."""
    bag = write_bag(tmp_path / "run.bag", small_recording, stamp_override={(PROBE, 7): 0.0})
    with pytest.raises(InputError, match=r"topic '/mocap_node/probe/pose', message 7: zero"):
        read_bag(bag, pose_topic=PROBE)
    streams = read_bag(bag, pose_topic=PROBE, stamps="receive")
    assert streams.pose.t[7] > EPOCH
    with pytest.raises(InputError, match="stamps"):
        read_bag(bag, pose_topic=PROBE, stamps="wall")  # type: ignore[arg-type]


def test_non_monotonic_time_names_the_message(tmp_path: Path, small_recording: Recording):
    """A stamp that goes back is reported with the topic and the index of the message."""
    rec = small_recording
    bag = write_bag(tmp_path / "run.bag", rec, stamp_override={("joints", 40): float(rec.tj[38])})
    with pytest.raises(InputError, match=r"'/out/joint_states', message 40: time is not incr"):
        read_bag(bag, pose_topic=PROBE)


def test_unknown_and_missing_joint_names(tmp_path: Path, small_recording: Recording):
    """Names outside the joint map, and mapped joints absent from a message, are errors that
    name topic and message; mapping the extra name to None accepts the bag."""
    names = [f"arm_joint_{i}" for i in range(1, 7)] + ["wrist_camera"]
    bag = write_bag(tmp_path / "run.bag", small_recording, names=names)
    with pytest.raises(InputError, match=r"message 0: unknown joint name\(s\) \['wrist_camera'\]"):
        read_bag(bag, pose_topic=PROBE)
    jmap = {**default_joint_map(), "wrist_camera": None}
    assert read_bag(bag, pose_topic=PROBE, joint_map=jmap).joints.q.shape[1] == 6
    jmap7 = {**default_joint_map(), "arm_joint_7": 7}
    with pytest.raises(
        InputError, match=r"no position for model joint\(s\) \['7 \(arm_joint_7\)'\]"
    ):
        read_bag(bag, pose_topic=PROBE, joint_map={**jmap7, "wrist_camera": None})


def test_moving_base_is_rejected(tmp_path: Path):
    """A base body that moves by more than max_base_spread_m is an InputError."""
    rec = simulate(np.random.default_rng(51), slots=2)
    rec.T_base[rec.tp.size // 2 :, 0, 3] += 0.005
    bag = write_bag(tmp_path / "run.bag", rec)
    with pytest.raises(InputError, match=r"base body is .* mm from its mean pose"):
        import_bag(bag, pose_topic=PROBE, base_pose_topic=BASE)


def test_unreadable_bags(tmp_path: Path):
    """Missing or corrupt bags are InputErrors naming the path."""
    with pytest.raises(InputError, match="no such bag"):
        read_bag(tmp_path / "nope.bag", pose_topic=PROBE)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(InputError, match=r"junk\.bag"):
        read_bag(junk, pose_topic=PROBE)


def test_model_with_other_joint_count_is_rejected(tmp_path: Path, small_recording: Recording):
    """A robot whose joint count differs from the joint map's is an InputError."""
    bag = write_bag(tmp_path / "run.bag", small_recording)
    jmap = {f"arm_joint_{i}": i for i in range(1, 6)} | {"arm_joint_6": None, "gripper": None}
    with pytest.raises(InputError, match="has 6 joints, the joint map 5"):
        import_bag(bag, pose_topic=PROBE, joint_map=jmap, robot=aria())


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_bag_to_calibration_through_the_cli_recovers_the_robot(tmp_path: Path, kind: str):
    """Round trip (issue: acquisition): a virtual ARIA with manufacturing errors -> a ROS 1 or
    ROS 2 bag -> ``kincal import bag`` -> ``kincal calibrate``: the 24 identified parameters
    come back within 5 standard errors of the truth, and the CLI exits 0 at each step."""
    import json

    from typer.testing import CliRunner

    from conftest import perturbed_aria
    from kincal.cli import app

    rng = np.random.default_rng(33)
    true = perturbed_aria(rng)
    rec = simulate(rng, robot=true, position_std=5e-5, rotation_std=float(np.deg2rad(0.01)))
    bag = write_bag(tmp_path / ("run.bag" if kind == "ros1" else "run"), rec, kind=kind)
    data = tmp_path / "data.csv"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "bag", str(bag), "--robot", "aria", "--pose", PROBE,
                              "--base-pose", BASE, "--out", str(data)])  # fmt: skip
    assert res.exit_code == 0, res.output
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(data), "--robot", "aria", "--method", "ols", "--out-dir", str(out),
                              "--sigma-pos-mm", "0.05", "--sigma-rot-deg", "0.01"])  # fmt: skip
    assert res.exit_code == 0, res.output
    record = json.loads((out / "calibration.json").read_text())
    params = record["results"]["ols"]["parameters"]
    assert len(params) == 24
    for p in params:
        err = abs(p["identified"] - true.parameter(p["name"]))
        assert err < 5 * p["standard_error"] + 1e-12, (p["name"], err, p["standard_error"])


def test_import_bag_csv_starts_with_the_robot_line(tmp_path: Path):
    """``kincal import bag --robot FILE`` writes a dataset CSV whose first line names the
    robot, the model sha256 of robot_record (the model as used) and the --robot value; the
    CSV reads back with every synchronised row."""
    from kincal.cli._common import robot_record
    from kincal.io.model_file import save_robot

    rng = np.random.default_rng(34)
    rec = simulate(rng, robot=aria())
    bag = write_bag(tmp_path / "run.bag", rec, kind="ros1")
    model = tmp_path / "my_aria.yaml"
    save_robot(aria(), model)
    data = tmp_path / "data.csv"
    res = CliRunner().invoke(app, ["import", "bag", str(bag), "--robot", str(model), "--pose",
                                   PROBE, "--base-pose", BASE, "--out", str(data)])  # fmt: skip
    assert res.exit_code == 0, res.output
    record = robot_record(str(model), aria())
    first = data.read_text().splitlines()[0]
    assert first == f"# robot: ARIA; model sha256 {record['sha256']}; source: {model}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)  # the provenance columns
        ds = read_csv(data, aria())
    assert len(ds) == len(data.read_text().splitlines()) - 2 > 0


@pytest.mark.parametrize("where", [0.3, 0.6, 0.9])
def test_corrupted_bag_body_is_a_clear_error(tmp_path: Path, where: float):
    """A ROS 1 bag whose body is overwritten with garbage part way in: ``kincal import bag``
    exits 2 naming the file, with no traceback and no output file (issue 14)."""
    rec = simulate(np.random.default_rng(21))
    bag = write_bag(tmp_path / "run.bag", rec)
    data = bytearray(bag.read_bytes())
    k = int(where * len(data))
    data[k : k + 400] = np.random.default_rng(1).integers(0, 256, 400, dtype=np.uint8).tobytes()
    bag.write_bytes(bytes(data))
    out = tmp_path / "dataset.csv"
    res = CliRunner().invoke(
        app, ["import", "bag", str(bag), "--pose", PROBE, "--base-pose", BASE, "--robot", "aria",
              "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 2, (res.output, res.exception)
    assert str(bag) in res.output.replace("\n", "")
    assert not out.exists()
