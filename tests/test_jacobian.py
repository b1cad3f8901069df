"""The analytic identification Jacobian (paper eq. 13, exact for beta != 0) vs finite differences."""

import numpy as np

from conftest import random_joints, random_robot
from kincal.jacobian import identification_jacobian, joint_jacobian
from kincal.kinematics import forward_kinematics
from kincal.spatial import log_so3


def _numeric_columns(robot, q, h=1e-6):  # type: ignore[no-untyped-def]
    """Central differences of the tool pose; rotations differenced on the manifold."""
    p0 = robot.parameters
    N = q.shape[0]
    J = np.zeros((N, 6, p0.size))
    for j in range(p0.size):
        dp = np.zeros_like(p0)
        dp[j] = h
        Tp = forward_kinematics(robot.with_parameters(p0 + dp), q)
        Tm = forward_kinematics(robot.with_parameters(p0 - dp), q)
        J[:, :3, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        J[:, 3:, j] = log_so3(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
    return J


def test_every_column_matches_central_differences() -> None:
    """All 5n + 12 columns (links incl. beta, base, tool), random robots with |beta| <= 0.1."""
    rng = np.random.default_rng(7)
    for trial in range(6):
        robot = random_robot(rng, beta_max=0.1, prismatic=(trial % 3 == 2))
        q = random_joints(robot, rng, 8)
        Ja = identification_jacobian(robot, q, "all")
        Jn = _numeric_columns(robot, q)
        scale = np.maximum(np.linalg.norm(Jn, axis=1, keepdims=True), 1e-3)
        rel = np.abs(Ja - Jn) / scale
        assert rel.max() < 1e-6, (trial, np.unravel_index(rel.argmax(), rel.shape), rel.max())


def test_paper_eq13_with_final_x_is_wrong_when_beta_nonzero() -> None:
    """With beta != 0 the paper's eq. 13c (final axis x_i) differs from the exact column."""
    rng = np.random.default_rng(8)
    robot = random_robot(rng, beta_max=0.1)
    links = robot.links.copy()
    links[1, 4] = 0.1
    robot = robot.with_parameters(np.r_[links.ravel(), robot.base, robot.tool])
    q = random_joints(robot, rng, 1)
    from kincal.kinematics import link_frames

    x2_final = link_frames(robot, q)[0, 2, :3, 0]
    col_a2 = identification_jacobian(robot, q, ["a2"])[0, :3, 0]
    assert np.linalg.norm(col_a2 - x2_final) > 0.05
    np.testing.assert_allclose(
        col_a2, _numeric_columns(robot, q)[0, :3, robot.index("a2")], atol=1e-8
    )


def test_column_selection_and_joint_jacobian(rng: np.random.Generator) -> None:
    """Named columns are slices of the full Jacobian; joint Jacobian = dT/dq by differences."""
    robot = random_robot(rng, prismatic=True)
    q = random_joints(robot, rng, 5)
    full = identification_jacobian(robot, q, "all")
    sel = identification_jacobian(robot, q)
    np.testing.assert_array_equal(sel, full[:, :, robot.identify_mask])
    Jq = joint_jacobian(robot, q)
    h = 1e-6
    for i in range(robot.n_joints):
        dq = np.zeros(robot.n_joints)
        dq[i] = h
        Tp, Tm = forward_kinematics(robot, q + dq), forward_kinematics(robot, q - dq)
        num_v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        num_w = log_so3(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        np.testing.assert_allclose(Jq[:, :3, i], num_v, atol=1e-7)
        np.testing.assert_allclose(Jq[:, 3:, i], num_w, atol=1e-7)
