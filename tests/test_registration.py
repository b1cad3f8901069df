"""Tests of kincal.registration (Kabsch/Umeyama point-set registration)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincal.errors import InputError, KincalError
from kincal.registration import (
    Registration,
    register_batch,
    register_points,
    transform_from_registration,
)


def _random_transform(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-2.0, 2.0, size=3)
    return R, t


def test_recovers_random_rigid_transform_exactly() -> None:
    """Noise-free points give back R and t to 1e-12, with a proper rotation."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        R, t = _random_transform(rng)
        P = rng.uniform(-0.5, 0.5, size=(int(rng.integers(3, 30)), 3))
        reg = register_points(P, P @ R.T + t)
        assert isinstance(reg, Registration)
        np.testing.assert_allclose(reg.R, R, atol=1e-12)
        np.testing.assert_allclose(reg.t, t, atol=1e-12)
        assert reg.scale == 1.0
        assert np.linalg.det(reg.R) == pytest.approx(1.0, abs=1e-12)
        assert reg.residuals.shape == (P.shape[0],)
        assert np.all(reg.residuals < 1e-12)
        assert reg.rms < 1e-12


def test_three_points_and_coplanar_points_suffice() -> None:
    """Three non-collinear (hence coplanar) points fix the rotation uniquely."""
    rng = np.random.default_rng(2)
    R, t = _random_transform(rng)
    P = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.05, 0.0]])
    reg = register_points(P, P @ R.T + t)
    np.testing.assert_allclose(reg.R, R, atol=1e-12)
    np.testing.assert_allclose(reg.t, t, atol=1e-12)


def test_noisy_residuals_match_definition_and_are_optimal() -> None:
    """With noise, residuals are |P_to - (R P_from + t)|, rms is their rms, and the fit
    matches scipy's independent Kabsch (Rotation.align_vectors) on centred points."""
    rng = np.random.default_rng(3)
    R, t = _random_transform(rng)
    P = rng.uniform(-0.3, 0.3, size=(50, 3))
    sigma = 1e-4
    Q = P @ R.T + t + rng.normal(0.0, sigma, size=P.shape)
    reg = register_points(P, Q)
    expected = np.linalg.norm(Q - (P @ reg.R.T + reg.t), axis=1)
    np.testing.assert_allclose(reg.residuals, expected, rtol=0, atol=1e-15)
    assert reg.rms == pytest.approx(np.sqrt(np.mean(expected**2)), rel=1e-12)
    # residual rms of a 6-dof fit to 50 points with 3-d noise sigma: sigma*sqrt(3*(1-6/150))
    assert reg.rms == pytest.approx(sigma * np.sqrt(3.0), rel=0.2)
    np.testing.assert_allclose(reg.R, R, atol=1e-3)
    ref, _ = Rotation.align_vectors(Q - Q.mean(axis=0), P - P.mean(axis=0))
    np.testing.assert_allclose(reg.R, ref.as_matrix(), atol=1e-12)
    # any small perturbation of the optimum increases the cost
    cost = np.sum(reg.residuals**2)
    for _ in range(10):
        dR = Rotation.from_rotvec(rng.normal(0.0, 1e-4, 3)).as_matrix()
        dt = rng.normal(0.0, 1e-5, 3)
        other = np.sum(np.linalg.norm(Q - (P @ (dR @ reg.R).T + reg.t + dt), axis=1) ** 2)
        assert other > cost


def test_weights_ignore_outlier_with_zero_weight() -> None:
    """A zero-weight outlier does not disturb the fit but keeps its (large) residual."""
    rng = np.random.default_rng(4)
    R, t = _random_transform(rng)
    P = rng.uniform(-0.3, 0.3, size=(6, 3))
    Q = P @ R.T + t
    Q[2] += [0.5, 0.0, 0.0]
    w = np.ones(6)
    w[2] = 0.0
    reg = register_points(P, Q, weights=w)
    np.testing.assert_allclose(reg.R, R, atol=1e-12)
    np.testing.assert_allclose(reg.t, t, atol=1e-12)
    assert reg.residuals[2] == pytest.approx(0.5, abs=1e-12)
    assert reg.rms < 1e-12


def test_with_scale_recovers_similarity() -> None:
    """with_scale=True recovers s, R, t of a similarity transform exactly."""
    rng = np.random.default_rng(5)
    R, t = _random_transform(rng)
    s = 1.7
    P = rng.uniform(-0.5, 0.5, size=(10, 3))
    reg = register_points(P, s * P @ R.T + t, with_scale=True)
    assert reg.scale == pytest.approx(s, rel=1e-12)
    np.testing.assert_allclose(reg.R, R, atol=1e-12)
    np.testing.assert_allclose(reg.t, t, atol=1e-12)
    assert reg.rms < 1e-12
    T = transform_from_registration(reg)
    ph = np.c_[P, np.ones(len(P))]
    np.testing.assert_allclose((ph @ T.T)[:, :3], s * P @ R.T + t, atol=1e-12)
    # without scale, the same data cannot be fitted exactly
    assert register_points(P, s * P @ R.T + t).rms > 1e-3


def test_transform_from_registration_is_rigid_transform() -> None:
    """The 4x4 transform maps P_from onto P_to and has last row [0, 0, 0, 1]."""
    rng = np.random.default_rng(6)
    R, t = _random_transform(rng)
    P = rng.uniform(-0.5, 0.5, size=(5, 3))
    T = transform_from_registration(register_points(P, P @ R.T + t))
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-12)
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_reflection_gives_best_proper_rotation() -> None:
    """A mirrored point set yields a proper rotation (det +1), never a reflection, and the
    result equals scipy's constrained Kabsch solution."""
    rng = np.random.default_rng(7)
    P = rng.uniform(-0.5, 0.5, size=(8, 3))
    mirror = np.diag([1.0, 1.0, -1.0])
    R, t = _random_transform(rng)
    Q = P @ (R @ mirror).T + t
    reg = register_points(P, Q)
    assert np.linalg.det(reg.R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(reg.R @ reg.R.T, np.eye(3), atol=1e-12)
    assert reg.rms > 1e-3
    ref, _ = Rotation.align_vectors(Q - Q.mean(axis=0), P - P.mean(axis=0))
    np.testing.assert_allclose(reg.R, ref.as_matrix(), atol=1e-10)


def test_planar_reflection_is_a_rotation() -> None:
    """A planar set mirrored through its own plane is matched exactly by a rotation."""
    rng = np.random.default_rng(8)
    P = np.c_[rng.uniform(-0.5, 0.5, size=(6, 2)), np.zeros(6)]
    Q = P * [1.0, -1.0, 1.0]  # mirror in y: for a planar set, a rotation by pi about x
    reg = register_points(P, Q)
    assert np.linalg.det(reg.R) == pytest.approx(1.0, abs=1e-12)
    assert reg.rms < 1e-12


@pytest.mark.parametrize(
    ("P_from", "match"),
    [
        (np.zeros((4, 3)), "collinear"),
        (np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [-1, -1, -1]]), "collinear"),
        (np.array([[0.0, 0, 0], [1, 0, 0]]), "at least 3"),
        (np.ones((4, 2)), r"shape \(N, 3\)"),
        (np.array([[0.0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), "finite"),
        ([["a", "b", "c"]] * 3, "numeric"),
    ],
)
def test_degenerate_and_bad_input_raise(P_from: object, match: str) -> None:
    """Coincident, collinear, too few, wrongly shaped, non-finite or non-numeric points
    raise an InputError (a KincalError and a ValueError) naming the argument."""
    P_to = np.asarray(P_from) if np.asarray(P_from).dtype.kind == "f" else P_from
    with pytest.raises(InputError, match=match) as info:
        register_points(P_from, P_to)  # type: ignore[arg-type]
    assert isinstance(info.value, KincalError)
    assert isinstance(info.value, ValueError)
    assert "P_from" in str(info.value)


def test_collinear_target_raises() -> None:
    """A collinear target set is rejected even if the source set is fine."""
    P = np.eye(3)
    Q = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(InputError, match=r"P_to.*collinear"):
        register_points(P, Q)


def test_mismatched_shapes_and_bad_weights_raise() -> None:
    """Different point counts, wrong weight shape, negative weights, or fewer than 3
    positively weighted points are rejected."""
    P = np.eye(3)
    with pytest.raises(InputError, match="same shape"):
        register_points(P, np.eye(4, 3))
    with pytest.raises(InputError, match="weights"):
        register_points(P, P, weights=[1.0, 1.0])
    with pytest.raises(InputError, match="non-negative"):
        register_points(P, P, weights=[1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="at least 3"):
        register_points(P, P, weights=[1.0, 0.0, 1.0])


def test_batch_equals_single_and_handles_occlusion() -> None:
    """The batched core equals register_points per batch, skips occluded points and yields
    NaN for batches with fewer than 3 visible points."""
    rng = np.random.default_rng(9)
    layout = rng.uniform(-0.1, 0.1, size=(5, 3))
    nb = 6
    Rs = Rotation.random(nb, random_state=rng).as_matrix()
    ts = rng.uniform(-1.0, 1.0, size=(nb, 3))
    P_to = np.einsum("bij,nj->bni", Rs, layout) + ts[:, None, :]
    P_to += rng.normal(0.0, 1e-4, size=P_to.shape)
    valid = np.ones((nb, 5), dtype=bool)
    valid[1, 3] = False
    valid[4, :3] = False  # only two markers visible
    P_to[~valid] = np.nan
    R, t, res = register_batch(layout, P_to, valid)
    for b in range(nb):
        if b == 4:
            assert np.all(np.isnan(R[b])) and np.all(np.isnan(t[b]))
            assert np.all(np.isnan(res[b]))
            continue
        v = valid[b]
        single = register_points(layout[v], P_to[b, v])
        np.testing.assert_allclose(R[b], single.R, atol=1e-12)
        np.testing.assert_allclose(t[b], single.t, atol=1e-12)
        np.testing.assert_allclose(res[b, v], single.residuals, atol=1e-12)
        assert np.all(np.isnan(res[b, ~v]))


def test_batch_rejects_bad_arguments() -> None:
    """register_batch checks its arguments: shapes, a boolean mask, finite valid points."""
    layout = np.eye(4, 3)
    P_to = np.tile(layout, (2, 1, 1))
    valid = np.ones((2, 4), dtype=bool)
    with pytest.raises(InputError, match="P_from"):
        register_batch(layout[:, :2], P_to, valid)
    with pytest.raises(InputError, match=r"P_to.*\(B, 4, 3\)"):
        register_batch(layout, P_to[:, :3], valid)
    with pytest.raises(InputError, match=r"valid.*boolean"):
        register_batch(layout, P_to, valid.astype(int))
    with pytest.raises(InputError, match=r"valid.*shape"):
        register_batch(layout, P_to, valid[:, :3])
    P_to[0, 1] = np.nan
    with pytest.raises(InputError, match=r"P_to.*finite"):
        register_batch(layout, P_to, valid)
    valid[0, 1] = False  # an occluded point may hold NaN
    R, t, res = register_batch(layout, P_to, valid)
    np.testing.assert_allclose(R, np.tile(np.eye(3), (2, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)
    assert np.isnan(res[0, 1]) and np.all(np.isfinite(res[1]))
