"""Recording a run as a ROS 2 bag (MCAP storage) and reading it back, with standard message types.

Written with ``rosbags`` (no ROS install needed; the ``bag`` extra); Foxglove and ``ros2 bag``
open the result. The package:

* :mod:`~naoteleop.record.topics`: the topics and their message types (below);
* :mod:`~naoteleop.record.writer`: :class:`BagRecorder` (crash safety: a killed run stays
  readable up to about its last ``chunk_seconds``);
* :mod:`~naoteleop.record.metadata`: the provisional ``metadata.yaml`` written at each flush;
* :mod:`~naoteleop.record.mcap`: the tolerant MCAP scanner, with the limits that bound what a
  hostile file can cost;
* :mod:`~naoteleop.record.reader`: :func:`read_bag` and :func:`repair_bag`.

Topics (all timestamps are log time = header stamp, see *Time* below):

- ``/tf`` (``tf2_msgs/msg/TFMessage``): the human skeleton as openni_tracker publishes it; one
  message per frame, one transform per valid joint, parent ``openni_depth_frame``, child = joint
  name (``head``, ``neck``, ..., ``right_foot``), translation = joint position [m] in the
  canonical world frame, rotation identity. Read back by the one OpenNI tf reader
  (:mod:`naoteleop.sources.openni_tf`), which ``sources.load`` uses too.
- ``/nao_left_arm``, ``/nao_right_arm``, ``/nao_left_leg``, ``/nao_right_leg``
  (``geometry_msgs/msg/PointStamped``, the seed's topics): effector targets of LArm, RArm, LLeg,
  RLeg, frame_id ``torso`` [m].
- ``/nao_support_state`` (``std_msgs/msg/String``): ``"double"`` | ``"left"`` | ``"right"``.
- ``/nao_support_polygon`` (``geometry_msgs/msg/PolygonStamped``): support polygon (z = 0) in the
  sole frame of the supporting foot (``l_sole`` / ``r_sole``; ``l_sole`` in double support) [m];
  Point32 stores float32, so vertices come back rounded to float32.
- ``/joint_commands``, ``/joint_states`` (``sensor_msgs/msg/JointState``): joint angles commanded
  and measured [rad], NAOqi names; velocity and effort left empty.
- ``/naoteleop/recording`` (``std_msgs/msg/String``): JSON written once at open, with the format
  version and ``start_time_ns``.

The state and the polygon are two topics because Foxglove draws a ``PolygonStamped`` in its 3D
panel and shows a ``String`` in its raw-message / state-transition panels; one message cannot do both.

Bag: rosbag2 metadata version 8 (the format of Iron and later; untested with Humble's reader),
message definitions from rosbags' ROS 2 Humble type store (these types are unchanged since).
Not tried against a real ``ros2 bag`` or Foxglove here (no ROS install); the tests use rosbags'
own reader as the stand-in.

Time: every message is stamped ``start_ns + round(t_s * 1e9)`` where ``t_s`` is the run time [s]
given to the ``write_*`` call and ``start_ns`` is the wall-clock time (ns since the Unix epoch)
when the recorder opened, unless given. The reader returns ``t_s`` back (quantised to 1 ns).
"""

from __future__ import annotations

from naoteleop.record.mcap import DEFAULT_LIMITS, RawMessage, ScanLimits, scan_mcap
from naoteleop.record.reader import (
    JointTrack,
    Recording,
    SkeletonTrack,
    TfMessages,
    read_bag,
    read_tf_messages,
    repair_bag,
)
from naoteleop.record.topics import (
    FORMAT_VERSION,
    JOINT_TOPICS,
    MESSAGE_TYPES,
    META_TOPIC,
    SKELETON_PARENT_FRAME,
    SKELETON_TOPIC,
    SUPPORT_FRAMES,
    SUPPORT_POLYGON_TOPIC,
    SUPPORT_STATE_TOPIC,
    SUPPORT_STATES,
    TARGET_FRAME,
    TARGET_TOPICS,
)
from naoteleop.record.writer import BagRecorder
from naoteleop.skeleton import OPENNI_JOINTS

__all__ = [
    "DEFAULT_LIMITS",
    "FORMAT_VERSION",
    "JOINT_TOPICS",
    "MESSAGE_TYPES",
    "META_TOPIC",
    "OPENNI_JOINTS",
    "SKELETON_PARENT_FRAME",
    "SKELETON_TOPIC",
    "SUPPORT_FRAMES",
    "SUPPORT_POLYGON_TOPIC",
    "SUPPORT_STATES",
    "SUPPORT_STATE_TOPIC",
    "TARGET_FRAME",
    "TARGET_TOPICS",
    "BagRecorder",
    "JointTrack",
    "RawMessage",
    "Recording",
    "ScanLimits",
    "SkeletonTrack",
    "TfMessages",
    "read_bag",
    "read_tf_messages",
    "repair_bag",
    "scan_mcap",
]
