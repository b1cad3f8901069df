"""Joint compliance under gravity (kincal.compliance, issue 13): the gravity torques against the
potential energy, the deflected forward and inverse kinematics, the compliance and geometric
Jacobian columns against central differences, the model file keys, and the identification of
geometry + compliance on a virtual ARIA (noise-free recovery, efficiency against the
Cramer-Rao bound, the named unidentifiable cases)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from conftest import perturbed_aria, random_joints, random_robot
from kincal.cli import app
from kincal.compliance import (
    coms_on_segments,
    deflected_joints,
    gravity_torques,
    loaded_joints,
    parameter_frames,
    rigid_frames,
    torque_derivatives,
)
from kincal.dataset import Dataset, dataset_to_csv_text
from kincal.errors import IdentifiabilityError, InputError
from kincal.identification import METHODS, analyze_identifiability, identify
from kincal.io.export import compliance_table, compliance_table_path, export_robot
from kincal.io.model_file import dumps_robot, loads_robot, robot_from_dict
from kincal.io.urdf.export import urdf_chain_poses
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics, inverse_kinematics, link_frames
from kincal.model import Robot, identify_mask_from_spec
from kincal.robots import aria
from kincal.simulation import Compliance
from kincal.simulation import gravity_torques as simulation_torques
from kincal.spatial import exp_so3, pose_error

SIGMA_POS = 1e-4
SIGMA_ROT = float(np.deg2rad(0.05))
#: ARIA-like masses [kg] and stiffnesses [N m/rad] (kincal.simulation.Compliance.aria)
ARIA_MASSES = np.array([1.0, 1.5, 0.8, 1.0, 0.5, 0.3])
ARIA_COMPLIANCE = 1.0 / np.array([1.5e4, 1.2e4, 1.0e4, 4.0e3, 4.0e3, 2.0e3])


# -- helpers ---------------------------------------------------------------------------------
def with_random_masses(robot: Robot, rng: np.random.Generator, *, c: bool = True) -> Robot:
    """``robot`` with random link masses, centres of mass, payload, gravity and compliances."""
    n = robot.n_joints
    comp = rng.uniform(1e-4, 1e-3, n) * np.where(robot.revolute, 1.0, 1e-2) if c else None
    return dataclasses.replace(
        robot, masses=rng.uniform(0.3, 3.0, n), coms=rng.normal(0.0, 0.1, (n, 3)),
        payload_mass=0.7, payload_com=rng.normal(0.0, 0.05, 3),
        gravity=rng.normal(0.0, 1.0, 3) * 5.0, compliance=comp,
    )  # fmt: skip


def compliant_aria(rng: np.random.Generator, *, geometry: Robot | None = None) -> Robot:
    """ARIA (or ``geometry``) with ARIA-like masses, centres of mass a few cm off the link
    frames' origins, a 0.3 kg probe 5 cm down the tool axis and the compliances of
    ``Compliance.aria`` (stiffness 1.5e4 .. 2e3 N m/rad)."""
    base = aria() if geometry is None else geometry
    return dataclasses.replace(
        base, masses=ARIA_MASSES, coms=rng.uniform(-0.05, 0.05, (6, 3)), payload_mass=0.3,
        payload_com=np.array([0.01, 0.0, 0.05]), compliance=ARIA_COMPLIANCE,
    )  # fmt: skip


def central_jacobian(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Central differences (N, 6, P) of forward_kinematics over the full parameter vector
    (rotations differenced on the manifold by pose_error)."""
    p0 = robot.parameters
    out = np.empty((q.shape[0], 6, p0.size))
    for j in range(p0.size):
        h = 1e-7 if robot.is_compliance[j] else 1e-6 * max(1.0, abs(p0[j]))
        a, b = p0.copy(), p0.copy()
        a[j] += h
        b[j] -= h
        Ta = forward_kinematics(robot.with_parameters(a), q)
        Tb = forward_kinematics(robot.with_parameters(b), q)
        out[:, :, j] = pose_error(Ta, Tb) / (2 * h)
    return out


def potential_torques(robot: Robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Gravity torques as ``tau_i = d/dq_i sum_k m_k g . p_k(q)`` (minus the derivative of the
    potential energy), by central differences over explicitly placed centres of mass."""

    def work(qq: np.ndarray) -> np.ndarray:
        F = link_frames(robot, qq, deflection=False)
        tool = F[:, -1] @ robot.T_n_tool
        assert robot.masses is not None and robot.coms is not None
        total = np.zeros(qq.shape[0])
        for k in range(robot.n_joints):
            p = F[:, k + 1, :3, :3] @ robot.coms[k] + F[:, k + 1, :3, 3]
            total += robot.masses[k] * (p @ robot.gravity)
        p = tool[:, :3, :3] @ robot.payload_com + tool[:, :3, 3]
        return total + robot.payload_mass * (p @ robot.gravity)

    out = np.empty_like(q)
    for i in range(robot.n_joints):
        dq = np.zeros(robot.n_joints)
        dq[i] = h
        out[:, i] = (work(q + dq) - work(q - dq)) / (2 * h)
    return out


def add_noise(ds: Dataset, rng: np.random.Generator) -> Dataset:
    """Gaussian measurement noise at SIGMA_POS / SIGMA_ROT (rotation vector, base frame)."""
    T = ds.T.copy()
    N = len(ds)
    T[:, :3, 3] += rng.normal(0.0, SIGMA_POS, (N, 3))
    T[:, :3, :3] = exp_so3(rng.normal(0.0, SIGMA_ROT, (N, 3))) @ T[:, :3, :3]
    return Dataset(q=ds.q, T=T)


def compliance_case(seed: int, n_poses: int) -> tuple[Robot, Robot, np.ndarray]:
    """A virtual ARIA with compliance: the truth (geometry perturbed by up to 5 mm / 5 deg,
    ARIA-like compliances), the nominal model (Table 1 geometry, the true masses, c = 0)
    identifying the 24 geometric parameters and the compliances of the loaded joints, and
    ``n_poses`` random joint vectors."""
    rng = np.random.default_rng(seed)
    true = compliant_aria(rng, geometry=perturbed_aria(rng))
    nominal = dataclasses.replace(true, links=aria().links, compliance=np.zeros(6))
    loaded = loaded_joints(nominal)
    names = [*aria().identified_names, *(f"c{i + 1}" for i in range(6) if loaded[i])]
    return true, nominal.with_identify(names), random_joints(true, rng, n_poses)


# -- the model ---------------------------------------------------------------------------------
def test_robot_without_masses_is_unchanged() -> None:
    """A robot without masses has 5 n + 12 parameters with the same names, no compliance, and
    its model file has none of the new keys; with masses it gains c1 .. cn (not identified by
    default) and 6 n + 12 parameters."""
    r = aria()
    assert r.n_parameters == 42 and r.parameter_names[-1] == "tool_rz"
    assert not r.has_masses and not r.deflects and r.compliance is None
    text = dumps_robot(r)
    assert all(k not in text for k in ("mass", "payload", "gravity", "compliance"))
    m = dataclasses.replace(r, masses=ARIA_MASSES)
    assert m.n_parameters == 48 and m.parameter_names[42:] == tuple(f"c{i}" for i in range(1, 7))
    assert not m.identify_mask[42:].any() and m.identified_names == r.identified_names
    assert not m.deflects
    np.testing.assert_array_equal(m.parameters[:42], r.parameters)


def test_masses_are_checked() -> None:
    """Bad mass inputs are refused with the argument named: a negative mass, coms, a payload
    or compliances without masses, a wrong shape."""
    r = aria()
    with pytest.raises(ValueError, match="masses"):
        dataclasses.replace(r, masses=-ARIA_MASSES)
    with pytest.raises(ValueError, match="coms: needs the link masses"):
        dataclasses.replace(r, coms=np.zeros((6, 3)))
    with pytest.raises(ValueError, match="payload_mass: needs"):
        dataclasses.replace(r, payload_mass=1.0)
    with pytest.raises(ValueError, match="compliance: expected shape"):
        dataclasses.replace(r, masses=ARIA_MASSES, compliance=np.zeros(5))


def test_identify_spec_names_compliances() -> None:
    """``+c3`` identifies c3 in the ``--identify`` syntax; ``+tool`` still means the six tool
    parameters only (not the compliances after them); ``c3`` is unknown without masses."""
    m = dataclasses.replace(aria(), masses=ARIA_MASSES)
    mask = identify_mask_from_spec("default+tool+c3", m)
    names = [n for n, k in zip(m.parameter_names, mask, strict=True) if k]
    assert "c3" in names and "c2" not in names and "tool_rz" in names
    assert sum(n.startswith("c") for n in names) == 1
    with pytest.raises(InputError, match="unknown parameter 'c3'"):
        identify_mask_from_spec("default+c3", aria())


def test_model_file_round_trip_with_masses() -> None:
    """The model file carries masses, centres of mass, compliances, payload and gravity, in SI
    and in mm/deg (com in the length unit, compliance always SI), and reads back equal;
    incomplete masses are refused with the key path."""
    rng = np.random.default_rng(3)
    r = compliant_aria(rng).with_identify([*aria().identified_names, "c2", "c3"])
    r = dataclasses.replace(r, gravity=np.array([0.1, -0.2, -9.8]))
    for kw in ({}, {"degrees": True, "mm": True}):
        back = loads_robot(dumps_robot(r, **kw))
        assert back.equals(r, atol=1e-12), kw
        np.testing.assert_allclose(back.joint_compliance, r.joint_compliance, rtol=1e-15)
    text = dumps_robot(r)
    with pytest.raises(InputError, match=r"links\[1\]\.com: needs the link's mass"):
        loads_robot(text.replace("\n  mass: 1.5", "", 1))
    i = text.index("\n  mass: 1.5")
    j = text.index("\n  compliance:", i)
    no_mass = text[:i] + text[text.index("\n", j + 1) :]
    with pytest.raises(InputError, match=r"links\[1\]\.mass: required key is missing"):
        loads_robot(no_mass)
    with pytest.raises(InputError, match="payload"):
        loads_robot(dumps_robot(aria()) + "payload: {mass: 1.0}\n")


# -- torques and deflected kinematics ------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gravity_torques_equal_the_potential_energy_derivative(seed: int) -> None:
    """On random robots (one with a prismatic joint) with random masses, centres of mass,
    payload and gravity direction, ``tau_i`` equals ``d/dq_i sum m_k g . p_k`` by central
    differences (1e-7 relative), and the module's own frames equal ``link_frames``."""
    rng = np.random.default_rng(seed)
    robot = with_random_masses(random_robot(rng, prismatic=seed == 2), rng)
    q = random_joints(robot, rng, 20)
    tau = gravity_torques(robot, q)
    ref = potential_torques(robot, q)
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-7 * np.abs(ref).max())
    F = rigid_frames(robot, q)
    np.testing.assert_allclose(F[:, :-1], link_frames(robot, q, deflection=False), atol=1e-14)
    np.testing.assert_allclose(F[:, -1], forward_kinematics(robot, q, deflection=False),
                               atol=1e-14)  # fmt: skip


def test_gravity_torques_equal_the_simulations() -> None:
    """The study's virtual ARIA (``kincal.simulation.Compliance.aria``, its own torque code)
    and a Robot with the same masses placed by :func:`coms_on_segments` (com offsets and a
    payload off the tool axis added; the simulation's 9.80665 m/s^2) have the same gravity
    torques, to 1e-12 N m."""
    rng = np.random.default_rng(14)
    geometry = perturbed_aria(rng).with_base(np.r_[0.1, -0.2, 0.3, 0.05, -0.04, 0.3])
    geometry = geometry.with_tool(np.r_[0.01, 0.02, 0.1, 0.1, 0.2, 0.3])
    offset = rng.uniform(-0.03, 0.03, (6, 3))
    sim = dataclasses.replace(Compliance.aria(), com_offset=tuple(map(tuple, offset)),
                              payload_com=(0.01, -0.02, 0.04))  # fmt: skip
    robot = dataclasses.replace(
        geometry, masses=np.array(sim.masses),
        coms=coms_on_segments(geometry, sim.com_fraction, offset),
        payload_mass=sim.payload_mass, payload_com=np.array(sim.payload_com),
        compliance=1.0 / np.array(sim.stiffness), gravity=np.array([0.0, 0.0, -sim.gravity]),
    )  # fmt: skip
    q = random_joints(robot, rng, 25)
    np.testing.assert_allclose(gravity_torques(robot, q), simulation_torques(geometry, sim, q),
                               rtol=0, atol=1e-12)  # fmt: skip


def test_forward_kinematics_poses_the_deflected_arm() -> None:
    """forward_kinematics of a compliant robot is the rigid pose at ``q + c * tau(q)``
    (``deflection=False`` the rigid pose at ``q``); with c = 0 it is the rigid pose; the
    deflection of an ARIA-like arm is of the order of a millimetre."""
    rng = np.random.default_rng(4)
    robot = compliant_aria(rng)
    q = random_joints(robot, rng, 30)
    qd = q + robot.joint_compliance * gravity_torques(robot, q)
    np.testing.assert_array_equal(deflected_joints(robot, q), qd)
    np.testing.assert_allclose(forward_kinematics(robot, q), forward_kinematics(aria(), qd),
                               atol=1e-15)  # fmt: skip
    rigid = forward_kinematics(robot, q, deflection=False)
    np.testing.assert_allclose(rigid, forward_kinematics(aria(), q), atol=1e-15)
    shift = np.linalg.norm(forward_kinematics(robot, q)[:, :3, 3] - rigid[:, :3, 3], axis=1)
    assert 1e-4 < shift.max() < 1e-2
    stiff = dataclasses.replace(robot, compliance=np.zeros(6))
    np.testing.assert_array_equal(forward_kinematics(stiff, q), forward_kinematics(aria(), q))


def test_inverse_kinematics_respects_the_deflection() -> None:
    """IK of a compliant ARIA finds the commanded joint values whose deflected pose is the
    target (to 1e-9), not the rigid solution (which misses by the deflection)."""
    rng = np.random.default_rng(5)
    robot = compliant_aria(rng)
    q = random_joints(robot, rng, 10)
    T = forward_kinematics(robot, q)
    ik = inverse_kinematics(robot, T, q + rng.normal(0, 0.05, q.shape))
    assert ik.all_success
    np.testing.assert_allclose(ik.q, q, atol=1e-9)
    assert np.max(np.abs(pose_error(T, forward_kinematics(robot, ik.q)))) < 1e-10
    rigid = inverse_kinematics(aria(), T, q)
    assert np.max(np.abs(rigid.q - q)) > 1e-5


# -- Jacobian --------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_jacobian_columns_match_central_differences(seed: int) -> None:
    """On random robots with random masses (seed 3: a prismatic joint), every column of the
    identification Jacobian (the compliances ``J_q(q_d)[:, i] tau_i`` and the geometric ones,
    whose torques move with the geometry) equals central differences of the deflected forward
    kinematics to 1e-6 relative (to the largest entry of the column)."""
    rng = np.random.default_rng(seed)
    robot = with_random_masses(random_robot(rng, prismatic=seed == 3), rng)
    q = random_joints(robot, rng, 6)
    J = identification_jacobian(robot, q, "all")
    Jn = central_jacobian(robot, q)
    scale = np.maximum(np.abs(Jn).max(axis=(0, 1)), 1e-300)
    rel = np.abs(J - Jn).max(axis=(0, 1)) / scale
    worst = int(np.argmax(rel))
    assert rel.max() < 1e-6, f"{robot.parameter_names[worst]}: {rel.max():.3g}"
    # the torque-derivative term matters: the rigid geometric columns at q_d miss it by far
    # more than the tolerance
    rigid = identification_jacobian(
        aria().with_parameters(robot.parameters[:42]), deflected_joints(robot, q), "all"
    )
    assert np.max(np.abs(rigid - Jn[:, :, :42]) / scale[:42]) > 1e-5
    # named subsets are the same columns
    sub = identification_jacobian(robot, q, ["c2", "theta3", "c5"])
    # (to rounding: the kernels compute only the requested columns, in another order)
    np.testing.assert_allclose(
        sub, J[:, :, [robot.index(n) for n in ("c2", "theta3", "c5")]], rtol=1e-13, atol=1e-15
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_torque_derivatives_in_the_joints_match_central_differences(seed: int) -> None:
    """``d tau / d q`` (the derivative inverse kinematics uses for the deflected arm,
    ``J(q_d) (I + diag(c) d tau / d q)``) from :func:`torque_derivatives` with the joint columns'
    twists equals central differences of :func:`gravity_torques` to 1e-7 of its largest entry
    (seed 1: a prismatic joint)."""
    rng = np.random.default_rng(seed)
    robot = with_random_masses(random_robot(rng, prismatic=seed == 1), rng)
    q = random_joints(robot, rng, 7)
    names = [("theta" if rev else "d") + str(i + 1) for i, rev in enumerate(robot.revolute)]
    cols = np.array([robot.index(nm) for nm in names], dtype=np.int64)
    rigid = dataclasses.replace(robot, compliance=np.zeros(robot.n_joints))
    twists = identification_jacobian(rigid, q, names)
    D = torque_derivatives(robot, q, twists, parameter_frames(robot, cols))
    h = 1e-6
    ref = np.empty_like(D)
    for j in range(robot.n_joints):
        dq = np.zeros(robot.n_joints)
        dq[j] = h
        ref[:, :, j] = (gravity_torques(robot, q + dq) - gravity_torques(robot, q - dq)) / (2 * h)
    np.testing.assert_allclose(D, ref, rtol=0, atol=1e-7 * np.abs(ref).max())


def test_geometric_columns_unchanged_without_compliance() -> None:
    """With masses but c = 0 the geometric columns are the rigid ones and the compliance
    columns are ``J_q[:, i] tau_i``."""
    rng = np.random.default_rng(6)
    robot = with_random_masses(random_robot(rng), rng, c=False)
    q = random_joints(robot, rng, 8)
    J = identification_jacobian(robot, q, "all")
    rigid = aria().with_parameters(robot.parameters[:42])
    np.testing.assert_array_equal(J[:, :, :42], identification_jacobian(rigid, q, "all"))
    tau = gravity_torques(robot, q)
    Jq = identification_jacobian(rigid, q, [f"theta{i}" for i in range(1, 7)])
    np.testing.assert_allclose(J[:, :, 42:], Jq * tau[:, None, :], rtol=0, atol=1e-15)


# -- identification ----------------------------------------------------------------------------
def test_loaded_joints_of_aria() -> None:
    """ARIA's first axis is vertical: gravity never loads joint 1 (its torque is zero to
    rounding), every other joint carries a torque somewhere in its limits."""
    loaded = loaded_joints(compliant_aria(np.random.default_rng(0)))
    assert loaded.tolist() == [False, True, True, True, True, True]


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_geometry_and_compliance_recovered(seed: int) -> None:
    """A virtual ARIA with ARIA-like joint compliances, measured without noise at 40 random
    poses: OLS, OPT1 and OPT2 identifying the 24 geometric parameters and c2 .. c6 from c = 0
    recover every one to 1e-9 (m, rad, rad/(N m)) and fit the data to 1e-9."""
    true, model, q = compliance_case(seed, 40)
    ds = Dataset.simulate(true, q)
    x_true = true.parameters[model.identify_mask]
    assert len(model.identified_names) == 29
    for m in METHODS:
        r = identify(model, ds, m)
        assert r.success, f"{m}: {r.message}"
        assert r.identifiability.rank == 29 and r.dropped == ()
        np.testing.assert_allclose(r.x, x_true, rtol=0, atol=1e-9, err_msg=m)
        assert np.max(np.abs(pose_error(ds.T, forward_kinematics(r.robot, ds.q)))) < 1e-9
        assert r.robot.has_masses and r.robot.deflects


def test_geometry_only_fit_of_a_compliant_arm_leaves_the_deflection() -> None:
    """The same data fitted with the geometry only (compliance not modelled) leave residuals
    far above the 1e-9 of the joint fit: the compliance columns are what absorbs them."""
    true, model, q = compliance_case(0, 40)
    ds = Dataset.simulate(true, q)
    geo = model.with_identify(list(aria().identified_names))
    r = identify(geo, ds, "ols")
    assert np.max(np.abs(pose_error(ds.T, forward_kinematics(r.robot, ds.q)))) > 1e-5


@pytest.mark.slow
def test_noisy_geometry_and_compliance_estimates_are_efficient() -> None:
    """Gaussian noise at the declared sigmas (0.1 mm, 0.05 deg), K = 600 seeded OLS trials
    on 40 fixed random poses, identifying the 24 geometric parameters and c2 .. c6 (as the
    geometric case of test_identification, with fewer trials: a compliant fit costs more):
    the empirical spread of each of the 29 estimates is within 15 % of the Cramer-Rao bound
    ``(J^T W J)^-1`` at the truth (efficient), the reported standard errors within 20 % of the
    spread, the estimates unbiased (mean within 4.5 CRB / sqrt(K)). With K = 600 a sample std
    has a relative spread of 2.9 %, so 15 % is 5.2 sigma (the geometric test's 10 % at
    K = 1500 is 5.5 sigma) and 20 % is 6.9 sigma; a loss of efficiency or a wrong compliance
    column shows."""
    K = 600
    true, model, q = compliance_case(7, 40)
    rng = np.random.default_rng(20261216)
    clean = Dataset.simulate(true, q)
    x_true = true.parameters[model.identify_mask]
    P = x_true.size
    J = identification_jacobian(true.with_identify(model.identify_mask), q)
    w = np.array([SIGMA_POS**-2] * 3 + [SIGMA_ROT**-2] * 3)
    crb = np.sqrt(np.diag(np.linalg.inv(np.einsum("kip,i,kiq->pq", J, w, J))))
    X = np.empty((K, P))
    SE = np.empty((K, P))
    for k in range(K):
        r = identify(model, add_noise(clean, rng), "ols", detect_outliers=False)
        assert r.success, r.message
        X[k], SE[k] = r.x, r.standard_errors
    spread = X.std(axis=0, ddof=1)
    crb_ratio = spread / crb
    se_ratio = SE.mean(axis=0) / spread
    names = model.identified_names
    report = ", ".join(f"{n} {a:.3f}/{b:.3f}" for n, a, b in
                       zip(names, se_ratio, crb_ratio, strict=True))  # fmt: skip
    print(f"spread/CRB {crb_ratio.min():.3f}-{crb_ratio.max():.3f}, SE ratio "
          f"{se_ratio.min():.3f}-{se_ratio.max():.3f}; c: CRB {crb[-5:]}")  # fmt: skip
    assert np.all(np.abs(crb_ratio - 1) < 0.15), report
    assert np.all(np.abs(se_ratio - 1) < 0.20), report
    bias = (X.mean(axis=0) - x_true) / (crb / np.sqrt(K))
    assert np.all(np.abs(bias) < 4.5), bias


def test_compliance_with_a_constant_torque_is_named_unidentifiable() -> None:
    """Poses that move only ARIA's vertical joint 1 keep every other joint's gravity torque
    constant, so ``c2 tau_2`` is a constant offset of joint 2: the identifiability analysis
    names c2 (not theta2: the compliances give way to the geometry) and the combination with
    theta2, and identify refuses the fit naming it."""
    rng = np.random.default_rng(8)
    true, model, _ = compliance_case(8, 1)
    q = np.tile(random_joints(true, rng, 1), (30, 1))
    q[:, 0] = np.linspace(-3.0, 3.0, 30)
    tau = gravity_torques(true, q)
    assert np.ptp(tau[:, 1]) < 1e-9 * np.abs(tau[:, 1]).max()
    model = model.with_identify(["theta2", "a2", "alpha2", "c2"])
    ds = Dataset.simulate(true, q)
    ident = analyze_identifiability(model, ds)
    assert ident.deficient and "c2" in ident.unidentifiable and "theta2" not in ident.unidentifiable
    assert "theta2" in ident.message() and "c2" in ident.message()
    with pytest.raises(IdentifiabilityError, match="c2"):
        identify(model, ds, "ols")


def test_a_mass_scale_is_absorbed_by_the_compliances() -> None:
    """Masses wrong by a common factor s change nothing but the compliances: c tau is what the
    data see, so the fit with masses s m returns c / s with the same geometry and residuals."""
    true, model, q = compliance_case(9, 40)
    ds = Dataset.simulate(true, q)
    assert true.masses is not None
    s = 1.2
    heavy = dataclasses.replace(model, masses=true.masses * s, payload_mass=true.payload_mass * s)
    r = identify(heavy, ds, "ols")
    assert r.success
    c_cols = [heavy.index(f"c{i}") for i in range(2, 7)]
    np.testing.assert_allclose(r.robot.parameters[c_cols], true.parameters[c_cols] / s,
                               rtol=1e-7)  # fmt: skip
    np.testing.assert_allclose(r.robot.parameters[:42], true.parameters[:42], atol=1e-9)


# -- export --------------------------------------------------------------------------------------
def test_model_exports_carry_the_compliance() -> None:
    """The YAML and JSON exports of a compliant robot read back with its masses and
    compliances (their self-check compares them and the deflected FK); the URDF export is the
    rigid geometry (checked undeflected), and the compliance table lists every c_i with its
    unit, saying that URDF cannot carry it."""
    robot = compliant_aria(np.random.default_rng(10)).with_identify(
        [*aria().identified_names, "c2"]
    )
    back_yaml = loads_robot(export_robot(robot, "yaml"))
    back_json = robot_from_dict(json.loads(export_robot(robot, "json")))
    for back in (back_yaml, back_json):
        np.testing.assert_array_equal(back.joint_compliance, robot.joint_compliance)
        assert back.masses is not None and robot.masses is not None
        np.testing.assert_array_equal(back.masses, robot.masses)
        assert back.identified_names == robot.identified_names
    text = export_robot(robot, "urdf")
    q = random_joints(robot, np.random.default_rng(11), 5)
    assert robot.joint_names is not None
    T = urdf_chain_poses(text, "base_link", "tool", dict(zip(robot.joint_names, q.T, strict=True)))
    np.testing.assert_allclose(T, forward_kinematics(robot, q, deflection=False), atol=1e-12)
    table = yaml.safe_load(compliance_table(robot))
    assert "URDF cannot carry joint compliance" in table["note"]
    assert [j["compliance"] for j in table["joints"]] == robot.joint_compliance.tolist()
    assert [j["identified"] for j in table["joints"]] == [False, True] + [False] * 4
    assert table["joints"][0]["compliance_unit"] == "rad/(N m)"
    assert compliance_table_path("out/arm.urdf").name == "arm.compliance.yaml"
    with pytest.raises(ValueError, match="no masses"):
        compliance_table(aria())


def test_cli_export_urdf_writes_the_compliance_table_beside(tmp_path: Path) -> None:
    """``kincal export --format urdf --out X.urdf`` of a model with masses writes
    ``X.compliance.yaml`` beside the URDF and says that URDF cannot carry compliance; a model
    without masses writes the URDF alone, as before."""
    model = tmp_path / "m.yaml"
    model.write_text(dumps_robot(compliant_aria(np.random.default_rng(12))), encoding="utf-8")
    res = CliRunner().invoke(app, ["export", "--robot", str(model), "--format", "urdf",
                                   "--out", str(tmp_path / "arm.urdf")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "URDF cannot carry joint compliance" in " ".join(res.output.split())
    assert (tmp_path / "arm.compliance.yaml").is_file()
    res = CliRunner().invoke(app, ["export", "--robot", "aria", "--format", "urdf",
                                   "--out", str(tmp_path / "plain.urdf")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "plain.compliance.yaml").exists()
    assert "compliance" not in res.output


# -- the CLI -----------------------------------------------------------------------------------
def test_cli_calibrate_compliance(tmp_path: Path) -> None:
    """``kincal calibrate --compliance`` with a model file carrying the masses identifies the
    24 geometric parameters and c2 .. c6 (ARIA's joint 1 carries no gravity torque), and the
    written model.yaml holds the true compliances and geometry (noise-free data, 1e-9); a
    model without masses is refused with exit 2 naming the option; ``kincal report`` of the
    result finds the nominal model again."""
    true, model, q = compliance_case(13, 40)
    nominal = dataclasses.replace(model, identify=None)  # the file's mask: ARIA's default 24
    model_file = tmp_path / "model.yaml"
    model_file.write_text(dumps_robot(nominal), encoding="utf-8")
    data = tmp_path / "data.csv"
    data.write_text(dataset_to_csv_text(Dataset.simulate(true, q), true), encoding="utf-8")
    out = tmp_path / "cal"
    runner = CliRunner()
    res = runner.invoke(app, ["calibrate", str(data), "--robot", str(model_file), "--method",
                              "ols", "--compliance", "--verbose", "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    got = loads_robot((out / "model.yaml").read_text(encoding="utf-8"))
    assert [n for n in got.identified_names if n.startswith("c")] == ["c2", "c3", "c4", "c5", "c6"]
    keep = np.arange(got.n_parameters) != got.index("c1")  # c1 does nothing: stays nominal
    np.testing.assert_allclose(got.parameters[keep], true.parameters[keep], rtol=0, atol=1e-9)
    assert got.parameter("c1") == 0.0
    assert "rad/(N m)" in res.output
    rep = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "report.html")])
    assert rep.exit_code == 0, rep.output
    res = runner.invoke(app, ["calibrate", str(data), "--robot", "aria", "--compliance",
                              "--out", str(tmp_path / "x")])  # fmt: skip
    assert res.exit_code == 2 and "--compliance" in res.output
