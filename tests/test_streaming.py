"""The streamed identification (issue 15) against today's dense one: the small factor
accumulated over chunks of poses (normal equations with a conditioning guard, or the
tall-skinny QR merge) gives the same fit as the full ``6 m x P`` Jacobian, to 1e-9; the same
statuses, identifiability and named combinations; the same outlier statistics; and the
kernels' pose errors and weighted rows equal the reference ones (log map against scipy's to
1e-13)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import perturbed_aria, random_joints, random_robot
from kincal import _accumulate, _kernels, identification
from kincal.dataset import Dataset
from kincal.errors import IdentifiabilityError
from kincal.identification import CalibrationResult, identify
from kincal.jacobian import identification_jacobian, parameter_columns
from kincal.kinematics import forward_kinematics, kernel_arguments
from kincal.model import FRAME_PARAMETERS, Robot, default_identify_mask
from kincal.robots import aria
from kincal.simulation import ManufacturingErrors, perturb_parameters
from kincal.spatial import exp_so3, log_so3, pose_error, right_jacobian_inv_so3

SIGMA_POS = 1e-4
SIGMA_ROT = float(np.deg2rad(0.05))
FRAMES = tuple(f"base_{p}" for p in FRAME_PARAMETERS) + tuple(f"tool_{p}" for p in FRAME_PARAMETERS)


def noisy(ds: Dataset, rng: np.random.Generator, scale: float = 1.0) -> Dataset:
    """Gaussian noise at ``scale`` times the declared sigmas."""
    T = ds.T.copy()
    N = len(ds)
    T[:, :3, 3] += rng.normal(0.0, scale * SIGMA_POS, (N, 3))
    T[:, :3, :3] = exp_so3(rng.normal(0.0, scale * SIGMA_ROT, (N, 3))) @ T[:, :3, :3]
    return Dataset(q=ds.q, T=T, has_orientation=ds.has_orientation)


def both(
    monkeypatch: pytest.MonkeyPatch, model: Robot, ds: Dataset, method: str, chunk: int = 7,
    qr: bool = False, **kw: Any,
) -> tuple[CalibrationResult, CalibrationResult]:  # fmt: skip
    """The dense fit and the streamed one (chunks of ``chunk`` poses, QR merge if ``qr``)."""
    with monkeypatch.context() as m:
        m.setattr(identification, "_DENSE", True)
        dense = identify(model, ds, method, **kw)
    with monkeypatch.context() as m:
        m.setattr(identification, "CHUNK_POSES", chunk)
        if qr:
            m.setattr(identification, "NORMAL_EQUATIONS_MAX_CONDITION", 0.0)
        streamed = identify(model, ds, method, **kw)
    return dense, streamed


def assert_same(dense: CalibrationResult, streamed: CalibrationResult, rtol: float = 1e-9) -> None:
    """Every field of the two results that does not depend on the wall clock agrees."""
    assert streamed.status == dense.status
    assert streamed.names == dense.names
    assert streamed.dropped == dense.dropped
    assert streamed.outliers == dense.outliers
    if dense.method == "ols":
        assert streamed.iterations == dense.iterations
    else:  # scipy's stopping tests (xtol 1e-13) are decided at rounding level near the optimum:
        # a step more or less, at the same optimum (x is compared below)
        assert abs(streamed.iterations - dense.iterations) <= 3
    assert streamed.dof == dense.dof
    # parameters to 1e-9 relative (1e-12 m / rad absolute for values near zero)
    np.testing.assert_allclose(streamed.x, dense.x, rtol=rtol, atol=1e-12)
    np.testing.assert_allclose(streamed.cost, dense.cost, rtol=rtol)
    # residuals to 1e-6 of the declared sigmas (1e-10 m, 1e-9 deg): what 1e-9 in x allows
    np.testing.assert_allclose(streamed.residuals, dense.residuals, rtol=0, atol=1e-6)
    np.testing.assert_allclose(streamed.errors, dense.errors, rtol=0, atol=1e-10)
    np.testing.assert_allclose(streamed.standard_errors, dense.standard_errors, rtol=1e-8)
    np.testing.assert_allclose(streamed.covariance, dense.covariance, rtol=1e-8,
                               atol=1e-8 * np.max(np.abs(dense.covariance)))  # fmt: skip
    for a, b in ((streamed.identifiability, dense.identifiability),
                 (streamed.identifiability_start, dense.identifiability_start)):  # fmt: skip
        assert a.rank == b.rank and a.unidentifiable == b.unidentifiable
        assert a.combinations == b.combinations
        np.testing.assert_allclose(a.singular_values, b.singular_values, rtol=1e-9,
                                   atol=1e-12 * b.singular_values[0])  # fmt: skip
    assert streamed.warnings == dense.warnings


@pytest.mark.parametrize("method", ["ols", "opt1", "opt2"])
@pytest.mark.parametrize("seed", [0, 1])
def test_streamed_equals_dense_on_random_robots(
    monkeypatch: pytest.MonkeyPatch, method: str, seed: int
) -> None:
    """Random 6-joint robots (one with a prismatic joint), the nominal model off by
    manufacturing errors, 60 noisy poses in chunks of 7: the streamed fit equals the dense
    one (parameters, cost, standard errors, rank and singular values) to 1e-9."""
    rng = np.random.default_rng(seed)
    true = random_robot(rng, prismatic=seed == 1)
    model = perturb_parameters(true, ManufacturingErrors(), rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 60)), rng)
    dense, streamed = both(monkeypatch, model, ds, method)
    assert dense.status == "converged"
    assert_same(dense, streamed)


@pytest.mark.parametrize("method", ["ols", "opt1", "opt2"])
def test_qr_merge_equals_dense(monkeypatch: pytest.MonkeyPatch, method: str) -> None:
    """With the normal equations refused (guard at 0), the tall-skinny QR merged chunk by
    chunk gives the dense fit to 1e-9."""
    rng = np.random.default_rng(5)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 50)), rng)
    dense, streamed = both(monkeypatch, aria(), ds, method, chunk=5, qr=True)
    assert dense.status == "converged"
    assert_same(dense, streamed)


@pytest.mark.parametrize("chunk", [1, 3, 4096])
def test_chunk_size_does_not_matter(monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    """One pose per chunk, a few, or all in one: the same OLS fit to 1e-9."""
    rng = np.random.default_rng(11)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 25)), rng)
    dense, streamed = both(monkeypatch, aria(), ds, "ols", chunk=chunk)
    assert_same(dense, streamed)


@pytest.mark.parametrize("method", ["ols", "opt2"])
def test_unknown_frames_rank_deficient_same_names(
    monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    """Base and tool frames identified beside the 24 link parameters (rank 30 of 36): both
    paths raise IdentifiabilityError with the same message and named parameters, and with
    ``drop_unidentifiable`` drop the same six and give the same fit."""
    rng = np.random.default_rng(3)
    true = perturbed_aria(rng)
    base = np.r_[1.5, -0.4, 0.3, rng.uniform(-np.pi, np.pi, 3)]
    tool = np.r_[rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.5, 0.5, 3)]
    true = true.with_base(base).with_tool(tool)
    model = aria().with_identify([*aria().identified_names, *FRAMES])
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 40)), rng)
    msgs = []
    for dense in (True, False):
        with monkeypatch.context() as m:
            m.setattr(identification, "_DENSE", dense)
            m.setattr(identification, "CHUNK_POSES", 6)
            with pytest.raises(IdentifiabilityError) as info:
                identify(model, ds, method)
            msgs.append((str(info.value), info.value.identifiability.unidentifiable))  # type: ignore[attr-defined]
    assert msgs[0] == msgs[1]
    assert len(msgs[0][1]) == 6
    dense_res, streamed = both(monkeypatch, model, ds, method, chunk=6, drop_unidentifiable=True)
    assert dense_res.dropped == msgs[0][1]
    assert_same(dense_res, streamed)


def test_rank_deficient_at_solution_same_status(monkeypatch: pytest.MonkeyPatch) -> None:
    """d2 identified beside d3 (parallel axes: only d2 + d3 is identifiable): the start
    analysis raises on both paths with the same combination; the names agree."""
    rng = np.random.default_rng(4)
    true = perturbed_aria(rng)
    model = aria().with_identify([*aria().identified_names, "d2"])
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 30)), rng)
    out = []
    for dense in (True, False):
        with monkeypatch.context() as m:
            m.setattr(identification, "_DENSE", dense)
            m.setattr(identification, "CHUNK_POSES", 4)
            with pytest.raises(IdentifiabilityError) as info:
                identify(model, ds)
            ident = info.value.identifiability  # type: ignore[attr-defined]
            out.append((str(info.value), ident.unidentifiable, ident.combinations, ident.rank))
    assert out[0] == out[1]
    assert "d2" in out[0][1] or "d3" in out[0][1]


@pytest.mark.parametrize("method", ["ols", "opt1", "opt2"])
def test_position_only_same_names_and_fit(monkeypatch: pytest.MonkeyPatch, method: str) -> None:
    """Position-only data (3 rows per pose): the same parameters named unidentifiable (theta6,
    alpha6, ...), dropped on request, and the same fit of the rest."""
    rng = np.random.default_rng(6)
    true = perturbed_aria(rng)
    full = noisy(Dataset.simulate(true, random_joints(true, rng, 45)), rng)
    ds = Dataset(q=full.q, T=full.T, has_orientation=False)
    names = []
    for dense in (True, False):
        with monkeypatch.context() as m:
            m.setattr(identification, "_DENSE", dense)
            m.setattr(identification, "CHUNK_POSES", 8)
            with pytest.raises(IdentifiabilityError) as info:
                identify(aria(), ds, method)
            names.append(info.value.identifiability.unidentifiable)  # type: ignore[attr-defined]
    assert names[0] == names[1] and {"theta6", "alpha6"} <= set(names[0])
    dense, streamed = both(monkeypatch, aria(), ds, method, chunk=8, drop_unidentifiable=True)
    assert dense.dropped == names[0]
    assert_same(dense, streamed)


def test_outlier_statistics_equal(monkeypatch: pytest.MonkeyPatch) -> None:
    """The deleted residuals ``r_k^T (I - H_kk)^-1 r_k`` from the small factor and a second
    chunked pass equal those of the dense thin SVD to 1e-9 (full and position-only data), and
    a 10 cm outlier is named and left out on both paths alike."""
    rng = np.random.default_rng(8)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 40)), rng)
    for data in (ds, Dataset(q=ds.q, T=ds.T, has_orientation=False)):
        model = aria() if data.has_orientation else aria().with_identify(
            [n for n in aria().identified_names if n not in ("theta6", "alpha6", "a5", "alpha5")])  # fmt: skip
        x = true.parameters[model.identify_mask]
        d = []
        for dense in (True, False):
            with monkeypatch.context() as m:
                m.setattr(identification, "_DENSE", dense)
                m.setattr(identification, "CHUNK_POSES", 9)
                prob = identification._Problem(model, data, SIGMA_POS, SIGMA_ROT)
                d.append(identification._deleted_residuals(prob, x))
        assert d[0].shape == (len(data),) and np.all(d[0] > 0)
        np.testing.assert_allclose(d[1], d[0], rtol=1e-9)
    T = ds.T.copy()
    T[17, :3, 3] += 0.1
    bad = Dataset(q=ds.q, T=T)
    dense, streamed = both(monkeypatch, aria(), bad, "ols", chunk=9)
    assert dense.outliers == (17,)
    assert_same(dense, streamed)


def test_non_finite_data_is_a_numerical_failure_on_both(monkeypatch: pytest.MonkeyPatch) -> None:
    """A model whose poses overflow (every length 1.7e308 m): ``numerical_failure`` on both
    paths, not an exception from the streamed factor."""
    rng = np.random.default_rng(9)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 20)), rng)
    for dense in (True, False):
        with monkeypatch.context() as m:
            m.setattr(identification, "_DENSE", dense)
            prob = identification._Problem(aria(), ds, SIGMA_POS, SIGMA_ROT)
            x = aria().parameters[aria().identify_mask].copy()
            x[aria().is_length[aria().identify_mask]] = 1.7e308
            with np.errstate(all="ignore"):  # the dense path's numpy warns of the overflow
                _, status, _ = identification._solve_ols(prob, x, np.ones(x.size), 10, 1e-13)
            assert status == "numerical_failure"


# -- kernels ---------------------------------------------------------------------------------
def near_pi_and_identity(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rotations at angles 0, 1e-12 .. 1e-3 (the series switch) .. pi - 1e-10, random axes."""
    angles = np.array([0.0, 1e-12, 1e-8, 1e-4, 1e-3 * (1 - 1e-9), 1e-3, 1e-3 * (1 + 1e-9), 0.3,
                       1.0, 2.0, 3.0, np.pi - 1e-3, np.pi - 1e-7, np.pi - 1e-10])  # fmt: skip
    axes = rng.normal(size=(n, angles.size, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    return np.asarray(exp_so3(axes * angles[None, :, None]).reshape(-1, 3, 3))


def test_log_map_equals_scipy() -> None:
    """``spatial.log_so3`` and the kernel's pose error equal scipy's ``as_rotvec`` to 1e-13,
    at random rotations and next to the identity and to pi; batch shapes are kept."""
    rng = np.random.default_rng(12)
    R = np.concatenate([Rotation.random(2000, rng=rng).as_matrix(),
                        near_pi_and_identity(rng, 200)])  # fmt: skip
    ref = Rotation.from_matrix(R).as_rotvec()
    np.testing.assert_allclose(log_so3(R), ref, rtol=0, atol=1e-13)
    T = np.tile(np.eye(4), (R.shape[0], 1, 1))
    Tm = T.copy()
    Tm[:, :3, :3] = R
    Tm[:, :3, 3] = rng.normal(size=(R.shape[0], 3))
    e = np.empty((R.shape[0], 6))
    _accumulate.pose_errors(Tm, T, e)
    np.testing.assert_allclose(e[:, 3:], ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(e[:, :3], Tm[:, :3, 3])
    assert log_so3(R[0]).shape == (3,)
    assert log_so3(R[:6].reshape(2, 3, 3, 3)).shape == (2, 3, 3)
    np.testing.assert_array_equal(log_so3(R[:6].reshape(2, 3, 3, 3)).reshape(6, 3), log_so3(R[:6]))


@pytest.mark.parametrize("has_orientation", [True, False])
def test_weighted_rows_equal_the_dense_residuals_and_jacobian(has_orientation: bool) -> None:
    """The kernel's weighted residuals and residual-Jacobian rows (inverse right Jacobian on
    the rotation rows, row weights) equal the dense ``residuals_and_jacobian`` to 1e-13
    relative, for errors from 1e-9 rad to 2 rad (the series switch of ``Jr^-1`` at 1e-6)."""
    rng = np.random.default_rng(13)
    true = perturbed_aria(rng)
    q = random_joints(true, rng, 40)
    T = Dataset.simulate(true, q).T.copy()
    mags = np.geomspace(1e-9, 2.0, 40)
    phi = rng.normal(size=(40, 3))
    T[:, :3, :3] = (
        exp_so3(phi / np.linalg.norm(phi, axis=1)[:, None] * mags[:, None]) @ T[:, :3, :3]
    )
    ds = Dataset(q=q, T=T, has_orientation=has_orientation)
    w = rng.uniform(0.0, 2.0, 40)
    x = aria().parameters[aria().identify_mask]
    prob = identification._Problem(aria(), ds, SIGMA_POS, SIGMA_ROT, w)
    r, J = prob.residuals_and_jacobian(x)
    rows = [A for _, _, A in prob.row_blocks(x)]
    A = np.vstack(rows)
    scale = np.max(np.abs(J))
    np.testing.assert_allclose(A[:, :-1], J, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(A[:, -1], r, rtol=0, atol=1e-13 * np.max(np.abs(r)))
    ref = pose_error(ds.T, forward_kinematics(aria(), q))
    np.testing.assert_allclose(prob.errors(x), ref, rtol=0, atol=1e-13)


def test_jacobian_pose_kernel_equals_fk_and_jacobian() -> None:
    """The fused kernel of the streamed pass writes the tool poses of ``fk_kernel`` and the
    Jacobian of ``identification_jacobian`` bit for bit (random robot, prismatic joint,
    base and tool frames, a batch that is not a multiple of the kernel's block)."""
    rng = np.random.default_rng(21)
    robot = random_robot(rng, prismatic=True)
    robot = robot.with_base(np.r_[0.3, -0.2, 0.1, rng.uniform(-1, 1, 3)]).with_tool(
        np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)])  # fmt: skip
    robot = robot.with_identify(robot.parameter_names)
    q = random_joints(robot, rng, 77)
    cols = parameter_columns(robot)
    J = np.empty((77, 6, cols.size))
    T = np.empty((77, 4, 4))
    assert (
        _kernels.jacobian_pose_kernel(
            q, kernel_arguments(robot).packed, _kernels.column_plan(robot.n_joints, cols), J, T
        )
        == 0.0
    )
    np.testing.assert_array_equal(T, forward_kinematics(robot, q))
    np.testing.assert_array_equal(J, identification_jacobian(robot, q))


def test_series_switches_of_the_residual_kernels() -> None:
    """At the kernels' series switches (rotation angle 2 asin(0.05) = 0.1 rad for the log map,
    0.01 rad for ``Jr^-1``) and next to them, the pose error equals scipy's rotation vector
    and the weighted rotation rows equal ``spatial.right_jacobian_inv_so3`` to 1e-13."""
    rng = np.random.default_rng(22)
    switch = 2 * np.arcsin(_accumulate.ASIN_SERIES_BELOW)
    angles = np.concatenate([
        switch * (1 + np.array([-1e-6, -1e-12, 0.0, 1e-12, 1e-6])),
        _accumulate.JR_SERIES_BELOW * (1 + np.array([-1e-6, -1e-12, 0.0, 1e-12, 1e-6])),
        [1e-5, 1e-3, 0.05, 0.099, 0.101, 0.5],
    ])  # fmt: skip
    axes = rng.normal(size=(angles.size, 3))
    phi = axes / np.linalg.norm(axes, axis=1)[:, None] * angles[:, None]
    R = exp_so3(phi)
    n = angles.size
    Tm = np.tile(np.eye(4), (n, 1, 1))
    Tm[:, :3, :3] = R
    Tk = np.tile(np.eye(4), (n, 1, 1))
    e = np.empty((n, 6))
    _accumulate.pose_errors(Tm, Tk, e)
    np.testing.assert_allclose(e[:, 3:], Rotation.from_matrix(R).as_rotvec(), rtol=0, atol=1e-13)
    # rows with J = identity columns: the rotation rows are -Jr^-1(e) (unit weights)
    J = np.zeros((n, 6, 6))
    J[:, np.arange(6), np.arange(6)] = 1.0
    A = np.empty((6 * n, 7))
    _accumulate.weighted_rows(Tm, Tk, J, np.ones(6), np.ones(n), 6, A, 0, np.empty((n, 6)))
    ref = -right_jacobian_inv_so3(e[:, 3:])
    got = A[:, :6].reshape(n, 6, 6)[:, 3:, 3:]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)


def test_split_rows_equal_the_whole_rows_and_lengths_leave_the_orientation() -> None:
    """The split normal equations of :meth:`_Problem._gram` rest on two facts, checked on a
    random robot with a prismatic joint and base and tool frames, every parameter identified:
    the kernel's rotation rows of every length column are exact zeros (a length translates
    the chain after it), and ``split_weighted_rows`` writes the rows of ``weighted_rows`` bit
    for bit (position rows whole, rotation rows in the other columns); the Gram then equals
    that of the whole rows to rounding."""
    rng = np.random.default_rng(23)
    robot = random_robot(rng, prismatic=True)
    robot = robot.with_base(np.r_[0.3, -0.2, 0.1, rng.uniform(-1, 1, 3)]).with_tool(
        np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)])  # fmt: skip
    robot = robot.with_identify(robot.parameter_names)
    n = 53
    q = random_joints(robot, rng, n)
    J = identification_jacobian(robot, q)
    length = robot.is_length[robot.identify_mask]
    assert length.sum() >= 6
    np.testing.assert_array_equal(J[:, 3:, length], 0.0)
    true = perturb_parameters(robot, ManufacturingErrors(), rng)
    ds = noisy(Dataset.simulate(true, q), rng)
    prob = identification._Problem(robot, ds, SIGMA_POS, SIGMA_ROT, rng.uniform(0.0, 2.0, n))
    assert prob.rot_cols is not None
    np.testing.assert_array_equal(prob.rot_cols, np.flatnonzero(~length))
    T = forward_kinematics(robot, q)
    P = J.shape[2]
    A, e = np.empty((6 * n, P + 1)), np.empty((n, 6))
    _accumulate.weighted_rows(ds.T, T, J, prob.w, prob.sw, 6, A, 0, e)
    Ap, Ar = np.empty((3 * n, P + 1)), np.empty((3 * n, prob.rot_cols.size + 1))
    e2 = np.empty((n, 6))
    _accumulate.split_weighted_rows(ds.T, T, J, prob.w, prob.sw, prob.rot_cols, Ap, Ar, e2)
    rows = A.reshape(n, 6, P + 1)
    np.testing.assert_array_equal(Ap, rows[:, :3].reshape(-1, P + 1))
    np.testing.assert_array_equal(Ar, rows[:, 3:][..., np.append(prob.rot_cols, P)].reshape(
        3 * n, -1))  # fmt: skip
    np.testing.assert_array_equal(rows[:, 3:, :P][..., length], 0.0)
    np.testing.assert_array_equal(e2, e)
    x = robot.parameters[robot.identify_mask]
    np.testing.assert_allclose(
        prob._gram(x), A.T @ A, rtol=1e-13, atol=1e-13 * np.abs(A.T @ A).max()
    )


def test_deleted_residuals_of_split_blocks_equal_the_whole() -> None:
    """``deleted_residuals`` on the position and rotation blocks gives what it gives on the six
    rows together, bit for bit, and returns False for a pose of leverage 1 (``I - U_k U_k^T``
    singular), for the caller's pseudo-inverse. (The two layouts were two kernels,
    ``deleted_residuals`` and ``deleted_residuals_split``; they are one kernel now, called with
    the two blocks, so the calls below changed, not what they check.)"""
    rng = np.random.default_rng(24)
    n, rank = 40, 9
    U = np.linalg.qr(rng.normal(size=(6 * n, rank)))[0].reshape(n, 6, rank)
    r = rng.normal(size=(n, 6))
    d, d2 = np.empty(n), np.empty(n)
    assert _accumulate.deleted_residuals(r, U, U, 3, d)
    Up, Ur = np.ascontiguousarray(U[:, :3]), np.ascontiguousarray(U[:, 3:])
    assert _accumulate.deleted_residuals(r, Up, Ur, 0, d2)
    np.testing.assert_array_equal(d2, d)
    assert np.all(d >= np.sum(r**2, axis=1) * (1 - 1e-12))  # (I - H)^-1 >= I
    Up[5], Ur[5] = 0.0, 0.0
    Ur[5, 0, 0] = 1.0  # a unit row of U: pose 5 alone fixes a direction (leverage 1)
    assert not _accumulate.deleted_residuals(r, Up, Ur, 0, d2)


def test_outlier_fallback_of_the_split_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the kernel reports a pose of leverage 1, the split outlier pass hands the chunk
    to the dense block solve with the two row blocks put back together in pose order: forced
    here (the kernel made to refuse every chunk), it gives the kernel's statistics to 1e-9."""
    rng = np.random.default_rng(25)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 30)), rng)
    x = true.parameters[aria().identify_mask]
    monkeypatch.setattr(identification, "CHUNK_POSES", 7)
    prob = identification._Problem(aria(), ds, SIGMA_POS, SIGMA_ROT)
    assert prob.rot_cols is not None
    d = identification._deleted_residuals(prob, x)
    monkeypatch.setattr(_accumulate, "deleted_residuals", lambda *args: False)
    prob = identification._Problem(aria(), ds, SIGMA_POS, SIGMA_ROT)
    np.testing.assert_allclose(identification._deleted_residuals(prob, x), d, rtol=1e-9)


def test_condition_bound_decides_as_the_svd() -> None:
    """The triangular-inverse bound of the normal equations' guard never accepts a factor the
    SVD would refuse: random upper factors from well to badly conditioned, and the SVD's
    ratio below the limit wherever the bound says so."""
    rng = np.random.default_rng(3)
    limit = identification.NORMAL_EQUATIONS_MAX_CONDITION
    accepted = 0
    for _ in range(400):
        P = int(rng.integers(2, 30))
        U = np.linalg.qr(rng.normal(size=(3 * P, P)))[0]
        V = np.linalg.qr(rng.normal(size=(P, P)))[0]
        A = (U * np.logspace(0, -rng.uniform(0, 4), P)) @ V.T
        R = np.linalg.qr(A, mode="r")
        R /= np.linalg.norm(R, axis=0)
        s = np.linalg.svd(R, compute_uv=False)
        if identification._condition_below(R, limit):
            accepted += 1
            assert s[0] / s[-1] <= limit
    assert 50 < accepted < 400  # both outcomes seen


def test_problems_on_one_dataset_share_a_linearisation_only_when_equal() -> None:
    """A second problem on the same dataset at the same point reuses the first's pass (the
    same arrays, read-only); other weights, sigmas or values are passes of their own, and the
    fits are the same as without the sharing."""
    rng = np.random.default_rng(4)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 12)), rng)
    robot = aria()
    x = robot.parameters[robot.identify_mask]
    a = identification._Problem(robot, ds, SIGMA_POS, SIGMA_ROT)
    b = identification._Problem(robot, ds, SIGMA_POS, SIGMA_ROT)
    fa, Ja = a.linearise(x)
    fb, Jb = b.linearise(x.copy())
    assert fa is fb and Ja is Jb and not Ja.flags.writeable
    other = [
        identification._Problem(robot, ds, 2 * SIGMA_POS, SIGMA_ROT),
        identification._Problem(robot, ds, SIGMA_POS, SIGMA_ROT, np.linspace(0.5, 1.0, 12)),
        identification._Problem(robot, Dataset(q=ds.q, T=ds.T), SIGMA_POS, SIGMA_ROT),
    ]
    for p in other:
        assert p.linearise(x)[1] is not Ja
    assert a.linearise(x + 1e-9)[1] is not Ja
    first = identify(robot, ds, "ols")
    identification._SHARED.clear()
    again = identify(robot, ds, "ols")
    assert np.array_equal(first.x, again.x) and first.cost == again.cost


def test_the_kept_passes_and_analyses_never_change_a_fit() -> None:
    """Fits in a row on one dataset (other tool, other mask, other sigmas, position-only data,
    the three methods, a warm start from another fit) equal the same fits with every kept
    linearisation and rank analysis dropped first: the caches of the identification only
    save work."""
    rng = np.random.default_rng(9)
    true = perturbed_aria(rng)
    ds = noisy(Dataset.simulate(true, random_joints(true, rng, 30)), rng)
    points = Dataset(q=ds.q, T=ds.T, has_orientation=False)
    point_robot = aria().with_identify(
        default_identify_mask(aria().links, aria().joint_types, position_only=True,
                              frames=np.r_[aria().base, aria().tool])
    )  # fmt: skip
    robot = aria()
    other_tool = robot.with_tool(np.r_[0.01, -0.02, 0.05, robot.tool[3:]])
    mask = robot.identify_mask.copy()
    mask[np.flatnonzero(mask)[:2]] = False
    fewer = robot.with_identify(mask)
    cases: list[tuple[Robot, Dataset, str, dict[str, Any]]] = [
        (robot, ds, "ols", {}),
        (robot, ds, "opt1", {}),
        (robot, ds, "opt2", {}),
        (other_tool, ds, "ols", {}),
        (fewer, ds, "ols", {}),
        (robot, ds, "ols", {"sigma_pos": 2 * SIGMA_POS}),
        (robot, ds, "opt2", {"robust": True}),
        (point_robot, points, "ols", {}),
    ]
    kept = [identify(r, d, m, **kw) for r, d, m, kw in cases]
    first = kept[0]
    warm = identify(robot, ds, "opt1", structure=robot) if first.success else None
    for (r, d, m, kw), res in zip(cases, kept, strict=True):
        identification._SHARED.clear()
        identification._ANALYSES.clear()
        fresh = identify(r, d, m, **kw)
        assert np.array_equal(res.x, fresh.x), (m, kw)
        assert res.cost == fresh.cost and res.status == fresh.status
        assert res.identifiability.unidentifiable == fresh.identifiability.unidentifiable
    if warm is not None:
        identification._SHARED.clear()
        identification._ANALYSES.clear()
        assert np.array_equal(warm.x, identify(robot, ds, "opt1", structure=robot).x)
