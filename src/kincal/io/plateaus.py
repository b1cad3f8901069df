"""Static poses from a continuous recording: plateau detection and averaging.

A calibration run moves the arm through a list of poses and holds each for a while (paper,
sec. 5.1). Joint positions and motion-capture poses are recorded continuously; this module
finds the holds ("plateaus") and averages the samples on each.

A sample is *static* when, for every signal, the speed estimated over a centred window of
``window_s`` (least-squares slope of each channel, then the Euclidean norm over the
channels) is at most that signal's ``max_speed``. Samples with a NaN in any channel
(occlusions) are *invalid*: they are never used, and a plateau may bridge a run of them no
longer than ``max_gap_s``. Any valid moving sample ends a plateau. A plateau is kept when
its first and last static samples are at least ``min_duration_s`` apart.

Default thresholds (see ``docs/motive.md``):

* :data:`JOINT_SPEED_MAX` = 1e-3 rad/s for joint positions;
* :data:`PROBE_SPEED_MAX` = 0.5 mm/s = 5e-4 m/s for probe (marker or rigid-body) positions;
* :data:`MIN_DURATION_S` = 0.5 s, :data:`WINDOW_S` = 0.5 s, :data:`MAX_GAP_S` = 0.1 s.

The window is long enough that 0.05 mm of motion-capture jitter at 100 Hz gives a speed
noise of about 0.05 mm/s per axis, ten times below the probe threshold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from kincal._checks import float_array
from kincal.errors import InputError

__all__ = [
    "JOINT_SPEED_MAX",
    "MAX_GAP_S",
    "MIN_DURATION_S",
    "PROBE_LEVER_M",
    "PROBE_SPEED_MAX",
    "WINDOW_S",
    "PlateauPoses",
    "Plateaus",
    "average_poses",
    "find_plateaus",
    "mean_pose",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Largest joint speed of a static sample [rad/s] (rad/s or m/s for prismatic joints).
JOINT_SPEED_MAX = 1e-3
#: Largest probe speed of a static sample [m/s] (0.5 mm/s).
PROBE_SPEED_MAX = 5e-4
#: Lever [m] of the points along the probe axes whose speed also counts (rotation is motion).
PROBE_LEVER_M = 0.1
#: Shortest plateau kept [s], first to last static sample.
MIN_DURATION_S = 0.5
#: Length of the centred window over which speeds are estimated [s].
WINDOW_S = 0.5
#: Longest run of invalid (NaN) samples a plateau may bridge [s].
MAX_GAP_S = 0.1

_CHUNK_CELLS = 2_000_000  # window cells processed at once (bounds memory)


@dataclass(frozen=True, eq=False)
class Plateaus:
    """Plateaus found by :func:`find_plateaus`; ``P`` plateaus over ``F`` samples.

    Attributes
    ----------
    start : ndarray of int, shape (P,)
        Index of the first static sample of each plateau.
    stop : ndarray of int, shape (P,)
        One past the index of its last static sample (``t[start:stop]`` spans it).
    t_start, t_end : ndarray, shape (P,)
        Times of the first and last static samples [s].
    n_samples : ndarray of int, shape (P,)
        Static, valid samples used (invalid samples bridged inside are not counted).
    mean : tuple of ndarray, shape (P, k_i)
        Per signal, the mean of each channel over the used samples.
    std : tuple of ndarray, shape (P, k_i)
        Per signal, the sample standard deviation (``ddof=1``) of each channel.
    spread : tuple of ndarray, shape (P, k_i)
        Per signal, the range (max - min) of each channel over the used samples.
    used : ndarray of bool, shape (F,)
        Samples belonging to some plateau.
    static : ndarray of bool, shape (F,)
        Samples that passed the speed test (before the duration and gap rules).
    speed : tuple of ndarray, shape (F,)
        Per signal, the windowed speed estimate [signal unit / s]; NaN where unknown.
    """

    start: IntArray
    stop: IntArray
    t_start: Array
    t_end: Array
    n_samples: IntArray
    mean: tuple[Array, ...]
    std: tuple[Array, ...]
    spread: tuple[Array, ...]
    used: NDArray[np.bool_]
    static: NDArray[np.bool_]
    speed: tuple[Array, ...]

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def duration(self) -> Array:
        """``t_end - t_start`` [s], shape (P,)."""
        return np.asarray(self.t_end - self.t_start, dtype=np.float64)

    def indices(self, p: int) -> IntArray:
        """Indices of the samples used by plateau ``p``."""
        if not -len(self) <= p < len(self):
            raise InputError(f"plateau index {p} out of range for {len(self)} plateaus", key="p")
        a, b = int(self.start[p]), int(self.stop[p])
        return np.flatnonzero(self.used[a:b]).astype(np.int64) + a


def _as_time(t: ArrayLike) -> Array:
    arr = float_array(t, "t", (None,), finite="any", letters="F")
    if arr.shape[0] < 2:
        raise InputError(f"need at least 2 samples, received {arr.shape[0]}", key="t")
    if not np.all(np.isfinite(arr)) or np.any(np.diff(arr) <= 0):
        raise InputError("must be finite and strictly increasing", key="t")
    return arr


def _as_signals(signals: Sequence[ArrayLike], n: int) -> list[Array]:
    if not signals:
        raise InputError("give at least one signal array, shape (F,) or (F, k)", key="signals")
    out = []
    for i, s in enumerate(signals):
        arr = float_array(s, f"signals[{i}]", finite="any")
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] < 1:
            raise InputError(
                f"expected shape ({n},) or ({n}, k), received {np.shape(s)}", key=f"signals[{i}]"
            )
        if np.any(np.isinf(arr)):
            raise InputError(
                "must not hold infinite values (NaN marks occlusions)", key=f"signals[{i}]"
            )
        out.append(arr)
    return out


def _positive(value: float, key: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number, received {value!r}", key=key) from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(
            f"must be {'non-negative' if allow_zero else 'positive'}, received {v}", key=key
        )
    return v


def _windowed_speed(t: Array, x: Array, valid: NDArray[np.bool_], w: int) -> tuple[Array, IntArray]:
    """Least-squares speed over a centred window of w samples, skipping invalid samples.

    Returns the Euclidean norm over channels of the per-channel slopes, shape (F,), and
    the number of valid samples in each window.
    """
    n, k = x.shape
    h = w // 2
    x0 = x - np.nanmean(np.where(valid[:, None], x, np.nan), axis=0) if np.any(valid) else x
    xp = np.pad(np.where(valid[:, None], x0, 0.0), ((h, h), (0, 0)))
    tp = np.pad(t, (h, h))
    wp = np.pad(valid.astype(np.float64), (h, h))
    speed = np.full(n, np.nan)
    count = np.zeros(n, dtype=np.int64)
    chunk = max(1, _CHUNK_CELLS // (w * (k + 2)))
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        tw = sliding_window_view(tp[a : b + 2 * h], w)  # (m, w)
        ww = sliding_window_view(wp[a : b + 2 * h], w)
        xw = sliding_window_view(xp[a : b + 2 * h], w, axis=0)  # (m, k, w)
        tau = (tw - t[a:b, None]) * ww
        s_w = ww.sum(axis=1)
        s_t = tau.sum(axis=1)
        s_tt = (tau * tau).sum(axis=1)
        s_x = (xw * ww[:, None, :]).sum(axis=2)
        s_tx = (xw * tau[:, None, :]).sum(axis=2)
        den = s_w * s_tt - s_t**2
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = (s_w[:, None] * s_tx - s_t[:, None] * s_x) / den[:, None]
        speed[a:b] = np.where(den > 0, np.linalg.norm(slope, axis=1), np.nan)
        count[a:b] = np.rint(s_w).astype(np.int64)
    return speed, count


def find_plateaus(
    t: ArrayLike,
    *signals: ArrayLike,
    max_speed: float | Sequence[float],
    min_duration_s: float = MIN_DURATION_S,
    window_s: float = WINDOW_S,
    max_gap_s: float = MAX_GAP_S,
    trim_s: float = 0.0,
) -> Plateaus:
    """Find the stretches where every signal holds still.

    Parameters
    ----------
    t : array_like, shape (F,)
        Sample times [s], strictly increasing (sampling close to uniform).
    *signals : array_like, shape (F,) or (F, k)
        One or more signals sampled at ``t``, e.g. joint positions ``(F, n)`` [rad] and probe
        positions ``(F, 3)`` [m]. NaN marks an occluded (invalid) sample.
    max_speed : float or sequence of float
        Largest speed of a static sample, per signal, in the signal's unit per second (the
        Euclidean norm of the channel speeds). A single value applies to every signal.
        Suggested: :data:`JOINT_SPEED_MAX` (1e-3 rad/s), :data:`PROBE_SPEED_MAX` (5e-4 m/s).
    min_duration_s : float, default 0.5
        Shortest plateau kept, first to last static sample [s].
    window_s : float, default 0.5
        Length of the centred window for the speed estimate [s]; at least 3 samples. Longer
        windows average noise better but shave about ``window_s / 2`` off each plateau end.
    max_gap_s : float, default 0.1
        Longest run of invalid samples (occlusions) a plateau may bridge [s]; 0 to never
        bridge.
    trim_s : float, default 0
        Extra time dropped from both ends of each plateau [s].

    Returns
    -------
    Plateaus
        Start/stop indices, times, sample counts, and per-signal mean, std and spread over
        the static samples of each plateau.

    Raises
    ------
    InputError
        Bad shapes, non-increasing time, infinite values, or bad thresholds.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(400) / 100.0
    >>> q = np.where(t < 2.0, 0.0, np.minimum((t - 2.0) * 0.5, 0.5))[:, None]
    >>> p = find_plateaus(t, q, max_speed=1e-3)
    >>> len(p), p.mean[0][:, 0].round(6).tolist()
    (2, [0.0, 0.5])
    """
    time = _as_time(t)
    n = time.shape[0]
    sigs = _as_signals(signals, n)
    if isinstance(max_speed, int | float | np.integer | np.floating):
        speeds = [_positive(max_speed, "max_speed")] * len(sigs)
    else:
        seq = list(max_speed)
        if len(seq) != len(sigs):
            raise InputError(
                f"expected one value per signal ({len(sigs)}), received {len(seq)}",
                key="max_speed",
            )
        speeds = [_positive(v, f"max_speed[{i}]") for i, v in enumerate(seq)]
    min_dur = _positive(min_duration_s, "min_duration_s", allow_zero=True)
    win = _positive(window_s, "window_s")
    gap = _positive(max_gap_s, "max_gap_s", allow_zero=True)
    trim = _positive(trim_s, "trim_s", allow_zero=True)

    dt = float(np.median(np.diff(time)))
    w = max(3, 2 * round(win / (2.0 * dt)) + 1)
    min_count = max(3, (w + 1) // 2)
    valid_each = [np.all(np.isfinite(s), axis=1) for s in sigs]
    valid = np.logical_and.reduce(valid_each)
    static = valid.copy()
    moving = np.zeros(n, dtype=bool)
    speed_out = []
    for s, ok, vmax in zip(sigs, valid_each, speeds, strict=True):
        speed, count = _windowed_speed(time, s, ok, w)
        known = count >= min_count
        speed = np.where(known, speed, np.nan)
        speed_out.append(speed)
        fast = known & (speed > vmax)
        moving |= ok & fast
        static &= known & ~fast
    # samples: static, moving (breaks a plateau), or unknown (invalid / too few in window)
    eps = 1e-9 * max(dt, 1.0)
    starts: list[int] = []
    stops: list[int] = []
    idx = np.flatnonzero(static | moving)
    i = 0
    while i < idx.size:
        if moving[idx[i]]:
            i += 1
            continue
        j = i
        while j + 1 < idx.size and static[idx[j + 1]]:
            a, b = idx[j], idx[j + 1]
            if b - a > 1 and time[b] - time[a] - dt > gap + eps:
                break
            j += 1
        first, last = int(idx[i]), int(idx[j])
        if trim > 0:
            sel = np.flatnonzero(
                static[first : last + 1]
                & (time[first : last + 1] >= time[first] + trim - eps)
                & (time[first : last + 1] <= time[last] - trim + eps)
            )
            if sel.size:
                first, last = first + int(sel[0]), first + int(sel[-1])
            else:
                first, last = -1, -1
        if first >= 0 and time[last] - time[first] >= min_dur - eps:
            starts.append(first)
            stops.append(last + 1)
        i = j + 1
    used = np.zeros(n, dtype=bool)
    for a, b in zip(starts, stops, strict=True):
        used[a:b] = static[a:b]
    n_used = np.array(
        [int(used[a:b].sum()) for a, b in zip(starts, stops, strict=True)], dtype=np.int64
    )
    means, stds, spreads = [], [], []
    for s in sigs:
        k = s.shape[1]
        m = np.full((len(starts), k), np.nan)
        sd = np.full((len(starts), k), np.nan)
        sp = np.full((len(starts), k), np.nan)
        for p, (a, b) in enumerate(zip(starts, stops, strict=True)):
            x = s[a:b][used[a:b]]
            m[p] = x.mean(axis=0)
            if x.shape[0] > 1:
                sd[p] = x.std(axis=0, ddof=1)
            sp[p] = x.max(axis=0) - x.min(axis=0)
        means.append(m)
        stds.append(sd)
        spreads.append(sp)
    start_arr = np.array(starts, dtype=np.int64)
    stop_arr = np.array(stops, dtype=np.int64)
    return Plateaus(
        start=start_arr,
        stop=stop_arr,
        t_start=time[start_arr] if starts else np.zeros(0),
        t_end=time[stop_arr - 1] if stops else np.zeros(0),
        n_samples=n_used,
        mean=tuple(means),
        std=tuple(stds),
        spread=tuple(spreads),
        used=used,
        static=static,
        speed=tuple(speed_out),
    )


@dataclass(frozen=True, eq=False)
class PlateauPoses:
    """Average pose per plateau, from :func:`average_poses`.

    Attributes
    ----------
    T_mean : ndarray, shape (P, 4, 4)
        Mean pose: arithmetic mean position [m], chordal L2 mean rotation
        (``scipy.spatial.transform.Rotation.mean``). NaN if no valid sample.
    position_std : ndarray, shape (P, 3)
        Sample standard deviation of the positions [m] (``ddof=1``).
    position_spread : ndarray, shape (P, 3)
        Range (max - min) of the positions [m].
    rotation_rms : ndarray, shape (P,)
        Root mean square rotation angle of the samples from the mean rotation [rad].
    rotation_max : ndarray, shape (P,)
        Largest such angle [rad].
    n_samples : ndarray of int, shape (P,)
        Valid samples averaged.
    """

    T_mean: Array
    position_std: Array
    position_spread: Array
    rotation_rms: Array
    rotation_max: Array
    n_samples: IntArray


def average_poses(T: ArrayLike, plateaus: Plateaus) -> PlateauPoses:
    """Average a pose recording over each plateau.

    Parameters
    ----------
    T : array_like, shape (F, 4, 4)
        Poses sampled at the ``t`` given to :func:`find_plateaus` [m], e.g.
        :func:`kincal.io.motive.probe_pose_in_base` output. NaN frames (occlusions) are
        skipped.
    plateaus : Plateaus
        From :func:`find_plateaus` on the same samples.

    Returns
    -------
    PlateauPoses
        Mean poses and their spread.

    Raises
    ------
    InputError
        Wrong shape, or a frame count that does not match the plateaus.
    """
    n = plateaus.used.shape[0]
    arr = _as_pose_series(T, n)
    return _average(arr, [plateaus.indices(p) for p in range(len(plateaus))])


def mean_pose(T: ArrayLike) -> PlateauPoses:
    """Average of a whole pose series (e.g. a static base), skipping NaN frames.

    Parameters
    ----------
    T : array_like, shape (F, 4, 4)
        Poses [m]; NaN frames (occlusions) are skipped.

    Returns
    -------
    PlateauPoses
        With a single entry (``P = 1``).
    """
    arr = _as_pose_series(T, None)
    return _average(arr, [np.arange(arr.shape[0])])


def _as_pose_series(T: ArrayLike, n: int | None) -> Array:
    return float_array(T, "T", (n, 4, 4), finite="any", letters="F")


def _average(arr: Array, groups: Sequence[IntArray]) -> PlateauPoses:
    P = len(groups)
    T_mean = np.full((P, 4, 4), np.nan)
    T_mean[:, 3] = [0.0, 0.0, 0.0, 1.0]
    pos_std = np.full((P, 3), np.nan)
    pos_spread = np.full((P, 3), np.nan)
    rot_rms = np.full(P, np.nan)
    rot_max = np.full(P, np.nan)
    counts = np.zeros(P, dtype=np.int64)
    finite = np.all(np.isfinite(arr), axis=(1, 2))
    for p, sel in enumerate(groups):
        sel = sel[finite[sel]]
        counts[p] = sel.size
        if sel.size == 0:
            continue
        pos = arr[sel, :3, 3]
        T_mean[p, :3, 3] = pos.mean(axis=0)
        pos_spread[p] = pos.max(axis=0) - pos.min(axis=0)
        if sel.size > 1:
            pos_std[p] = pos.std(axis=0, ddof=1)
        rots = Rotation.from_matrix(arr[sel, :3, :3])
        mean = rots.mean()
        T_mean[p, :3, :3] = mean.as_matrix()
        angles = (mean.inv() * rots).magnitude()
        rot_rms[p] = float(np.sqrt(np.mean(angles**2)))
        rot_max[p] = float(angles.max())
    return PlateauPoses(
        T_mean=T_mean,
        position_std=pos_std,
        position_spread=pos_spread,
        rotation_rms=rot_rms,
        rotation_max=rot_max,
        n_samples=counts,
    )
