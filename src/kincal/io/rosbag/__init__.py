"""ROS bags to the dataset: joint states and motion-capture poses, synchronised on static poses.

The ARIA setup of the paper (sec. 5.1, Fig. 10) publishes, on one ROS graph,

* ``sensor_msgs/JointState`` on ``/out/joint_states`` from the manufacturer's driver
  (``/aria_v2_ros_driver``), joints ``arm_joint_1 .. arm_joint_6`` and possibly ``gripper``;
* ``geometry_msgs/PoseStamped`` on ``/mocap_node/<body>/pose`` from ``mocap_optitrack``, one
  topic per rigid body (the end-effector probe; optionally the base markers), already Z-up.

:func:`import_bag` reads a ROS 1 ``.bag`` or a ROS 2 bag (a directory, or one ``.db3`` /
``.mcap`` file) with the pure-Python ``rosbags`` package (``pip install 'kincal[bag]'``, no ROS
installation needed) and builds one dataset row per static pose:

1. the joint names are mapped to model joints (:func:`default_joint_map`, or a YAML file read
   by :func:`load_joint_map`);
2. the clock offset between the two streams is estimated (:func:`estimate_clock_offset`): the
   speed profile of the tool point predicted from the joints (forward kinematics of the
   nominal model) is cross-correlated with the measured probe speed; speed norms do not depend
   on the frame the poses are given in, so this works before the base frame is known;
3. the static plateaus of each stream are found (:func:`kincal.io.plateaus.find_plateaus`),
   and each probe plateau is paired with the joint plateau overlapping it most, on the common
   clock;
4. inside the overlap, each pose sample is paired with the joint sample nearest in time,
   within ``tolerance_s``; the paired samples are averaged (joints: mean; pose: mean position
   and chordal mean rotation) and their spread is reported.

Time is the messages' ``header.stamp`` (``stamps="header"``, default) or the time the bag
recorder received them (``stamps="receive"``). Everything inside is SI: seconds, radians,
metres. The offset convention is that of :func:`kincal.io.motive.import_motive`: ``offset_s``
is added to the joint stamps to put them on the pose clock.
The subpackage, one idea a module: :mod:`~kincal.io.ros_topics` (topic names and the joint
map, shared with the live node :mod:`kincal.ros`), :mod:`.streams` (what a bag holds),
:mod:`.reader` (``rosbags``, ROS 1 / ROS 2, message decoding), :mod:`.clock` (the clock
offset), :mod:`.sync` (pairing on static plateaus) and :mod:`.convert` (the dataset).
"""

from kincal.io.ros_topics import (
    JOINTS_TOPIC,
    check_joint_map,
    default_joint_map,
    load_joint_map,
    mocap_pose_topic,
)
from kincal.io.rosbag.clock import ClockOffset, estimate_clock_offset
from kincal.io.rosbag.convert import BagImport, import_bag
from kincal.io.rosbag.reader import read_bag
from kincal.io.rosbag.streams import BagStreams, JointStates, PoseStream
from kincal.io.rosbag.sync import Synchronised as Synchronised
from kincal.io.rosbag.sync import synchronise

__all__ = [
    "JOINTS_TOPIC",
    "BagImport",
    "BagStreams",
    "ClockOffset",
    "JointStates",
    "PoseStream",
    "check_joint_map",
    "default_joint_map",
    "estimate_clock_offset",
    "import_bag",
    "load_joint_map",
    "mocap_pose_topic",
    "read_bag",
    "synchronise",
]
