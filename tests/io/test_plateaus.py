"""Tests of kincal.io.plateaus: static-pose extraction from continuous recordings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kincal.io.plateaus as plateaus_mod
from kincal.errors import InputError
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MIN_DURATION_S,
    PROBE_SPEED_MAX,
    WINDOW_S,
    average_poses,
    find_plateaus,
)

RATE = 100.0


@dataclass
class StepAndHold:
    t: np.ndarray  # (F,)
    q: np.ndarray  # (F, n) true joints [rad]
    p: np.ndarray  # (F, 3) true probe positions [m]
    holds: list[tuple[int, int]]  # [a, b) sample ranges of the holds
    q_hold: np.ndarray  # (H, n)
    p_hold: np.ndarray  # (H, 3)


def _step_and_hold(
    rng: np.random.Generator,
    n_holds: int = 6,
    n_joints: int = 6,
    hold_s: tuple[float, float] = (1.0, 3.0),
    move_s: tuple[float, float] = (0.6, 1.2),
) -> StepAndHold:
    """Hold, move with a cosine profile, hold, ...; the probe follows a linear map of q."""
    q_hold = rng.uniform(-1.0, 1.0, size=(n_holds, n_joints))
    M = rng.uniform(-0.3, 0.3, size=(3, n_joints))
    qs, holds = [], []
    count = 0
    for h in range(n_holds):
        nh = round(rng.uniform(*hold_s) * RATE)
        qs.append(np.repeat(q_hold[h][None], nh, axis=0))
        holds.append((count, count + nh))
        count += nh
        if h + 1 < n_holds:
            nm = round(rng.uniform(*move_s) * RATE)
            s = (1.0 - np.cos(np.pi * (np.arange(1, nm + 1) / (nm + 1)))) / 2.0
            qs.append(q_hold[h] + s[:, None] * (q_hold[h + 1] - q_hold[h]))
            count += nm
    q = np.concatenate(qs)
    t = np.arange(q.shape[0]) / RATE + 12.0
    return StepAndHold(t, q, q @ M.T + 1.0, holds, q_hold, q_hold @ M.T + 1.0)


def _check_found_exactly(found: plateaus_mod.Plateaus, sim: StepAndHold, window_s: float) -> None:
    margin = round(window_s * RATE / 2) + 2
    assert len(found) == len(sim.holds)
    for k, (a, b) in enumerate(sim.holds):
        start, stop = int(found.start[k]), int(found.stop[k])
        assert a <= start <= a + margin, (k, a, start)
        assert b - margin <= stop <= b, (k, b, stop)
    # no sample outside a true hold is ever used
    in_hold = np.zeros(sim.t.shape, dtype=bool)
    for a, b in sim.holds:
        in_hold[a:b] = True
    assert not np.any(found.used & ~in_hold)


def test_finds_exactly_the_held_segments_with_noise() -> None:
    """Joints (1e-5 rad noise) and probe (0.05 mm noise) at 100 Hz: every hold is found,
    no moving sample is used, and the means are within the noise of the held values."""
    rng = np.random.default_rng(31)
    sim = _step_and_hold(rng)
    sq, sp = 1e-5, 5e-5
    q = sim.q + rng.normal(0.0, sq, sim.q.shape)
    p = sim.p + rng.normal(0.0, sp, sim.p.shape)
    found = find_plateaus(sim.t, q, p, max_speed=(JOINT_SPEED_MAX, PROBE_SPEED_MAX))
    _check_found_exactly(found, sim, WINDOW_S)
    assert found.start[0] == 0 and found.stop[-1] == sim.t.size  # holds at both ends
    n = found.n_samples[:, None]
    assert np.all(np.abs(found.mean[0] - sim.q_hold) < 5 * sq / np.sqrt(n))
    assert np.all(np.abs(found.mean[1] - sim.p_hold) < 5 * sp / np.sqrt(n))
    np.testing.assert_allclose(found.std[1], sp, rtol=0.4)
    assert np.all(found.spread[1] > found.std[1])
    np.testing.assert_array_equal(found.n_samples, found.stop - found.start)
    np.testing.assert_allclose(found.duration, (found.stop - found.start - 1) / RATE, atol=1e-9)
    assert np.all(found.duration >= MIN_DURATION_S)
    np.testing.assert_array_equal(found.indices(2), np.arange(found.start[2], found.stop[2]))


def test_each_signal_alone_finds_the_holds() -> None:
    """Joints alone and probe alone give the same segmentation as a single (F, k) array."""
    rng = np.random.default_rng(32)
    sim = _step_and_hold(rng, n_holds=4)
    p = sim.p + rng.normal(0.0, 2e-5, sim.p.shape)
    _check_found_exactly(find_plateaus(sim.t, sim.q, max_speed=JOINT_SPEED_MAX), sim, WINDOW_S)
    _check_found_exactly(find_plateaus(sim.t, p, max_speed=PROBE_SPEED_MAX), sim, WINDOW_S)
    one_d = find_plateaus(sim.t, sim.q[:, 0], max_speed=JOINT_SPEED_MAX)
    assert one_d.mean[0].shape == (len(one_d), 1)


def test_short_holds_are_dropped() -> None:
    """Holds of 0.3 s are dropped with the default min_duration_s, kept with 0.15 s (the
    window shaves about window_s / 2 off each end of a hold)."""
    rng = np.random.default_rng(33)
    sim = _step_and_hold(rng, n_holds=5, hold_s=(0.3, 0.3))
    found = find_plateaus(sim.t, sim.q, max_speed=JOINT_SPEED_MAX, window_s=0.1)
    assert len(found) == 0
    found = find_plateaus(
        sim.t, sim.q, max_speed=JOINT_SPEED_MAX, window_s=0.1, min_duration_s=0.15
    )
    _check_found_exactly(found, sim, 0.1)


def test_short_occlusions_bridged_long_ones_split() -> None:
    """NaN samples are never used; a 0.05 s occlusion inside a hold is bridged, a 0.4 s one
    splits the hold in two."""
    rng = np.random.default_rng(34)
    sim = _step_and_hold(rng, n_holds=3, hold_s=(3.0, 3.0))
    p = sim.p + rng.normal(0.0, 2e-5, sim.p.shape)
    a, b = sim.holds[1]
    mid = (a + b) // 2
    p_short = p.copy()
    p_short[mid : mid + 5] = np.nan
    found = find_plateaus(sim.t, sim.q, p_short, max_speed=(JOINT_SPEED_MAX, PROBE_SPEED_MAX))
    _check_found_exactly(found, sim, WINDOW_S)
    assert not np.any(found.used[mid : mid + 5])
    assert found.n_samples[1] == found.stop[1] - found.start[1] - 5
    assert np.all(np.isfinite(found.mean[1]))
    p_long = p.copy()
    p_long[mid : mid + 40] = np.nan
    found = find_plateaus(sim.t, sim.q, p_long, max_speed=(JOINT_SPEED_MAX, PROBE_SPEED_MAX))
    assert len(found) == 4
    assert found.stop[1] <= mid and found.start[2] >= mid + 40
    no_bridge = find_plateaus(
        sim.t, sim.q, p_short, max_speed=(JOINT_SPEED_MAX, PROBE_SPEED_MAX), max_gap_s=0.0
    )
    assert len(no_bridge) == 4


def test_slow_creep_is_moving() -> None:
    """A drift at twice the threshold speed is never static; at half of it, it is."""
    t = np.arange(300) / RATE
    for factor, expected in ((2.0, 0), (0.5, 1)):
        x = (factor * PROBE_SPEED_MAX * t)[:, None] * [1.0, 0.0, 0.0]
        found = find_plateaus(t, x, max_speed=PROBE_SPEED_MAX)
        assert len(found) == expected


def test_speed_estimate_of_a_ramp_is_exact() -> None:
    """The windowed least-squares speed of a straight line is its speed, also at the ends
    and around NaN samples; chunked evaluation equals whole-array evaluation."""
    t = np.arange(500) / RATE
    v = np.array([0.01, -0.02, 0.005])
    x = 0.3 + t[:, None] * v
    x[100:103] = np.nan
    found = find_plateaus(t, x, max_speed=1.0)
    speed = found.speed[0]
    ok = np.isfinite(speed)
    assert ok.sum() >= 495
    np.testing.assert_allclose(speed[ok], np.linalg.norm(v), rtol=1e-9)
    old = plateaus_mod._CHUNK_CELLS
    try:
        plateaus_mod._CHUNK_CELLS = 300
        chunked = find_plateaus(t, x, max_speed=1.0)
    finally:
        plateaus_mod._CHUNK_CELLS = old
    np.testing.assert_array_equal(chunked.speed[0], speed)
    np.testing.assert_array_equal(chunked.start, found.start)


def test_trim_shortens_each_end() -> None:
    """trim_s drops that much time from both ends of each plateau."""
    rng = np.random.default_rng(35)
    sim = _step_and_hold(rng, n_holds=3, hold_s=(2.0, 2.0))
    plain = find_plateaus(sim.t, sim.q, max_speed=JOINT_SPEED_MAX)
    trimmed = find_plateaus(sim.t, sim.q, max_speed=JOINT_SPEED_MAX, trim_s=0.2)
    np.testing.assert_array_equal(trimmed.start, plain.start + 20)
    np.testing.assert_array_equal(trimmed.stop, plain.stop - 20)


def test_bad_arguments_raise() -> None:
    """Bad time, signal shapes, infinite values and thresholds are InputErrors."""
    t = np.arange(10) / RATE
    x = np.zeros((10, 2))
    with pytest.raises(InputError, match="strictly increasing"):
        find_plateaus(t[::-1], x, max_speed=1.0)
    with pytest.raises(InputError, match=r"signals\[1\]"):
        find_plateaus(t, x, np.zeros(9), max_speed=1.0)
    with pytest.raises(InputError, match="infinite"):
        find_plateaus(t, np.full(10, np.inf), max_speed=1.0)
    with pytest.raises(InputError, match="one value per signal"):
        find_plateaus(t, x, x, max_speed=[1.0])
    with pytest.raises(InputError, match="max_speed"):
        find_plateaus(t, x, max_speed=-1.0)
    with pytest.raises(InputError, match="at least one signal"):
        find_plateaus(t, max_speed=1.0)
    with pytest.raises(InputError, match="min_duration_s"):
        find_plateaus(t, x, max_speed=1.0, min_duration_s=float("nan"))


def _noisy_poses(
    rng: np.random.Generator, sim: StepAndHold, sigma_p: float, sigma_r: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poses whose position is sim.p and rotation a function of q, with noise."""
    R_true = Rotation.from_rotvec(sim.q[:, :3] * 0.5)
    T = np.tile(np.eye(4), (sim.t.size, 1, 1))
    T[:, :3, :3] = (
        Rotation.from_rotvec(rng.normal(0.0, sigma_r, (sim.t.size, 3))) * R_true
    ).as_matrix()
    T[:, :3, 3] = sim.p + rng.normal(0.0, sigma_p, sim.p.shape)
    R_hold = Rotation.from_rotvec(sim.q_hold[:, :3] * 0.5).as_matrix()
    return T, R_hold


def test_average_poses_on_plateaus() -> None:
    """Mean positions and rotations per plateau are within the noise of the held pose;
    spreads match the noise; occluded frames are skipped; equals Rotation.mean directly."""
    rng = np.random.default_rng(36)
    sim = _step_and_hold(rng, n_holds=4)
    sp, sr = 5e-5, 2e-4
    T, R_hold = _noisy_poses(rng, sim, sp, sr)
    T[sim.holds[2][0] + 60] = np.nan
    found = find_plateaus(sim.t, sim.q, max_speed=JOINT_SPEED_MAX)
    avg = average_poses(T, found)
    assert avg.T_mean.shape == (4, 4, 4)
    n = avg.n_samples
    assert n[2] == found.n_samples[2] - 1
    assert np.all(np.abs(avg.T_mean[:, :3, 3] - sim.p_hold) < 5 * sp / np.sqrt(n[:, None]))
    err = Rotation.from_matrix(np.swapaxes(R_hold, 1, 2) @ avg.T_mean[:, :3, :3]).magnitude()
    assert np.all(err < 5 * sr / np.sqrt(n) * np.sqrt(3))
    np.testing.assert_allclose(avg.position_std, sp, rtol=0.4)
    np.testing.assert_allclose(avg.rotation_rms, sr * np.sqrt(3), rtol=0.3)
    assert np.all(avg.rotation_max >= avg.rotation_rms)
    assert np.all(avg.position_spread >= avg.position_std)
    np.testing.assert_array_equal(avg.T_mean[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)))
    sel = found.indices(1)
    ref = Rotation.from_matrix(T[sel, :3, :3]).mean().as_matrix()
    np.testing.assert_allclose(avg.T_mean[1, :3, :3], ref, atol=1e-14)


def test_average_poses_rejects_wrong_frame_count() -> None:
    """The pose array must match the samples the plateaus were found on."""
    t = np.arange(100) / RATE
    found = find_plateaus(t, np.zeros(100), max_speed=1.0)
    with pytest.raises(InputError, match=r"\(100, 4, 4\)"):
        average_poses(np.tile(np.eye(4), (99, 1, 1)), found)
    assert len(found) == 1
    avg = average_poses(np.tile(np.eye(4), (100, 1, 1)), found)
    np.testing.assert_allclose(avg.T_mean[0], np.eye(4), atol=1e-15)
    assert avg.rotation_rms[0] == pytest.approx(0.0, abs=1e-7)
