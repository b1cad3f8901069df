"""Forward kinematics (paper eq. 6-8) and inverse kinematics."""

import numpy as np
import pytest

from conftest import perturbed_aria, random_joints, random_robot, reference_fk
from kincal.fixture import aria_table2, reach
from kincal.kinematics import forward_kinematics, inverse_kinematics, link_frames, same_branch
from kincal.robots import aria
from kincal.spatial import pose_error, transform_from_xyz_rpy


def test_aria_fk_hand_derived_zero_configuration() -> None:
    """ARIA (paper Table 1) at q = 0, worked by hand from eq. 8.

    Frame 1 at z = d1 = 0.205 with z1 = -y; a2 = 0.41 along x; theta3 = pi/2 turns x3 up,
    so a3 = 0.03 raises the wrist to z = 0.235 and d3 = -0.0048 moves it by +0.0048 along y;
    z3 = +x carries d4 = 0.336; d5 = -0.049 along z4 = -y; d6 = 0.202 along z5 = +x.
    """
    T = forward_kinematics(aria(), np.zeros(6))[0]
    np.testing.assert_allclose(T[:3, 3], [0.41 + 0.336 + 0.202, 0.0048 + 0.049, 0.235], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-15)


def test_aria_fk_hand_derived_q2_q3() -> None:
    """q2 = pi/2 raises the upper arm: the elbow sits at z = 0.205 + 0.41 (hand-derived)."""
    F = link_frames(aria(), np.array([0, np.pi / 2, 0, 0, 0, 0]))[0]
    np.testing.assert_allclose(F[2, :3, 3], [0.0, 0.0, 0.205 + 0.41], atol=1e-15)
    # theta3 = pi/2 with q2 = pi/2: the forearm (z3) points along -x ... a3 points up-left
    np.testing.assert_allclose(F[3, :3, 3], [-0.03, 0.0048, 0.615], atol=1e-15)


def test_fk_matches_reference_and_batch_equals_single(rng: np.random.Generator) -> None:
    """The compiled kernel equals plain 4x4 products of eq. 8, batched and one pose at a time."""
    for prismatic in (False, True):
        robot = random_robot(rng, prismatic=prismatic)
        q = random_joints(robot, rng, 40)
        T = forward_kinematics(robot, q)
        for k in range(q.shape[0]):
            np.testing.assert_allclose(T[k], reference_fk(robot, q[k]), atol=1e-13)
            np.testing.assert_array_equal(forward_kinematics(robot, q[k])[0], T[k])


def test_fk_composes_with_base_and_tool(rng: np.random.Generator) -> None:
    """T_base_tool = T_base_0 T_0_n T_n_tool (eq. 6); link_frames ends at the flange."""
    robot = random_robot(rng)
    bare = robot.with_base(np.zeros(6)).with_tool(np.zeros(6))
    q = random_joints(robot, rng, 10)
    expected = robot.T_base_0 @ forward_kinematics(bare, q) @ robot.T_n_tool
    np.testing.assert_allclose(forward_kinematics(robot, q), expected, atol=1e-13)
    F = link_frames(robot, q)
    assert F.shape == (10, 7, 4, 4)
    np.testing.assert_allclose(F[:, 0], np.broadcast_to(robot.T_base_0, (10, 4, 4)), atol=0)
    np.testing.assert_allclose(F[:, -1] @ robot.T_n_tool, forward_kinematics(robot, q), atol=1e-13)


def test_fk_input_validation() -> None:
    with pytest.raises(ValueError, match=r"q: expected shape \(N, 6\)"):
        forward_kinematics(aria(), np.zeros((3, 5)))
    with pytest.raises(ValueError, match="finite"):
        forward_kinematics(aria(), np.full(6, np.nan))


def _check_fixture(robot, res) -> None:  # type: ignore[no-untyped-def]
    assert res.all_success, (res.position_error, res.rotation_error)
    assert np.all(res.position_error < 1e-9) and np.all(res.rotation_error < 1e-9)
    assert np.all(robot.within_limits(res.q))
    T = forward_kinematics(robot, res.q)
    err = pose_error(aria_table2().poses, T)
    assert np.max(np.abs(err)) < 1e-9
    for k in range(res.q.shape[0] - 1):
        assert same_branch(robot, res.q[k], res.q[k + 1]), f"slots {k + 1} -> {k + 2} change branch"


def test_ik_reaches_table2_on_nominal_aria() -> None:
    """All ten poses of paper Table 2 (RPY zyx in deg) reached to 1e-9 m / 1e-9 rad, one branch."""
    robot = aria()
    _check_fixture(robot, reach(robot, aria_table2()))


def test_ik_reaches_table2_on_100_virtual_arias() -> None:
    """The same on 100 ARIAs with manufacturing errors up to 5 mm / 5 deg (paper sec. 2.4)."""
    rng = np.random.default_rng(2024)
    for _ in range(100):
        robot = perturbed_aria(rng)
        _check_fixture(robot, reach(robot, aria_table2()))


def test_ik_respects_limits_and_reports_unreachable() -> None:
    """A pose 3 m away is reported as failure with its residual, never as a solution."""
    robot = aria()
    far = transform_from_xyz_rpy([3.0, 0.0, 0.2], [0.0, 0.0, 0.0])
    res = inverse_kinematics(robot, far, np.zeros(6), restarts=4)
    assert not res.success[0]
    assert res.position_error[0] > 1.5


def test_ik_recovers_random_reachable_poses(rng: np.random.Generator) -> None:
    """Poses made by FK of random configurations are reached from a nearby seed."""
    robot = perturbed_aria(rng)
    q = random_joints(robot, rng, 30)
    T = forward_kinematics(robot, q)
    res = inverse_kinematics(robot, T, q + rng.normal(scale=0.05, size=q.shape))
    assert res.all_success
    np.testing.assert_allclose(forward_kinematics(robot, res.q), T, atol=1e-9)


def test_fk_out_argument(rng: np.random.Generator) -> None:
    """forward_kinematics(..., out=buf) writes into buf and returns it; a bad buffer is refused."""
    robot = random_robot(rng)
    q = random_joints(robot, rng, 7)
    buf = np.empty((7, 4, 4))
    res = forward_kinematics(robot, q, out=buf)
    assert res is buf
    np.testing.assert_array_equal(buf, forward_kinematics(robot, q))
    with pytest.raises(ValueError, match="out: expected"):
        forward_kinematics(robot, q, out=np.empty((6, 4, 4)))
    with pytest.raises(ValueError, match="out: expected"):
        forward_kinematics(robot, q, out=np.empty((7, 4, 4), dtype=np.float32))


def test_kernel_sincos_matches_libm() -> None:
    """The kernels' own sin/cos (Cody-Waite reduction + Taylor series) agree with numpy to
    within 2.3e-16 over joint-angle ranges and far beyond, and fall back to libm for huge,
    infinite or NaN arguments."""
    import numba

    from kincal._kernels import sincos

    @numba.njit
    def both(x, s, c):  # type: ignore[no-untyped-def]
        for i in range(x.size):
            s[i], c[i] = sincos(x[i])

    rng = np.random.default_rng(11)
    x = np.concatenate([
        rng.uniform(-np.pi, np.pi, 200_000),
        rng.uniform(-30.0, 30.0, 200_000),
        rng.uniform(-9e4, 9e4, 50_000),
        np.arange(-40, 41) * (np.pi / 4),  # reduction boundaries
        [0.0, 1e-300, 2e5, -3e7],
    ])  # fmt: skip
    s, c = np.empty_like(x), np.empty_like(x)
    both(x, s, c)
    assert np.max(np.abs(s - np.sin(x))) <= 2.3e-16
    assert np.max(np.abs(c - np.cos(x))) <= 2.3e-16
    special = np.array([np.inf, -np.inf, np.nan])
    s, c = np.empty(3), np.empty(3)
    both(special, s, c)
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))
