"""Shared test helpers: random robots and a plain reference implementation of eq. 6-8."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from kincal.model import Robot
from kincal.robots import aria
from kincal.spatial import rot_x, rot_y, rot_z, transform_from_xyz_rpy

SHARED = Path(__file__).resolve().parents[2] / "shared"  # ../shared beside the checkout
if not SHARED.exists():  # a clone elsewhere on this machine
    SHARED = Path("/work/shared")
REAL_DATA = SHARED / "data" / "real"
#: the real TALOS motion-capture sessions and TALOS's URDF (FIGAROH's data, under shared/)
TALOS_MOCAP = REAL_DATA / "figaroh_talos_mocap"
TALOS_URDF = REAL_DATA / "example_robot_data_urdf" / "talos_full_v2.urdf"


def needs_talos(what: str) -> pytest.MarkDecorator:
    """Skip ``what`` (a test or a module, in its reason) without the real TALOS data."""
    return pytest.mark.skipif(
        not (TALOS_MOCAP.is_dir() and TALOS_URDF.is_file()),
        reason=f"the real TALOS data are not here ({TALOS_MOCAP}, {TALOS_URDF}): {what} not run",
    )


#: (file, base link, tip link, tool link) of every real URDF chain the tests import
REAL_URDF_CHAINS = [
    ("ur5_robot.urdf", "world", "wrist_3_link", "tool0"),
    ("ur10_robot.urdf", "base_link", "tool0", None),
    ("panda.urdf", "panda_link0", "panda_link8", "panda_hand_tcp"),
    ("kinova.urdf", "base", "j2s6s200_end_effector", None),
    ("talos_full_v2.urdf", "base_link", "arm_left_7_link", "wrist_left_ft_tool_link"),
    ("aria_v2.urdf", "Link_0", "Link_6", "eef_link"),
]


def real_urdf(file: str) -> Path:
    """Path of a real URDF of ``REAL_URDF_CHAINS`` under shared/; the test skips without it."""
    folder = "aria_ros_urdf" if file.startswith("aria") else "example_robot_data_urdf"
    p = REAL_DATA / folder / file
    if not p.exists():
        pytest.skip(f"real URDF {p} not available")
    return p


def reference_fk(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Tool pose of one configuration by explicit 4x4 products of paper eq. 8 (slow, plain)."""

    def trans(x: float, y: float, z: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = [x, y, z]
        return T

    def rot(R: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = R
        return T

    T = robot.T_base_0.copy()
    for i in range(robot.n_joints):
        theta, d, a, alpha, beta = robot.links[i]
        if robot.joint_types[i] == "revolute":
            theta = theta + q[i]
        else:
            d = d + q[i]
        T = T @ rot(rot_z(theta)) @ trans(0, 0, d) @ trans(a, 0, 0) @ rot(rot_x(alpha))
        T = T @ rot(rot_y(beta))
    return T @ robot.T_n_tool


def random_robot(
    rng: np.random.Generator, *, beta_max: float = 0.1, prismatic: bool = False
) -> Robot:
    """ARIA-like 6-joint robot with random link parameters, |beta| <= beta_max, random base/tool."""
    nominal = aria()
    links = nominal.links.copy()
    links[:, [0, 3]] += rng.uniform(-0.3, 0.3, size=(6, 2))
    links[:, [1, 2]] += rng.uniform(-0.05, 0.05, size=(6, 2))
    links[:, 4] = rng.uniform(-beta_max, beta_max, size=6)
    types = ["revolute"] * 6
    limits = nominal.limits.copy()
    if prismatic:
        types[2] = "prismatic"
        limits[2] = [-0.2, 0.3]
    base = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3)]
    tool = np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3)]
    return Robot(links=links, joint_types=tuple(types), limits=limits, base=base, tool=tool)  # type: ignore[arg-type]


def perturbed_aria(
    rng: np.random.Generator, *, length: float = 5e-3, angle: float = np.deg2rad(5)
) -> Robot:
    """A virtual ARIA: every identified parameter perturbed uniformly by up to 5 mm / 5 deg."""
    r = aria()
    p = r.parameters.copy()
    mask = r.identify_mask
    span = np.where(r.is_length, length, angle)
    p[mask] += rng.uniform(-1, 1, size=mask.sum()) * span[mask]
    return r.with_parameters(p)


def random_joints(robot: Robot, rng: np.random.Generator, N: int) -> np.ndarray:
    lo = np.maximum(robot.limits[:, 0], -np.pi)
    hi = np.minimum(robot.limits[:, 1], np.pi)
    return rng.uniform(lo, hi, size=(N, robot.n_joints))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


__all__ = ["REAL_DATA", "TALOS_MOCAP", "TALOS_URDF", "needs_talos", "perturbed_aria", "random_joints", "random_robot", "reference_fk",
           "transform_from_xyz_rpy"]  # fmt: skip


def joints_within_limits(robot: Robot, rng: np.random.Generator, N: int) -> np.ndarray:
    """``N`` joint vectors drawn uniformly within the robot's limits, shape (N, n)."""
    return rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(N, robot.n_joints))


def yourdfpy_fk(
    source: str | Path, joint_names: Sequence[str], q: np.ndarray, frm: str, to: str
) -> np.ndarray:
    """FK by yourdfpy, an independent URDF reader: ``T_frm_to`` at each joint vector of ``q``
    (``joint_names`` in column order, every other joint at 0); ``source`` is a path or text."""
    yourdfpy = pytest.importorskip("yourdfpy")
    load = str(source) if isinstance(source, Path) else io.BytesIO(source.encode("utf-8"))
    u = yourdfpy.URDF.load(load, load_meshes=False, build_scene_graph=True,
                           load_collision_meshes=False)  # fmt: skip
    out = np.empty((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        cfg = dict.fromkeys(u.actuated_joint_names, 0.0)
        cfg.update(zip(joint_names, (float(v) for v in q[k]), strict=True))
        u.update_cfg(cfg)
        out[k] = u.get_transform(frame_to=to, frame_from=frm)
    return out
