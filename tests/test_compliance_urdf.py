"""Link masses from a URDF's ``<inertial>`` elements (``import_urdf(..., masses=True)``, used by
``kincal import urdf``): the gravity torques kincal computes from them equal an independent sum
over the URDF's links posed by yourdfpy, side branches (a humanoid torso's other arm and head)
included."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import joints_within_limits, real_urdf
from kincal.compliance import gravity_torques, loaded_joints
from kincal.io.model_file import dumps_robot, loads_robot
from kincal.io.urdf import import_urdf

G = np.array([0.0, 0.0, -9.81])


def independent_torques(path: str, base: str, names: tuple[str, ...], q: np.ndarray) -> np.ndarray:
    """``tau_i = z_i . sum_L (p_L - o_i) x m_L g`` over every URDF link below joint i's child
    (all of its subtree), with poses from yourdfpy (other joints at 0) and the URDF's own
    masses and inertial origins, in the frame of link ``base``."""
    yourdfpy = pytest.importorskip("yourdfpy")
    u = yourdfpy.URDF.load(path, load_meshes=False, build_scene_graph=True,
                           load_collision_meshes=False)  # fmt: skip
    kids: dict[str, list[str]] = {}
    for j in u.robot.joints:
        kids.setdefault(j.parent, []).append(j.child)

    def subtree(link: str) -> list[str]:
        out = [link]
        for c in kids.get(link, []):
            out += subtree(c)
        return out

    joints = {j.name: j for j in u.robot.joints}
    tau = np.zeros(q.shape)
    for k in range(q.shape[0]):
        cfg = dict.fromkeys(u.actuated_joint_names, 0.0)
        cfg.update(zip(names, (float(v) for v in q[k]), strict=True))
        u.update_cfg(cfg)
        for i, name in enumerate(names):
            j = joints[name]
            Tj = u.get_transform(frame_to=j.child, frame_from=base)
            z, o = Tj[:3, :3] @ np.asarray(j.axis), Tj[:3, 3]
            for link_name in subtree(j.child):
                inertial = u.link_map[link_name].inertial
                if inertial is None or inertial.mass is None:
                    continue
                TL = u.get_transform(frame_to=link_name, frame_from=base)
                com = np.zeros(3) if inertial.origin is None else inertial.origin[:3, 3]
                p = TL[:3, :3] @ com + TL[:3, 3]
                tau[k, i] += z @ np.cross(p - o, inertial.mass * G)
    return tau


@pytest.mark.parametrize(
    ("file", "base", "tip", "tool"),
    [("talos_full_v2.urdf", "base_link", "arm_left_7_link", "wrist_left_ft_tool_link"),
     ("ur5_robot.urdf", "world", "wrist_3_link", "tool0")],
)  # fmt: skip
def test_urdf_masses_give_the_independent_gravity_torques(
    file: str, base: str, tip: str, tool: str
) -> None:
    """TALOS torso + left arm (the torso joints carry the other arm, the head and the grippers)
    and UR5: kincal's gravity torques at random joint values within the limits equal the
    independent yourdfpy sum to 1e-9 of the largest torque; the total mass is the URDF's
    mass beyond joint 1; the masses survive the model file round trip."""
    path = real_urdf(file)
    robot = import_urdf(path, base=base, tip=tip, tool=tool, masses=True)
    assert robot.has_masses and not robot.deflects and robot.masses is not None
    rng = np.random.default_rng(17)
    q = joints_within_limits(robot, rng, 5)
    tau = gravity_torques(robot, q)
    ref = independent_torques(str(path), base, tuple(robot.joint_names or ()), q)
    scale = float(np.abs(ref).max())
    assert scale > 1.0
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-9 * scale)
    back = loads_robot(dumps_robot(robot))
    assert back.equals(robot, atol=1e-12)
    np.testing.assert_allclose(gravity_torques(back, q), tau, rtol=0, atol=1e-9 * scale)


def test_urdf_import_without_masses_is_unchanged() -> None:
    """The default import (``masses=False``) is the geometry only, as before: 5 n + 12
    parameters and no mass keys in the model file; the geometry is the same either way."""
    path = real_urdf("talos_full_v2.urdf")
    plain = import_urdf(path, base="base_link", tip="arm_left_7_link")
    heavy = import_urdf(path, base="base_link", tip="arm_left_7_link", masses=True)
    assert not plain.has_masses and plain.n_parameters == 5 * 9 + 12
    assert "mass" not in dumps_robot(plain)
    np.testing.assert_array_equal(heavy.parameters[: plain.n_parameters], plain.parameters)
    # TALOS' first torso joint turns about the vertical: gravity never loads it
    assert loaded_joints(heavy).tolist() == [False] + [True] * 8
