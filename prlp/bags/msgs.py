"""Message type stores (standard ROS types plus ``vision_msgs``) and the canonical type names.

rosbags ships the standard ROS 1 (Noetic) and ROS 2 (Humble) types except ``vision_msgs`` (and,
for Noetic, ``tf2_msgs``), so their
``Detection2DArray`` definitions (ROS 1 ``vision_msgs`` 1.x and ROS 2 ``vision_msgs`` 4.x) are
registered here. Bags written by rosbags or ROS embed their definitions, so reading never depends
on these stores except for ROS 2 bags recorded without definitions.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
IMU = "sensor_msgs/msg/Imu"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
DETECTION2DARRAY = "vision_msgs/msg/Detection2DArray"

#: Accepted message types per sensors-file role.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "camera_image": (IMAGE, COMPRESSED_IMAGE),
    "camera_info": (CAMERA_INFO,),
    "lidar": (POINTCLOUD2,),
    "odometry": (ODOMETRY,),
    "gps": (NAVSATFIX,),
    "imu": (IMU,),
    "detections": (DETECTION2DARRAY,),
    "tf_static": (TFMESSAGE,),
}

_VISION_ROS2 = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n"
    ),
}

_VISION_ROS1 = {
    # tf2_msgs is not in rosbags' Noetic store either.
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "vision_msgs/msg/BoundingBox2D": (
        "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n"
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nsensor_msgs/Image source_img\n"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n"
    ),
}


@cache
def typestore(ros: Literal[1, 2]) -> Typestore:
    """The standard type store of ROS 1 Noetic or ROS 2 Humble with ``vision_msgs`` registered.

    Args:
        ros: ROS major version (1 or 2).

    Returns:
        A type store (cached; treat it as read-only).
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    types = {}
    for name, text in (_VISION_ROS1 if ros == 1 else _VISION_ROS2).items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store
