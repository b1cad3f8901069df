"""Reading a ROS 1 ``.bag`` or a ROS 2 bag with ``rosbags``: topics, messages, stamps.

``rosbags`` (``pip install 'kincal[bag]'``, pure Python, no ROS installation) is imported
when a bag is read, so this module imports without it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from kincal.errors import InputError
from kincal.io.ros_topics import JOINTS_TOPIC, JointMap, check_joint_map, default_joint_map
from kincal.io.rosbag.streams import BagStreams, JointStates, PoseStream

__all__ = ["JOINT_STATE_TYPE", "POSE_STAMPED_TYPE", "Stamps", "read_bag"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
PathLike = str | os.PathLike[str]
Stamps = Literal["header", "receive"]

#: Message types read, as ``rosbags`` names them.
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"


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
        messages = reader.messages(connections=conns)
        n_read = 0
        while True:
            try:  # a corrupted body fails inside rosbags' iterator
                conn, timestamp, raw = next(messages)
            except StopIteration:
                break
            except Exception as exc:
                raise InputError(
                    f"cannot read the bag after {n_read} message(s), the file looks corrupted: "
                    f"{exc}",
                    file=source,
                ) from None
            n_read += 1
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
