"""Simulated peers of the acquire node (ROS 1): an ARIA driver and a motion-capture node.

Both draw the same virtual robot from ``--seed`` (the nominal ARIA with manufacturing errors,
:func:`kincal.simulation.virtual_robot` with :meth:`~kincal.simulation.SimulationConfig.geometric`),
so together they behave like the real arm observed by OptiTrack:

``driver``
    Publishes ``sensor_msgs/JointState`` on ``/out/joint_states`` at ``--rate-hz`` (names
    ``arm_joint_1 .. arm_joint_6`` and ``gripper``, encoder noise ``--joint-noise-rad``), and
    the noise-free link angles on ``/sim/joint_states_true`` for the mocap node. It moves
    between commanded poses with the cosine profile of :mod:`kincal.ros.simulate`, commanded by

    * a ``sensor_msgs/JointState`` on ``~command`` (positions in model order, or by name);
    * ``std_srvs/Trigger`` ``~next_slot``: move to the next fixture slot, where the *true*
      robot's tool sits exactly at the slot's target pose (inverse kinematics of the virtual
      robot), as an operator jogging the probe into the fixture would do (paper sec. 5.1).

``mocap``
    Publishes ``geometry_msgs/PoseStamped`` of the probe on ``/mocap_node/<body>/pose`` at
    ``--rate-hz``: ``T_mocap_base FK_true(q_true)`` with white position and rotation noise,
    and the base body's pose ``T_mocap_base`` (with noise) on ``/mocap_node/<base>/pose``.
    ``T_mocap_base`` is identity unless ``--base-xyz`` / ``--base-rpy-deg`` are given.

Run as ``python -m kincal.ros.sim_nodes driver|mocap [options]``.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from kincal.fixture import ARIA_TABLE2_SEED
from kincal.io.ros_topics import JOINTS_TOPIC, default_joint_map, mocap_pose_topic
from kincal.kinematics import forward_kinematics, inverse_kinematics
from kincal.robots import aria
from kincal.ros.acquire import load_fixture
from kincal.ros.runtime import import_ros, node_args
from kincal.ros.simulate import Move, move_duration
from kincal.simulation import SimulationConfig, VirtualRobot, perturb_poses, virtual_robot
from kincal.spatial import quat_wxyz_from_matrix, transform_from_xyz_rpy

__all__ = ["TRUE_JOINTS_TOPIC", "main", "run_driver", "run_mocap", "virtual_aria"]

#: Noise-free link angles of the virtual robot, from the driver to the mocap node.
TRUE_JOINTS_TOPIC = "/sim/joint_states_true"
_NAMES = [name for name, j in default_joint_map(6).items() if j is not None]


def virtual_aria(seed: int) -> VirtualRobot:
    """The virtual ARIA both simulated nodes share: geometric errors drawn from ``seed``."""
    return virtual_robot(aria(), SimulationConfig.geometric(), rng=seed)


def slot_configurations(seed: int, fixture: str = "aria-table2") -> np.ndarray:
    """Link angles (m, 6) [rad] at which the virtual robot's tool sits in each fixture slot."""
    vr = virtual_aria(seed)
    design = load_fixture(fixture, vr.true)
    ik = inverse_kinematics(vr.true, design.poses, design.seed, sequential=True, rng=seed)
    if not np.all(ik.success):
        bad = [int(k) + 1 for k in np.flatnonzero(~ik.success)]
        raise RuntimeError(f"the virtual robot cannot reach slot(s) {bad}")
    return np.asarray(ik.q, dtype=np.float64)


def run_driver(
    *,
    seed: int = 7,
    fixture: str = "aria-table2",
    rate_hz: float = 100.0,
    joint_speed: float = 0.8,
    min_move_s: float = 0.6,
    joint_noise_rad: float = 1e-5,
    joints_topic: str = JOINTS_TOPIC,
    argv: Sequence[str] | None = None,
) -> None:
    """Run the simulated ARIA driver until shutdown (see the module docstring)."""
    rospy, JointState, _PoseStamped, Trigger, TriggerResponse = import_ros()

    slots = slot_configurations(seed, fixture)
    rospy.init_node("sim_driver", argv=list(sys.argv if argv is None else argv))
    rng = np.random.default_rng(seed + 1)
    lock = threading.Lock()
    q0 = np.asarray(ARIA_TABLE2_SEED, dtype=np.float64)
    state: dict[str, Any] = {"move": Move(q0, q0, 0.0, 0.0), "slot": 0}
    pub = rospy.Publisher(joints_topic, JointState, queue_size=50)
    pub_true = rospy.Publisher(TRUE_JOINTS_TOPIC, JointState, queue_size=50)

    def now_s() -> float:
        return float(rospy.get_time())

    def go(target: np.ndarray) -> float:
        with lock:
            t = now_s()
            q = state["move"].position(t)[0]
            T = move_duration(q, target, joint_speed=joint_speed, min_move_s=min_move_s)
            state["move"] = Move(q, np.asarray(target, dtype=np.float64), t, T)
            return T

    def on_command(msg: Any) -> None:
        pos = np.asarray(msg.position, dtype=np.float64)
        if msg.name:
            where = {n: i for i, n in enumerate(msg.name)}
            if not all(n in where for n in _NAMES):
                rospy.logwarn("sim_driver: command without all of %s", _NAMES)
                return
            pos = pos[[where[n] for n in _NAMES]]
        if pos.shape != (6,) or not np.all(np.isfinite(pos)):
            rospy.logwarn("sim_driver: command needs 6 finite positions")
            return
        go(pos)

    def on_next(_req: Any) -> Any:
        with lock:
            state["slot"] = state["slot"] % slots.shape[0] + 1
            slot = state["slot"]
        T = go(slots[slot - 1])
        return TriggerResponse(success=True, message=f"moving to slot {slot} ({T:.2f} s)")

    rospy.Subscriber("~command", JointState, on_command, queue_size=5)
    rospy.Service("~next_slot", Trigger, on_next)
    rate = rospy.Rate(rate_hz)
    k = 0
    while not rospy.is_shutdown():
        stamp = rospy.Time.now()
        with lock:
            q = state["move"].position(stamp.to_sec())[0]
        for publisher, values, names in (
            (pub, q + rng.normal(0.0, joint_noise_rad, 6), [*_NAMES, "gripper"]),
            (pub_true, q, _NAMES),
        ):
            msg = JointState()
            msg.header.seq = k
            msg.header.stamp = stamp
            msg.name = names
            msg.position = [*values.tolist(), 0.0] if len(names) == 7 else values.tolist()
            publisher.publish(msg)
        k += 1
        try:
            rate.sleep()
        except rospy.ROSInterruptException:
            break


def run_mocap(
    *,
    seed: int = 7,
    rate_hz: float = 120.0,
    body: str = "probe",
    base_body: str | None = "aria_base",
    base_xyz: Sequence[float] = (0.0, 0.0, 0.0),
    base_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
    position_noise_m: float = 5e-5,
    rotation_noise_deg: float = 0.02,
    argv: Sequence[str] | None = None,
) -> None:
    """Run the simulated motion-capture node until shutdown (see the module docstring)."""
    rospy, JointState, PoseStamped, _Trigger, _TriggerResponse = import_ros()

    vr = virtual_aria(seed)
    T_mb = transform_from_xyz_rpy(np.asarray(base_xyz, dtype=np.float64),
                                  np.deg2rad(np.asarray(base_rpy_deg, dtype=np.float64)))  # fmt: skip
    rospy.init_node("sim_mocap", argv=list(sys.argv if argv is None else argv))
    rng = np.random.default_rng(seed + 2)
    latest: dict[str, np.ndarray] = {}

    def on_true(msg: Any) -> None:
        latest["q"] = np.asarray(msg.position, dtype=np.float64)

    rospy.Subscriber(TRUE_JOINTS_TOPIC, JointState, on_true, queue_size=5)
    pub = rospy.Publisher(mocap_pose_topic(body), PoseStamped, queue_size=50)
    pub_base = (
        rospy.Publisher(mocap_pose_topic(base_body), PoseStamped, queue_size=50)
        if base_body
        else None
    )
    rot_std = float(np.deg2rad(rotation_noise_deg))

    def message(T: np.ndarray, stamp: Any, k: int) -> Any:
        msg = PoseStamped()
        msg.header.seq = k
        msg.header.stamp = stamp
        msg.header.frame_id = "world"
        w, x, y, z = quat_wxyz_from_matrix(T[:3, :3])
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = T[:3, 3].tolist()
        msg.pose.orientation.w = float(w)
        msg.pose.orientation.x = float(x)
        msg.pose.orientation.y = float(y)
        msg.pose.orientation.z = float(z)
        return msg

    rate = rospy.Rate(rate_hz)
    k = 0
    while not rospy.is_shutdown():
        q = latest.get("q")
        if q is not None:
            stamp = rospy.Time.now()
            T = T_mb @ forward_kinematics(vr.true, q[None])[0]
            noisy = perturb_poses(np.stack([T, T_mb]), position_noise_m, rot_std, rng)
            pub.publish(message(noisy[0], stamp, k))
            if pub_base is not None:
                pub_base.publish(message(noisy[1], stamp, k))
            k += 1
        try:
            rate.sleep()
        except rospy.ROSInterruptException:
            break


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m kincal.ros.sim_nodes driver|mocap [options]`` (ROS remappings allowed)."""
    raw = list(sys.argv if argv is None else [sys.argv[0], *argv])
    args_in = node_args(raw)
    p = argparse.ArgumentParser(prog="python -m kincal.ros.sim_nodes")
    sub = p.add_subparsers(dest="node", required=True)
    d = sub.add_parser("driver", help="simulated ARIA driver")
    d.add_argument("--seed", type=int, default=7)
    d.add_argument("--fixture", default="aria-table2")
    d.add_argument("--rate-hz", type=float, default=100.0)
    d.add_argument("--joint-speed", type=float, default=0.8, help="peak joint speed [rad/s]")
    d.add_argument("--min-move-s", type=float, default=0.6)
    d.add_argument("--joint-noise-rad", type=float, default=1e-5)
    m = sub.add_parser("mocap", help="simulated motion-capture node")
    m.add_argument("--seed", type=int, default=7)
    m.add_argument("--rate-hz", type=float, default=120.0)
    m.add_argument("--body", default="probe")
    m.add_argument("--base-body", default="aria_base", help="'' for none")
    m.add_argument("--base-xyz", type=float, nargs=3, default=(0.0, 0.0, 0.0), help="[m]")
    m.add_argument("--base-rpy-deg", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    m.add_argument("--position-noise-m", type=float, default=5e-5)
    m.add_argument("--rotation-noise-deg", type=float, default=0.02)
    a = p.parse_args(args_in)
    if a.node == "driver":
        run_driver(seed=a.seed, fixture=a.fixture, rate_hz=a.rate_hz, joint_speed=a.joint_speed,
                   min_move_s=a.min_move_s, joint_noise_rad=a.joint_noise_rad, argv=raw)  # fmt: skip
    else:
        run_mocap(seed=a.seed, rate_hz=a.rate_hz, body=a.body, base_body=a.base_body or None,
                  base_xyz=a.base_xyz, base_rpy_deg=a.base_rpy_deg,
                  position_noise_m=a.position_noise_m, rotation_noise_deg=a.rotation_noise_deg,
                  argv=raw)  # fmt: skip
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
