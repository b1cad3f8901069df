"""Virtual robots: manufacturing errors, gravity compliance, encoder and measurement noise."""

import dataclasses

import numpy as np
import pytest

from conftest import random_joints
from kincal.fixture import aria_table2, reach
from kincal.identification import identify
from kincal.kinematics import forward_kinematics, link_frames
from kincal.robots import aria
from kincal.simulation import (
    Compliance,
    ManufacturingErrors,
    MeasurementSystem,
    SimulationConfig,
    VirtualRobot,
    gravity_torques,
    perturb_parameters,
    perturb_poses,
    virtual_robot,
)
from kincal.spatial import log_so3, pose_error


def _fixture_q() -> np.ndarray:
    return reach(aria(), aria_table2()).q


def test_manufacturing_errors_within_sec24_tolerances_and_seeded() -> None:
    """Every identified parameter moves by at most 5 mm / 5 deg (paper sec. 2.4); the others
    stay nominal; the same seed gives the same robot, another seed another one."""
    nominal = aria()
    a = perturb_parameters(nominal, rng=7)
    b = perturb_parameters(nominal, rng=7)
    c = perturb_parameters(nominal, rng=8)
    np.testing.assert_array_equal(a.parameters, b.parameters)
    assert not np.allclose(a.parameters, c.parameters)
    d = a.parameters - nominal.parameters
    mask = nominal.identify_mask
    span = np.where(nominal.is_length, 5e-3, np.deg2rad(5.0))
    assert np.all(np.abs(d[mask]) <= span[mask])
    np.testing.assert_array_equal(d[~mask], 0.0)
    # uniform over the whole interval, not a fraction of it
    draws = np.array([perturb_parameters(nominal, rng=k).parameters for k in range(200)])
    rel = (draws - nominal.parameters)[:, mask] / span[mask]
    assert rel.max() > 0.95 and rel.min() < -0.95
    zero = perturb_parameters(nominal, ManufacturingErrors(length=0.0, angle=0.0), rng=1)
    np.testing.assert_array_equal(zero.parameters, nominal.parameters)


def test_gravity_torque_matches_virtual_work() -> None:
    """tau = -dV/dq: the gravity torque is minus the derivative of the potential energy of the
    link and payload masses (central differences), for a robot with beta != 0 and a tilted base."""
    rng = np.random.default_rng(3)
    robot = perturb_parameters(aria(), ManufacturingErrors(0.02, 0.2), rng).with_base(
        [0.1, -0.2, 0.3, 0.1, -0.05, 0.7]
    )
    robot = robot.with_parameters({"beta3": 0.05}).with_tool([0.01, 0.02, 0.1, 0.2, 0.1, 0.3])
    comp = dataclasses.replace(
        Compliance.aria(),
        com_offset=tuple(tuple(rng.uniform(-0.03, 0.03, 3)) for _ in range(6)),
        payload_com=(0.01, -0.02, 0.05),
    )
    from kincal.simulation import _body_points

    m = np.array([*comp.masses, comp.payload_mass])

    def potential(q: np.ndarray) -> float:
        pts = _body_points(robot, comp, link_frames(robot, q))[0]
        return float(np.sum(m * comp.gravity * pts[:, 2]))

    for q in random_joints(robot, rng, 5):
        tau = gravity_torques(robot, comp, q)[0]
        h = 1e-6
        num = np.array(
            [-(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(6)]
        )
        np.testing.assert_allclose(tau, num, atol=1e-6)


def test_deflection_plausible_at_the_fixture_and_over_the_workspace() -> None:
    """The default ARIA compliance moves the tool by a plausible amount: at the Table 2 slots
    between 0.05 mm and 2 mm (RMS below 1 mm), nowhere in the workspace more than 5 mm, and the
    joint-1 axis (vertical) never deflects."""
    vr = VirtualRobot(nominal=aria(), true=aria(), compliance=Compliance.aria())
    d = vr.deflection_displacement(_fixture_q())
    p = np.linalg.norm(d[:, :3], axis=1)
    assert p.min() > 0.05e-3 and p.max() < 2e-3
    assert np.sqrt(np.mean(p**2)) < 1e-3
    q = random_joints(aria(), np.random.default_rng(0), 500)
    dq = vr.deflection(q)
    pw = np.linalg.norm(vr.deflection_displacement(q)[:, :3], axis=1)
    assert pw.max() < 5e-3
    np.testing.assert_allclose(dq[:, 0], 0.0, atol=1e-15)
    assert np.max(np.abs(dq)) < np.deg2rad(0.5)


def test_fixed_point_solved_and_true_pose_is_fk_at_link_angles() -> None:
    """q_link = q + tau(q_link)/k to machine precision; the true pose is FK at q_link."""
    vr = virtual_robot(aria(), SimulationConfig(), rng=4)
    q = random_joints(aria(), np.random.default_rng(1), 50)
    q_link = vr.link_angles(q)
    k = np.asarray(vr.compliance.stiffness)  # type: ignore[union-attr]
    np.testing.assert_allclose(q_link, q + vr.gravity_torques(q_link) / k, atol=1e-15)
    np.testing.assert_allclose(vr.true_pose(q), forward_kinematics(vr.true, q_link), atol=1e-15)


def test_compliance_off_gives_the_rigid_geometric_robot() -> None:
    """Without compliance and noise the deflection is exactly zero and measurements are FK."""
    vr = virtual_robot(aria(), SimulationConfig.geometric(), rng=5)
    assert vr.rigid and not SimulationConfig.geometric().nongeometric
    q = random_joints(aria(), np.random.default_rng(2), 30)
    np.testing.assert_array_equal(vr.deflection(q), 0.0)
    ds = vr.measure(q, rng=0)
    np.testing.assert_array_equal(ds.q, q)
    np.testing.assert_array_equal(ds.T, forward_kinematics(vr.true, q))
    assert SimulationConfig().nongeometric


def test_measure_is_reproducible_for_a_seed_and_noise_has_the_declared_size() -> None:
    """Same seed, same data; the sample standard deviations of encoder, position and rotation
    noise match the configured ones (within 10 %, 3000 samples)."""
    system = MeasurementSystem(name="t", position_std=2e-4, rotation_std=np.deg2rad(0.1))
    vr = virtual_robot(aria(), SimulationConfig(measurement=system, joint_noise_std=1e-4), rng=6)
    q = random_joints(aria(), np.random.default_rng(3), 1000)
    a = vr.measure(q, rng=11, registration=np.eye(4))
    b = vr.measure(q, rng=11, registration=np.eye(4))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.T, b.T)
    e = pose_error(a.T, vr.true_pose(q))
    assert np.std(e[:, :3]) == pytest.approx(2e-4, rel=0.1)
    assert np.std(e[:, 3:]) == pytest.approx(np.deg2rad(0.1), rel=0.1)
    assert np.std(a.q - q) == pytest.approx(1e-4, rel=0.1)


def test_registration_error_is_one_rigid_transform_per_session() -> None:
    """A motion-capture session reports every pose through the same registration transform."""
    mocap = dataclasses.replace(
        MeasurementSystem.motion_capture(), position_std=0.0, rotation_std=0.0
    )
    vr = virtual_robot(aria(), SimulationConfig.geometric(), rng=1)
    q = random_joints(aria(), np.random.default_rng(4), 20)
    ds = vr.measure(q, rng=3, system=mocap)
    T_reg = ds.T @ np.linalg.inv(vr.true_pose(q))
    np.testing.assert_allclose(T_reg, np.broadcast_to(T_reg[0], T_reg.shape), atol=1e-12)
    angle = np.linalg.norm(log_so3(T_reg[0, :3, :3]))
    assert 0 < angle < np.deg2rad(0.5)
    assert 0 < np.linalg.norm(T_reg[0, :3, 3]) < 3e-3


def test_place_reaches_the_fixture_on_the_true_robot() -> None:
    """Placing the tool in the Table 2 slots: the true pose at the recorded encoder angles is
    the slot pose (exact system), with compliance included."""
    vr = virtual_robot(
        aria(), SimulationConfig(joint_noise_std=0.0, measurement=MeasurementSystem.exact()), rng=2
    )
    des = aria_table2()
    ds, ok = vr.place(des.poses, des.seed, rng=0)
    assert ok.all() and len(ds) == 10
    np.testing.assert_allclose(pose_error(des.poses, vr.true_pose(ds.q)), 0.0, atol=1e-9)
    assert np.max(np.abs(vr.deflection(ds.q))) > 1e-5  # compliance is really there


def test_geometric_virtual_robot_is_recovered_exactly() -> None:
    """perturb -> place in the fixture -> identify -> recover the true parameters (noise-free)."""
    vr = virtual_robot(aria(), SimulationConfig.geometric(), rng=9)
    des = aria_table2()
    ds, _ = vr.place(des.poses, des.seed, rng=0)
    res = identify(aria(), ds, "ols")
    assert res.success
    np.testing.assert_allclose(res.robot.parameters, vr.true.parameters, atol=1e-9)


def test_perturb_poses_and_input_validation() -> None:
    """Pose noise keeps rotations orthonormal; bad inputs are named."""
    T = forward_kinematics(aria(), _fixture_q())
    P = perturb_poses(T, 1e-3, 1e-2, rng=0)
    R = P[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    with pytest.raises(ValueError, match="length"):
        ManufacturingErrors(length=-1.0)
    with pytest.raises(ValueError, match="stiffness"):
        Compliance(masses=(1.0,), com_fraction=(0.5,), stiffness=(0.0,))
    with pytest.raises(ValueError, match="com_fraction"):
        Compliance(masses=(1.0, 1.0), com_fraction=(0.5,), stiffness=(1.0, 1.0))
    with pytest.raises(ValueError, match="position_std"):
        MeasurementSystem(position_std=float("nan"))
    with pytest.raises(ValueError, match="targets"):
        virtual_robot(aria(), rng=0).place(np.zeros((3, 3)), aria_table2().seed)
    with pytest.raises(ValueError, match="compliance"):
        VirtualRobot(nominal=aria(), true=aria(), compliance=Compliance((1.0,), (0.5,), (1.0,)))
