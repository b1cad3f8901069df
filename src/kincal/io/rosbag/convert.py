"""A ROS bag to a calibration dataset: read, estimate the clock offset, pair, average, write."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.dataset import Dataset, write_csv
from kincal.errors import InputError
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MAX_GAP_S,
    MIN_DURATION_S,
    PROBE_SPEED_MAX,
    WINDOW_S,
    mean_pose,
)
from kincal.io.ros_topics import JOINTS_TOPIC, JointMap, load_joint_map
from kincal.io.rosbag.clock import MAX_OFFSET_S, ClockOffset, estimate_clock_offset
from kincal.io.rosbag.reader import Stamps, read_bag
from kincal.io.rosbag.streams import BagStreams
from kincal.io.rosbag.sync import TOLERANCE_S, Synchronised, synchronise
from kincal.model import Robot
from kincal.robots import aria
from kincal.spatial import invert_transform

__all__ = ["BagImport", "import_bag"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]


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


def _marker_means(
    path: PathLike, joints_topic: str, topic: str, jmap: JointMap | None, stamps: Stamps,
    T_mocap_base: Array, sync: Synchronised,
) -> Array:  # fmt: skip
    """Mean position (N, 3) of one marker topic over each row's pose interval, base frame [m]."""
    stream = read_bag(path, joints_topic=joints_topic, pose_topic=topic, base_pose_topic=None,
                      joint_map=jmap, stamps=stamps).pose  # fmt: skip
    R, t = T_mocap_base[:3, :3], T_mocap_base[:3, 3]
    local = (stream.T[:, :3, 3] - t) @ R  # R^T (p - t), row by row
    tracked = np.all(np.isfinite(local), axis=1)
    out = np.full((len(sync), 3), np.nan)
    for k in range(len(sync)):
        use = tracked & (stream.t >= sync.t_start[k]) & (stream.t <= sync.t_end[k])
        if use.any():
            out[k] = local[use].mean(axis=0)
    return out


def _body_means(
    path: PathLike, joints_topic: str, topic: str, jmap: JointMap | None, stamps: Stamps,
    T_mocap_base: Array, sync: Synchronised,
) -> Array:  # fmt: skip
    """Mean pose (N, 4, 4) of one body topic over each row's pose interval, base frame [m];
    NaN where it has no tracked sample."""
    stream = read_bag(path, joints_topic=joints_topic, pose_topic=topic, base_pose_topic=None,
                      joint_map=jmap, stamps=stamps).pose  # fmt: skip
    local = invert_transform(T_mocap_base) @ stream.T  # NaN stays NaN
    tracked = np.all(np.isfinite(local), axis=(1, 2))
    out = np.full((len(sync), 4, 4), np.nan)
    for k in range(len(sync)):
        use = tracked & (stream.t >= sync.t_start[k]) & (stream.t <= sync.t_end[k])
        if use.any():
            out[k] = mean_pose(local[use]).T_mean[0]
    return out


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
    marker_topics: Sequence[str] = (),
    comment: str | Sequence[str] | None = None,
    body_topics: Sequence[str] = (),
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
    comment : str or sequence of str, optional
        Comment lines before the CSV's header (``kincal import bag`` writes the robot line,
        :func:`kincal.dataset.robot_comment`).
    marker_topics : sequence of str, optional
        ``PoseStamped`` topics of several measured points of the end effector (markers, or
        several bodies, on the pose topic's clock); with them the dataset has marker columns
        ``m1_x_m ..`` in this order (the first is the tool point) instead of the probe pose
        (docs/conventions.md, "Several markers per row"): each topic's positions are averaged
        over each row's interval of the pose stream (``t_start .. t_end``), in the base frame;
        a topic without a tracked sample there is occluded in that row. The plateaus are
        still found on ``pose_topic``; ``T_probe_ee`` is refused with them.
    body_topics : sequence of str, optional
        ``PoseStamped`` topics of more rigid bodies on the end effector (on the pose topic's
        clock), written as bodies 2..K (``b2_x_m ..``, docs/conventions.md, "Several bodies
        per row") beside the ``pose_topic`` pose, body 1 (the tool frame, ``T_probe_ee``
        applied): each averaged over each row's interval of the pose stream in the base frame;
        a topic without a tracked sample there is missing in that row. Not together with
        ``marker_topics``.

    Returns
    -------
    BagImport

    Raises
    ------
    InputError
        See :func:`read_bag` and :func:`synchronise`; a moving base body.
    """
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
        T_pose = invert_transform(T_mocap_base) @ T_pose
    if body_topics and marker_topics:
        raise InputError("marker and body topics cannot be mixed: write several points "
                         "(markers) or several full poses (bodies) per row", key="body_topics")  # fmt: skip
    if len(set(body_topics)) != len(body_topics) or pose_topic in body_topics:
        raise InputError(f"expected distinct topics other than the pose topic {pose_topic!r}; "
                         f"got {', '.join(body_topics)}", key="body_topics")  # fmt: skip
    if marker_topics and T_probe_ee is not None:
        raise InputError("T_probe_ee does not apply to marker topics: their offsets are "
                         "identified", key="T_probe_ee")  # fmt: skip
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
    if marker_topics:
        M = np.stack([_marker_means(path, joints_topic, topic, jmap, stamps, T_mocap_base,
                                    sync) for topic in marker_topics], axis=1)  # fmt: skip
        hidden = ~np.any(np.all(np.isfinite(M), axis=2), axis=1)
        if hidden.any():
            raise InputError(
                f"rows {', '.join(ids[k] for k in np.flatnonzero(hidden))}: none of the marker "
                f"topics {', '.join(marker_topics)} is tracked there", file=streams.source,
                key="marker_topics",
            )  # fmt: skip
        dataset = Dataset.from_markers(sync.q, M, ids=ids, source=streams.source)
    elif body_topics:
        B = np.stack([sync.T, *(_body_means(path, joints_topic, topic, jmap, stamps, T_mocap_base,
                                            sync) for topic in body_topics)], axis=1)  # fmt: skip
        dataset = Dataset.from_bodies(sync.q, B, ids=ids, source=streams.source)
    else:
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
        write_csv(out_path, dataset, robot, degrees=degrees, mm=mm, extra=extra, comment=comment)
    return result
