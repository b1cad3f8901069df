"""Rotations, transforms and the pose error (paper eq. 15-16)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincal import spatial as sp


def test_rpy_zyx_convention_and_round_trip() -> None:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (paper Table 2 'RPY/zyx'), and rpy <- R inverts it."""
    rng = np.random.default_rng(0)
    rpy = np.c_[
        rng.uniform(-np.pi, np.pi, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-np.pi, np.pi, 50)
    ]
    R = sp.matrix_from_rpy_zyx(rpy)
    expected = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(R, expected, atol=1e-14)
    np.testing.assert_allclose(sp.rpy_zyx_from_matrix(R), rpy, atol=1e-12)


def test_rpy_gimbal_lock_reproduces_rotation() -> None:
    """At pitch = 90 deg the angles are not unique but must give back the same matrix."""
    R = sp.matrix_from_rpy_zyx([0.3, np.pi / 2, -0.4])
    np.testing.assert_allclose(sp.matrix_from_rpy_zyx(sp.rpy_zyx_from_matrix(R)), R, atol=1e-12)


def test_quaternion_round_trip_scalar_first() -> None:
    """quat_wxyz is scalar-first, w >= 0, and inverts matrix_from_quat_wxyz."""
    rng = np.random.default_rng(1)
    R = Rotation.random(20, random_state=rng).as_matrix()
    q = sp.quat_wxyz_from_matrix(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(sp.matrix_from_quat_wxyz(q), R, atol=1e-14)
    np.testing.assert_allclose(sp.quat_wxyz_from_matrix(np.eye(3)), [1, 0, 0, 0])


def test_log_exp_inverse_up_to_pi() -> None:
    rng = np.random.default_rng(2)
    axis = rng.normal(size=(30, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    phi = axis * rng.uniform(0, np.pi - 1e-6, (30, 1))
    np.testing.assert_allclose(sp.log_so3(sp.exp_so3(phi)), phi, atol=1e-10)


def test_skew_vee() -> None:
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -0.7])
    np.testing.assert_allclose(sp.skew(v) @ w, np.cross(v, w))
    np.testing.assert_allclose(sp.vee(sp.skew(v)), v)


def test_right_jacobian_inverse_matches_finite_differences() -> None:
    """log(exp(phi) exp(d)) = phi + Jr^-1(phi) d to first order."""
    rng = np.random.default_rng(3)
    for phi in [rng.normal(size=3) * 0.8, np.array([1e-8, 0, 0]), np.array([0.0, 2.5, 1.0])]:
        Jinv = sp.right_jacobian_inv_so3(phi)
        h = 1e-6
        num = np.zeros((3, 3))
        for j in range(3):
            d = np.zeros(3)
            d[j] = h
            num[:, j] = (
                sp.log_so3(sp.exp_so3(phi) @ sp.exp_so3(d))
                - sp.log_so3(sp.exp_so3(phi) @ sp.exp_so3(-d))
            ) / (2 * h)
        np.testing.assert_allclose(Jinv, num, atol=1e-7)


def test_pose_error_log_and_skew_agree_to_second_order() -> None:
    """Eq. 16 (skew form) equals the exact log map up to O(|dphi|^2)."""
    rng = np.random.default_rng(4)
    T_model = sp.transform_from_xyz_rpy(rng.normal(size=3), rng.normal(size=3))
    for eps in [1e-2, 1e-3, 1e-4]:
        phi = rng.normal(size=3)
        phi *= eps / np.linalg.norm(phi)
        T_meas = T_model.copy()
        T_meas[:3, :3] = sp.exp_so3(phi) @ T_model[:3, :3]
        T_meas[:3, 3] += [eps, 0, 0]
        e_log = sp.pose_error(T_meas, T_model)
        e_skew = sp.pose_error(T_meas, T_model, method="skew")
        np.testing.assert_allclose(e_log[3:], phi, atol=1e-14)
        np.testing.assert_allclose(e_log[:3], [eps, 0, 0], atol=1e-14)
        assert np.linalg.norm(e_log[3:] - e_skew[3:]) <= 0.5 * eps**2 + 1e-15


def test_invert_transform_and_shape_errors() -> None:
    T = sp.transform_from_xyz_rpy([1, 2, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(sp.invert_transform(T) @ T, np.eye(4), atol=1e-14)
    with pytest.raises(ValueError, match="expected shape"):
        sp.pose_error(np.eye(3), np.eye(4))
    with pytest.raises(ValueError, match="method"):
        sp.pose_error(np.eye(4), np.eye(4), method="euler")  # type: ignore[arg-type]


@pytest.mark.parametrize("pitch0", [np.pi / 2, -np.pi / 2])
@pytest.mark.parametrize("delta", [-1e-7, -1e-8, -1e-10, 0.0, 1e-10, 1e-8, 1e-7])
def test_rpy_exact_next_to_gimbal_lock(pitch0: float, delta: float) -> None:
    """rpy_zyx_from_matrix reproduces R to rounding within 1e-7 of pitch = +-pi/2.

    pytransform3d's ``test_euler_near_gimbal_lock`` probes the same band. The former arcsin
    version was off by 9.6e-9 rad in pitch at pi/2 - 1e-8.
    """
    rpy = np.array([0.3, pitch0 + delta, -1.2])
    R = sp.matrix_from_rpy_zyx(rpy)
    back = sp.rpy_zyx_from_matrix(R)
    assert np.abs(sp.matrix_from_rpy_zyx(back) - R).max() < 5e-16
    if abs(delta) >= 1e-10 and abs(rpy[1]) < np.pi / 2:  # inside the range: the same angles
        assert back == pytest.approx(rpy, abs=2e-15)
