"""Tests of kincal.validation: error statistics, ISO 9283-style AP/RP, paper eq. 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kincal.errors import InputError
from kincal.spatial import exp_so3, pose_error
from kincal.validation import (
    ISO9283_LABEL,
    allowed_orientation_error,
    error_statistics,
    pose_accuracy_repeatability,
)


def _random_poses(rng: np.random.Generator, M: int) -> np.ndarray:
    T = np.repeat(np.eye(4)[None], M, axis=0)
    T[:, :3, :3] = exp_so3(rng.uniform(-2, 2, size=(M, 3)))
    T[:, :3, 3] = rng.uniform(-0.5, 0.5, size=(M, 3))
    return T


def _displaced(T: np.ndarray, dp: np.ndarray, dphi: np.ndarray) -> np.ndarray:
    """Poses with base-frame position offsets dp and rotation vectors dphi (log(R' R^T))."""
    out = T.copy()
    out[..., :3, 3] += dp
    out[..., :3, :3] = exp_so3(dphi) @ T[..., :3, :3]
    return out


# -- error statistics -----------------------------------------------------------------------
def test_error_statistics_hand_computed() -> None:
    """Norms 3, 4, 0, 5 [m-ish]: mean 3, RMS sqrt(12.5), max 5, P95 by linear interpolation."""
    e = np.zeros((4, 6))
    e[0, :3] = [3, 0, 0]
    e[1, :3] = [0, 4, 0]
    e[3, :3] = [3, 4, 0]
    e[:, 3:] = np.array([[0.1, 0, 0], [0, 0, 0], [0, 0, 0.2], [0, 0, 0]])
    s = error_statistics(e)
    assert s.n == 4
    assert s.position_mean == pytest.approx(3.0, abs=1e-15)
    assert s.position_rms == pytest.approx(math.sqrt(50 / 4), abs=1e-15)
    assert s.position_max == 5.0
    assert s.position_p95 == pytest.approx(4 + 0.85 * 1, abs=1e-12)  # sorted 0,3,4,5; rank 2.85
    assert s.orientation_mean == pytest.approx(0.075, abs=1e-15)
    assert s.orientation_max == pytest.approx(0.2)
    np.testing.assert_allclose(s.axis_mean, [1.5, 2.0, 0.0, 0.025, 0.0, 0.05], atol=1e-15)
    np.testing.assert_allclose(s.axis_std, np.std(e, axis=0, ddof=1), atol=1e-15)
    d = s.to_dict()
    assert d["position_rms_m"] == s.position_rms and d["axis_std"]["x_m"] == s.axis_std[0]


def test_error_statistics_of_pose_error_batch() -> None:
    """Statistics of pose_error output: norms are the position distance and rotation angle."""
    rng = np.random.default_rng(0)
    T = _random_poses(rng, 50)
    dp = rng.normal(scale=1e-3, size=(50, 3))
    dphi = rng.normal(scale=1e-3, size=(50, 3))
    s = error_statistics(pose_error(_displaced(T, dp, dphi), T))
    np.testing.assert_allclose(s.position_norm, np.linalg.norm(dp, axis=1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.orientation_norm, np.linalg.norm(dphi, axis=1), atol=1e-14)
    one = error_statistics(pose_error(_displaced(T[:1], dp[:1], dphi[:1]), T[:1]))
    assert one.n == 1 and np.all(np.isnan(one.axis_std))


def test_error_statistics_validates_input() -> None:
    """Wrong shapes and NaN rows are refused, naming the argument and the row."""
    with pytest.raises(InputError, match=r"errors: expected shape \(N, 6\)"):
        error_statistics(np.zeros((3, 5)))
    with pytest.raises(InputError, match="errors"):
        error_statistics(np.zeros((0, 6)))
    e = np.zeros((4, 6))
    e[2, 4] = np.nan
    with pytest.raises(InputError, match=r"row\(s\) \[2\]"):
        error_statistics(e)
    with pytest.raises(ValueError, match="finite"):  # InputError is a ValueError
        error_statistics(np.full((1, 6), np.inf))


# -- ISO 9283-style AP / RP -----------------------------------------------------------------
def test_ap_recovers_noise_free_bias() -> None:
    """Attained = commanded displaced by a known bias (no noise): AP is the bias to 1e-12."""
    rng = np.random.default_rng(1)
    M, n = 5, 10
    Tc = _random_poses(rng, M)
    bias_p = rng.uniform(-2e-3, 2e-3, size=(M, 3))
    bias_r = rng.uniform(-1e-2, 1e-2, size=(M, 3))
    Ta = _displaced(Tc, bias_p, bias_r)
    ids = np.repeat(np.arange(M) * 10, n)
    res = pose_accuracy_repeatability(np.repeat(Tc, n, axis=0), np.repeat(Ta, n, axis=0), ids)
    np.testing.assert_array_equal(res.pose_ids, np.arange(M) * 10)
    np.testing.assert_array_equal(res.n, n)
    np.testing.assert_allclose(res.ap_xyz, bias_p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.ap_p, np.linalg.norm(bias_p, axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.ap_abc, bias_r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.rp_l, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.rp_abc, 0.0, atol=1e-12)
    # one commanded pose per id gives the same result
    res2 = pose_accuracy_repeatability(Tc, np.repeat(Ta, n, axis=0), ids)
    np.testing.assert_array_equal(res2.ap_xyz, res.ap_xyz)


def test_ap_rp_with_known_bias_and_symmetric_spread() -> None:
    """Bias plus +-delta along each axis: AP = bias, l_j = delta so RP_l = delta; for angles
    each axis sees (+eps, -eps, 0, 0, 0, 0): S = eps sqrt(2/5), RP = 3 eps sqrt(2/5)."""
    rng = np.random.default_rng(2)
    Tc = _random_poses(rng, 1)
    bias_p = np.array([1e-3, -2e-3, 0.5e-3])
    bias_r = np.array([2e-3, 1e-3, -3e-3])
    delta, eps = 0.2e-3, 1e-4
    S = np.vstack([np.eye(3), -np.eye(3)])
    Ta = _displaced(np.repeat(Tc, 6, axis=0), bias_p + delta * S, bias_r + eps * S)
    res = pose_accuracy_repeatability(np.repeat(Tc, 6, axis=0), Ta, ["p1"] * 6)
    np.testing.assert_allclose(res.ap_xyz[0], bias_p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.ap_abc[0], bias_r, rtol=0, atol=1e-12)
    assert res.l_mean[0] == pytest.approx(delta, abs=1e-12)
    assert res.s_l[0] == pytest.approx(0.0, abs=1e-12)
    assert res.rp_l[0] == pytest.approx(delta, abs=1e-12)
    np.testing.assert_allclose(res.rp_abc[0], 3 * eps * math.sqrt(2 / 5), rtol=1e-9)
    assert res.pose_ids.tolist() == ["p1"]


def test_ap_rp_hand_computed_small_example() -> None:
    """Three positions dp = (0,0,0), (2,0,0), (1,0,0) mm at the identity, angles 0, 0.03, 0:

    mean (1,0,0) mm so AP_P = 1 mm; l = (1, 1, 0) mm, mean 2/3 mm, S_l = sqrt(1/3) mm,
    RP_l = 2/3 + sqrt(3) mm; a = (0, 0.03, 0): AP_a = 0.01, S_a = sqrt(3e-4), RP_a = 3 S_a.
    """
    Tc = np.repeat(np.eye(4)[None], 3, axis=0)
    dp = np.array([[0, 0, 0], [2e-3, 0, 0], [1e-3, 0, 0]])
    dphi = np.array([[0, 0, 0], [0.03, 0, 0], [0, 0, 0]])
    res = pose_accuracy_repeatability(Tc, _displaced(Tc, dp, dphi), [7, 7, 7])
    assert res.ap_p[0] == pytest.approx(1e-3, abs=1e-15)
    np.testing.assert_allclose(res.ap_xyz[0], [1e-3, 0, 0], atol=1e-15)
    assert res.l_mean[0] == pytest.approx(2e-3 / 3, abs=1e-15)
    assert res.s_l[0] == pytest.approx(math.sqrt(1 / 3) * 1e-3, abs=1e-15)
    assert res.rp_l[0] == pytest.approx((2 / 3 + math.sqrt(3)) * 1e-3, abs=1e-15)
    assert res.ap_abc[0, 0] == pytest.approx(0.01, abs=1e-15)
    assert res.rp_abc[0, 0] == pytest.approx(3 * math.sqrt(3e-4), abs=1e-14)
    np.testing.assert_allclose(res.rp_abc[0, 1:], 0.0, atol=1e-15)
    d = res.to_dict()
    assert d["label"] == ISO9283_LABEL and "ISO 9283-style" in d["label"]
    assert d["poses"][0]["pose_id"] == 7 and d["poses"][0]["n"] == 3


def test_ap_rp_validates_input() -> None:
    """NaN, shapes, single measurements and disagreeing commanded poses are refused by name."""
    T = np.repeat(np.eye(4)[None], 4, axis=0)
    ids = [0, 0, 1, 1]
    bad = T.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(InputError, match=r"T_attained: .*row\(s\) \[1\]"):
        pose_accuracy_repeatability(T, bad, ids)
    with pytest.raises(InputError, match="T_commanded"):
        pose_accuracy_repeatability(bad, T, ids)
    with pytest.raises(InputError, match=r"T_attained: expected shape \(N, 4, 4\)"):
        pose_accuracy_repeatability(T, T[:, :3], ids)
    with pytest.raises(InputError, match="pose_id: expected shape"):
        pose_accuracy_repeatability(T, T, [0, 0, 1])
    with pytest.raises(InputError, match="pose_id 1 has a single measurement"):
        pose_accuracy_repeatability(T, T, [0, 0, 1, 2])
    with pytest.raises(InputError, match="finite"):
        pose_accuracy_repeatability(T, T, [0.0, 0.0, np.nan, 1.0])
    moved = T.copy()
    moved[1, 2, 3] = 1e-6
    with pytest.raises(InputError, match=r"row 1 .*pose_id 0"):
        pose_accuracy_repeatability(moved, T, ids)
    with pytest.raises(InputError, match=r"expected 4 rows .* or 2"):
        pose_accuracy_repeatability(T[:3], T, ids)
    skewed = T.copy()
    skewed[0, 0, 0] = 2.0
    with pytest.raises(InputError, match="not rigid"):
        pose_accuracy_repeatability(T, skewed, ids)


# -- paper eq. 3 ----------------------------------------------------------------------------
def test_allowed_orientation_error_paper_value() -> None:
    """Paper sec. 2.4, eq. 3: r_t = 5 mm, l_max = 200 mm, d = (1, 1, 1) mm gives 0.66 deg."""
    phi = float(allowed_orientation_error(5e-3, 0.2, [1e-3, 1e-3, 1e-3]))
    assert round(math.degrees(phi), 2) == 0.66
    expected = 2 * math.asin((5e-3 - math.sqrt(3) * 1e-3) / (2 * math.sqrt(2) * 0.2))
    assert phi == pytest.approx(expected, rel=1e-15)


def test_allowed_orientation_error_batch_and_validation() -> None:
    """A batch of position errors gives one angle each; impossible or bad inputs are refused."""
    d = np.array([[0, 0, 0], [1e-3, 1e-3, 1e-3], [4.9e-3, 0, 0]])
    phi = allowed_orientation_error(5e-3, 0.2, d)
    assert phi.shape == (3,)
    assert phi[0] > phi[1] > phi[2] > 0
    with pytest.raises(InputError, match=r"position_error_xyz.*cannot be met"):
        allowed_orientation_error(5e-3, 0.2, [5e-3, 0, 0])
    with pytest.raises(InputError, match="tumor_radius"):
        allowed_orientation_error(-1.0, 0.2, [0, 0, 0])
    with pytest.raises(InputError, match="needle_length"):
        allowed_orientation_error(5e-3, float("nan"), [0, 0, 0])
    with pytest.raises(InputError, match="needle_length"):
        allowed_orientation_error(5e-3, 1e-3, [0, 0, 0])
    with pytest.raises(InputError, match=r"position_error_xyz: expected shape \(\.\.\., 3\)"):
        allowed_orientation_error(5e-3, 0.2, [1e-3, 1e-3])
    with pytest.raises(InputError, match="position_error_xyz: every value must be finite"):
        allowed_orientation_error(5e-3, 0.2, [np.nan, 0, 0])
