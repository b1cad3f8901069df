"""ROS bags to the dataset: joint states and motion-capture poses, synchronised on static poses.

The ARIA setup of the paper (sec. 5.1, Fig. 10) publishes, on one ROS graph,

* ``sensor_msgs/JointState`` on ``/out/joint_states`` from the manufacturer's driver
  (``/aria_v2_ros_driver``), joints ``arm_joint_1 .. arm_joint_6`` and possibly ``gripper``;
* ``geometry_msgs/PoseStamped`` on ``/mocap_node/<body>/pose`` from ``mocap_optitrack``, one
  topic per rigid body (the end-effector probe; optionally the base markers), already Z-up.

:func:`import_bag` reads a ROS 1 ``.bag`` or a ROS 2 bag (a directory, or one ``.db3`` /
``.mcap`` file) with the pure-Python ``rosbags`` package (``pip install 'kincal[bag]'``, no ROS
installation needed) and builds one dataset row per static pose:

1. the joint names are mapped to model joints (:func:`default_joint_map`, or a YAML file read
   by :func:`load_joint_map`);
2. the clock offset between the two streams is estimated (:func:`estimate_clock_offset`): the
   speed profile of the tool point predicted from the joints (forward kinematics of the
   nominal model) is cross-correlated with the measured probe speed; speed norms do not depend
   on the frame the poses are given in, so this works before the base frame is known;
3. the static plateaus of each stream are found (:func:`kincal.io.plateaus.find_plateaus`),
   and each probe plateau is paired with the joint plateau overlapping it most, on the common
   clock;
4. inside the overlap, each pose sample is paired with the joint sample nearest in time,
   within ``tolerance_s``; the paired samples are averaged (joints: mean; pose: mean position
   and chordal mean rotation) and their spread is reported.

Time is the messages' ``header.stamp`` (``stamps="header"``, default) or the time the bag
recorder received them (``stamps="receive"``). Everything inside is SI: seconds, radians,
metres. The offset convention is that of :func:`kincal.io.motive.import_motive`: ``offset_s``
is added to the joint stamps to put them on the pose clock.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MAX_GAP_S,
    MIN_DURATION_S,
    PROBE_SPEED_MAX,
    WINDOW_S,
    Plateaus,
    find_plateaus,
    mean_pose,
)

if TYPE_CHECKING:
    from kincal.dataset import Dataset
    from kincal.model import Robot

__all__ = [
    "JOINTS_TOPIC",
    "BagImport",
    "BagStreams",
    "ClockOffset",
    "JointStates",
    "PoseStream",
    "check_joint_map",
    "default_joint_map",
    "estimate_clock_offset",
    "import_bag",
    "load_joint_map",
    "mocap_pose_topic",
    "read_bag",
    "synchronise",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
PathLike = str | os.PathLike[str]
JointMap = Mapping[str, int | None]
Stamps = Literal["header", "receive"]

#: Joint-state topic of the ARIA driver (paper Fig. 10).
JOINTS_TOPIC = "/out/joint_states"
#: Message types read, as ``rosbags`` names them.
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
#: Lever [m] of the extra points along the probe axes used to detect rotation in plateaus.
PROBE_LEVER_M = 0.1
#: Default largest stamp difference of a paired joint and pose sample [s].
TOLERANCE_S = 0.02
#: Default search range of the clock offset [s].
MAX_OFFSET_S = 0.5
#: Grid step of the clock-offset cross-correlation [s].
RESOLUTION_S = 1e-3
#: Length of the moving average applied before differentiating for speeds [s].
SMOOTH_S = 0.05


def mocap_pose_topic(body: str) -> str:
    """Topic of a rigid body's pose published by ``mocap_optitrack``: ``/mocap_node/<body>/pose``."""
    return f"/mocap_node/{body}/pose"


# ----------------------------------------------------------------------------------------
# joint map


def default_joint_map(n_joints: int = 6) -> dict[str, int | None]:
    """ARIA driver names to model joint numbers: ``arm_joint_i -> i``, ``gripper`` ignored.

    Joint numbers are 1-based, as in the dataset columns ``q1_rad .. qn_rad``; ``None`` marks a
    name that is read and ignored.
    """
    if n_joints < 1:
        raise InputError(f"expected at least 1 joint, received {n_joints}", key="n_joints")
    out: dict[str, int | None] = {f"arm_joint_{i}": i for i in range(1, n_joints + 1)}
    out["gripper"] = None
    return out


def check_joint_map(joint_map: Any, *, file: str | None = None) -> dict[str, int | None]:
    """Validate a joint map: names to joint numbers 1 .. n (each once) or None.

    Raises
    ------
    InputError
        Not a mapping, empty names, numbers below 1 or not integers, numbers not 1 .. n.
    """
    if not isinstance(joint_map, Mapping) or not joint_map:
        raise InputError(
            "a joint map is a non-empty mapping of driver joint names to model joint numbers "
            f"(1-based) or null, received {type(joint_map).__name__}",
            file=file,
        )
    out: dict[str, int | None] = {}
    for name, number in joint_map.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"joint names must be non-empty strings, received {name!r}", file=file)
        if number is not None and (
            isinstance(number, bool) or not isinstance(number, int | np.integer) or number < 1
        ):
            raise InputError(
                f"expected a joint number >= 1 or null, received {number!r}", file=file, key=name
            )
        out[name] = None if number is None else int(number)
    numbers = sorted(v for v in out.values() if v is not None)
    if not numbers:
        raise InputError("the joint map maps no name to a model joint", file=file)
    if numbers != list(range(1, len(numbers) + 1)):
        dup = sorted({v for v in numbers if numbers.count(v) > 1})
        missing = sorted(set(range(1, max(numbers) + 1)) - set(numbers))
        parts = []
        if dup:
            parts.append(f"joint number(s) {dup} given twice")
        if missing:
            parts.append(f"joint number(s) {missing} missing")
        raise InputError(
            "the joint numbers must be 1 .. n, each once: " + "; ".join(parts), file=file
        )
    return out


def load_joint_map(path: PathLike) -> dict[str, int | None]:
    """Read a joint map from YAML: ``driver_name: joint_number`` (1-based) or ``null`` (ignore).

    Example::

        arm_joint_1: 1
        arm_joint_2: 2
        # ...
        gripper: null

    Raises
    ------
    InputError
        Unreadable file, not a mapping, numbers that are not 1 .. n once each.
    """
    import yaml

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the joint map: {exc.strerror}", file=str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {exc}", file=str(p)) from None
    if isinstance(data, Mapping) and set(data) == {"joints"}:
        data = data["joints"]
    return check_joint_map(data, file=str(p))


# ----------------------------------------------------------------------------------------
# streams


@dataclass(frozen=True, eq=False)
class JointStates:
    """Joint positions read from a ``sensor_msgs/JointState`` topic.

    Attributes
    ----------
    topic : str
    t : ndarray, shape (F,)
        Stamps [s] (joint clock), strictly increasing.
    q : ndarray, shape (F, n)
        Joint positions in model order [rad] (prismatic joints [m]).
    names : tuple of str
        Driver name of each model joint.
    message_index : ndarray of int, shape (F,)
        Index of each sample's message on its topic (0-based), for messages.
    """

    topic: str
    t: Array
    q: Array
    names: tuple[str, ...]
    message_index: IntArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class PoseStream:
    """Poses read from a ``geometry_msgs/PoseStamped`` topic.

    Attributes
    ----------
    topic : str
    t : ndarray, shape (F,)
        Stamps [s] (pose clock), strictly increasing.
    T : ndarray, shape (F, 4, 4)
        Poses ``T_frame_body`` [m]; all-NaN where the message held no valid pose (a zero or
        non-finite quaternion or position: the body was not tracked).
    frame_id : str
        ``header.frame_id`` of the first message.
    message_index : ndarray of int, shape (F,)
    """

    topic: str
    t: Array
    T: Array
    frame_id: str
    message_index: IntArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class BagStreams:
    """What :func:`read_bag` read from one bag."""

    source: str
    joints: JointStates
    pose: PoseStream
    base: PoseStream | None
    topics: dict[str, str]


def _rosbags() -> Any:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "reading ROS bags needs the 'rosbags' package: pip install 'kincal[bag]'"
        ) from exc
    return AnyReader, Stores, get_typestore


def _stamp(msg: Any) -> float:
    st = msg.header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


def _check_time(t: Array, topic: str, index: IntArray, source: str, what: str) -> None:
    zero = np.flatnonzero(t == 0.0)
    if zero.size:
        k = int(index[zero[0]])
        raise InputError(
            f"topic {topic!r}, message {k}: zero {what} ({zero.size} message(s) in all); the "
            "publisher does not set header.stamp: use the recorder's receive times instead "
            "(stamps='receive')",
            file=source,
        )
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(
            f"topic {topic!r}, message {int(index[k])}: time is not increasing ({what} "
            f"{t[k]:.9f} s after {t[k - 1]:.9f} s of message {int(index[k - 1])}; "
            f"{bad.size} such step(s) in all)",
            file=source,
        )


def _joint_rows(
    msg: Any,
    k: int,
    topic: str,
    source: str,
    joint_map: Mapping[str, int | None],
    n: int,
    cache: dict[tuple[str, ...], NDArray[np.int64]],
) -> Array:
    names = tuple(str(x) for x in msg.name)
    perm = cache.get(names)
    if perm is None:
        unknown = [x for x in names if x not in joint_map]
        if unknown:
            raise InputError(
                f"topic {topic!r}, message {k}: unknown joint name(s) {unknown}; the joint map "
                f"knows {sorted(joint_map)} (map them to a joint number, or to null to ignore "
                "them, in a joint-map file)",
                file=source,
            )
        where = {joint_map[x]: i for i, x in enumerate(names) if joint_map[x] is not None}
        missing = [j for j in range(1, n + 1) if j not in where]
        if missing:
            want = {v: key for key, v in joint_map.items() if v is not None}
            raise InputError(
                f"topic {topic!r}, message {k}: no position for model joint(s) "
                f"{[f'{j} ({want[j]})' for j in missing]}; the message names {list(names)}",
                file=source,
            )
        perm = np.array([where[j] for j in range(1, n + 1)], dtype=np.int64)
        cache[names] = perm
    pos = np.asarray(msg.position, dtype=np.float64)
    if pos.shape != (len(names),):
        raise InputError(
            f"topic {topic!r}, message {k}: {pos.shape[0]} positions for {len(names)} names",
            file=source,
        )
    row = pos[perm]
    if not np.all(np.isfinite(row)):
        raise InputError(
            f"topic {topic!r}, message {k}: non-finite joint position {row.tolist()}", file=source
        )
    return row


def _pose_matrix(msg: Any) -> Array:
    p = msg.pose.position
    o = msg.pose.orientation
    xyz = np.array([p.x, p.y, p.z], dtype=np.float64)
    wxyz = np.array([o.w, o.x, o.y, o.z], dtype=np.float64)
    T = np.full((4, 4), np.nan)
    norm = float(np.linalg.norm(wxyz))
    if not (np.all(np.isfinite(xyz)) and np.isfinite(norm) and norm > 1e-6):
        return T
    w, x, y, z = wxyz / norm
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = xyz
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


def read_bag(
    path: PathLike,
    *,
    joints_topic: str = JOINTS_TOPIC,
    pose_topic: str,
    base_pose_topic: str | None = None,
    joint_map: JointMap | None = None,
    stamps: Stamps = "header",
) -> BagStreams:
    """Read the joint-state and pose topics of a ROS 1 or ROS 2 bag.

    Parameters
    ----------
    path : str or path-like
        A ROS 1 ``.bag`` file, or a ROS 2 bag: its directory, or one ``.db3`` / ``.mcap`` file.
    joints_topic : str, default ``/out/joint_states``
        ``sensor_msgs/JointState`` topic.
    pose_topic : str
        ``geometry_msgs/PoseStamped`` topic of the probe, e.g. ``/mocap_node/probe/pose``.
    base_pose_topic : str, optional
        ``geometry_msgs/PoseStamped`` topic of the robot base body, in the same frame.
    joint_map : mapping, optional
        Driver joint name to model joint number (1-based) or ``None`` (ignored); default
        :func:`default_joint_map`.
    stamps : {"header", "receive"}
        Use ``header.stamp`` or the recorder's receive time.

    Raises
    ------
    InputError
        Unreadable bag; a missing topic (the message lists the bag's topics and types); a
        topic of another message type; zero stamps; time that does not increase; unknown or
        missing joint names; non-finite joint positions. Messages name topic and message index.
    """
    AnyReader, Stores, get_typestore = _rosbags()
    if stamps not in ("header", "receive"):
        raise InputError(f"expected 'header' or 'receive', received {stamps!r}", key="stamps")
    jmap = check_joint_map(default_joint_map() if joint_map is None else joint_map)
    n = max(v for v in jmap.values() if v is not None)
    p = Path(path)
    source = str(p)
    if pose_topic == joints_topic:
        raise InputError(
            f"the pose topic {pose_topic!r} is the joint-state topic", key="pose_topic"
        )
    wanted = {joints_topic: JOINT_STATE_TYPE, pose_topic: POSE_STAMPED_TYPE}
    if base_pose_topic is not None:
        if base_pose_topic in wanted:
            raise InputError(
                f"the base pose topic {base_pose_topic!r} is also the "
                f"{'probe pose' if base_pose_topic == pose_topic else 'joint-state'} topic",
                key="base_pose_topic",
            )
        wanted[base_pose_topic] = POSE_STAMPED_TYPE
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    except FileNotFoundError:
        raise InputError("no such bag file or directory", file=source) from None
    except Exception as exc:  # rosbags raises its own error types for unreadable bags
        raise InputError(f"cannot open the bag: {exc}", file=source) from None
    try:
        reader.open()
    except Exception as exc:
        raise InputError(f"cannot read the bag: {exc}", file=source) from None
    try:
        available = {name: info.msgtype for name, info in reader.topics.items()}
        for topic, typ in wanted.items():
            if topic not in available:
                listing = ", ".join(f"{k} [{v}]" for k, v in sorted(available.items())) or "none"
                raise InputError(
                    f"topic {topic!r} is not in the bag; its topics: {listing}", file=source
                )
            if available[topic] != typ:
                raise InputError(
                    f"topic {topic!r} holds {available[topic]}, expected {typ}", file=source
                )
        conns = [c for c in reader.connections if c.topic in wanted]
        data: dict[str, dict[str, list[Any]]] = {
            topic: {"t": [], "rows": [], "index": [], "frame": []} for topic in wanted
        }
        cache: dict[tuple[str, ...], NDArray[np.int64]] = {}
        for conn, timestamp, raw in reader.messages(connections=conns):
            d = data[conn.topic]
            k = len(d["index"])
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise InputError(
                    f"topic {conn.topic!r}, message {k}: cannot deserialize: {exc}", file=source
                ) from None
            d["t"].append(_stamp(msg) if stamps == "header" else 1e-9 * timestamp)
            d["index"].append(k)
            if conn.topic == joints_topic:
                d["rows"].append(_joint_rows(msg, k, conn.topic, source, jmap, n, cache))
            else:
                d["rows"].append(_pose_matrix(msg))
                if k == 0:
                    d["frame"].append(str(msg.header.frame_id))
    finally:
        reader.close()

    what = "header.stamp" if stamps == "header" else "receive time"

    def arrays(topic: str) -> tuple[Array, IntArray, list[Any]]:
        d = data[topic]
        if not d["index"]:
            raise InputError(f"topic {topic!r} has no messages", file=source)
        t = np.array(d["t"], dtype=np.float64)
        idx = np.array(d["index"], dtype=np.int64)
        _check_time(t, topic, idx, source, what)
        return t, idx, d["rows"]

    tj, ij, rows = arrays(joints_topic)
    names = tuple(next(k for k, v in jmap.items() if v == j) for j in range(1, n + 1))
    joints = JointStates(joints_topic, tj, np.array(rows, dtype=np.float64), names, ij)

    def pose_stream(topic: str) -> PoseStream:
        t, idx, rows_ = arrays(topic)
        T = np.array(rows_, dtype=np.float64)
        if not np.any(np.isfinite(T[:, 0, 0])):
            raise InputError(f"topic {topic!r}: no message holds a valid pose", file=source)
        frame = data[topic]["frame"][0] if data[topic]["frame"] else ""
        return PoseStream(topic, t, T, frame, idx)

    pose = pose_stream(pose_topic)
    base = pose_stream(base_pose_topic) if base_pose_topic is not None else None
    return BagStreams(source, joints, pose, base, available)


# ----------------------------------------------------------------------------------------
# clock offset


@dataclass(frozen=True, eq=False)
class ClockOffset:
    """Estimated clock offset between the joint and pose streams.

    Attributes
    ----------
    offset_s : float
        Added to joint stamps to put them on the pose clock [s].
    correlation : float
        Peak Pearson correlation of the two speed profiles (1 = same shape); NaN when given.
    method : str
        ``"fk-speed"`` (tool speed from the model against probe speed), ``"joint-speed"``
        (joint-speed norm against probe speed, no model) or ``"given"``.
    lags_s : ndarray, shape (L,)
        Offsets tried [s] (empty when given).
    scores : ndarray, shape (L,)
        Correlation at each offset.
    """

    offset_s: float
    correlation: float
    method: str
    lags_s: Array
    scores: Array


def _box(x: Array, w: int) -> Array:
    if w <= 1:
        return x
    from scipy.ndimage import uniform_filter1d

    return np.asarray(uniform_filter1d(x, w, axis=0, mode="nearest"), dtype=np.float64)


def _speed_on_grid(t: Array, x: Array, grid: Array, smooth: int) -> Array:
    """Speed norm [unit/s] of samples x (F, k) at times t, interpolated on a uniform grid."""
    ok = np.all(np.isfinite(x), axis=1)
    tt, xx = t[ok], x[ok]
    xi = np.stack([np.interp(grid, tt, xx[:, j]) for j in range(x.shape[1])], axis=1)
    v = np.gradient(_box(xi, smooth), grid, axis=0)
    return np.asarray(np.linalg.norm(v, axis=1), dtype=np.float64)


def estimate_clock_offset(
    joints: JointStates,
    pose: PoseStream,
    *,
    robot: Robot | None = None,
    max_offset_s: float = MAX_OFFSET_S,
    resolution_s: float = RESOLUTION_S,
    smooth_s: float = SMOOTH_S,
) -> ClockOffset:
    """Estimate the clock offset by cross-correlating the speed profiles of the two streams.

    The probe speed ``|dp/dt|`` (a norm, so independent of the frame the poses are in) is
    compared with the tool-point speed predicted from the joints by forward kinematics of
    ``robot`` (``method="fk-speed"``; accurate to about a millisecond, as model errors barely
    change the shape of the speed profile), or, without a robot, with the joint-speed norm
    ``|dq/dt|`` (``"joint-speed"``; the shapes differ, which biases the estimate by a few
    milliseconds). Both are interpolated on a grid of ``resolution_s``, smoothed over
    ``smooth_s`` and differentiated; the Pearson correlation is evaluated for every offset in
    ``[-max_offset_s, max_offset_s]`` over the full joint span, and its peak is refined by a
    parabola through the three best grid points.

    Parameters
    ----------
    joints : JointStates
    pose : PoseStream
    robot : Robot, optional
        Model for ``"fk-speed"``; its joint count must match.
    max_offset_s : float
        Search range [s].
    resolution_s : float
        Grid step [s].
    smooth_s : float
        Moving-average length before differentiation [s].

    Returns
    -------
    ClockOffset

    Raises
    ------
    InputError
        Streams that do not overlap, or hold no motion to align.
    """
    for key, v in (("max_offset_s", max_offset_s), ("resolution_s", resolution_s)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"must be a positive number of seconds, received {v!r}", key=key)
    if not (math.isfinite(smooth_s) and smooth_s >= 0):
        raise InputError(f"must be >= 0 [s], received {smooth_s!r}", key="smooth_s")
    tj, tp = joints.t, pose.t
    a0, a1 = max(tj[0], tp[0] - max_offset_s), min(tj[-1], tp[-1] + max_offset_s)
    if a1 - a0 < 4 * max_offset_s + 10 * smooth_s:
        raise InputError(
            f"the streams overlap for {max(a1 - a0, 0.0):.3g} s (topics {joints.topic!r} "
            f"{tj[0]:.3f}-{tj[-1]:.3f} s, {pose.topic!r} {tp[0]:.3f}-{tp[-1]:.3f} s); too "
            "short to estimate a clock offset: give it (clock_offset_s)",
        )
    L = round(max_offset_s / resolution_s)
    ga = a0 + resolution_s * np.arange(int((a1 - a0) / resolution_s) + 1)
    gb = a0 + resolution_s * np.arange(-L, ga.size + L)
    w = max(1, round(smooth_s / resolution_s))
    if robot is not None:
        from kincal.kinematics import forward_kinematics

        if robot.n_joints != joints.q.shape[1]:
            raise InputError(
                f"the model {robot.name!r} has {robot.n_joints} joints, the joint map "
                f"{joints.q.shape[1]}",
                key="robot",
            )
        x = forward_kinematics(robot, joints.q)[:, :3, 3]
        method = "fk-speed"
    else:
        x = joints.q
        method = "joint-speed"
    a = _speed_on_grid(tj, x, ga, w)
    b = _speed_on_grid(tp, pose.T[:, :3, 3], gb, w)
    ac = a - a.mean()
    na = float(np.linalg.norm(ac))
    if not na > 0 or not float(np.ptp(b)) > 0:
        raise InputError(
            f"no motion to align in topics {joints.topic!r} and {pose.topic!r}: give the "
            "clock offset (clock_offset_s)"
        )
    from scipy.signal import correlate

    num = correlate(b, ac, mode="valid", method="fft")
    m = a.size
    cs = np.concatenate([[0.0], np.cumsum(b)])
    cs2 = np.concatenate([[0.0], np.cumsum(b * b)])
    sb = cs[m:] - cs[:-m]
    sbb = cs2[m:] - cs2[:-m]
    sd = np.sqrt(np.maximum(sbb - sb * sb / m, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(sd > 0, num / (na * sd), 0.0)
    lags = np.asarray(resolution_s * np.arange(-L, L + 1), dtype=np.float64)
    i = int(np.argmax(rho))
    frac = 0.0
    if 0 < i < rho.size - 1:
        den = rho[i - 1] - 2.0 * rho[i] + rho[i + 1]
        if den < 0:
            frac = float(0.5 * (rho[i - 1] - rho[i + 1]) / den)
    return ClockOffset(
        offset_s=float(lags[i] + frac * resolution_s),
        correlation=float(rho[i]),
        method=method,
        lags_s=lags,
        scores=np.asarray(rho, dtype=np.float64),
    )


# ----------------------------------------------------------------------------------------
# synchronisation on static plateaus


@dataclass(frozen=True, eq=False)
class Synchronised:
    """Static poses found in both streams, from :func:`synchronise`; ``N`` rows.

    Attributes
    ----------
    q : ndarray, shape (N, n)
        Mean joint positions [rad].
    T : ndarray, shape (N, 4, 4)
        Mean poses [m] in the frame of the pose stream (or the base, see :func:`import_bag`).
    t_joints : ndarray, shape (N,)
        Mean stamp of the joint samples used, joint clock [s].
    t_pose : ndarray, shape (N,)
        Mean stamp of the pose samples used, pose clock [s].
    t_start, t_end : ndarray, shape (N,)
        Interval used, pose clock [s].
    n_joint_samples, n_pose_samples : ndarray of int, shape (N,)
    joint_spread : ndarray, shape (N, n)
        Range (max - min) of each joint over the samples used [rad].
    position_spread : ndarray, shape (N, 3)
        Range of the positions [m].
    rotation_spread : ndarray, shape (N,)
        Largest rotation of a pose sample from the mean [rad].
    max_stamp_gap : ndarray, shape (N,)
        Largest stamp difference of a paired joint and pose sample [s].
    pose_plateau, joint_plateau : ndarray of int, shape (N,)
        Index of the plateau of each stream each row comes from.
    dropped : tuple of str
        Pose plateaus left out, with the reason.
    pose_plateaus, joint_plateaus : Plateaus
        All plateaus of each stream (joint times on the pose clock).
    """

    q: Array
    T: Array
    t_joints: Array
    t_pose: Array
    t_start: Array
    t_end: Array
    n_joint_samples: IntArray
    n_pose_samples: IntArray
    joint_spread: Array
    position_spread: Array
    rotation_spread: Array
    max_stamp_gap: Array
    pose_plateau: IntArray
    joint_plateau: IntArray
    dropped: tuple[str, ...]
    pose_plateaus: Plateaus
    joint_plateaus: Plateaus

    def __len__(self) -> int:
        return int(self.q.shape[0])


def _positive(value: float, key: str, *, zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number, received {value!r}", key=key) from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero):
        raise InputError(f"must be {'>= 0' if zero else '> 0'}, received {value!r}", key=key)
    return v


def synchronise(
    t_joints: ArrayLike,
    q: ArrayLike,
    t_pose: ArrayLike,
    T: ArrayLike,
    *,
    offset_s: float = 0.0,
    tolerance_s: float = TOLERANCE_S,
    joint_speed_max: float = JOINT_SPEED_MAX,
    probe_speed_max: float = PROBE_SPEED_MAX,
    min_duration_s: float = MIN_DURATION_S,
    window_s: float = WINDOW_S,
    max_gap_s: float = MAX_GAP_S,
    trim_s: float = 0.0,
) -> Synchronised:
    """Pair static joint and pose plateaus and average nearest-stamp sample pairs on them.

    Parameters
    ----------
    t_joints : array_like, shape (F,)
        Joint stamps, joint clock [s].
    q : array_like, shape (F, n)
        Joint positions [rad].
    t_pose : array_like, shape (G,)
        Pose stamps, pose clock [s].
    T : array_like, shape (G, 4, 4)
        Poses [m]; NaN frames are occlusions.
    offset_s : float
        Added to ``t_joints`` to put them on the pose clock [s].
    tolerance_s : float
        Largest stamp difference of a joint and pose sample paired [s].
    joint_speed_max, probe_speed_max : float
        Static thresholds [rad/s], [m/s] (the probe test also applies to points
        :data:`PROBE_LEVER_M` along each probe axis, so rotation counts as motion).
    min_duration_s, window_s, max_gap_s, trim_s : float
        Plateau settings [s], see :func:`kincal.io.plateaus.find_plateaus`; ``min_duration_s``
        also bounds the overlap of paired plateaus from below.

    Returns
    -------
    Synchronised

    Raises
    ------
    InputError
        Bad shapes or settings, or no static pose common to both streams.
    """
    tol = _positive(tolerance_s, "tolerance_s")
    min_dur = _positive(min_duration_s, "min_duration_s", zero=True)
    qa = np.asarray(q, dtype=np.float64)
    Ta = np.asarray(T, dtype=np.float64)
    tj = np.asarray(t_joints, dtype=np.float64) + float(offset_s)
    tp = np.asarray(t_pose, dtype=np.float64)
    if qa.ndim != 2 or qa.shape[0] != tj.shape[0]:
        raise InputError(f"expected shape ({tj.shape[0]}, n), received {qa.shape}", key="q")
    if Ta.shape != (tp.shape[0], 4, 4):
        raise InputError(f"expected shape ({tp.shape[0]}, 4, 4), received {Ta.shape}", key="T")
    settings: dict[str, float] = {
        "min_duration_s": min_dur,
        "window_s": window_s,
        "max_gap_s": max_gap_s,
        "trim_s": trim_s,
    }
    jp = find_plateaus(tj, qa, max_speed=joint_speed_max, **settings)
    p = Ta[:, :3, 3]
    levers = [p + PROBE_LEVER_M * Ta[:, :3, k] for k in range(3)]
    pp = find_plateaus(tp, p, *levers, max_speed=probe_speed_max, **settings)
    rows: list[dict[str, Any]] = []
    dropped: list[str] = []
    for i in range(len(pp)):
        a, b = float(pp.t_start[i]), float(pp.t_end[i])
        overlap = np.minimum(b, jp.t_end) - np.maximum(a, jp.t_start)
        label = f"static pose {a:.3f}-{b:.3f} s"
        if overlap.size == 0 or float(np.max(overlap)) < min_dur:
            best = float(np.max(overlap)) if overlap.size else 0.0
            dropped.append(
                f"{label}: the joints hold still for at most {max(best, 0.0):.3g} s of it "
                f"(needed {min_dur:g} s)"
            )
            continue
        k = int(np.argmax(overlap))
        lo, hi = max(a, float(jp.t_start[k])), min(b, float(jp.t_end[k]))
        ip = pp.indices(i)
        ip = ip[(tp[ip] >= lo) & (tp[ip] <= hi)]
        ij = jp.indices(k)
        ij = ij[(tj[ij] >= lo - tol) & (tj[ij] <= hi + tol)]
        if ip.size == 0 or ij.size == 0:
            dropped.append(f"{label}: no samples in the overlap with the joint plateau")
            continue
        pos = np.clip(np.searchsorted(tj[ij], tp[ip]), 1, max(ij.size - 1, 1))
        left = ij[np.maximum(pos - 1, 0)]
        right = ij[np.minimum(pos, ij.size - 1)]
        nearest = np.where(np.abs(tj[left] - tp[ip]) <= np.abs(tj[right] - tp[ip]), left, right)
        gap = np.abs(tj[nearest] - tp[ip])
        keep = gap <= tol
        if not np.any(keep):
            dropped.append(
                f"{label}: no joint sample within {tol:g} s of a pose sample "
                f"(nearest {float(np.min(gap)):.3g} s)"
            )
            continue
        jsel = np.unique(nearest[keep])
        psel = ip[keep]
        mp = mean_pose(Ta[psel])
        qs = qa[jsel]
        rows.append(
            {
                "q": qs.mean(axis=0),
                "T": mp.T_mean[0],
                "t_joints": float(np.mean(tj[jsel])) - float(offset_s),
                "t_pose": float(np.mean(tp[psel])),
                "t_start": lo,
                "t_end": hi,
                "nj": int(jsel.size),
                "np": int(psel.size),
                "q_spread": qs.max(axis=0) - qs.min(axis=0),
                "p_spread": mp.position_spread[0],
                "r_spread": float(mp.rotation_max[0]),
                "gap": float(np.max(gap[keep])),
                "pi": i,
                "ji": k,
            }
        )
    if not rows:
        detail = "; ".join(dropped) if dropped else "no static pose in the pose stream"
        raise InputError(
            f"no static pose common to both streams ({len(pp)} pose and {len(jp)} joint "
            f"plateaus): {detail}; check the clock offset and the speed thresholds "
            f"(joints {joint_speed_max:g} rad/s, probe {probe_speed_max:g} m/s)"
        )
    n = qa.shape[1]

    def col(key: str, shape: tuple[int, ...] = ()) -> Array:
        return np.array([r[key] for r in rows], dtype=np.float64).reshape(len(rows), *shape)

    def icol(key: str) -> IntArray:
        return np.array([r[key] for r in rows], dtype=np.int64)

    return Synchronised(
        q=col("q", (n,)),
        T=col("T", (4, 4)),
        t_joints=col("t_joints"),
        t_pose=col("t_pose"),
        t_start=col("t_start"),
        t_end=col("t_end"),
        n_joint_samples=icol("nj"),
        n_pose_samples=icol("np"),
        joint_spread=col("q_spread", (n,)),
        position_spread=col("p_spread", (3,)),
        rotation_spread=col("r_spread"),
        max_stamp_gap=col("gap"),
        pose_plateau=icol("pi"),
        joint_plateau=icol("ji"),
        dropped=tuple(dropped),
        pose_plateaus=pp,
        joint_plateaus=jp,
    )


# ----------------------------------------------------------------------------------------
# the import


@dataclass(frozen=True, eq=False)
class BagImport:
    """Result of :func:`import_bag`.

    Attributes
    ----------
    dataset : kincal.dataset.Dataset
        One row per static pose: mean joint values and mean ``T_base_ee`` [m]; ids
        ``p001, p002, ...`` in time order.
    q : ndarray, shape (N, n)
        Joint values [rad] (the dataset's).
    T_base_ee : ndarray, shape (N, 4, 4)
        End-effector poses in the base frame [m] (in the pose stream's frame without a base
        topic).
    sync : Synchronised
        Stamps, sample counts and spreads of each row, and the plateaus.
    clock : ClockOffset
        The clock offset used.
    T_mocap_base : ndarray, shape (4, 4)
        Mean base-body pose [m]; identity without a base topic.
    base_spread_m : float
        Largest distance of a base position sample from its mean [m]; 0 without a base topic.
    streams : BagStreams
        The topics as read.
    """

    dataset: Dataset
    q: Array
    T_base_ee: Array
    sync: Synchronised
    clock: ClockOffset
    T_mocap_base: Array
    base_spread_m: float
    streams: BagStreams

    @property
    def stamps(self) -> Array:
        """Mean joint stamp of each row, joint clock [s], shape (N,)."""
        return self.sync.t_joints

    def csv_columns(self) -> dict[str, Array]:
        """Per-row provenance columns for the dataset CSV, names with units (SI)."""
        s = self.sync
        return {
            "t_joints_s": s.t_joints,
            "t_pose_s": s.t_pose,
            "clock_offset_s": np.full(len(s), self.clock.offset_s),
            "n_joint_samples": s.n_joint_samples.astype(np.float64),
            "n_pose_samples": s.n_pose_samples.astype(np.float64),
            "joint_spread_max_rad": s.joint_spread.max(axis=1),
            "position_spread_max_m": s.position_spread.max(axis=1),
            "rotation_spread_rad": s.rotation_spread,
        }

    def summary(self) -> str:
        """A few lines for the terminal: rows, clock offset, spreads, what was dropped."""
        s = self.sync
        c = self.clock
        lines = [
            f"{self.streams.source}: {len(s)} static pose(s) from {len(self.streams.joints)} "
            f"joint states ({self.streams.joints.topic}) and {len(self.streams.pose)} poses "
            f"({self.streams.pose.topic})",
            f"clock offset {c.offset_s * 1e3:+.1f} ms ({c.method}"
            + (f", correlation {c.correlation:.3f})" if c.method != "given" else ")"),
            f"largest spread on a static pose: joints "
            f"{np.rad2deg(float(np.max(s.joint_spread))):.4f} deg, position "
            f"{float(np.max(s.position_spread)) * 1e3:.3f} mm, rotation "
            f"{np.rad2deg(float(np.max(s.rotation_spread))):.4f} deg",
        ]
        if self.streams.base is not None:
            lines.append(
                f"base body {self.streams.base.topic}: moves by up to "
                f"{self.base_spread_m * 1e3:.3f} mm"
            )
        lines += [f"dropped {d}" for d in s.dropped]
        return "\n".join(lines)


def import_bag(
    path: PathLike,
    *,
    pose_topic: str,
    joints_topic: str = JOINTS_TOPIC,
    base_pose_topic: str | None = None,
    joint_map: JointMap | PathLike | None = None,
    robot: Robot | None = None,
    out_path: PathLike | None = None,
    stamps: Stamps = "header",
    clock_offset_s: float | None = None,
    max_offset_s: float = MAX_OFFSET_S,
    tolerance_s: float = TOLERANCE_S,
    T_probe_ee: ArrayLike | None = None,
    joint_speed_max: float = JOINT_SPEED_MAX,
    probe_speed_max: float = PROBE_SPEED_MAX,
    min_duration_s: float = MIN_DURATION_S,
    window_s: float = WINDOW_S,
    max_gap_s: float = MAX_GAP_S,
    trim_s: float = 0.0,
    max_base_spread_m: float = 1e-3,
    provenance_columns: bool = True,
    degrees: bool = False,
    mm: bool = False,
) -> BagImport:
    """Build a calibration dataset from a ROS bag of joint states and motion-capture poses.

    Parameters
    ----------
    path : str or path-like
        ROS 1 ``.bag``, or ROS 2 bag directory / ``.db3`` / ``.mcap`` file.
    pose_topic : str
        Probe ``PoseStamped`` topic (``/mocap_node/<body>/pose``, see
        :func:`mocap_pose_topic`).
    joints_topic : str, default ``/out/joint_states``
    base_pose_topic : str, optional
        Base-body ``PoseStamped`` topic; the base must stay still (``max_base_spread_m``) and
        its mean pose ``T_mocap_base`` gives ``T_base_ee = inv(T_mocap_base) T_mocap_probe
        T_probe_ee``. Without it the poses are taken to be in the base frame already.
    joint_map : mapping or path-like, optional
        Driver joint names to model joint numbers, or a YAML file of it
        (:func:`load_joint_map`); default :func:`default_joint_map`.
    robot : Robot, optional
        Model for the clock-offset estimate and the dataset units; default the built-in
        ARIA when the joint map has 6 joints (else the model-free ``"joint-speed"`` method).
    out_path : str or path-like, optional
        Dataset CSV to write (atomically).
    stamps : {"header", "receive"}
    clock_offset_s : float, optional
        Known offset (added to joint stamps) [s]; estimated when not given.
    max_offset_s : float
        Search range of the estimate [s].
    tolerance_s : float
        Largest stamp difference of a paired joint and pose sample [s].
    T_probe_ee : array_like, shape (4, 4), optional
        End-effector frame in the probe body frame [m]; default identity.
    joint_speed_max, probe_speed_max, min_duration_s, window_s, max_gap_s, trim_s : float
        Plateau settings, see :func:`synchronise`.
    max_base_spread_m : float
        Largest tolerated base motion [m].
    provenance_columns : bool
        Add the stamp, sample-count and spread columns of :meth:`BagImport.csv_columns` to
        the CSV.
    degrees, mm : bool
        Units of the written CSV.

    Returns
    -------
    BagImport

    Raises
    ------
    InputError
        See :func:`read_bag` and :func:`synchronise`; a moving base body.
    """
    from kincal.dataset import Dataset, write_csv

    if joint_map is None or isinstance(joint_map, Mapping):
        jmap = joint_map
    else:
        jmap = load_joint_map(joint_map)
    streams = read_bag(
        path,
        joints_topic=joints_topic,
        pose_topic=pose_topic,
        base_pose_topic=base_pose_topic,
        joint_map=jmap,
        stamps=stamps,
    )
    n = streams.joints.q.shape[1]
    if robot is None and n == 6:
        from kincal.robots import aria

        robot = aria()
    if robot is not None and robot.n_joints != n:
        raise InputError(
            f"the model {robot.name!r} has {robot.n_joints} joints, the joint map {n}", key="robot"
        )
    if clock_offset_s is None:
        clock = estimate_clock_offset(
            streams.joints, streams.pose, robot=robot, max_offset_s=max_offset_s
        )
    else:
        off = float(clock_offset_s)
        if not math.isfinite(off):
            raise InputError(f"must be finite, received {clock_offset_s!r}", key="clock_offset_s")
        clock = ClockOffset(off, math.nan, "given", np.zeros(0), np.zeros(0))

    T_pose = streams.pose.T
    T_mocap_base = np.eye(4)
    spread = 0.0
    if streams.base is not None:
        base = streams.base
        T_mocap_base = mean_pose(base.T).T_mean[0]
        ok = np.all(np.isfinite(base.T), axis=(1, 2))
        spread = float(np.max(np.linalg.norm(base.T[ok, :3, 3] - T_mocap_base[:3, 3], axis=1)))
        if spread > max_base_spread_m:
            k = int(base.message_index[ok][np.argmax(
                np.linalg.norm(base.T[ok, :3, 3] - T_mocap_base[:3, 3], axis=1))])  # fmt: skip
            raise InputError(
                f"topic {base.topic!r}, message {k}: the base body is {spread * 1e3:.3g} mm from "
                f"its mean pose (limit {max_base_spread_m * 1e3:.3g} mm); it must not move",
                file=streams.source,
                key="max_base_spread_m",
            )
        from kincal.spatial import invert_transform

        T_pose = invert_transform(T_mocap_base) @ T_pose
    if T_probe_ee is not None:
        Tpe = np.asarray(T_probe_ee, dtype=np.float64)
        if Tpe.shape != (4, 4) or not np.all(np.isfinite(Tpe)):
            raise InputError(f"expected a finite (4, 4) transform, received {Tpe.shape}",
                             key="T_probe_ee")  # fmt: skip
        T_pose = T_pose @ Tpe
    sync = synchronise(
        streams.joints.t,
        streams.joints.q,
        streams.pose.t,
        T_pose,
        offset_s=clock.offset_s,
        tolerance_s=tolerance_s,
        joint_speed_max=joint_speed_max,
        probe_speed_max=probe_speed_max,
        min_duration_s=min_duration_s,
        window_s=window_s,
        max_gap_s=max_gap_s,
        trim_s=trim_s,
    )
    ids = tuple(f"p{k + 1:03d}" for k in range(len(sync)))
    dataset = Dataset(q=sync.q, T=sync.T, ids=ids, source=streams.source)
    result = BagImport(
        dataset=dataset,
        q=dataset.q,
        T_base_ee=dataset.T,
        sync=sync,
        clock=clock,
        T_mocap_base=T_mocap_base,
        base_spread_m=spread,
        streams=streams,
    )
    if out_path is not None:
        extra = result.csv_columns() if provenance_columns else None
        write_csv(out_path, dataset, robot, degrees=degrees, mm=mm, extra=extra)
    return result
