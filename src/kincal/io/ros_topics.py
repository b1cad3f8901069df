"""What the bag reader and the live ROS node share: topic names and the joint-name map.

The ARIA setup of the paper (sec. 5.1, Fig. 10) publishes ``sensor_msgs/JointState`` on
:data:`JOINTS_TOPIC` from the manufacturer's driver, joints ``arm_joint_1 .. arm_joint_6``
and possibly ``gripper``, and ``geometry_msgs/PoseStamped`` on ``/mocap_node/<body>/pose``
(:func:`mocap_pose_topic`) from ``mocap_optitrack``, one topic per rigid body.

A *joint map* names, for each driver joint name, the model joint it measures (1-based, as in
the dataset columns ``q1_rad .. qn_rad``) or ``None`` for a name that is read and ignored:
:func:`default_joint_map`, :func:`check_joint_map`, :func:`load_joint_map` (a YAML file).
No ROS is needed here.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from kincal.errors import InputError

__all__ = [
    "JOINTS_TOPIC",
    "PROBE_POSE_TOPIC",
    "JointMap",
    "check_joint_map",
    "default_joint_map",
    "load_joint_map",
    "mocap_pose_topic",
]

PathLike = str | os.PathLike[str]
JointMap = Mapping[str, int | None]

#: Joint-state topic of the ARIA driver (paper Fig. 10).
JOINTS_TOPIC = "/out/joint_states"


def mocap_pose_topic(body: str) -> str:
    """Topic of a rigid body's pose published by ``mocap_optitrack``: ``/mocap_node/<body>/pose``."""
    return f"/mocap_node/{body}/pose"


#: Pose topic of the probe rigid body (named ``probe`` in Motive).
PROBE_POSE_TOPIC = mocap_pose_topic("probe")


def default_joint_map(n_joints: int = 6) -> dict[str, int | None]:
    """ARIA driver names to model joint numbers: ``arm_joint_i -> i``, ``gripper`` ignored.

    Joint numbers are 1-based, as in the dataset columns ``q1_rad .. qn_rad``; ``None`` marks a
    name that is read and ignored.
    """
    if n_joints < 1:
        raise InputError(f"expected at least 1 joint, received {n_joints}", key="n_joints")
    out: dict[str, int | None] = {f"arm_joint_{i}": i for i in range(1, n_joints + 1)}
    out["gripper"] = None
    return out


def check_joint_map(joint_map: Any, *, file: str | None = None) -> dict[str, int | None]:
    """Validate a joint map: names to joint numbers 1 .. n (each once) or None.

    Raises
    ------
    InputError
        Not a mapping, empty names, numbers below 1 or not integers, numbers not 1 .. n.
    """
    if not isinstance(joint_map, Mapping) or not joint_map:
        raise InputError(
            "a joint map is a non-empty mapping of driver joint names to model joint numbers "
            f"(1-based) or null, received {type(joint_map).__name__}",
            file=file,
        )
    out: dict[str, int | None] = {}
    for name, number in joint_map.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"joint names must be non-empty strings, received {name!r}", file=file)
        if number is not None and (
            isinstance(number, bool) or not isinstance(number, int | np.integer) or number < 1
        ):
            raise InputError(
                f"expected a joint number >= 1 or null, received {number!r}", file=file, key=name
            )
        out[name] = None if number is None else int(number)
    numbers = sorted(v for v in out.values() if v is not None)
    if not numbers:
        raise InputError("the joint map maps no name to a model joint", file=file)
    if numbers != list(range(1, len(numbers) + 1)):
        dup = sorted({v for v in numbers if numbers.count(v) > 1})
        missing = sorted(set(range(1, max(numbers) + 1)) - set(numbers))
        parts = []
        if dup:
            parts.append(f"joint number(s) {dup} given twice")
        if missing:
            parts.append(f"joint number(s) {missing} missing")
        raise InputError(
            "the joint numbers must be 1 .. n, each once: " + "; ".join(parts), file=file
        )
    return out


def load_joint_map(path: PathLike) -> dict[str, int | None]:
    """Read a joint map from YAML: ``driver_name: joint_number`` (1-based) or ``null`` (ignore).

    Example::

        arm_joint_1: 1
        arm_joint_2: 2
        # ...
        gripper: null

    Raises
    ------
    InputError
        Unreadable file, not a mapping, numbers that are not 1 .. n once each.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the joint map: {exc.strerror}", file=str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {exc}", file=str(p)) from None
    if isinstance(data, Mapping) and set(data) == {"joints"}:
        data = data["joints"]
    return check_joint_map(data, file=str(p))
