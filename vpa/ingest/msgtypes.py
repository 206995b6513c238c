"""Message type names as bags spell them, and what each type can serve as.

ROS 2 bags name types ``pkg/msg/Type``; ROS 1 bags (through rosbags) and ROS 2 bags of the
Dashing era write ``pkg/Type``; MCAP files of Foxglove write ``foxglove.RawImage``. Every name
is compared in its canonical form (:func:`canonical`: ``pkg/msg/Type``; other spellings as
they are), so a type is accepted whichever way a bag spells it, and an error names the type as
the bag spells it next to the canonical names accepted.
"""

from __future__ import annotations

RAW_IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
FOXGLOVE_RAW_IMAGE = "foxglove.RawImage"
FOXGLOVE_COMPRESSED_IMAGE = "foxglove.CompressedImage"
IMAGE_TYPES = (RAW_IMAGE, COMPRESSED_IMAGE, FOXGLOVE_RAW_IMAGE, FOXGLOVE_COMPRESSED_IMAGE)
"""Canonical names of the image types."""

RAW_IMAGE_TYPES = (RAW_IMAGE, FOXGLOVE_RAW_IMAGE)
COMPRESSED_IMAGE_TYPES = (COMPRESSED_IMAGE, FOXGLOVE_COMPRESSED_IMAGE)

POSE_TYPES = ("geometry_msgs/msg/Pose", "geometry_msgs/msg/PoseStamped")
"""Types whose actions are, by default, the change between frames (``action_mode = auto``)."""

ACTION_TYPES = (
    "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "sensor_msgs/msg/JointState",
    *POSE_TYPES, "std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray",
    "geometry_msgs/msg/Point", "geometry_msgs/msg/PointStamped",
)
"""Canonical names of the types robots publish commands in (``--list-topics`` marks them)."""


def canonical(msgtype: str) -> str:
    """The canonical spelling of a message type name.

    ``sensor_msgs/Image`` and ``sensor_msgs/msg/Image`` → ``sensor_msgs/msg/Image``; a name
    without ``/`` (``foxglove.RawImage``) is returned as it is.
    """
    if "/" not in msgtype:
        return msgtype
    # as rosbags.typesys.msg.normalize_msgtype, without importing rosbags for a name
    package, _, name = msgtype.rpartition("/")
    if package.rpartition("/")[2] in ("msg", "action"):
        return msgtype
    return f"{package}/msg/{name}"


def is_image(msgtype: str) -> bool:
    """Whether ``msgtype`` (any spelling) is an image type."""
    return canonical(msgtype) in IMAGE_TYPES
