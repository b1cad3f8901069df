"""The ``acquire`` node (ROS 1, rospy): record a calibration dataset slot by slot, live.

The node of the paper's ManipKinCal_ROS (sec. 5.1, Fig. 10): it subscribes to the driver's
``sensor_msgs/JointState`` (``/out/joint_states``) and the probe's ``geometry_msgs/PoseStamped``
(``/mocap_node/<body>/pose``, optionally the base body's too), shows in the terminal the
current end-effector pose beside the target pose of fixture slot ``l`` (paper Table 2 by
default) with the remaining error, and records one dataset row (:class:`Recorder`) on

* a key press in the terminal: ``r``, space or Enter record, ``n`` / ``p`` next / previous
  slot, ``q`` quit;
* a ``std_srvs/Trigger`` call of ``~record`` (``/acquire/record``), for automation; ``~next``
  and ``~previous`` change the slot the same way.

It refuses to record while the arm or the probe moves or a stream is silent (the service
answers ``success=False`` with the reason). The dataset CSV is rewritten atomically after
each row.

Run it with ``kincal acquire`` or ``python -m kincal.ros.acquire``; ROS 1 comes from Debian:
``apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs
python3-std-srvs``.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rich.console import Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from kincal.dataset import robot_comment
from kincal.errors import InputError, KincalError
from kincal.fixture import FixtureDesign, aria_table2, read_design_csv
from kincal.io.model_file import model_sha256
from kincal.io.ros_topics import JOINTS_TOPIC, PROBE_POSE_TOPIC, load_joint_map
from kincal.model import Robot
from kincal.robots import resolve_robot
from kincal.ros.recorder import AcquireSettings, NotReady, Recorder, Status
from kincal.ros.runtime import ROS_INSTALL_HINT, import_ros, node_args
from kincal.spatial import matrix_from_quat_wxyz, xyz_rpy_from_transform

__all__ = [
    "POSE_TOPIC",
    "ROS_INSTALL_HINT",
    "AcquireNode",
    "load_fixture",
    "main",
    "render_status",
    "run_acquire",
]

#: Default probe pose topic.
POSE_TOPIC = PROBE_POSE_TOPIC


def load_fixture(spec: str, robot: Robot | None = None) -> FixtureDesign:
    """A fixture design: ``aria-table2`` (paper Table 2) or a design CSV file."""
    if spec.lower() in ("aria-table2", "table2"):
        return aria_table2()
    return read_design_csv(spec, n_joints=None if robot is None else robot.n_joints)


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.secs) + 1e-9 * float(msg.header.stamp.nsecs)


def _pose_matrix(msg: Any) -> np.ndarray:
    p, o = msg.pose.position, msg.pose.orientation
    wxyz = np.array([o.w, o.x, o.y, o.z], dtype=np.float64)
    T = np.full((4, 4), np.nan)
    if not (np.all(np.isfinite(wxyz)) and np.linalg.norm(wxyz) > 1e-6):
        return T
    T[:3, :3] = matrix_from_quat_wxyz(wxyz)
    T[:3, 3] = [p.x, p.y, p.z]
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


class AcquireNode:
    """ROS wiring of a :class:`Recorder`: subscribers and the ``~record``, ``~next``,
    ``~previous`` Trigger services. Call after ``rospy.init_node``."""

    def __init__(
        self,
        recorder: Recorder,
        *,
        joints_topic: str = JOINTS_TOPIC,
        pose_topic: str = POSE_TOPIC,
        base_pose_topic: str | None = None,
        on_event: Any = None,
    ) -> None:
        rospy, JointState, PoseStamped, Trigger, TriggerResponse = import_ros()
        self.recorder = recorder
        self._response = TriggerResponse
        self._on_event = on_event
        self._subs = [
            rospy.Subscriber(joints_topic, JointState, self._joints, queue_size=200),
            rospy.Subscriber(pose_topic, PoseStamped, self._pose, queue_size=200),
        ]
        if base_pose_topic is not None:
            self._subs.append(
                rospy.Subscriber(base_pose_topic, PoseStamped, self._base, queue_size=200)
            )
        self._services = [
            rospy.Service("~record", Trigger, self._record),
            rospy.Service("~next", Trigger, self._next),
            rospy.Service("~previous", Trigger, self._previous),
        ]

    def _joints(self, msg: Any) -> None:
        self.recorder.on_joints(_stamp(msg), list(msg.name), list(msg.position))

    def _pose(self, msg: Any) -> None:
        self.recorder.on_pose(_stamp(msg), _pose_matrix(msg))

    def _base(self, msg: Any) -> None:
        self.recorder.on_base(_stamp(msg), _pose_matrix(msg))

    def record(self) -> tuple[bool, str]:
        """Record a row; ``(success, message)``."""
        try:
            self.recorder.record()
        except NotReady as exc:
            ok, text = False, f"not recorded: {exc.reason}"
        except (OSError, KincalError) as exc:
            ok, text = False, f"not recorded: cannot write the dataset: {exc}"
        else:
            ok, text = True, self.recorder.message
        if self._on_event is not None:
            self._on_event(text)
        return ok, text

    def _record(self, _req: Any) -> Any:
        ok, text = self.record()
        return self._response(success=ok, message=text)

    def _next(self, _req: Any) -> Any:
        slot = self.recorder.next_slot()
        return self._response(success=True, message=f"slot {slot}")

    def _previous(self, _req: Any) -> Any:
        slot = self.recorder.previous_slot()
        return self._response(success=True, message=f"slot {slot}")

    def shutdown(self) -> None:
        """Unregister subscribers and services."""
        for s in self._subs:
            s.unregister()
        for v in self._services:
            v.shutdown()


def render_status(status: Status, out_path: str | os.PathLike[str] = "") -> Any:
    """A rich renderable of the status: target beside current pose, error, stillness."""
    xyz_t, rpy_t = xyz_rpy_from_transform(status.T_target)
    table = Table(title=f"slot {status.slot} / {status.n_slots}", expand=False)
    for col in ("", "x [mm]", "y [mm]", "z [mm]", "roll [deg]", "pitch [deg]", "yaw [deg]"):
        table.add_column(Text(col), justify="right")
    table.add_row("target", *(f"{v * 1e3:9.2f}" for v in xyz_t),
                  *(f"{math.degrees(v):9.3f}" for v in rpy_t))  # fmt: skip
    if status.T_current is not None and status.error is not None:
        xyz_c, rpy_c = xyz_rpy_from_transform(status.T_current)
        table.add_row("measured", *(f"{v * 1e3:9.2f}" for v in xyz_c),
                      *(f"{math.degrees(v):9.3f}" for v in rpy_c))  # fmt: skip
        e = status.error
        table.add_row("error", *(f"{v * 1e3:+9.2f}" for v in e[:3]),
                      *(f"{math.degrees(v):+9.3f}" for v in e[3:]), style="bold")  # fmt: skip
    else:
        table.add_row("measured", *("-" for _ in range(6)))
    lines = []
    if status.error is not None:
        lines.append(
            f"remaining error: {np.linalg.norm(status.error[:3]) * 1e3:.2f} mm, "
            f"{math.degrees(float(np.linalg.norm(status.error[3:]))):.3f} deg"
        )
    if status.q is not None:
        lines.append("q [deg]: " + "  ".join(f"{math.degrees(v):8.3f}" for v in status.q))
    state = Text("READY" if status.ready else "WAIT", style="bold green" if status.ready
                 else "bold yellow")  # fmt: skip
    state.append(f"  {status.reason}", style="")
    footer = Text(
        f"{status.rows} row(s) in {out_path}    keys: r/space/enter record, n next, p previous, "
        "q quit",
        style="dim",
    )
    return Group(table, *(Text(x) for x in lines), state, Text(status.message), footer)


def _keys(stop: threading.Event, handle: Any) -> None:  # pragma: no cover - needs a terminal
    import termios  # POSIX only: imported when the terminal display starts
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                ch = os.read(fd, 1).decode(errors="ignore")
                handle(ch)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def run_acquire(
    out: str | os.PathLike[str],
    *,
    fixture: str = "aria-table2",
    joints_topic: str = JOINTS_TOPIC,
    pose_topic: str = POSE_TOPIC,
    base_pose_topic: str | None = None,
    joint_map: Mapping[str, int | None] | str | os.PathLike[str] | None = None,
    robot: Robot,
    settings: AcquireSettings | None = None,
    resume: bool = False,
    pose_source: Literal["measured", "target"] = "measured",
    ui: bool | None = None,
    node_name: str = "acquire",
    argv: Sequence[str] | None = None,
    comment: str | Sequence[str] | None = None,
) -> int:
    """Run the acquire node until shut down (``q``, Ctrl-C, ``rosnode kill``).

    Parameters
    ----------
    out : str or path-like
        Dataset CSV, rewritten atomically after every row.
    fixture : str
        ``aria-table2`` (paper Table 2) or a fixture design CSV.
    joints_topic, pose_topic, base_pose_topic : str
        Topics (``/out/joint_states``, ``/mocap_node/probe/pose``, none).
    joint_map : mapping or path, optional
        Driver names to joint numbers, or its YAML file; default ``arm_joint_i -> i``.
    robot : Robot
        Model (units of the CSV, joint count); required, as ``--robot`` is in ``kincal
        acquire`` (a 6-joint fixture is not evidence of ARIA).
    settings : AcquireSettings, optional
        Window and thresholds.
    resume : bool
        Continue an existing dataset.
    pose_source : {"measured", "target"}
        Pose stored per row (see :class:`Recorder`).
    ui : bool, optional
        Live terminal display with key presses; default when stdin and stdout are terminals.
        Without it, every recording attempt is printed as one line.
    node_name : str
        ROS node name (services live under it: ``/<node_name>/record``).
    argv : sequence of str, optional
        Passed to ``rospy.init_node`` (remappings ``from:=to``); default ``sys.argv``.
    comment : str or sequence of str, optional
        Comment lines before the CSV's header: the robot line
        (:func:`kincal.dataset.robot_comment`; ``kincal acquire`` and ``main`` write it).
        Resuming a dataset whose robot line names another model sha256 is refused.

    Returns
    -------
    int
        Rows in the dataset at the end.

    Raises
    ------
    InputError
        Bad fixture, joint map, existing dataset without ``resume``.
    KincalError
        ROS 1 is not installed.
    """
    design = load_fixture(fixture, robot)
    jmap = joint_map
    if jmap is not None and not isinstance(jmap, Mapping):
        jmap = load_joint_map(jmap)
    recorder = Recorder(
        design,
        out,
        robot=robot,
        joint_map=jmap,
        settings=settings,
        base=base_pose_topic is not None,
        resume=resume,
        pose_source=pose_source,
        comment=comment,
    )
    rospy = import_ros()[0]
    if ui is None:
        ui = sys.stdin.isatty() and sys.stdout.isatty()
    rospy.init_node(node_name, argv=list(sys.argv if argv is None else argv),
                    disable_signals=bool(ui))  # fmt: skip

    def log(text: str) -> None:
        if not ui:
            print(text, flush=True)

    node = AcquireNode(
        recorder,
        joints_topic=joints_topic,
        pose_topic=pose_topic,
        base_pose_topic=base_pose_topic,
        on_event=log,
    )
    print(
        f"acquire: {design.m} slots of {design.name!r}, writing {out}; services "
        f"{rospy.get_name()}/record, /next, /previous",
        flush=True,
    )
    try:
        if ui:  # pragma: no cover - needs a terminal
            _run_ui(rospy, node, out)
        else:
            rospy.spin()
    finally:
        node.shutdown()
        if ui and not rospy.is_shutdown():  # pragma: no cover
            rospy.signal_shutdown("quit")
    return len(recorder.rows)


def _run_ui(rospy: Any, node: AcquireNode, out: str | os.PathLike[str]) -> None:  # pragma: no cover
    stop = threading.Event()

    def handle(ch: str) -> None:
        if ch in ("r", " ", "\n", "\r"):
            node.record()
        elif ch == "n":
            node.recorder.next_slot()
        elif ch == "p":
            node.recorder.previous_slot()
        elif ch in ("q", "\x1b"):
            stop.set()

    keys = threading.Thread(target=_keys, args=(stop, handle), daemon=True)
    keys.start()
    try:
        with Live(render_status(node.recorder.status(), out), refresh_per_second=10,
                  transient=False) as live:  # fmt: skip
            while not stop.is_set() and not rospy.is_shutdown():
                live.update(render_status(node.recorder.status(), out))
                stop.wait(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        keys.join(timeout=1.0)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m kincal.ros.acquire --out DATASET.csv --robot ROBOT [options]`` (ROS remappings
    allowed); the robot is required, as in ``kincal acquire``, and recorded in the CSV."""
    raw = list(sys.argv if argv is None else [sys.argv[0], *argv])
    args_in = node_args(raw)
    p = argparse.ArgumentParser(prog="python -m kincal.ros.acquire", description=__doc__.split(
        "\n")[0])  # fmt: skip
    p.add_argument("--out", required=True, help="dataset CSV to write")
    p.add_argument("--fixture", default="aria-table2", help="aria-table2 or a design CSV")
    p.add_argument("--joints", default=JOINTS_TOPIC, help="JointState topic")
    p.add_argument("--pose", default=POSE_TOPIC, help="probe PoseStamped topic")
    p.add_argument("--base-pose", default=None, help="base-body PoseStamped topic")
    p.add_argument("--joint-map", default=None, help="joint-map YAML file")
    p.add_argument("--robot", required=True, help="built-in name (aria) or model YAML")
    p.add_argument("--window-s", type=float, default=AcquireSettings.window_s)
    p.add_argument("--resume", action="store_true", help="continue an existing dataset")
    p.add_argument("--target-pose", action="store_true",
                   help="store the slot's target pose instead of the measured one")  # fmt: skip
    p.add_argument("--no-ui", action="store_true", help="no live display, one line per event")
    p.add_argument("--name", default="acquire", help="node name")
    a = p.parse_args(args_in)
    try:
        model = resolve_robot(a.robot)
        line = robot_comment(model.name, model_sha256(model), a.robot)
        print(line, flush=True)
        n = run_acquire(
            Path(a.out),
            fixture=a.fixture,
            joints_topic=a.joints,
            pose_topic=a.pose,
            base_pose_topic=a.base_pose,
            joint_map=a.joint_map,
            robot=model,
            settings=AcquireSettings(window_s=a.window_s),
            resume=a.resume,
            pose_source="target" if a.target_pose else "measured",
            ui=False if a.no_ui else None,
            node_name=a.name,
            argv=raw,
            comment=line,
        )
    except (InputError, KincalError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"acquire: {n} row(s) in {a.out}", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
