"""Identification (paper sec. 3.3, eq. 19-21; sec. 4.1.3, the OLS / OPT1 / OPT2 solvers):
noise-free recovery, the statistics of the estimates under noise against the Cramer-Rao
bound, unknown base and tool frames, units, named unidentifiable combinations, outliers
and non-convergence."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import perturbed_aria, random_joints
from kincal.dataset import Dataset, read_csv, write_csv
from kincal.errors import IdentifiabilityError
from kincal.fixture import ARIA_TABLE2_SEED, FixtureDesign, aria_table2, reach
from kincal.identification import (
    METHODS,
    CalibrationResult,
    analyze_identifiability,
    bootstrap,
    identify,
    initial_frames,
)
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics
from kincal.model import FRAME_PARAMETERS, Robot
from kincal.quality import assess_fit
from kincal.robots import aria
from kincal.simulation import ManufacturingErrors, perturb_parameters, perturb_poses
from kincal.spatial import exp_so3, pose_error, transform_from_xyz_rpy

#: declared measurement noise (the identify defaults): 0.1 mm, 0.05 deg per axis
SIGMA_POS = 1e-4
SIGMA_ROT = float(np.deg2rad(0.05))
FRAMES = tuple(f"base_{p}" for p in FRAME_PARAMETERS) + tuple(f"tool_{p}" for p in FRAME_PARAMETERS)


# -- helpers ---------------------------------------------------------------------------------
def table2_joints(robot: Robot) -> np.ndarray:
    """Joint values of the 10 fixture slots of paper Table 2 on ``robot`` (one IK branch)."""
    ik = reach(robot, aria_table2())
    assert ik.all_success
    return ik.q


def add_noise(
    ds: Dataset, rng: np.random.Generator, sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
) -> Dataset:  # fmt: skip
    """Gaussian measurement noise: ``p + N(0, sigma_pos^2 I)``, ``exp(N(0, sigma_rot^2 I)) R``
    (a rotation vector in the base frame, the frame of the pose error eq. 16)."""
    T = ds.T.copy()
    N = len(ds)
    T[:, :3, 3] += rng.normal(0.0, sigma_pos, (N, 3))
    T[:, :3, :3] = exp_so3(rng.normal(0.0, sigma_rot, (N, 3))) @ T[:, :3, :3]
    return Dataset(q=ds.q, T=T, has_orientation=ds.has_orientation, ids=ds.ids)


def working_region_joints(robot: Robot, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random poses in the fixture's working region (paper Fig. 5a: the table in front of
    the arm, the tool pointing down like the Table 2 slots), reached by IK on ``robot``."""
    xyz = rng.uniform([0.10, 0.15, 0.15], [0.55, 0.55, 0.35], (n, 3))
    rpy = np.deg2rad(np.c_[rng.uniform(-170, -140, n), rng.uniform(-15, 15, n),
                           rng.uniform(-15, 15, n)])  # fmt: skip
    design = FixtureDesign(poses=transform_from_xyz_rpy(xyz, rpy), seed=ARIA_TABLE2_SEED)
    ik = reach(robot, design)
    return ik.q[ik.success]


def max_pose_error(robot: Robot, ds: Dataset) -> float:
    return float(np.max(np.abs(pose_error(ds.T, forward_kinematics(robot, ds.q)))))


def true_values(true: Robot, model: Robot) -> np.ndarray:
    """The true values of ``model``'s identified parameters."""
    return true.parameters[model.identify_mask]


def crb_std(true: Robot, q: np.ndarray) -> np.ndarray:
    """Square roots of the diagonal of the Cramer-Rao bound ``(J^T W J)^-1`` at the truth,
    ``W = diag(1/sigma_pos^2 (x3), 1/sigma_rot^2 (x3))`` per pose, J from eq. 12-13."""
    J = identification_jacobian(true, q)  # (N, 6, P)
    w = np.array([SIGMA_POS**-2] * 3 + [SIGMA_ROT**-2] * 3)
    fisher = np.einsum("kip,i,kiq->pq", J, w, J)
    return np.sqrt(np.diag(np.linalg.inv(fisher)))


def frames_case(seed: int, n_random: int) -> tuple[Robot, Dataset, Robot]:
    """A virtual ARIA measured in a camera frame 2 m away with an arbitrary rotation and an
    unknown tool offset; poses: Table 2 plus ``n_random`` random joint vectors. Returns the
    truth, the noise-free data, and the nominal model identifying the 24 + 12 frame
    parameters."""
    rng = np.random.default_rng(seed)
    true = perturbed_aria(rng)
    q = np.vstack([table2_joints(true), random_joints(true, rng, n_random)])
    u = rng.normal(size=3)
    base = np.r_[2.0 * u / np.linalg.norm(u), rng.uniform(-np.pi, np.pi, 3)]
    tool = np.r_[rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.5, 0.5, 3)]
    true = true.with_base(base).with_tool(tool)
    model = aria()
    model = model.with_identify([*model.identified_names, *FRAMES])
    return true, Dataset.simulate(true, q), model


# -- 1. noise-free recovery ------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_noise_free_table2_all_methods_recover_the_24_parameters(seed: int) -> None:
    """Paper sec. 4.1.2 (first method) and 4.1.3: a virtual ARIA perturbed by up to 5 mm /
    5 deg, measured without noise at the 10 fixture poses of Table 2; OLS, OPT1 and OPT2
    each recover the 24 parameters to 1e-9 (m, rad) and agree with each other to 1e-9."""
    rng = np.random.default_rng(seed)
    true = perturbed_aria(rng)
    ds = Dataset.simulate(true, table2_joints(true))
    model = aria()
    x_true = true_values(true, model)
    assert np.max(np.abs(x_true - model.parameters[model.identify_mask])) > 1e-3
    results = {m: identify(model, ds, m) for m in METHODS}
    for m, r in results.items():
        assert r.success, f"{m}: {r.message}"
        assert r.status == "converged" and r.dropped == ()
        assert len(r.names) == 24 and r.identifiability.rank == 24
        np.testing.assert_allclose(r.x, x_true, rtol=0, atol=1e-9, err_msg=m)
        assert max_pose_error(r.robot, ds) < 1e-9
        assert r.outliers == ()
        # the calibrated model carries the identified values, the nominal one is untouched
        np.testing.assert_array_equal(r.robot.parameters[model.identify_mask], r.x)
        assert r.nominal is model
    for m in ("opt1", "opt2"):
        np.testing.assert_allclose(results[m].x, results["ols"].x, rtol=0, atol=1e-9)


def test_nominal_data_are_a_fixed_point() -> None:
    """Data measured on the nominal model itself: every method returns the nominal values."""
    model = aria()
    ds = Dataset.simulate(model, table2_joints(model))
    for m in METHODS:
        r = identify(model, ds, m)
        assert r.success, f"{m}: {r.message}"
        np.testing.assert_allclose(r.x, model.parameters[model.identify_mask], atol=1e-12)
        assert r.cost_before < 1e-18 and r.cost < 1e-18


def test_row_order_does_not_matter() -> None:
    """The estimate is a function of the set of poses: permuting the rows changes it by
    less than 1e-12 (batch results equal per-pose results, house style)."""
    rng = np.random.default_rng(21)
    true = perturbed_aria(rng)
    ds = add_noise(Dataset.simulate(true, table2_joints(true)), rng)
    a = identify(aria(), ds)
    b = identify(aria(), ds.subset(rng.permutation(len(ds))))
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.standard_errors, b.standard_errors, rtol=1e-9)


def test_result_is_frozen_and_json_ready() -> None:
    """CalibrationResult is a frozen record; to_dict() is JSON without NaN, in SI units, with
    one named entry per parameter."""
    rng = np.random.default_rng(22)
    true = perturbed_aria(rng)
    ds = add_noise(Dataset.simulate(true, table2_joints(true)), rng)
    r = identify(aria(), ds)
    assert isinstance(r, CalibrationResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.success = False  # type: ignore[misc]
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert [p["name"] for p in d["parameters"]] == list(aria().identified_names)
    assert d["identifiability"]["rank"] == 24
    assert d["status"] == "converged" and d["success"] is True
    assert d["residuals_after"]["position_m"]["rms"] < d["residuals_before"]["position_m"]["rms"]


def test_bad_method_is_rejected() -> None:
    """An unknown method name is a ValueError naming the accepted ones."""
    model = aria()
    ds = Dataset.simulate(model, table2_joints(model))
    with pytest.raises(ValueError, match="ols, opt1, opt2"):
        identify(model, ds, "lm")  # type: ignore[arg-type]


def bounded_a2_case() -> tuple[Robot, Dataset, np.ndarray, np.ndarray, float]:
    """Noise-free Table 2 data; OPT1 intervals nominal +- 10 mm / 10 deg except a2, whose
    interval [a2_true + 1 mm, a2_true + 2 mm] excludes the truth; start a2 inside it."""
    rng = np.random.default_rng(23)
    true = perturbed_aria(rng)
    ds = Dataset.simulate(true, table2_joints(true))
    model = aria()
    x0 = model.parameters[model.identify_mask]
    span = np.where(model.is_length[model.identify_mask], 0.01, np.deg2rad(10))
    lo, hi = x0 - span, x0 + span
    k = model.identified_names.index("a2")
    a2_true = true.parameter("a2")
    lo[k], hi[k] = a2_true + 1e-3, a2_true + 2e-3
    return model.with_parameters({"a2": a2_true + 1.5e-3}), ds, lo, hi, a2_true


def test_opt1_respects_its_bounds() -> None:
    """OPT1 (paper sec. 4.1.3: fmincon with prior intervals of the parameters): with an
    interval that excludes the true a2, every estimate stays inside its interval and a2 ends
    on the bound nearest the truth."""
    model, ds, lo, hi, a2_true = bounded_a2_case()
    r = identify(model, ds, "opt1", bounds=(lo, hi))
    assert np.all(r.x >= lo - 1e-12) and np.all(r.x <= hi + 1e-12)
    assert r.x[model.identified_names.index("a2")] == pytest.approx(a2_true + 1e-3, abs=1e-6)


def test_opt1_solution_on_a_bound_is_a_success() -> None:
    """OPT1 converging to the constrained optimum with one bound active is a success (the
    prior interval is the point of OPT1), reported in a few iterations."""
    model, ds, lo, hi, _ = bounded_a2_case()
    r = identify(model, ds, "opt1", bounds=(lo, hi))
    assert r.success, f"{r.status}: {r.message} after {r.iterations} iterations"


# -- 2. noise: standard errors and the Cramer-Rao bound ---------------------------------------
@pytest.mark.slow
def test_noisy_estimates_are_efficient_and_standard_errors_honest() -> None:
    """Gaussian noise at the declared sigmas (0.1 mm, 0.05 deg), K = 1500 seeded trials of OLS
    on the Table 2 poses visited three times (30 poses, so the nonlinearity is negligible):

    * the mean reported standard error is within 15 % of the empirical spread of each of
      the 24 estimates;
    * the empirical spread is within 10 % of the Cramer-Rao bound ``(J^T W J)^-1`` at the
      truth, i.e. the estimator is efficient;
    * the estimates are unbiased (mean within 4 CRB / sqrt(K)) and the variance factor
      ``cost / (m - P)`` averages 1.

    With K trials the relative std of a sample std is ~1/sqrt(2K) = 1.8 %, so the 10 % bound
    is ~5.5 sigma for each parameter (the 15 % bound ~8 sigma): with 24 parameters a correct
    estimator fails it with probability < 1e-6, while a 10 % error in the standard errors or a
    loss of efficiency shows. Measured (this seed): SE ratio 0.983-1.046, spread / CRB
    0.956-1.017."""
    K = 1500
    rng = np.random.default_rng(20240611)
    true = perturbed_aria(rng)
    q = np.tile(table2_joints(true), (3, 1))
    clean = Dataset.simulate(true, q)
    model = aria()
    x_true = true_values(true, model)
    crb = crb_std(true, q)
    X = np.empty((K, 24))
    SE = np.empty((K, 24))
    vf = np.empty(K)
    for k in range(K):
        r = identify(model, add_noise(clean, rng), "ols")
        assert r.success, r.message
        X[k], SE[k], vf[k] = r.x, r.standard_errors, r.variance_factor
    spread = X.std(axis=0, ddof=1)
    se_ratio = SE.mean(axis=0) / spread
    crb_ratio = spread / crb
    names = model.identified_names
    report = ", ".join(
        f"{n} {a:.3f}/{b:.3f}" for n, a, b in zip(names, se_ratio, crb_ratio, strict=True)
    )
    print(
        f"SE ratio {se_ratio.min():.3f}-{se_ratio.max():.3f}, spread/CRB {crb_ratio.min():.3f}-{crb_ratio.max():.3f}"
    )
    assert np.all(np.abs(se_ratio - 1) < 0.15), report
    assert np.all(np.abs(crb_ratio - 1) < 0.10), report
    bias = (X.mean(axis=0) - x_true) / (crb / np.sqrt(K))
    assert np.all(np.abs(bias) < 4.0), bias
    dof = 6 * len(q) - 24
    assert abs(vf.mean() - 1.0) < 4 * np.sqrt(2.0 / (dof * K))


def test_standard_errors_scale_with_the_declared_noise() -> None:
    """The standard errors come from the residual variance: doubling the noise doubles them
    (within the sampling spread of the variance factor), and declaring a different sigma
    does not change them (the variance factor compensates)."""
    rng = np.random.default_rng(24)
    true = perturbed_aria(rng)
    clean = Dataset.simulate(true, np.tile(table2_joints(true), (3, 1)))
    noise = rng.standard_normal((len(clean), 6))

    def with_noise(f: float) -> Dataset:
        T = clean.T.copy()
        T[:, :3, 3] += f * SIGMA_POS * noise[:, :3]
        T[:, :3, :3] = exp_so3(f * SIGMA_ROT * noise[:, 3:]) @ T[:, :3, :3]
        return Dataset(q=clean.q, T=T)

    r1 = identify(aria(), with_noise(1.0))
    r2 = identify(aria(), with_noise(2.0))
    np.testing.assert_allclose(r2.standard_errors / r1.standard_errors, 2.0, rtol=0.02)
    assert r2.variance_factor == pytest.approx(4 * r1.variance_factor, rel=0.02)
    r3 = identify(aria(), with_noise(1.0), sigma_pos=3 * SIGMA_POS, sigma_rot=3 * SIGMA_ROT)
    np.testing.assert_allclose(r3.standard_errors, r1.standard_errors, rtol=1e-6)
    np.testing.assert_allclose(r3.x, r1.x, rtol=0, atol=1e-12)
    assert r3.variance_factor == pytest.approx(r1.variance_factor / 9, rel=1e-6)


# -- 3. unknown base and tool frames ---------------------------------------------------------
def test_unknown_base_and_tool_name_the_redundant_combinations() -> None:
    """Data in a camera frame 2 m away, arbitrarily rotated, and an unknown tool: identifying
    base_* and tool_* beside the 24 link parameters raises IdentifiabilityError before
    solving, naming each redundant combination (tool_z with d6, tool_x with a6, base_rz with
    theta1, base_z with d1; the tool rotation with theta6 / alpha6)."""
    _, ds, model = frames_case(1, n_random=20)
    with pytest.raises(IdentifiabilityError) as info:
        identify(model, ds)
    msg = str(info.value)
    assert "6 parameter(s) not identifiable" in msg and "rank 30 of 36" in msg
    assert "d6 and tool_z cannot be separated: only d6 + tool_z is identifiable" in msg
    assert "a6 and tool_x cannot be separated: only a6 + tool_x is identifiable" in msg
    combos = dict(zip(info.value.identifiability.unidentifiable,  # type: ignore[attr-defined]
                      info.value.identifiability.combinations, strict=True))  # type: ignore[attr-defined]  # fmt: skip
    # the frames are kept; the link parameters they absorb are the ones named
    assert set(combos) == {"theta1", "d1", "theta6", "d6", "a6", "alpha6"}
    assert "base_rz" in combos["theta1"]
    assert "base_" in combos["d1"]
    assert "tool_rz" in combos["theta6"]
    assert "tool_rx" in combos["alpha6"]
    # analyze_identifiability says the same at the closed-form start
    a = analyze_identifiability(initial_frames(model, ds), ds)
    assert a.unidentifiable == tuple(combos)


def test_initial_frames_closed_form_is_close() -> None:
    """The closed-form start (Kabsch base, least-squares tool) puts the model within a few cm
    / a few degrees of data measured 2 m away in a rotated frame, starting from identity."""
    _, ds, model = frames_case(2, n_random=20)
    e0 = pose_error(ds.T, forward_kinematics(model, ds.q))
    start = initial_frames(model, ds)
    e = pose_error(ds.T, forward_kinematics(start, ds.q))
    assert np.max(np.linalg.norm(e0[:, :3], axis=1)) > 1.0
    assert np.max(np.linalg.norm(e[:, :3], axis=1)) < 0.15
    assert np.max(np.linalg.norm(e[:, 3:], axis=1)) < np.deg2rad(20)


@pytest.mark.parametrize(
    ("method", "seed"),
    [
        ("ols", 1),
        ("ols", 2),
        ("ols", 3),
        ("opt2", 1),
        ("opt2", 2),
        ("opt2", 3),
        ("opt1", 1),
        ("opt1", 2),
        ("ols", 0),
        ("opt2", 0),
    ],
)
def test_unknown_base_and_tool_drop_unidentifiable_converges(method: str, seed: int) -> None:
    """With drop_unidentifiable=True the same problem converges from the closed-form start,
    the dropped parameters are recorded (result and JSON), the calibrated model reproduces
    the noise-free data to 1e-9, and the link parameters of links 2-5 (not confounded with
    any frame) equal the truth to 1e-9. The frames are kept and the link parameters they
    absorb exactly (theta1, d1 into the base; theta6, d6, a6, alpha6 into the tool) are held
    at nominal."""
    true, ds, model = frames_case(seed, n_random=20)
    r = identify(model, ds, method, drop_unidentifiable=True)  # type: ignore[arg-type]
    assert r.success, f"{method}: {r.status}: {r.message}"
    assert r.dropped == ("theta1", "d1", "theta6", "d6", "a6", "alpha6")
    for n in r.dropped:
        assert r.robot.parameter(n) == model.parameter(n)
    assert r.to_dict()["dropped"] == list(r.dropped)
    assert not set(r.dropped) & set(r.names) and len(r.names) == 30
    assert r.identifiability.rank == 30
    assert max_pose_error(r.robot, ds) < 1e-9
    inner = [n for n in r.names if n[-1] in "2345" and not n.startswith(("base", "tool"))]
    assert len(inner) == 16
    for n in inner:
        assert r.robot.parameter(n) == pytest.approx(true.parameter(n), abs=1e-9), n


def test_rank_deficient_solution_is_not_reported_as_success() -> None:
    """House style: a tiny cost or success=True never overrides a rank deficiency. On the 10
    Table 2 poses alone (all rolled about the base x axis) base and tool cannot all be
    separated from the links; whatever identify returns, success=True must come with a full
    rank Jacobian at the solution."""
    _, ds, model = frames_case(3, n_random=0)
    r = identify(model, ds, "opt2", drop_unidentifiable=True)
    at_solution = analyze_identifiability(r.robot.with_identify(r.names), ds)
    assert not (r.success and at_solution.deficient), at_solution.message()


# -- 4. units ---------------------------------------------------------------------------------
def test_same_data_in_m_rad_and_mm_deg_give_the_same_parameters(tmp_path: Path) -> None:
    """The same noisy measurements written as m/rad, as mm/deg and with quaternions give the
    same identified parameters and standard errors to 1e-9 relative (OLS, whose Gauss-Newton
    iteration runs to the roundoff floor). OPT1 (trust-constr) and OPT2 (MINPACK) stop
    ~1e-9 m / rad short of the optimum by their own tolerances, so for them the three agree to
    1e-4 standard errors."""
    rng = np.random.default_rng(41)
    true = perturbed_aria(rng)
    ds = add_noise(Dataset.simulate(true, table2_joints(true)), rng)
    write_csv(tmp_path / "si.csv", ds, true)
    write_csv(tmp_path / "mmdeg.csv", ds, true, degrees=True, mm=True)
    write_csv(tmp_path / "quat.csv", ds, true, orientation="quat")
    assert "q1_deg" in (tmp_path / "mmdeg.csv").read_text().splitlines()[0]
    sets = [read_csv(tmp_path / f, aria()) for f in ("si.csv", "mmdeg.csv", "quat.csv")]
    for m in METHODS:
        ref, *others = [identify(aria(), d, m) for d in sets]
        assert ref.success
        for o in others:
            assert o.success
            if m == "ols":
                np.testing.assert_allclose(o.x, ref.x, rtol=1e-9, atol=1e-15)
                np.testing.assert_allclose(o.standard_errors, ref.standard_errors, rtol=1e-9)
            else:
                assert np.max(np.abs(o.x - ref.x) / ref.standard_errors) < 1e-4, m
                np.testing.assert_allclose(o.standard_errors, ref.standard_errors, rtol=1e-6)


# -- 5. named unidentifiable combination -------------------------------------------------------
def test_d2_beside_d3_is_unidentifiable_by_name() -> None:
    """Joint axes 2 and 3 of ARIA are parallel (paper sec. 3.1, Table 1: alpha2 = 0): d2 and d3
    only act through their sum, so identifying d2 beside d3 raises before solving with the
    message "only d2 + d3 is identifiable". Dropping keeps the model's own choice (d3 in the
    default mask, beta2 instead of d2, sec. 5.2) and holds d2 at nominal."""
    rng = np.random.default_rng(51)
    true = perturbed_aria(rng)
    ds = Dataset.simulate(true, table2_joints(true))
    model = aria()
    model = model.with_identify([*model.identified_names, "d2"])
    with pytest.raises(IdentifiabilityError, match=r"only d2 \+ d3 is identifiable") as info:
        identify(model, ds)
    assert "rank 24 of 25" in str(info.value)
    ident = info.value.identifiability  # type: ignore[attr-defined]
    assert ident.unidentifiable == ("d2",)
    assert analyze_identifiability(model, ds).unidentifiable == ("d2",)
    r = identify(model, ds, drop_unidentifiable=True)
    assert r.success and r.dropped == ("d2",) and "d2" not in r.names
    assert max_pose_error(r.robot, ds) < 1e-9
    # d2 stays nominal and d3 takes the sum (to first order: the true alpha2, beta2 of a few
    # degrees tilt axis 3 slightly, and the other parameters absorb the rest)
    assert r.robot.parameter("d2") == aria().parameter("d2")
    assert r.robot.parameter("d2") + r.robot.parameter("d3") == pytest.approx(
        true.parameter("d2") + true.parameter("d3"), abs=1e-6
    )


def test_too_few_poses_is_unidentifiable() -> None:
    """Three poses give 18 residuals for 24 parameters: IdentifiabilityError, not a fit."""
    rng = np.random.default_rng(52)
    true = perturbed_aria(rng)
    ds = Dataset.simulate(true, table2_joints(true)[:3])
    with pytest.raises(IdentifiabilityError, match="rank 18 of 24"):
        identify(aria(), ds)


def test_position_only_names_the_orientation_only_parameters() -> None:
    """Position-only data with the tool point on the joint-6 axis (nominal ARIA, tool =
    flange): theta6 and alpha6 only turn the tool about its own point, so they are named as
    having no effect. At nominal a5 = 0 the tool point also makes theta5 act like a5 (lever
    d6 = 0.202 m) and alpha5 like d5: those pairs are named with their identifiable sums."""
    model = aria()
    full = Dataset.simulate(model, table2_joints(model))
    ds = Dataset(q=full.q, T=full.T, has_orientation=False)
    with pytest.raises(IdentifiabilityError) as info:
        identify(model, ds)
    ident = info.value.identifiability  # type: ignore[attr-defined]
    combos = dict(zip(ident.unidentifiable, ident.combinations, strict=True))
    assert {"theta6", "alpha6"} <= set(combos), ident.message()
    assert "no effect" in combos["theta6"] and "no effect" in combos["alpha6"]
    assert set(combos) <= {"theta6", "alpha6", "a5", "alpha5"}, ident.message()
    assert "4.95 a5" in combos["a5"]  # 1 / d6


# -- 6. outliers -------------------------------------------------------------------------------
def outlier_case(seed: int, tmp_path: Path) -> tuple[Dataset, Dataset, int]:
    """30 random poses in the working region plus Table 2 on a virtual ARIA, noise at the
    declared sigmas, read from CSV; returns (clean, with pose ``k`` moved 10 cm, k)."""
    rng = np.random.default_rng(seed)
    true = perturbed_aria(rng)
    q = np.vstack([table2_joints(true), working_region_joints(true, rng, 30)])
    assert len(q) >= 38
    noisy = add_noise(Dataset.simulate(true, q), rng)
    k = int(rng.integers(len(q)))
    T = noisy.T.copy()
    u = rng.normal(size=3)
    T[k, :3, 3] += 0.10 * u / np.linalg.norm(u)
    write_csv(tmp_path / "clean.csv", noisy, true)
    write_csv(tmp_path / "outlier.csv", Dataset(q=q, T=T), true)
    return read_csv(tmp_path / "clean.csv", aria()), read_csv(tmp_path / "outlier.csv", aria()), k


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_outlier_is_named_by_its_csv_line_and_robust_refit_recovers(
    seed: int, tmp_path: Path
) -> None:
    """One pose moved 10 cm (1000 sigma) among 40: the fit names its CSV line in
    ``outlier_labels`` (the data row k is line k + 2: the header is line 1) and leaves it out
    of the fit it reports (issue 14: a named outlier kept in the fit was a silent error), so
    that fit lands within 3 standard errors of the clean one; the clean data flag nothing; the
    robust refit (robust=True) down-weights exactly that row and lands there too."""
    clean, dirty, k = outlier_case(seed, tmp_path)
    line = f"line {k + 2}"
    rc = identify(aria(), clean)
    assert rc.success and rc.outliers == ()
    r = identify(aria(), dirty)
    assert k in r.outliers
    assert any(lab.startswith(line + ",") for lab in r.outlier_labels), r.outlier_labels
    assert any(line in w for w in r.warnings)
    rr = identify(aria(), dirty, robust=True)
    assert rr.success, rr.message
    assert rr.outliers == (k,) and rr.outlier_labels[0].startswith(line + ",")
    assert rr.row_weights[k] < 1e-3 and np.all(np.delete(rr.row_weights, k) > 0.5)
    z_robust = np.abs(rr.x - rc.x) / rc.standard_errors
    z_plain = np.abs(r.x - rc.x) / rc.standard_errors
    assert np.max(z_robust) < 3.0, z_robust
    assert r.row_weights[k] == 0.0 and np.all(np.delete(r.row_weights, k) == 1.0)
    assert r.dof == rc.dof - 6
    assert np.max(z_plain) < 3.0, z_plain


def test_robust_fit_on_clean_data_changes_nothing_much() -> None:
    """robust=True on data without outliers keeps every row (weights > 0.5, none named) and
    lands within 0.2 standard errors of the plain fit."""
    rng = np.random.default_rng(61)
    true = perturbed_aria(rng)
    q = np.vstack([table2_joints(true), working_region_joints(true, rng, 30)])
    ds = add_noise(Dataset.simulate(true, q), rng)
    plain = identify(aria(), ds)
    rob = identify(aria(), ds, robust=True)
    assert rob.success and rob.outliers == () and np.all(rob.row_weights > 0.5)
    assert np.max(np.abs(rob.x - plain.x) / plain.standard_errors) < 0.2


def test_single_outlier_is_the_only_row_named(tmp_path: Path) -> None:
    """Without robust=True the report names only the moved pose, not good poses whose
    residuals the outlier's pull has inflated."""
    _, dirty, k = outlier_case(0, tmp_path)
    assert identify(aria(), dirty).outliers == (k,)


# -- 7. non-convergence ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "method",
    [
        "ols",
        "opt1",
        "opt2",
    ],
)
def test_iteration_limit_gives_success_false(method: str) -> None:
    """max_iter=1 on perturbed data: not converging is a result with success=False, status
    "max_iterations" and a message saying so (not an exception), with every field filled."""
    rng = np.random.default_rng(71)
    true = perturbed_aria(rng)
    ds = add_noise(Dataset.simulate(true, table2_joints(true)), rng)
    r = identify(aria(), ds, method, max_iter=1)  # type: ignore[arg-type]
    assert not r.success
    assert r.status == "max_iterations"
    assert r.message == "iteration limit reached (1) before convergence"
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.errors))
    assert r.to_dict()["success"] is False


def test_first_order_check_catches_a_premature_stop() -> None:
    """A huge step tolerance makes OLS stop after its first step; the first-order check (one
    more Gauss-Newton step still lowers the cost) turns that into success=False."""
    rng = np.random.default_rng(72)
    true = perturbed_aria(rng)
    ds = Dataset.simulate(true, table2_joints(true))
    r = identify(aria(), ds, "ols", xtol=1e3)
    assert not r.success
    assert r.status == "not_converged"
    assert "not converged" in r.message


def test_ols_step_control_reaches_the_optimum_from_far() -> None:
    """A virtual ARIA 150 mm / 60 deg off nominal (30 times the sec. 2.4 tolerances): the plain
    Gauss-Newton of OLS used to stop rank deficient at a cost of 1e8; with step control it
    reaches the optimum Levenberg-Marquardt (OPT2) finds, to 1e-9 of the cost."""
    nominal = aria()
    rng = np.random.default_rng(4)
    true = perturb_parameters(nominal, ManufacturingErrors(length=0.15, angle=np.deg2rad(60)), rng)
    lo, hi = nominal.limits[:, 0], nominal.limits[:, 1]
    q = rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5), (30, 6))
    T = perturb_poses(forward_kinematics(true, q), 1e-4, np.deg2rad(0.05), rng)
    ds = Dataset(q=q, T=T)
    ols = identify(nominal, ds, "ols", detect_outliers=False)
    lm = identify(nominal, ds, "opt2", detect_outliers=False)
    assert ols.success and lm.success
    assert ols.cost == pytest.approx(lm.cost, rel=1e-9)
    np.testing.assert_allclose(ols.x, lm.x, rtol=0, atol=1e-7)


def _corrupted(fraction: float, seed: int) -> tuple[Dataset, Dataset, np.ndarray]:
    """40 noisy poses of a virtual ARIA, and the same with ``fraction`` of them moved 5-10 cm
    (a marker relabelling moves the measured body origin by a marker spacing)."""
    rng = np.random.default_rng(seed)
    true = perturbed_aria(rng)
    q = random_joints(aria(), rng, 40)
    clean = Dataset.simulate(true, q)
    T = perturb_poses(clean.T, 1e-4, np.deg2rad(0.05), rng)
    clean = Dataset(q=q, T=T.copy())
    bad = np.sort(rng.choice(40, round(fraction * 40), replace=False))
    u = rng.normal(size=(bad.size, 3))
    T[bad, :3, 3] += rng.uniform(0.05, 0.1, (bad.size, 1)) * u / np.linalg.norm(u, axis=1)[:, None]
    return clean, Dataset(q=q, T=T), bad


def test_a_third_of_bad_rows_hands_the_fit_to_the_robust_one() -> None:
    """35 % of the rows moved 5-10 cm: the outlier elimination reaches its 30 % cap, the robust
    fit takes over, names exactly the bad rows and lands within 3 standard errors of the clean
    fit (issue 14: the plain fit used to report "converged" at 51 mm RMS)."""
    clean, dirty, bad = _corrupted(0.35, 11)
    rc = identify(aria(), clean)
    r = identify(aria(), dirty)
    assert r.success, r.message
    assert set(r.outliers) == set(bad.tolist())
    assert any("robust fit was used" in w for w in r.warnings)
    assert np.max(np.abs(r.x - rc.x) / rc.standard_errors) < 3.0


def test_bad_rows_that_cannot_be_told_from_good_ones_are_refused() -> None:
    """60 % of the rows moved: no fit can say which rows are right. The robust fit finds no
    consistent majority (it down-weights none of them), and the fit-quality gate refuses the
    result as ``poor_fit`` (chi-square per degree of freedom in the tens of thousands) instead
    of a silent "converged"."""
    _, dirty, _ = _corrupted(0.6, 12)
    r = identify(aria(), dirty, robust=True)
    quality = assess_fit(r)
    assert not (r.success and quality.ok)
    assert quality.status == "poor_fit" and r.variance_factor > 1e3


def test_bootstrap_draws_only_the_rows_the_fit_keeps(tmp_path: Path) -> None:
    """A 10 cm outlier among 40 poses is left out of the fit; the pose bootstrap draws from the
    rows the fit keeps, so its spread matches the scaled standard errors (it was 3-6 times
    larger with the outlier drawn back in)."""
    _, dirty, k = outlier_case(0, tmp_path)
    res = identify(aria(), dirty)
    assert res.row_weights[k] == 0.0
    boot = bootstrap(aria(), dirty, "ols", resamples=40, rng=5)
    ratio = boot.standard_errors / res.standard_errors
    assert boot.failed == 0
    assert 0.5 < float(np.median(ratio)) < 1.5, ratio
