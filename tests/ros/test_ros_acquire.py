"""Live acquisition end to end on a real ROS 1 master: roscore on a free port, the simulated
ARIA driver and motion-capture nodes, and the acquire node, all as subprocesses; the ten
fixture slots of paper Table 2 are recorded through the ``/acquire/record`` Trigger service
(paper sec. 5.1, Fig. 10), and the dataset is calibrated.

rospy never runs inside the pytest process: service calls go through
``tests/ros/service_client.py`` in its own process, so no warning filter is needed here
(rospy 1.15 under Python 3.11 emits ``DeprecationWarning: notifyAll()`` from
``rospy/impl/registration.py`` and unclosed-socket ``ResourceWarning``s from its XML-RPC
calls, which ``filterwarnings = error`` would turn into failures).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from kincal.ros.acquire import ROS_INSTALL_HINT

HERE = Path(__file__).resolve().parent
SEED = 7
BASE_XYZ = (0.4, -0.25, 0.02)
BASE_RPY_DEG = (0.0, 0.0, 25.0)


def _ros_missing() -> str | None:
    if shutil.which("roscore") is None:
        return "roscore not found"
    for mod in ("rospy", "sensor_msgs.msg", "geometry_msgs.msg", "std_srvs.srv"):
        try:
            if importlib.util.find_spec(mod) is None:
                return f"{mod} not importable"
        except ModuleNotFoundError:
            return f"{mod} not importable"
    return None


_MISSING = _ros_missing()
if _MISSING is not None:
    if os.environ.get("CI"):
        pytest.fail(f"CI must have ROS 1 ({_MISSING}): {ROS_INSTALL_HINT}", pytrace=False)
    pytest.skip(f"needs Debian's ROS 1 ({_MISSING}): {ROS_INSTALL_HINT}", allow_module_level=True)

pytestmark = pytest.mark.ros


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Graph:
    """Subprocesses of one test on their own ROS master; all ended at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = _free_port()
        self.env = {
            **os.environ,
            "ROS_MASTER_URI": f"http://127.0.0.1:{self.port}",
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(tmp / "ros_home"),
            "ROS_LOG_DIR": str(tmp / "ros_log"),
            "PYTHONUNBUFFERED": "1",
        }
        self.env.pop("ROS_HOSTNAME", None)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, args: list[str], **kw: object) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{name}.log", "wb")
        proc = subprocess.Popen(args, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, **kw)  # type: ignore[call-overload]  # fmt: skip
        log.close()
        self.procs[name] = proc
        return proc

    def logs(self) -> str:
        parts = []
        for name in self.procs:
            f = self.tmp / f"{name}.log"
            text = f.read_text(errors="replace") if f.exists() else ""
            parts.append(f"--- {name}.log (last 2000 chars)\n{text[-2000:]}")
        return "\n".join(parts)

    def wait_master(self, timeout: float = 30.0) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                with xmlrpc.client.ServerProxy(self.env["ROS_MASTER_URI"]) as proxy:
                    code, _, _ = proxy.getSystemState("/test")  # type: ignore[misc]
                if code == 1:
                    return
            except OSError:
                pass
            time.sleep(0.1)
        raise AssertionError("roscore did not come up\n" + self.logs())

    def stop(self) -> None:
        for name in reversed(list(self.procs)):
            proc = self.procs[name]
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    continue
        deadline = time.monotonic() + 15.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=5.0)
            for stream in (proc.stdin, proc.stdout):
                if stream is not None:
                    stream.close()


@pytest.fixture
def graph(tmp_path: Path) -> Iterator[Graph]:
    g = Graph(tmp_path)
    try:
        g.start("roscore", ["roscore", "-p", str(g.port)])
        g.wait_master()
        yield g
    finally:
        g.stop()


class Client:
    """The Trigger-service client subprocess."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph
        self.proc = graph.start("client", [sys.executable, str(HERE / "service_client.py")],
                                stdin=subprocess.PIPE)  # fmt: skip
        self.out = open(graph.tmp / "client.log", "rb")

    def call(self, service: str, timeout: float = 60.0) -> dict[str, object]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{service}\n".encode())
        self.proc.stdin.flush()
        t0 = time.monotonic()
        buf = b""
        while time.monotonic() - t0 < timeout:
            chunk = self.out.readline()
            if chunk:
                buf += chunk
                if buf.endswith(b"\n"):
                    line = buf.decode().strip()
                    buf = b""
                    if line.startswith("{"):
                        reply: dict[str, object] = json.loads(line)
                        if "error" in reply:
                            raise AssertionError(
                                f"{service}: {reply['error']}\n" + self.graph.logs()
                            )
                        return reply
            else:
                if self.proc.poll() is not None:
                    raise AssertionError("the service client died\n" + self.graph.logs())
                time.sleep(0.02)
        raise AssertionError(f"no answer from {service} in {timeout} s\n" + self.graph.logs())

    def close(self) -> None:
        self.out.close()


def _rows(path: Path) -> int:
    if not path.exists():
        return 0
    lines = [x for x in path.read_text().splitlines() if x.strip() and not x.startswith("#")]
    return max(0, len(lines) - 1)  # the header; "#" lines: the robot line


def test_acquire_records_the_ten_slots_and_calibrates(graph: Graph, tmp_path: Path):
    """Ten Table 2 slots recorded through the service: the node refuses while the arm moves,
    the CSV grows by one complete row per recording (atomic rewrite), the rows hold the
    virtual robot's joint values and its measured tool poses in the base frame (through the
    base body), and calibrating them recovers the virtual robot's geometry; the CSV's first
    line records the robot (--robot aria) and its model sha256."""
    from kincal.dataset import DatasetWarning, read_csv
    from kincal.fixture import aria_table2
    from kincal.identification import identify
    from kincal.io.model_file import model_sha256
    from kincal.kinematics import forward_kinematics
    from kincal.robots import aria
    from kincal.ros.recorder import PROVENANCE_COLUMNS
    from kincal.ros.sim_nodes import slot_configurations, virtual_aria
    from kincal.spatial import pose_error

    out = tmp_path / "dataset.csv"
    py = sys.executable
    graph.start("driver", [py, "-m", "kincal.ros.sim_nodes", "driver", "--seed", str(SEED)])
    graph.start("mocap", [py, "-m", "kincal.ros.sim_nodes", "mocap", "--seed", str(SEED),
                          "--base-xyz", *map(str, BASE_XYZ),
                          "--base-rpy-deg", *map(str, BASE_RPY_DEG)])  # fmt: skip
    graph.start("acquire", [py, "-m", "kincal.ros.acquire", "--out", str(out), "--no-ui",
                            "--robot", "aria",
                            "--base-pose", "/mocap_node/aria_base/pose"])  # fmt: skip
    client = Client(graph)
    t_start = time.monotonic()
    refusals: list[str] = []
    try:
        for slot in range(1, 11):
            reply = client.call("/sim_driver/next_slot")
            t_cmd = time.monotonic()  # the driver starts the move just before it answers
            assert reply["success"], reply
            m = re.fullmatch(rf"moving to slot {slot} \((\d+\.\d+) s\)", str(reply["message"]))
            assert m, reply
            duration = float(m.group(1))
            time.sleep(max(0.0, t_cmd + 0.5 * duration - time.monotonic()))
            reply = client.call("/acquire/record")  # mid-move: refused
            assert not reply["success"], reply
            refusals.append(str(reply["message"]))
            # the arm stops at t_cmd + duration; the 0.5 s window must then fill with rest
            time.sleep(max(0.0, t_cmd + duration + 0.5 - time.monotonic()))
            for _attempt in range(200):
                reply = client.call("/acquire/record")
                if reply["success"]:
                    break
                refusals.append(str(reply["message"]))
                time.sleep(0.1)
            else:
                raise AssertionError(
                    f"slot {slot} never recorded: {refusals[-3:]}\n" + graph.logs()
                )
            assert f"(slot {slot})" in str(reply["message"]), reply
            assert _rows(out) == slot
    finally:
        client.close()
    elapsed = time.monotonic() - t_start
    assert any("the arm is moving" in r for r in refusals), refusals[:5]
    assert elapsed < 240.0

    robot = aria()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)  # the provenance columns
        ds = read_csv(out, robot)
    first, header_line = out.read_text().splitlines()[:2]
    sha = model_sha256(robot)
    assert first == f"# robot: ARIA; model sha256 {sha}; source: aria"  # the robot line
    header = header_line.split(",")
    assert all(c in header for c in PROVENANCE_COLUMNS)
    assert ds.ids == tuple(f"s{k:02d}" for k in range(1, 11))
    # joints: the driver's slot configurations (encoder noise 1e-5 rad, averaged)
    q_true = slot_configurations(SEED)
    np.testing.assert_allclose(ds.q, q_true, atol=5e-5)
    # poses: the virtual robot's tool at the targets, measured in the base frame
    vr = virtual_aria(SEED)
    err = pose_error(ds.T, forward_kinematics(vr.true, q_true))
    # each row averages n_pose_samples poses of the probe and of the base body, each with white
    # noise of 5e-5 m and 0.02 deg per coordinate (the mocap node's defaults); the base body's
    # rotation noise moves the tool by its distance from the base: 5 sigma of that average per
    # row (a fixed 5e-5 m, and 0.01 deg, failed under load, when fewer samples fill the 0.5 s
    # window)
    with open(out, encoding="utf-8") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    n = np.array([float(r["n_pose_samples"]) for r in rows])
    lever = np.linalg.norm(ds.T[:, :3, 3], axis=1)
    sigma = np.sqrt(2 * 5e-5**2 + (np.deg2rad(0.02) * lever) ** 2) / np.sqrt(n)
    assert np.all(np.abs(err[:, :3]) < 5 * sigma[:, None]), (np.abs(err[:, :3]).max(), sigma)
    sigma_rot = np.sqrt(2) * np.deg2rad(0.02) / np.sqrt(n)
    assert np.all(np.abs(err[:, 3:]) < 5 * sigma_rot[:, None]), (np.abs(err[:, 3:]).max(), n)
    err_target = pose_error(ds.T, aria_table2().poses)
    assert np.max(np.linalg.norm(err_target[:, :3], axis=1)) < 1e-4
    # calibration recovers the virtual robot where it was measured
    res = identify(robot, ds, "ols", sigma_pos=1e-5, sigma_rot=float(np.deg2rad(0.003)))
    assert res.success, res.message
    before = pose_error(forward_kinematics(robot, ds.q), forward_kinematics(vr.true, ds.q))
    after = pose_error(forward_kinematics(res.robot, ds.q), forward_kinematics(vr.true, ds.q))
    assert np.max(np.abs(before[:, :3])) > 1e-3
    assert np.max(np.abs(after[:, :3])) < 5e-5
    dx = res.x - vr.true.parameters[res.robot.identify_mask]
    assert np.all(np.abs(dx) < 6 * res.standard_errors + 1e-9)
