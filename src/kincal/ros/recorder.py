"""What the acquisition node does with the streams, without ROS: buffer, check, average, write.

A :class:`Recorder` receives joint states and probe (and optionally base-body) poses as they
arrive, tells at any time where the end-effector is against the target fixture slot
(:meth:`Recorder.status`), and on request (:meth:`Recorder.record`) turns the last
``window_s`` of both streams into one dataset row: the mean joint values, the mean measured
pose in the base frame, their stamps, sample counts and spreads. It refuses while the arm or
the probe moves (least-squares speed over the window above ``joint_speed_max`` /
``probe_speed_max``, as :func:`kincal.io.plateaus.find_plateaus` judges a static sample), while
a stream is silent, and while the base body moves. After every row the whole dataset CSV is
rewritten atomically (:func:`kincal.dataset.write_csv`: temporary file, then ``os.replace``),
so a crash loses nothing recorded.

The CSV holds the dataset columns (``id, q1_rad .. qn_rad, x_m, y_m, z_m, roll_rad,
pitch_rad, yaw_rad``) and the provenance columns of :data:`PROVENANCE_COLUMNS`. Row ids are
``s01, s02, ...``, the fixture slot recorded; a second round over the slots repeats them, which
marks repeated visits of one commanded pose.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.dataset import Dataset, DatasetWarning, csv_comments, read_csv, write_csv
from kincal.errors import InputError, KincalError
from kincal.fixture import FixtureDesign
from kincal.io.plateaus import JOINT_SPEED_MAX, PROBE_LEVER_M, PROBE_SPEED_MAX, mean_pose
from kincal.io.ros_topics import check_joint_map, default_joint_map
from kincal.model import Robot
from kincal.spatial import invert_transform, pose_error

__all__ = [
    "PROVENANCE_COLUMNS",
    "AcquireSettings",
    "NotReady",
    "RecordedRow",
    "Recorder",
    "Status",
]

Array = NDArray[np.float64]

#: Extra columns of the acquisition CSV, SI units in the names.
PROVENANCE_COLUMNS = (
    "slot",
    "t_joints_s",
    "t_pose_s",
    "n_joint_samples",
    "n_pose_samples",
    "joint_spread_max_rad",
    "position_spread_max_m",
    "rotation_spread_rad",
    "target_position_error_m",
    "target_rotation_error_rad",
)


@dataclass(frozen=True)
class AcquireSettings:
    """Thresholds of the recorder.

    Attributes
    ----------
    window_s : float
        Averaging and stillness window [s] (default 0.5).
    joint_speed_max : float
        Largest joint speed of a still arm [rad/s] (1e-3).
    probe_speed_max : float
        Largest probe speed of a still probe [m/s] (5e-4), also applied to points
        :data:`PROBE_LEVER_M` along the probe axes.
    max_age_s : float
        A stream whose last message arrived longer ago than this is silent [s] (0.5).
    min_samples : int
        Fewest samples of each stream in the window (5).
    buffer_s : float
        History kept [s] (10).
    max_base_spread_m : float
        Largest distance of a base-body sample from its mean [m] (1e-3).
    """

    window_s: float = 0.5
    joint_speed_max: float = JOINT_SPEED_MAX
    probe_speed_max: float = PROBE_SPEED_MAX
    max_age_s: float = 0.5
    min_samples: int = 5
    buffer_s: float = 10.0
    max_base_spread_m: float = 1e-3

    def __post_init__(self) -> None:
        for name in (
            "window_s",
            "joint_speed_max",
            "probe_speed_max",
            "max_age_s",
            "buffer_s",
            "max_base_spread_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"must be a positive number, received {v!r}", key=name)
        if not (isinstance(self.min_samples, int) and self.min_samples >= 2):
            raise InputError(f"must be an integer >= 2, received {self.min_samples!r}",
                             key="min_samples")  # fmt: skip
        if self.buffer_s < self.window_s:
            raise InputError(
                f"must be at least window_s ({self.window_s} s), received {self.buffer_s}",
                key="buffer_s",
            )


class NotReady(KincalError):
    """The recorder cannot record now; ``reason`` says why (moving, silent stream, ...)."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


#: the model sha256 of a dataset CSV's robot line (:func:`kincal.dataset.robot_comment`)
_MODEL_SHA = re.compile(r"model sha256 ([0-9a-f]{64})")


@dataclass(frozen=True, eq=False)
class RecordedRow:
    """One recorded dataset row.

    Attributes
    ----------
    slot : int
        Fixture slot, 1-based.
    id : str
        Row id, ``s<slot>``.
    q : ndarray, shape (n,)
        Mean joint values [rad].
    T : ndarray, shape (4, 4)
        Mean measured ``T_base_ee`` [m] (or the slot's target with ``pose_source="target"``).
    t_joints_s, t_pose_s : float
        Mean stamps of the samples averaged [s].
    n_joint_samples, n_pose_samples : int
    joint_spread_max_rad : float
        Largest range of a joint over the window [rad].
    position_spread_max_m : float
        Largest range of a probe coordinate over the window [m].
    rotation_spread_rad : float
        Largest rotation of a probe sample from the mean [rad].
    target_position_error_m, target_rotation_error_rad : float
        Distance and rotation angle of the measured pose from the slot's target [m], [rad].
    """

    slot: int
    id: str
    q: Array
    T: Array
    t_joints_s: float
    t_pose_s: float
    n_joint_samples: int
    n_pose_samples: int
    joint_spread_max_rad: float
    position_spread_max_m: float
    rotation_spread_rad: float
    target_position_error_m: float
    target_rotation_error_rad: float


@dataclass(frozen=True, eq=False)
class Status:
    """What the display shows.

    Attributes
    ----------
    slot, n_slots : int
        Current target slot (1-based) and the number of slots.
    T_target : ndarray, shape (4, 4)
        Target ``T_base_ee`` of the slot [m].
    T_current : ndarray, shape (4, 4) or None
        Latest measured ``T_base_ee`` (mean over the last 0.1 s) [m]; None before any pose.
    error : ndarray, shape (6,) or None
        ``(dp, dphi)`` of the current pose from the target, ``kincal.spatial.pose_error``
        [m, rad].
    q : ndarray, shape (n,) or None
        Latest joint values [rad].
    joint_speed, probe_speed : float
        Speeds over the window [rad/s], [m/s] (NaN when unknown).
    ready : bool
        Whether :meth:`Recorder.record` would record now.
    reason : str
        Why not, or ``"still"``.
    rows : int
        Rows recorded so far.
    message : str
        Last event (row recorded, refusal, stream problem).
    """

    slot: int
    n_slots: int
    T_target: Array
    T_current: Array | None
    error: Array | None
    q: Array | None
    joint_speed: float
    probe_speed: float
    ready: bool
    reason: str
    rows: int
    message: str


@dataclass
class _Evaluation:
    T_current: Array | None
    error: Array | None
    q: Array | None
    joint_speed: float
    probe_speed: float
    reasons: list[str]
    tj: Array
    qj: Array
    tp: Array
    Tp: Array
    T_mb: Array


def _slope_norm(t: Array, x: Array) -> float:
    """Norm of the least-squares slopes of the channels of x (F, k) against t [unit/s]."""
    tau = t - t.mean()
    den = float(tau @ tau)
    if den <= 0:
        return math.nan
    slope = tau @ (x - x.mean(axis=0)) / den
    return float(np.linalg.norm(slope))


class Recorder:
    """Buffers of the live streams and the rows recorded from them (thread-safe).

    Parameters
    ----------
    design : FixtureDesign
        Target slots (paper Table 2: :func:`kincal.fixture.aria_table2`).
    out_path : str or path-like
        Dataset CSV, rewritten atomically after every row.
    robot : Robot
        Model for the CSV units (revolute ``_rad`` / prismatic ``_m``), the joint count and
        resuming (no default: a guessed model would write a prismatic joint as ``_rad``).
    joint_map : mapping, optional
        Driver joint name to model joint number (1-based) or None (ignored); default
        :func:`kincal.io.ros_topics.default_joint_map` with the design's joint count.
    settings : AcquireSettings, optional
    base : bool
        Whether base-body poses come (:meth:`on_base`); then ``T_base_ee = inv(T_mocap_base)
        T_mocap_probe`` with ``T_mocap_base`` averaged over the buffer.
    resume : bool
        Continue an existing ``out_path`` (its rows are kept, recording goes on after its last
        slot); without it an existing file is an error.
    pose_source : {"measured", "target"}
        Pose stored in a row: the averaged measurement (default), or the slot's target pose
        (the paper's fixture procedure, sec. 5.1: the probe sits in the slot, only ``q`` is
        measured).
    clock : callable, optional
        Monotonic clock [s] for the silence test; default ``time.monotonic``.
    comment : str or sequence of str, optional
        Comment lines written before the CSV's header on every rewrite: the robot line
        (:func:`kincal.dataset.robot_comment`). Resuming a file whose robot line names another
        model sha256 is an ``InputError`` (key ``robot``).
    """

    def __init__(
        self,
        design: FixtureDesign,
        out_path: str | os.PathLike[str],
        *,
        robot: Robot,
        joint_map: Mapping[str, int | None] | None = None,
        settings: AcquireSettings | None = None,
        base: bool = False,
        resume: bool = False,
        pose_source: Literal["measured", "target"] = "measured",
        clock: Callable[[], float] | None = None,
        comment: str | Sequence[str] | None = None,
    ) -> None:
        self.design = design
        self.comment = comment
        self.out_path = Path(out_path)
        self.settings = AcquireSettings() if settings is None else settings
        n = int(design.seed.size)
        if robot.n_joints != n:
            raise InputError(
                f"the fixture design {design.name!r} is for {n} joints, the model "
                f"{robot.name!r} has {robot.n_joints}",
                key="robot",
            )
        self.robot = robot
        self.n_joints = n
        jmap = check_joint_map(default_joint_map(n) if joint_map is None else joint_map)
        if max(v for v in jmap.values() if v is not None) != n:
            raise InputError(f"the joint map must map joints 1 .. {n}", key="joint_map")
        self.joint_map = jmap
        if pose_source not in ("measured", "target"):
            raise InputError(
                f"expected 'measured' or 'target', received {pose_source!r}", key="pose_source"
            )
        self.pose_source = pose_source
        self.base = bool(base)
        self._clock: Callable[[], float] = time.monotonic if clock is None else clock
        self._lock = threading.Lock()
        maxlen = 100_000
        self._joints: deque[tuple[float, Array]] = deque(maxlen=maxlen)
        self._poses: deque[tuple[float, Array]] = deque(maxlen=maxlen)
        self._bases: deque[tuple[float, Array]] = deque(maxlen=maxlen)
        self._received = {"joints": -math.inf, "pose": -math.inf, "base": -math.inf}
        self._perm: dict[tuple[str, ...], NDArray[np.int64]] = {}
        self._problem: str = ""
        self.rows: list[RecordedRow] = []
        self.slot = 1
        self.message = "waiting for data"
        if self.out_path.exists():
            if not resume:
                raise InputError(
                    "the dataset exists; resume it (resume=True, --resume) or choose another file",
                    file=str(self.out_path),
                )
            self.rows = self._read_rows()
            if self.rows:
                self.slot = self.rows[-1].slot % design.m + 1
            self.message = f"resumed {len(self.rows)} row(s) from {self.out_path}"

    # -- input ----------------------------------------------------------------------------
    def on_joints(
        self,
        stamp_s: float,
        names: Sequence[str],
        positions: ArrayLike,
        received_s: float | None = None,
    ) -> None:
        """A ``JointState``: stamp [s], names and positions [rad]. Bad messages are dropped and
        reported in :attr:`Status.message`."""
        key = tuple(str(x) for x in names)
        pos = np.asarray(positions, dtype=np.float64)
        with self._lock:
            perm = self._perm.get(key)
            if perm is None:
                unknown = [x for x in key if x not in self.joint_map]
                where = {self.joint_map[x]: i for i, x in enumerate(key) if x in self.joint_map}
                missing = [j for j in range(1, self.n_joints + 1) if j not in where]
                if unknown or missing:
                    self._problem = (
                        f"joint states dropped: unknown joint name(s) {unknown}"
                        if unknown
                        else f"joint states dropped: no position for joint(s) {missing}"
                    )
                    return
                perm = np.array([where[j] for j in range(1, self.n_joints + 1)], dtype=np.int64)
                self._perm[key] = perm
            if pos.shape != (len(key),) or not np.all(np.isfinite(pos[perm])):
                self._problem = "joint states dropped: positions do not match the names"
                return
            self._problem = ""
            self._push(self._joints, stamp_s, pos[perm].copy())
            self._received["joints"] = self._now(received_s)

    def on_pose(self, stamp_s: float, T: ArrayLike, received_s: float | None = None) -> None:
        """A probe ``PoseStamped`` as a (4, 4) transform [m]; NaN (untracked) is skipped."""
        self._on_pose(self._poses, "pose", stamp_s, T, received_s)

    def on_base(self, stamp_s: float, T: ArrayLike, received_s: float | None = None) -> None:
        """A base-body ``PoseStamped`` as a (4, 4) transform [m]."""
        self._on_pose(self._bases, "base", stamp_s, T, received_s)

    def _on_pose(
        self,
        buf: deque[tuple[float, Array]],
        which: str,
        stamp_s: float,
        T: ArrayLike,
        received_s: float | None,
    ) -> None:
        Ta = np.array(T, dtype=np.float64)
        if Ta.shape != (4, 4) or not np.all(np.isfinite(Ta)):
            return
        with self._lock:
            self._push(buf, stamp_s, Ta)
            self._received[which] = self._now(received_s)

    def _now(self, received_s: float | None) -> float:
        return float(self._clock()) if received_s is None else float(received_s)

    def _push(self, buf: deque[tuple[float, Array]], stamp_s: float, value: Array) -> None:
        t = float(stamp_s)
        if buf and t <= buf[-1][0]:
            if t < buf[-1][0] - 1.0:  # the publisher's clock jumped back: start over
                buf.clear()
            else:
                return
        buf.append((t, value))
        while buf and buf[0][0] < t - self.settings.buffer_s:
            buf.popleft()

    # -- slots ----------------------------------------------------------------------------
    def next_slot(self) -> int:
        """Target the next slot (wrapping); returns it."""
        with self._lock:
            self.slot = self.slot % self.design.m + 1
            return self.slot

    def previous_slot(self) -> int:
        """Target the previous slot (wrapping); returns it."""
        with self._lock:
            self.slot = (self.slot - 2) % self.design.m + 1
            return self.slot

    # -- evaluation -----------------------------------------------------------------------
    def _window(self, buf: deque[tuple[float, Array]], span: float) -> tuple[Array, Array]:
        if not buf:
            return np.zeros(0), np.zeros((0,))
        t_last = buf[-1][0]
        items = [(t, v) for t, v in buf if t >= t_last - span]
        return np.array([t for t, _ in items]), np.array([v for _, v in items])

    def _T_mocap_base(self) -> tuple[Array, float]:
        if not self.base:
            return np.eye(4), 0.0
        _, Tb = self._window(self._bases, self.settings.buffer_s)
        if Tb.shape[0] == 0:
            return np.full((4, 4), np.nan), math.nan
        mp = mean_pose(Tb)
        T = mp.T_mean[0]
        spread = float(np.max(np.linalg.norm(Tb[:, :3, 3] - T[:3, 3], axis=1)))
        return T, spread

    def _evaluate(self, now: float) -> _Evaluation:
        s = self.settings
        T_target = self.design.poses[self.slot - 1]
        reasons: list[str] = []
        if self._problem:
            reasons.append(self._problem)
        tj, qj = self._window(self._joints, s.window_s)
        tp, Tp = self._window(self._poses, s.window_s)
        T_mb, base_spread = self._T_mocap_base()
        ev = _Evaluation(None, None, None, math.nan, math.nan, reasons, tj, qj, tp, Tp, T_mb)
        if qj.shape[0]:
            ev.q = qj[-1]
        if Tp.shape[0] and np.all(np.isfinite(T_mb)):
            recent = Tp[tp >= tp[-1] - 0.1]
            ev.T_current = invert_transform(T_mb) @ mean_pose(recent).T_mean[0]
            ev.error = pose_error(ev.T_current, T_target)
        streams = (("joint states", "joints", tj.size), ("probe poses", "pose", tp.size))
        for name, which, count in streams:
            age = now - self._received[which]
            if not math.isfinite(age):
                reasons.append(f"no {name} yet")
            elif age > s.max_age_s:
                reasons.append(f"no {name} for {age:.1f} s")
            elif count < s.min_samples:
                reasons.append(f"only {count} {name} in the last {s.window_s:g} s")
        if self.base:
            age = now - self._received["base"]
            if not math.isfinite(age):
                reasons.append("no base-body poses yet")
            elif age > s.max_age_s:
                reasons.append(f"no base-body poses for {age:.1f} s")
            elif base_spread > s.max_base_spread_m:
                reasons.append(
                    f"the base body moves ({base_spread * 1e3:.2f} mm from its mean, limit "
                    f"{s.max_base_spread_m * 1e3:.2f} mm)"
                )
        moving = []
        if tj.size >= 2:
            ev.joint_speed = _slope_norm(tj, qj)
            if not ev.joint_speed <= s.joint_speed_max:
                moving.append(f"joint speed {ev.joint_speed:.3g} rad/s > {s.joint_speed_max:g}")
        if tp.size >= 2:
            p = Tp[:, :3, 3]
            ev.probe_speed = max(
                _slope_norm(tp, p),
                *(_slope_norm(tp, p + PROBE_LEVER_M * Tp[:, :3, k]) for k in range(3)),
            )
            if not ev.probe_speed <= s.probe_speed_max:
                moving.append(
                    f"probe speed {ev.probe_speed * 1e3:.3g} mm/s > {s.probe_speed_max * 1e3:g}"
                )
        if moving:
            reasons.insert(0, "the arm is moving (" + ", ".join(moving) + ")")
        return ev

    def status(self, now: float | None = None) -> Status:
        """Where the end-effector is against the target slot, and whether recording would work."""
        with self._lock:
            ev = self._evaluate(self._now(now))
            return Status(
                slot=self.slot,
                n_slots=self.design.m,
                T_target=self.design.poses[self.slot - 1],
                T_current=ev.T_current,
                error=ev.error,
                q=ev.q,
                joint_speed=ev.joint_speed,
                probe_speed=ev.probe_speed,
                ready=not ev.reasons,
                reason="; ".join(ev.reasons) if ev.reasons else "still",
                rows=len(self.rows),
                message=self.message,
            )

    def record(self, now: float | None = None) -> RecordedRow:
        """Record the current slot from the last ``window_s`` of both streams.

        The row is appended, the CSV rewritten atomically, and the next slot targeted.

        Raises
        ------
        NotReady
            The arm or probe moves, a stream is silent or sparse, or the base moves; nothing
            is recorded.
        """
        with self._lock:
            ev = self._evaluate(self._now(now))
            if ev.reasons:
                self.message = f"not recorded: {'; '.join(ev.reasons)}"
                raise NotReady("; ".join(ev.reasons))
            mp = mean_pose(ev.Tp)
            T_meas = invert_transform(ev.T_mb) @ mp.T_mean[0]
            T_target = self.design.poses[self.slot - 1]
            err = pose_error(T_meas, T_target)
            qj = ev.qj
            row = RecordedRow(
                slot=self.slot,
                id=f"s{self.slot:02d}",
                q=qj.mean(axis=0),
                T=T_meas if self.pose_source == "measured" else T_target.copy(),
                t_joints_s=float(ev.tj.mean()),
                t_pose_s=float(ev.tp.mean()),
                n_joint_samples=int(ev.tj.size),
                n_pose_samples=int(ev.tp.size),
                joint_spread_max_rad=float(np.max(qj.max(axis=0) - qj.min(axis=0))),
                position_spread_max_m=float(np.max(mp.position_spread[0])),
                rotation_spread_rad=float(mp.rotation_max[0]),
                target_position_error_m=float(np.linalg.norm(err[:3])),
                target_rotation_error_rad=float(np.linalg.norm(err[3:])),
            )
            self.rows.append(row)
            try:
                self._write()
            except BaseException:
                self.rows.pop()
                raise
            self.message = (
                f"recorded row {len(self.rows)} (slot {row.slot}): "
                f"{row.target_position_error_m * 1e3:.2f} mm, "
                f"{math.degrees(row.target_rotation_error_rad):.3f} deg from the target"
            )
            self.slot = self.slot % self.design.m + 1
            return row

    # -- file -----------------------------------------------------------------------------
    def dataset(self) -> Dataset:
        """The rows as a :class:`kincal.dataset.Dataset`."""
        if not self.rows:
            raise NotReady("no rows recorded")
        return Dataset(
            q=np.array([r.q for r in self.rows]),
            T=np.array([r.T for r in self.rows]),
            ids=tuple(r.id for r in self.rows),
            source=str(self.out_path),
        )

    def _write(self) -> None:
        ds = self.dataset()
        extra = {c: np.array([float(getattr(r, c)) for r in self.rows]) for c in PROVENANCE_COLUMNS}
        write_csv(self.out_path, ds, self.robot, extra=extra, comment=self.comment)

    def _check_same_robot(self, comments: Sequence[str]) -> None:
        """Resuming a dataset recorded with another model (by its recorded sha256): refused."""
        new = [] if self.comment is None else [self.comment] if isinstance(self.comment, str) \
            else list(self.comment)  # fmt: skip
        old_sha = {m.group(1) for c in comments if (m := _MODEL_SHA.search(c))}
        new_sha = {m.group(1) for c in new if (m := _MODEL_SHA.search(c))}
        if old_sha and new_sha and old_sha != new_sha:
            raise InputError(
                f"the dataset was recorded with another robot model ({'; '.join(comments)}); "
                f"resuming it with {'; '.join(new)} would mix two models: choose another file",
                file=str(self.out_path),
                key="robot",
            )

    def _read_rows(self) -> list[RecordedRow]:
        robot = self.robot
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)  # the provenance columns
            ds = read_csv(self.out_path, robot)
        with open(self.out_path, encoding="utf-8-sig", newline="") as f:
            text = f.read()
        comments = csv_comments(text)
        self._check_same_robot(comments)
        lines = text.splitlines(keepends=True)
        skipped = 0  # the comment lines before the header (the robot line)
        while skipped < len(lines) and lines[skipped].lstrip(" \t").startswith("#"):
            skipped += 1
        records = list(csv.DictReader(io.StringIO("".join(lines[skipped:]))))
        missing = [c for c in PROVENANCE_COLUMNS if records and c not in records[0]]
        if missing:
            raise InputError(
                f"not an acquisition file: missing column(s) {missing}", file=str(self.out_path)
            )
        rows = []
        for k, rec in enumerate(records):
            try:
                vals = {c: float(rec[c]) for c in PROVENANCE_COLUMNS}
            except (TypeError, ValueError):
                raise InputError(
                    "bad provenance value", file=str(self.out_path), line=k + 2 + skipped
                ) from None
            slot = int(vals["slot"])
            if not 1 <= slot <= self.design.m:
                raise InputError(
                    f"slot {slot} outside the design's 1 .. {self.design.m}",
                    file=str(self.out_path),
                    line=k + 2 + skipped,
                    column="slot",
                )
            rows.append(
                RecordedRow(
                    slot=slot,
                    id=ds.ids[k] if ds.ids is not None else f"s{slot:02d}",
                    q=np.array(ds.q[k]),
                    T=np.array(ds.T[k]),
                    t_joints_s=vals["t_joints_s"],
                    t_pose_s=vals["t_pose_s"],
                    n_joint_samples=int(vals["n_joint_samples"]),
                    n_pose_samples=int(vals["n_pose_samples"]),
                    joint_spread_max_rad=vals["joint_spread_max_rad"],
                    position_spread_max_m=vals["position_spread_max_m"],
                    rotation_spread_rad=vals["rotation_spread_rad"],
                    target_position_error_m=vals["target_position_error_m"],
                    target_rotation_error_rad=vals["target_rotation_error_rad"],
                )
            )
        return rows
