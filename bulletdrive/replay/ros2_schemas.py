"""ros2msg schema texts of the ROS 2 messages bulletdrive writes, in the form MCAP (and Foxglove) expects:
the message definition followed by every dependency after a ``====`` line and a ``MSG: pkg/Name`` line.

Standard types (builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs, nav_msgs) follow their ROS 2
Humble definitions; ``bulletdrive_msgs/msg/LaneGroundTruth`` and ``bulletdrive_msgs/msg/PathEstimate`` are
bulletdrive's own (documented in docs/formats.md). :func:`codec` returns a cached
:class:`~bulletdrive.replay.cdr.MessageCodec` per type.
"""

from __future__ import annotations

import math
from functools import cache

from bulletdrive.replay.cdr import MessageCodec, parse_schema

_SEP = "=" * 80

# Bare definitions (fields only), keyed by ``pkg/Name``.
_DEFS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/Float64": "float64 data",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "Vector3  linear\nVector3  angular",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "nav_msgs/Odometry": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "sensor_msgs/Image": "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data",
    "sensor_msgs/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\n"
    "bool do_rectify",
    "sensor_msgs/CameraInfo": "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
    "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
    "uint32 binning_y\nsensor_msgs/RegionOfInterest roi",
    "bulletdrive_msgs/LaneGroundTruth": (
        "# Exact lane-relative state of the host (bulletdrive design §3 sign conventions)\n"
        "std_msgs/Header header\n"
        "float64 s_m            # arc length along the track centerline [m]\n"
        "int32 lane             # ego lane index, 0 = rightmost\n"
        "float64 offset_m       # lateral offset, positive when the vehicle is left of the lane centre [m]\n"
        "float64 heading_rad    # vehicle yaw minus lane tangent [rad]\n"
        "float64 curvature_1pm  # lane-centre curvature, positive left [1/m]\n"
        "float64 lane_width_m   # ego lane width [m]"
    ),
    "bulletdrive_msgs/PathEstimate": (
        "# CNN-PP perception output for one camera frame (vehicle frame ISO 8855; NaN = not estimated)\n"
        "std_msgs/Header header\n"
        "bool valid\nstring reason\n"
        "float64 offset_m           # default lateral estimate [m]\n"
        "string offset_source       # roi | fit\n"
        "float64 offset_roi_m\nfloat64 offset_roi_px\nfloat64 offset_fit_m\n"
        "float64 heading_rad\nfloat64 curvature_1pm\nfloat64 curvature_raw_1pm\nfloat64 lane_width_m\n"
        "bool offset_available\nbool curvature_available\nbool heading_available\n"
        "float64[4] coeffs          # parallel fit a, b, c_left, c_right: y = a x^2 + b x + c\n"
        "float64[3] center          # centre path a, b, c\n"
        "float64[2] x_range_m\n"
        "int32[2] roi_rows_px       # first and last RoI row [px]\n"
        "float64[2] roi_centroids_px  # RoI centroid columns left, right [px]\n"
        "float64 cnn_ms\nfloat64 pp_ms\nfloat64 total_ms"
    ),
}

_DEPS: dict[str, tuple[str, ...]] = {
    "std_msgs/Header": ("builtin_interfaces/Time",),
    "geometry_msgs/Pose": ("geometry_msgs/Point", "geometry_msgs/Quaternion"),
    "geometry_msgs/PoseWithCovariance": ("geometry_msgs/Pose",),
    "geometry_msgs/Twist": ("geometry_msgs/Vector3",),
    "geometry_msgs/TwistWithCovariance": ("geometry_msgs/Twist",),
    "nav_msgs/Odometry": (
        "std_msgs/Header",
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/TwistWithCovariance",
    ),
    "sensor_msgs/CompressedImage": ("std_msgs/Header",),
    "sensor_msgs/Image": ("std_msgs/Header",),
    "sensor_msgs/CameraInfo": ("std_msgs/Header", "sensor_msgs/RegionOfInterest"),
    "bulletdrive_msgs/LaneGroundTruth": ("std_msgs/Header",),
    "bulletdrive_msgs/PathEstimate": ("std_msgs/Header",),
}

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
FLOAT64 = "std_msgs/msg/Float64"
LANE_GROUND_TRUTH = "bulletdrive_msgs/msg/LaneGroundTruth"
PATH_ESTIMATE = "bulletdrive_msgs/msg/PathEstimate"


def _short(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}"


def _closure(name: str) -> list[str]:
    out: list[str] = []

    def visit(n: str) -> None:
        for d in _DEPS.get(n, ()):
            if d not in out:
                out.append(d)
                visit(d)

    visit(name)
    return out


def schema_text(name: str) -> str:
    """Full ros2msg text of ``name`` (``pkg/msg/Name``) with its dependencies, as stored in MCAP."""
    short = _short(name)
    if short not in _DEFS:
        raise KeyError(f"no ros2msg definition for {name}")
    parts = [_DEFS[short]]
    for dep in _closure(short):
        parts.append(f"{_SEP}\nMSG: {dep}\n{_DEFS[dep]}")
    return "\n".join(parts) + "\n"


@cache
def codec(name: str) -> MessageCodec:
    """CDR codec for one of bulletdrive's known message types."""
    return parse_schema(name, schema_text(name))


def stamp(t: float) -> dict[str, int]:
    """builtin_interfaces/Time from seconds (floor, so negative times stay valid)."""
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def stamp_seconds(st: dict[str, int]) -> float:
    return st["sec"] + st["nanosec"] * 1e-9


def header(t: float, frame_id: str) -> dict:
    return {"stamp": stamp(t), "frame_id": frame_id}


def yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
