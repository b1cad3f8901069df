"""Simulated acquisition: step-and-hold joint motion and the streams a driver and mocap publish.

Pure numpy, no ROS: the simulated ARIA driver and mocap nodes (:mod:`kincal.ros.sim_nodes`)
and the ROS bag tests build on it.

A move from ``q_a`` to ``q_b`` that starts at ``t0`` and lasts ``T`` follows the cosine
profile ``q(t) = q_a + (q_b - q_a) s((t - t0) / T)`` with ``s(u) = (1 - cos(pi u)) / 2``: every
joint starts and stops together with zero velocity, and the peak joint speed is
``pi / 2 * |q_b - q_a| / T``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Move",
    "Trajectory",
    "move_duration",
    "sample_times",
    "smooth_step",
    "step_and_hold",
]

Array = NDArray[np.float64]
RNGLike = np.random.Generator | int | None


def smooth_step(u: ArrayLike) -> Array:
    """The cosine profile ``s(u) = (1 - cos(pi u)) / 2`` on ``u`` clipped to [0, 1]."""
    uc = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return np.asarray(0.5 * (1.0 - np.cos(np.pi * uc)), dtype=np.float64)


def move_duration(
    q_from: ArrayLike, q_to: ArrayLike, *, joint_speed: float = 0.5, min_move_s: float = 1.0
) -> float:
    """Duration [s] of a cosine move whose fastest joint peaks at ``joint_speed`` [rad/s]."""
    if not joint_speed > 0:
        raise ValueError(f"joint_speed: expected > 0 [rad/s], got {joint_speed!r}")
    dq = np.abs(np.asarray(q_to, dtype=np.float64) - np.asarray(q_from, dtype=np.float64))
    return max(float(min_move_s), 0.5 * np.pi * float(np.max(dq, initial=0.0)) / joint_speed)


@dataclass(frozen=True, eq=False)
class Move:
    """One cosine move from ``q_from`` to ``q_to``.

    Attributes
    ----------
    q_from, q_to : ndarray, shape (n,)
        Start and end joint values [rad].
    t_start : float
        Start time [s].
    duration : float
        Duration [s]; 0 jumps at ``t_start``.
    """

    q_from: Array
    q_to: Array
    t_start: float
    duration: float

    def position(self, t: ArrayLike) -> Array:
        """Joint values (F, n) at times ``t`` (F,) [s]; constant before and after the move."""
        ta = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if self.duration <= 0:
            u = (ta >= self.t_start).astype(np.float64)
        else:
            u = (ta - self.t_start) / self.duration
        s = smooth_step(u)[:, None]
        return np.asarray(self.q_from[None] + (self.q_to - self.q_from)[None] * s)

    @property
    def t_end(self) -> float:
        """End time [s]."""
        return self.t_start + self.duration

    def moving(self, t: float) -> bool:
        """True while the move is under way at time ``t`` [s]."""
        return self.t_start <= t < self.t_end


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A step-and-hold trajectory: hold, move, hold, ... through ``P`` waypoints.

    Attributes
    ----------
    waypoints : ndarray, shape (P, n)
        Joint values of the holds [rad].
    hold_start, hold_end : ndarray, shape (P,)
        Time interval of each hold [s].
    """

    waypoints: Array
    hold_start: Array
    hold_end: Array

    @property
    def duration(self) -> float:
        """End of the last hold [s]."""
        return float(self.hold_end[-1])

    def position(self, t: ArrayLike) -> Array:
        """Joint values (F, n) at times ``t`` (F,) [s]."""
        ta = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.repeat(self.waypoints[:1], ta.shape[0], axis=0)
        for k in range(1, self.waypoints.shape[0]):
            move = Move(
                self.waypoints[k - 1],
                self.waypoints[k],
                float(self.hold_end[k - 1]),
                float(self.hold_start[k] - self.hold_end[k - 1]),
            )
            sel = ta >= move.t_start
            out[sel] = move.position(ta[sel])
        return out


def step_and_hold(
    waypoints: ArrayLike,
    *,
    hold_s: float = 3.0,
    joint_speed: float = 0.5,
    min_move_s: float = 1.0,
    t_start: float = 0.0,
) -> Trajectory:
    """A trajectory that holds each waypoint for ``hold_s`` and moves between them.

    Parameters
    ----------
    waypoints : array_like, shape (P, n)
        Joint values [rad].
    hold_s : float
        Duration of each hold [s].
    joint_speed : float
        Peak speed of the fastest joint of each move [rad/s].
    min_move_s : float
        Shortest move [s].
    t_start : float
        Time the first hold begins [s].
    """
    W = np.array(waypoints, dtype=np.float64)
    if W.ndim != 2 or W.shape[0] < 1:
        raise ValueError(f"waypoints: expected shape (P, n) with P >= 1, got {W.shape}")
    starts = [float(t_start)]
    ends = [float(t_start) + hold_s]
    for k in range(1, W.shape[0]):
        T = move_duration(W[k - 1], W[k], joint_speed=joint_speed, min_move_s=min_move_s)
        starts.append(ends[-1] + T)
        ends.append(starts[-1] + hold_s)
    W.setflags(write=False)
    return Trajectory(waypoints=W, hold_start=np.array(starts), hold_end=np.array(ends))


def sample_times(
    t_start: float,
    t_end: float,
    rate_hz: float,
    *,
    jitter_s: float = 0.0,
    rng: RNGLike = None,
) -> Array:
    """Sample stamps at ``rate_hz`` in [t_start, t_end) with uniform jitter, strictly increasing.

    The jitter is drawn uniformly in ``[-jitter_s, jitter_s]`` and must stay below half the
    sampling period so that the stamps keep their order.
    """
    if not rate_hz > 0:
        raise ValueError(f"rate_hz: expected > 0 [Hz], got {rate_hz!r}")
    period = 1.0 / rate_hz
    if not 0 <= jitter_s < 0.5 * period:
        raise ValueError(f"jitter_s: expected in [0, {0.5 * period:g}) [s], got {jitter_s!r}")
    gen = np.random.default_rng(rng)
    t = t_start + period * np.arange(int(np.floor((t_end - t_start) * rate_hz)))
    if jitter_s > 0:
        t = t + gen.uniform(-jitter_s, jitter_s, t.shape)
    return np.asarray(t, dtype=np.float64)
