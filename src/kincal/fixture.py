"""Calibration-fixture designs (paper sec. 4.2-4.3): a fixture forces the tool into m known poses.

A :class:`FixtureDesign` is a table of target tool poses in the base frame plus the seed
configuration of its first slot; the slots are reached in order, each seeded with the previous
solution, so the arm keeps one branch (sec. 4.1.2, second method).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.kinematics import IKResult, inverse_kinematics
from kincal.model import Robot
from kincal.spatial import transform_from_xyz_rpy, xyz_rpy_from_transform

__all__ = [
    "ARIA_TABLE2_RPY_DEG",
    "ARIA_TABLE2_SEED",
    "ARIA_TABLE2_XYZ_M",
    "FixtureDesign",
    "aria_table2",
    "circle_design",
    "reach",
]

Array = NDArray[np.float64]

#: Paper Table 2, positions [m] as printed.
ARIA_TABLE2_XYZ_M = np.array(
    [
        [0.566, 0.354, 0.235],
        [0.518, 0.501, 0.235],
        [0.393, 0.592, 0.235],
        [0.238, 0.592, 0.235],
        [0.113, 0.501, 0.235],
        [0.066, 0.354, 0.235],
        [0.113, 0.207, 0.235],
        [0.238, 0.116, 0.235],
        [0.393, 0.116, 0.235],
        [0.518, 0.207, 0.235],
    ]
)
#: Paper Table 2, RPY/zyx angles (X = roll, Y = pitch, Z = yaw) [deg] as printed.
ARIA_TABLE2_RPY_DEG = np.array([[-150.0 if k % 2 == 0 else -160.0, 0.0, 0.0] for k in range(10)])
#: Seed of slot 1: elbow up, the wrist above the fixture plate (one of ARIA's 8 IK branches).
ARIA_TABLE2_SEED = np.array([0.35, 0.8, -1.2, 0.6, -1.0, 0.0])


@dataclass(frozen=True)
class FixtureDesign:
    """m target tool poses in the base frame and the seed of the first slot.

    Attributes
    ----------
    poses : ndarray, shape (m, 4, 4)
        Target tool poses ``T_base_tool`` [m].
    seed : ndarray, shape (n,)
        Joint seed [rad] of slot 1 (chooses the IK branch).
    name : str
    """

    poses: Array
    seed: Array
    name: str = "fixture"
    info: dict[str, object] = field(default_factory=dict)

    @property
    def m(self) -> int:
        """Number of slots."""
        return int(self.poses.shape[0])

    @property
    def xyz_m(self) -> Array:
        """Slot positions (m, 3) [m]."""
        return self.poses[:, :3, 3].copy()

    @property
    def rpy_zyx(self) -> Array:
        """Slot orientations as RPY/zyx (m, 3) [rad]."""
        return xyz_rpy_from_transform(self.poses)[1]


def circle_design(
    center: ArrayLike,
    radius: float,
    count: int,
    rpy_a: ArrayLike,
    rpy_b: ArrayLike | None = None,
    *,
    phase: float = 0.0,
    seed: ArrayLike | None = None,
    name: str = "circle",
) -> FixtureDesign:
    """The arbitrary-choice design of sec. 4.3: ``count`` slots evenly spaced on a circle.

    Slot ``l`` (0-based) sits at ``center + radius (cos(phase + 2 pi l / count),
    sin(...), 0)`` at the centre's height; orientations alternate ``rpy_a``, ``rpy_b``
    (RPY/zyx [rad]; ``rpy_b`` defaults to ``rpy_a``).
    """
    c = np.asarray(center, dtype=np.float64)
    if c.shape != (3,):
        raise ValueError(f"center: expected 3 numbers [m], got shape {c.shape}")
    if not radius > 0:
        raise ValueError(f"radius: expected > 0 [m], got {radius}")
    if count < 1:
        raise ValueError(f"count: expected >= 1, got {count}")
    a = np.asarray(rpy_a, dtype=np.float64)
    b = a if rpy_b is None else np.asarray(rpy_b, dtype=np.float64)
    ang = phase + 2.0 * np.pi * np.arange(count) / count
    xyz = c + radius * np.stack([np.cos(ang), np.sin(ang), np.zeros(count)], axis=1)
    rpy = np.where((np.arange(count) % 2 == 0)[:, None], a[None], b[None])
    poses = transform_from_xyz_rpy(xyz, rpy)
    s = ARIA_TABLE2_SEED if seed is None else np.asarray(seed, dtype=np.float64)
    return FixtureDesign(poses=poses, seed=s, name=name,
                         info={"center_m": c.tolist(), "radius_m": float(radius), "phase_rad": phase})  # fmt: skip


def aria_table2() -> FixtureDesign:
    """The ARIA calibration tool of paper Table 2 (``aria-table2``), values as printed."""
    poses = transform_from_xyz_rpy(ARIA_TABLE2_XYZ_M, np.deg2rad(ARIA_TABLE2_RPY_DEG))
    return FixtureDesign(poses=poses, seed=ARIA_TABLE2_SEED.copy(), name="aria-table2")


def reach(robot: Robot, design: FixtureDesign, **ik_options: object) -> IKResult:
    """Joint values of every slot on ``robot``, in slot order, keeping one branch."""
    return inverse_kinematics(robot, design.poses, design.seed, sequential=True, **ik_options)  # type: ignore[arg-type]
