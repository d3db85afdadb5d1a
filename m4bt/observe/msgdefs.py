"""ROS 2 message definitions, as the text that MCAP's ``ros2msg`` schema encoding carries.

The field lists are those of the ROS 2 interfaces (comments dropped); :func:`schema_text`
joins a type with every type it uses, separated as ``ros2 bag`` and Foxglove expect
(a line of 80 ``=`` then ``MSG: package/Type``). No ROS installation is needed.
"""

from __future__ import annotations

import re

FIELDS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/String": "string data",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "nav_msgs/MapMetaData": (
        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\n"
        "geometry_msgs/Pose origin"
    ),
    "nav_msgs/OccupancyGrid": "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data",
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist"
    ),
    "sensor_msgs/PointField": (
        "uint8 INT8 = 1\nuint8 UINT8 = 2\nuint8 INT16 = 3\nuint8 UINT16 = 4\nuint8 INT32 = 5\n"
        "uint8 UINT32 = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\n"
        "uint8 datatype\nuint32 count"
    ),
    "sensor_msgs/PointCloud2": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n"
        "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense"
    ),
}

_SEPARATOR = "=" * 80


def _used_types(name: str) -> list[str]:
    """The message types that ``name``'s fields use (package/Type), in order of first use."""
    used: list[str] = []
    for line in FIELDS[name].splitlines():
        type_name = re.sub(r"\[.*\]$", "", line.split()[0])
        if "/" in type_name and type_name not in used:
            used.append(type_name)
    return used


def schema_text(name: str) -> str:
    """``name``'s definition followed by those of every type it uses, directly or not."""
    order: list[str] = []
    pending = list(_used_types(name))
    while pending:
        dependency = pending.pop(0)
        if dependency not in order:
            order.append(dependency)
            pending.extend(_used_types(dependency))
    parts = [FIELDS[name]] + [
        f"{_SEPARATOR}\nMSG: {dependency}\n{FIELDS[dependency]}" for dependency in order
    ]
    return "\n".join(parts) + "\n"
