"""The clock offset between the joint and pose streams, by cross-correlating speed profiles."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d
from scipy.signal import correlate

from kincal.errors import InputError
from kincal.io.rosbag.streams import JointStates, PoseStream
from kincal.kinematics import forward_kinematics
from kincal.model import Robot

__all__ = ["MAX_OFFSET_S", "RESOLUTION_S", "SMOOTH_S", "ClockOffset", "estimate_clock_offset"]

Array = NDArray[np.float64]

#: Default search range of the clock offset [s].
MAX_OFFSET_S = 0.5
#: Grid step of the clock-offset cross-correlation [s].
RESOLUTION_S = 1e-3
#: Length of the moving average applied before differentiating for speeds [s].
SMOOTH_S = 0.05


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
