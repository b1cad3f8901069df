"""ROS 1 at run time: the one lazy import of ``rospy`` and its messages, and node arguments.

``rospy`` comes from Debian (``python3-rospy``) and is importable only under the system
Python, so it is imported when a node starts, never when a module of :mod:`kincal.ros` is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from kincal.errors import KincalError

__all__ = ["ROS_INSTALL_HINT", "import_ros", "node_args"]

#: How to install ROS 1 on Debian.
ROS_INSTALL_HINT = (
    "apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs "
    "python3-std-srvs (Debian 12+), then use a virtualenv made with --system-site-packages"
)


def import_ros() -> tuple[Any, Any, Any, Any, Any]:
    """``rospy, JointState, PoseStamped, Trigger, TriggerResponse``, imported now.

    Raises
    ------
    KincalError
        ROS 1 is not installed (the message says how to install it).
    """
    try:
        import rospy
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger, TriggerResponse
    except ImportError as exc:
        raise KincalError(f"the acquire node needs ROS 1 (rospy): {ROS_INSTALL_HINT}") from exc
    return rospy, JointState, PoseStamped, Trigger, TriggerResponse


def node_args(raw: Sequence[str]) -> list[str]:
    """The command-line arguments of a node, ``raw[1:]`` without ROS remappings (``from:=to``).

    ``rospy.myargv`` when rospy is there, else every argument holding ``:=`` is dropped.
    """
    try:
        import rospy
    except ImportError:
        return [a for a in raw[1:] if ":=" not in a]
    return list(rospy.myargv(list(raw)))[1:]
