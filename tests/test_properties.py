"""Property tests (hypothesis): configurations drawn inside the joint limits, with the wrist
singularity (q5 = 0 for ARIA, joint axes 4 and 6 aligned) sampled on purpose."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.jacobian import identification_jacobian, joint_jacobian
from kincal.kinematics import forward_kinematics, inverse_kinematics
from kincal.robots import aria
from kincal.spatial import log_so3, pose_error

ROBOT = aria()
LO = np.maximum(ROBOT.limits[:, 0], -np.pi)
HI = np.minimum(ROBOT.limits[:, 1], np.pi)

unit = st.floats(0.0, 1.0, allow_nan=False)
near_zero = st.floats(-1e-6, 1e-6, allow_nan=False)


@st.composite
def configurations(draw: st.DrawFn) -> np.ndarray:
    """A configuration inside the limits; one time in three at the wrist singularity."""
    q = LO + np.array([draw(unit) for _ in range(6)]) * (HI - LO)
    if draw(st.integers(0, 2)) == 0:
        q[4] = draw(near_zero)
    return q


@settings(max_examples=40, deadline=None)
@given(configurations(), configurations())
def test_batch_equals_single(qa: np.ndarray, qb: np.ndarray) -> None:
    """FK and the Jacobian of a batch equal those of its poses one at a time, exactly."""
    q = np.stack([qa, qb])
    T = forward_kinematics(ROBOT, q)
    J = identification_jacobian(ROBOT, q, "all")
    for k in range(2):
        np.testing.assert_array_equal(T[k], forward_kinematics(ROBOT, q[k])[0])
        np.testing.assert_array_equal(J[k], identification_jacobian(ROBOT, q[k], "all")[0])


@settings(max_examples=30, deadline=None)
@given(configurations())
def test_joint_jacobian_matches_differences_even_at_singularities(q: np.ndarray) -> None:
    """The joint Jacobian equals central differences of FK (rotations on the manifold), also
    where it loses rank."""
    J = joint_jacobian(ROBOT, q)[0]
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = forward_kinematics(ROBOT, q + dq)[0], forward_kinematics(ROBOT, q - dq)[0]
        np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(
            J[3:, i], log_so3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h), atol=1e-8
        )


@settings(max_examples=30, deadline=None)
@given(configurations(), st.floats(0.0, 0.05))
def test_ik_returns_a_configuration_reaching_the_pose(q: np.ndarray, noise: float) -> None:
    """From a seed near q, IK either reaches FK(q) to 1e-9 within the limits, or says it did
    not (success False) -- it never returns a wrong configuration as a success."""
    T = forward_kinematics(ROBOT, q)
    seed = np.clip(q + noise, LO, HI)
    res = inverse_kinematics(ROBOT, T, seed, restarts=4)
    if res.success[0]:
        err = pose_error(T, forward_kinematics(ROBOT, res.q))
        assert np.max(np.abs(err)) < 1e-9
        assert ROBOT.within_limits(res.q)[0]
    else:
        assert res.position_error[0] > 1e-11 or res.rotation_error[0] > 1e-11
