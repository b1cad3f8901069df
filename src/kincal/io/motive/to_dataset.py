"""The dataset conversion: a Motive take and the robot's joint values to a calibration dataset.

The probe pose in the robot base (:func:`probe_pose_in_base`) is cut into static plateaus
(:mod:`kincal.io.plateaus`), averaged per plateau and matched to the joints file's rows.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.dataset import Dataset, write_csv
from kincal.errors import InputError
from kincal.io.motive.body_poses import probe_pose_in_base
from kincal.io.motive.joints import read_joints_csv
from kincal.io.motive.reader import read_motive_csv
from kincal.io.motive.take import MotiveTake
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MAX_GAP_S,
    MIN_DURATION_S,
    PROBE_SPEED_MAX,
    WINDOW_S,
    PlateauPoses,
    Plateaus,
    average_poses,
    find_plateaus,
    mean_pose,
)

__all__ = ["PROBE_LEVER_M", "MotiveImport", "import_motive"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

#: Lever arm [m] of the virtual points along the probe axes whose speeds detect rotation of
#: the probe in :func:`import_motive` (so the probe speed threshold of 0.5 mm/s also bounds
#: the angular speed by 0.5 mm/s / 0.1 m = 5 mrad/s).
PROBE_LEVER_M = 0.1


@dataclass(frozen=True, eq=False)
class MotiveImport:
    """Result of :func:`import_motive`.

    Attributes
    ----------
    dataset : kincal.dataset.Dataset
        One row per matched static pose: joint values and ``T_base_ee`` [m].
    take : MotiveTake
        The take as read (after the axis change).
    plateaus : Plateaus
        Static stretches of the probe in the base frame.
    poses : PlateauPoses
        Mean probe (end-effector) pose in the base per probe plateau, with spreads.
    matched : ndarray of int, shape (N,)
        For each dataset row, the index of its probe plateau.
    joint_rows : ndarray of int, shape (N,)
        For each dataset row, the joints-file row (ordered file) or joint plateau (timed).
    T_mocap_base : ndarray, shape (4, 4)
        Base pose used, averaged over the take [m]; NaN with ``static_base=False``.
    base_spread_m : float
        Largest distance of a base-body position sample from its mean [m]; NaN with
        ``static_base=False``.
    marker_names : tuple of str
        The probe's markers written as ``m1 ..`` (empty without ``markers``).
    body_names : tuple of str
        The rigid bodies written as bodies 2..K (``b2_x_m ..``; empty without ``bodies``).
    """

    dataset: Dataset
    take: MotiveTake
    plateaus: Plateaus
    poses: PlateauPoses
    matched: NDArray[np.int64]
    joint_rows: NDArray[np.int64]
    T_mocap_base: Array
    base_spread_m: float
    marker_names: tuple[str, ...] = ()
    body_names: tuple[str, ...] = ()


def _marker_names(take: MotiveTake, probe: str, markers: bool | Sequence[str]) -> tuple[str, ...]:
    """The probe's marker names to write (``markers`` of :func:`import_motive`), checked."""
    if markers is False:
        return ()
    have = dict(take.rigid_body(probe).markers or {})
    if not have:
        raise InputError(f"the probe rigid body {probe!r} has no labelled marker columns "
                         "(export the take with markers)", file=take.source, key="markers")  # fmt: skip
    names = tuple(sorted(have)) if markers is True else tuple(str(m) for m in markers)
    unknown = [m for m in names if m not in have]
    if unknown or not names or len(set(names)) != len(names):
        raise InputError(f"markers: expected distinct names among {', '.join(sorted(have))}; "
                         f"got {', '.join(names) or 'none'}", file=take.source, key="markers")  # fmt: skip
    return names


def _plateau_markers(
    take: MotiveTake, probe: str, names: tuple[str, ...], base_arg: Array, C: Array,
    found: Plateaus, matched: NDArray[np.int64],
) -> Array:  # fmt: skip
    """Mean of each marker over each matched plateau, in the robot base frame (N, K, 3) [m].

    The base frame is the base body's own frame (as for the probe pose: the take's axis change
    is undone), ``p_base = C^T inv(T_mocap_base) p``; NaN where a marker has no sample.
    """
    body = take.rigid_body(probe).markers or {}
    inv_base = np.linalg.inv(base_arg)  # (4, 4) or (F, 4, 4)
    out = np.full((matched.size, len(names), 3), np.nan)
    for k, name in enumerate(names):
        P = np.asarray(body[name], dtype=np.float64)  # (F, 3), NaN where occluded
        ph = np.concatenate([P, np.ones((P.shape[0], 1))], axis=1)
        local = (ph @ np.swapaxes(inv_base, -1, -2) if inv_base.ndim == 2
                 else np.einsum("fij,fj->fi", inv_base, ph))  # fmt: skip
        local = local @ C  # C^T applied to each row vector x: (C^T x)^T = x^T C
        for i, m in enumerate(matched):
            seg = local[found.start[m] : found.stop[m], :3]
            seg = seg[np.all(np.isfinite(seg), axis=1)]
            if seg.shape[0]:
                out[i, k] = seg.mean(axis=0)
    return out


def import_motive(
    take_path: PathLike,
    *,
    base: str,
    probe: str,
    joints_path: PathLike,
    out_path: PathLike | None = None,
    up_axis: Literal["y", "z"] | None = "y",
    T_probe_ee: ArrayLike | None = None,
    static_base: bool = True,
    time_offset_s: float = 0.0,
    probe_speed_max: float = PROBE_SPEED_MAX,
    joint_speed_max: float = JOINT_SPEED_MAX,
    min_duration_s: float = MIN_DURATION_S,
    window_s: float = WINDOW_S,
    max_gap_s: float = MAX_GAP_S,
    trim_s: float = 0.0,
    max_base_spread_m: float = 1e-3,
    degrees: bool = False,
    mm: bool = False,
    markers: bool | Sequence[str] = False,
    comment: str | Sequence[str] | None = None,
    bodies: Sequence[str] = (),
) -> MotiveImport:
    """Build a calibration dataset from a Motive take and the robot's joint values.

    The probe pose in the base, ``T_base_ee = inv(T_mocap_base) T_mocap_probe T_probe_ee``
    (paper, sec. 5.1, Fig. 9), is segmented into static plateaus (:func:`find_plateaus` on
    the probe origin and on points :data:`PROBE_LEVER_M` along its axes) and averaged per
    plateau (:func:`average_poses`). Plateaus are matched to joint values:

    * joints file **without** a time column: one row per commanded pose, in the order
      visited; the number of rows must equal the number of probe plateaus;
    * joints file **with** a ``t_s`` (or ``time_s``) column: a continuous recording;
      joint plateaus (``joint_speed_max``) are matched to the probe plateau overlapping
      them most in time, after adding ``time_offset_s`` to the joint times. Unmatched
      plateaus on either side are dropped (see ``matched`` / ``joint_rows``).

    Parameters
    ----------
    take_path : str or path-like
        Motive CSV export (:func:`read_motive_csv`).
    base, probe : str
        Rigid-body names of the robot base markers and of the end-effector probe.
    joints_path : str or path-like
        CSV with header ``[id,] [t_s,] q1_rad, ..., qn_rad`` (``_deg``; prismatic ``_m`` /
        ``_mm``).
    out_path : str or path-like, optional
        Where to write the dataset CSV (``kincal.dataset.write_csv``, atomic).
    up_axis : {"y", "z", None}, default "y"
        Passed to :func:`read_motive_csv`. (The base frame cancels the world frame, so this
        only changes the frame of ``take``, not the dataset.)
    T_probe_ee : array_like, shape (4, 4), optional
        End-effector (tool) frame in the probe rigid-body frame [m]; default identity.
    static_base : bool, default True
        Average the base pose over the take (it must not move by more than
        ``max_base_spread_m``); False uses the base pose of each frame.
    time_offset_s : float, default 0
        Added to the joints-file times to put them on the take's clock [s].
    probe_speed_max : float, default 5e-4
        Probe speed threshold [m/s] (0.5 mm/s).
    joint_speed_max : float, default 1e-3
        Joint speed threshold [rad/s] (timed joints files only).
    min_duration_s, window_s, max_gap_s, trim_s : float
        Plateau settings, see :func:`find_plateaus`.
    max_base_spread_m : float, default 1e-3
        Largest tolerated base motion when ``static_base`` [m].
    degrees, mm : bool, default False
        Units of the written dataset CSV.
    comment : str or sequence of str, optional
        Comment lines before the CSV's header (``kincal import motive`` writes the robot line,
        :func:`kincal.dataset.robot_comment`).
    markers : bool or sequence of str, default False
        Write the probe's measured markers (its labelled ``Marker`` columns, not the
        ``Rigid Body Marker`` ones, which Motive computes from the solved pose) instead of its
        pose: ``True`` for every marker of the probe body in name order, or the marker names
        in the order wanted (the first is marker 1, the tool point). Each marker is averaged
        over the plateau's frames in the base frame (``m<k>_x_m ..``, docs/conventions.md,
        "Several markers per row"); a marker with no visible sample in a plateau is occluded
        there (empty cells). The plateaus are still found on the probe's pose; a ``T_probe_ee``
        other than the identity is refused (the offsets are identified).
    bodies : sequence of str, default ()
        More rigid bodies on the end effector (or on another tool of it), written as bodies
        2..K in this order (``b2_x_m .. b2_qz``, docs/conventions.md, "Several bodies per
        row") beside the probe's pose, which is body 1 (the tool frame, ``T_probe_ee``
        applied). Each is averaged over the probe plateau's frames in the base frame; a body
        without a visible sample in a plateau is missing there (empty cells). Not together
        with ``markers``.

    Returns
    -------
    MotiveImport
        The dataset and what it was built from.

    Raises
    ------
    InputError
        Bad files, unknown body names, a moving base, or (ordered joints) a count mismatch
        between joint rows and probe plateaus, listing the plateau times.
    """
    take = read_motive_csv(take_path, up_axis=up_axis)
    T_base_body = take.rigid_body(base).transforms()
    T_probe = take.rigid_body(probe).transforms()
    marker_names = _marker_names(take, probe, markers)
    body_names = tuple(str(b) for b in bodies)
    if body_names:
        if marker_names:
            raise InputError("markers and bodies cannot be mixed: write several points "
                             "(markers) or several full poses (bodies) per row", key="bodies")  # fmt: skip
        if len(set(body_names)) != len(body_names) or probe in body_names or base in body_names:
            raise InputError(f"bodies: expected distinct rigid bodies other than the base "
                             f"{base!r} and the probe {probe!r}; got {', '.join(body_names)}",
                             file=take.source, key="bodies")  # fmt: skip
        T_bodies = [take.rigid_body(b).transforms() for b in body_names]
    if marker_names and T_probe_ee is not None and not np.array_equal(T_probe_ee, np.eye(4)):
        raise InputError("T_probe_ee (--tool-xyz-mm, --tool-rpy-deg) does not apply to markers: "
                         "their offsets are identified", key="T_probe_ee")  # fmt: skip
    t_joints, q_rows, ids = read_joints_csv(Path(joints_path))

    visible = np.all(np.isfinite(T_base_body), axis=(1, 2))
    if not np.any(visible):
        raise InputError(f"the base rigid body {base!r} is never visible", file=take.source)
    if static_base:
        base_mean = mean_pose(T_base_body)
        T_mocap_base = base_mean.T_mean[0]
        spread = float(
            np.max(np.linalg.norm(T_base_body[visible, :3, 3] - T_mocap_base[:3, 3], axis=1))
        )
        if spread > max_base_spread_m:
            raise InputError(
                f"the base rigid body {base!r} moves by up to {spread * 1e3:.3g} mm during the "
                f"take (limit {max_base_spread_m * 1e3:.3g} mm); pass static_base=False to use "
                "its pose frame by frame",
                file=take.source,
                key="static_base",
            )
        base_arg: Array = T_mocap_base
    else:
        T_mocap_base = np.full((4, 4), np.nan)
        spread = math.nan
        base_arg = T_base_body
    # The axis change conjugates every body pose (T -> C T C^-1, as mocap_optitrack does), which
    # re-expresses the body frames too. The probe in the base must not depend on the world's
    # axes, so undo the conjugation on the relative pose before applying T_probe_ee.
    C = np.eye(4)
    C[:3, :3] = take.R_world_motive
    T_rel = probe_pose_in_base(base_arg, T_probe, None)
    T_base_ee = probe_pose_in_base(np.eye(4), C.T @ T_rel @ C, T_probe_ee)
    p = T_base_ee[:, :3, 3]
    levers = [p + PROBE_LEVER_M * T_base_ee[:, :3, k] for k in range(3)]
    found = find_plateaus(
        take.time,
        p,
        *levers,
        max_speed=probe_speed_max,
        min_duration_s=min_duration_s,
        window_s=window_s,
        max_gap_s=max_gap_s,
        trim_s=trim_s,
    )
    poses = average_poses(T_base_ee, found)

    def listing() -> str:
        return ", ".join(
            f"{a:.2f}-{b:.2f} s" for a, b in zip(found.t_start, found.t_end, strict=True)
        )

    if t_joints is None:
        if q_rows.shape[0] != len(found):
            raise InputError(
                f"{q_rows.shape[0]} joint rows but {len(found)} static probe poses in the take "
                f"({listing()}); adjust the plateau thresholds or the joints file",
                file=str(joints_path),
            )
        matched = np.arange(len(found), dtype=np.int64)
        joint_rows = np.arange(len(found), dtype=np.int64)
        q = q_rows
        row_ids = ids
    else:
        tj = t_joints + float(time_offset_s)
        jp = find_plateaus(
            tj,
            q_rows,
            max_speed=joint_speed_max,
            min_duration_s=min_duration_s,
            window_s=window_s,
            max_gap_s=max_gap_s,
            trim_s=trim_s,
        )
        pairs: list[tuple[int, int]] = []
        taken: set[int] = set()
        for k in range(len(jp)):
            overlap = np.minimum(found.t_end, jp.t_end[k]) - np.maximum(
                found.t_start, jp.t_start[k]
            )
            best = int(np.argmax(overlap)) if overlap.size else -1
            if best >= 0 and overlap[best] > 0 and best not in taken:
                pairs.append((best, k))
                taken.add(best)
        matched = np.array([a for a, _ in pairs], dtype=np.int64)
        joint_rows = np.array([b for _, b in pairs], dtype=np.int64)
        if matched.size == 0:
            raise InputError(
                f"no joint plateau overlaps a static probe pose ({listing()}); check time_offset_s",
                file=str(joints_path),
            )
        q = jp.mean[0][joint_rows]
        row_ids = None if ids is None else tuple(ids[int(jp.start[b])] for b in joint_rows)
    T_rows = poses.T_mean[matched]
    ok = np.all(np.isfinite(T_rows), axis=(1, 2))
    if not np.all(ok):
        raise InputError(
            f"static probe poses {np.flatnonzero(~ok).tolist()} have no visible samples",
            file=take.source,
        )
    if row_ids is None:
        row_ids = tuple(f"p{int(m)}" for m in matched)
    if marker_names:
        M = _plateau_markers(take, probe, marker_names, base_arg, C, found, matched)
        hidden = ~np.any(np.all(np.isfinite(M), axis=2), axis=1)
        if hidden.any():
            raise InputError(
                f"static probe poses {matched[hidden].tolist()}: none of the markers "
                f"{', '.join(marker_names)} is visible", file=take.source, key="markers",
            )  # fmt: skip
        dataset = Dataset.from_markers(q, M, ids=row_ids, source=take.source)
    elif body_names:
        B = [T_rows]
        for Tb in T_bodies:
            rel = C.T @ probe_pose_in_base(base_arg, Tb, None) @ C
            mean = average_poses(rel, found).T_mean[matched]
            mean[~np.all(np.isfinite(mean), axis=(1, 2))] = np.nan  # missing as a whole
            B.append(mean)
        dataset = Dataset.from_bodies(q, np.stack(B, axis=1), ids=row_ids, source=take.source)
    else:
        dataset = Dataset(q=q, T=T_rows, ids=row_ids, source=take.source)
    if out_path is not None:
        write_csv(out_path, dataset, degrees=degrees, mm=mm, comment=comment)
    return MotiveImport(
        dataset=dataset,
        marker_names=marker_names,
        body_names=body_names,
        take=take,
        plateaus=found,
        poses=poses,
        matched=matched,
        joint_rows=joint_rows,
        T_mocap_base=T_mocap_base,
        base_spread_m=spread,
    )
