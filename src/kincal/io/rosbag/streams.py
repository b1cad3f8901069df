"""What :func:`~kincal.io.rosbag.reader.read_bag` returns: the joint-state and pose streams."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["BagStreams", "JointStates", "PoseStream"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class JointStates:
    """Joint positions read from a ``sensor_msgs/JointState`` topic.

    Attributes
    ----------
    topic : str
    t : ndarray, shape (F,)
        Stamps [s] (joint clock), strictly increasing.
    q : ndarray, shape (F, n)
        Joint positions in model order [rad] (prismatic joints [m]).
    names : tuple of str
        Driver name of each model joint.
    message_index : ndarray of int, shape (F,)
        Index of each sample's message on its topic (0-based), for messages.
    """

    topic: str
    t: Array
    q: Array
    names: tuple[str, ...]
    message_index: IntArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class PoseStream:
    """Poses read from a ``geometry_msgs/PoseStamped`` topic.

    Attributes
    ----------
    topic : str
    t : ndarray, shape (F,)
        Stamps [s] (pose clock), strictly increasing.
    T : ndarray, shape (F, 4, 4)
        Poses ``T_frame_body`` [m]; all-NaN where the message held no valid pose (a zero or
        non-finite quaternion or position: the body was not tracked).
    frame_id : str
        ``header.frame_id`` of the first message.
    message_index : ndarray of int, shape (F,)
    """

    topic: str
    t: Array
    T: Array
    frame_id: str
    message_index: IntArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class BagStreams:
    """What :func:`read_bag` read from one bag."""

    source: str
    joints: JointStates
    pose: PoseStream
    base: PoseStream | None
    topics: dict[str, str]
