"""Pairing joints with poses on static plateaus: nearest-stamp samples, averaged per pose."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MAX_GAP_S,
    MIN_DURATION_S,
    PROBE_LEVER_M,
    PROBE_SPEED_MAX,
    WINDOW_S,
    Plateaus,
    find_plateaus,
    mean_pose,
)

__all__ = ["PROBE_LEVER_M", "TOLERANCE_S", "Synchronised", "synchronise"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Default largest stamp difference of a paired joint and pose sample [s].
TOLERANCE_S = 0.02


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
