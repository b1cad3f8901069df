"""``kincal import bag --bodies``: more PoseStamped bodies per static pose, b2_x_m .. columns."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="needs the 'bag' extra: pip install 'kincal[bag]'")

from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from kincal.cli import app
from kincal.dataset import DatasetWarning, read_csv
from kincal.errors import InputError
from kincal.fixture import aria_table2, reach
from kincal.io.ros_topics import JOINTS_TOPIC
from kincal.io.rosbag import import_bag
from kincal.kinematics import forward_kinematics
from kincal.markers import offset_transforms
from kincal.robots import aria
from kincal.ros.simulate import sample_times, step_and_hold
from kincal.spatial import quat_wxyz_from_matrix, transform_from_xyz_rpy

EPOCH = 1.7e9
PROBE, BASE, SECOND = "/mocap/probe/pose", "/mocap/base/pose", "/mocap/second/pose"
#: body 2 from the tool frame: [x, y, z] [m], rotation vector [rad]
OFFSET = np.array([[0.0] * 6, [0.05, 0.02, -0.01, 0.4, -1.1, 2.0]])


def _write(path: Path, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A ROS 1 bag: ARIA stepping through 5 of the Table 2 slots; joints at 100 Hz, the probe,
    the base and a second body at 120 Hz, noise-free; the second body untracked during the 4th
    hold. Returns the slot joints and the true body poses in the base (5, 2, 4, 4)."""
    robot = aria()
    q_slots = reach(robot, aria_table2()).q[:5]
    traj = step_and_hold(q_slots, hold_s=2.0, joint_speed=0.5, t_start=1.0)
    end = traj.duration + 1.0
    tj = sample_times(0.0, end, 100.0, jitter_s=1e-3, rng=rng)
    tp = sample_times(0.003, end, 120.0, jitter_s=1e-3, rng=rng)
    T_mb = transform_from_xyz_rpy([1.2, -0.4, 0.05], [0.02, -0.03, 2.0])
    O = offset_transforms(OFFSET)
    T = T_mb @ forward_kinematics(robot, traj.position(tp))
    want = forward_kinematics(robot, q_slots)[:, None] @ O[None]
    ts = get_typestore(Stores.ROS1_NOETIC)
    ty = ts.types

    def header(k: int, t: float):  # type: ignore[no-untyped-def]
        ns = round(t * 1e9)
        return ty["std_msgs/msg/Header"](seq=k, stamp=ty["builtin_interfaces/msg/Time"](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id="world")  # fmt: skip

    def pose(k: int, t: float, P: np.ndarray | None):  # type: ignore[no-untyped-def]
        xyz, wxyz = (
            (np.zeros(3), np.zeros(4))
            if P is None
            else (P[:3, 3], quat_wxyz_from_matrix(P[:3, :3]))
        )
        return ty["geometry_msgs/msg/PoseStamped"](header=header(k, t), pose=ty[
            "geometry_msgs/msg/Pose"](position=ty["geometry_msgs/msg/Point"](
                x=xyz[0], y=xyz[1], z=xyz[2]), orientation=ty["geometry_msgs/msg/Quaternion"](
                x=wxyz[1], y=wxyz[2], z=wxyz[3], w=wxyz[0])))  # fmt: skip

    events = []
    q = traj.position(tj)
    for k in range(tj.size):
        msg = ty["sensor_msgs/msg/JointState"](
            header=header(k, EPOCH + tj[k]), name=[f"arm_joint_{i}" for i in range(1, 7)],
            position=q[k], velocity=np.zeros(0), effort=np.zeros(0),
        )  # fmt: skip
        events.append((EPOCH + tj[k] + 0.002, JOINTS_TOPIC, msg))
    hold4 = (tp > traj.hold_start[3] - 0.2) & (tp < traj.hold_end[3] + 0.2)
    for k in range(tp.size):
        t = EPOCH + tp[k]
        events.append((t + 0.001, PROBE, pose(k, t, T[k])))
        events.append((t + 0.001, BASE, pose(k, t, T_mb)))
        events.append((t + 0.001, SECOND, pose(k, t, None if hold4[k] else T[k] @ O[1])))
    events.sort(key=lambda e: e[0])
    with Writer(path) as w:
        conns = {JOINTS_TOPIC: w.add_connection(JOINTS_TOPIC, "sensor_msgs/msg/JointState",
                                                typestore=ts)}  # fmt: skip
        for topic in (PROBE, BASE, SECOND):
            conns[topic] = w.add_connection(topic, "geometry_msgs/msg/PoseStamped", typestore=ts)
        for t_recv, topic, msg in events:
            w.write(conns[topic], round(t_recv * 1e9), ts.serialize_ros1(msg, msg.__msgtype__))
    want[3, 1] = np.nan
    return q_slots, want


def test_import_bag_body_topics(tmp_path: Path) -> None:
    """``import_bag(body_topics=...)`` gives one row per static pose with the probe as body 1
    and each body topic averaged over the row's interval in the base frame: equal to the true
    poses to 1e-6 (noise-free, sampled while holding), body 2 missing in the row where it was
    untracked; ``kincal import bag --bodies`` writes the same b2_* columns; mixing with marker
    topics is refused."""
    rng = np.random.default_rng(5)
    path = tmp_path / "run.bag"
    q_slots, want = _write(path, rng)
    res = import_bag(path, pose_topic=PROBE, base_pose_topic=BASE, body_topics=(SECOND,),
                     clock_offset_s=0.0)  # fmt: skip
    B = res.dataset.bodies
    assert B is not None and B.shape == (5, 2, 4, 4)
    np.testing.assert_array_equal(np.isnan(B), np.isnan(want))
    np.testing.assert_allclose(B, want, atol=1e-6)
    np.testing.assert_allclose(res.dataset.q, q_slots, atol=1e-6)
    out = tmp_path / "b.csv"
    r = CliRunner().invoke(app, ["import", "bag", str(path), "--robot", "aria", "--pose", PROBE,
                                 "--base-pose", BASE, "--clock-offset-s", "0", "--out", str(out),
                                 "--bodies", SECOND])  # fmt: skip
    assert r.exit_code == 0, r.output
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        ds = read_csv(out, aria())
    assert ds.bodies is not None
    np.testing.assert_allclose(ds.bodies, B, rtol=0, atol=1e-14)
    with pytest.raises(InputError, match="cannot be mixed"):
        import_bag(path, pose_topic=PROBE, base_pose_topic=BASE, body_topics=(SECOND,),
                   marker_topics=(PROBE, SECOND), clock_offset_s=0.0)  # fmt: skip
