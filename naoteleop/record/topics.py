"""What a naoteleop bag holds: topics, their ROS 2 message types, the format version; and the
lazy import of ``rosbags`` (the ``bag`` extra)."""

from __future__ import annotations

from typing import Any, Literal

from naoteleop.errors import DependencyMissingError
from naoteleop.nao import SUPPORTS
from naoteleop.sources.openni_tf import OPENNI_PARENT

SKELETON_TOPIC = "/tf"
SKELETON_PARENT_FRAME = OPENNI_PARENT
TARGET_TOPICS: dict[str, str] = {
    "LArm": "/nao_left_arm",
    "RArm": "/nao_right_arm",
    "LLeg": "/nao_left_leg",
    "RLeg": "/nao_right_leg",
}
TARGET_FRAME = "torso"
SUPPORT_STATE_TOPIC = "/nao_support_state"
SUPPORT_POLYGON_TOPIC = "/nao_support_polygon"
SUPPORT_STATES = SUPPORTS
SUPPORT_FRAMES = {"double": "l_sole", "left": "l_sole", "right": "r_sole"}
JOINT_TOPICS: dict[str, str] = {"commands": "/joint_commands", "states": "/joint_states"}
META_TOPIC = "/naoteleop/recording"
FORMAT_VERSION = 1

MESSAGE_TYPES: dict[str, str] = {
    SKELETON_TOPIC: "tf2_msgs/msg/TFMessage",
    **{topic: "geometry_msgs/msg/PointStamped" for topic in TARGET_TOPICS.values()},
    SUPPORT_STATE_TOPIC: "std_msgs/msg/String",
    SUPPORT_POLYGON_TOPIC: "geometry_msgs/msg/PolygonStamped",
    JOINT_TOPICS["commands"]: "sensor_msgs/msg/JointState",
    JOINT_TOPICS["states"]: "sensor_msgs/msg/JointState",
    META_TOPIC: "std_msgs/msg/String",
}
"""Topic -> ROS 2 message type of every topic the recorder writes."""

BAG_VERSION: Literal[8] = 8  # rosbag2 metadata version 8 (Iron+); QoS profiles stored as a YAML string


def rosbags() -> Any:
    """The ``rosbags`` package (imported on first use), or :class:`DependencyMissingError`."""
    try:
        import rosbags.rosbag2
        import rosbags.typesys
    except ImportError as err:
        raise DependencyMissingError(
            f"ROS bag recording needs the 'rosbags' package ({err}); install naoteleop[bag]"
        ) from err
    return rosbags


def typestore() -> Any:
    """rosbags' ROS 2 Humble type store (the message definitions the recorder writes)."""
    typesys = rosbags().typesys
    return typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
