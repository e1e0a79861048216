"""The ROS 2 message types bulletdrive writes: their ros2msg schema texts and CDR encoders, from the reference
libraries (no hand-written codec).

Standard types (builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs, nav_msgs, tf2_msgs) come from the
ROS 2 Humble type store of ``rosbags``; ``foxglove_msgs`` (SceneUpdate, ImageAnnotations, CompressedVideo and
their parts, field for field as published in github.com/foxglove/schemas ``ros_foxglove_msgs/ros2``) and
bulletdrive's own ``bulletdrive_msgs`` (docs/formats.md) are registered in that store from the message
definitions below. :func:`schema_text` gives the text MCAP stores (the definition, then every dependency after
a ``====`` line and ``MSG: pkg/Name``, as ``rosbags`` generates it); :func:`encode` serializes a ``dict`` with
``mcap_ros2`` (missing fields get zero values); :func:`typestore` serves ROS 1 / ROS 2 bag writing and reading.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
FLOAT64 = "std_msgs/msg/Float64"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
SCENE_UPDATE = "foxglove_msgs/msg/SceneUpdate"
IMAGE_ANNOTATIONS = "foxglove_msgs/msg/ImageAnnotations"
COMPRESSED_VIDEO = "foxglove_msgs/msg/CompressedVideo"
LANE_GROUND_TRUTH = "bulletdrive_msgs/msg/LaneGroundTruth"
PATH_ESTIMATE = "bulletdrive_msgs/msg/PathEstimate"

# foxglove_msgs (ros_foxglove_msgs/ros2, comments dropped; constants kept) --------------------------------
_FOXGLOVE: dict[str, str] = {
    "Color": "float64 r\nfloat64 g\nfloat64 b\nfloat64 a",
    "Point2": "float64 x\nfloat64 y",
    "KeyValuePair": "string key\nstring value",
    "ArrowPrimitive": "geometry_msgs/Pose pose\nfloat64 shaft_length\nfloat64 shaft_diameter\n"
    "float64 head_length\nfloat64 head_diameter\nfoxglove_msgs/Color color",
    "CubePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color",
    "SpherePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color",
    "CylinderPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfloat64 bottom_scale\n"
    "float64 top_scale\nfoxglove_msgs/Color color",
    "LinePrimitive": "uint8 LINE_STRIP=0\nuint8 LINE_LOOP=1\nuint8 LINE_LIST=2\nuint8 type\n"
    "geometry_msgs/Pose pose\nfloat64 thickness\nbool scale_invariant\ngeometry_msgs/Point[] points\n"
    "foxglove_msgs/Color color\nfoxglove_msgs/Color[] colors\nuint32[] indices",
    "TriangleListPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Point[] points\nfoxglove_msgs/Color color\n"
    "foxglove_msgs/Color[] colors\nuint32[] indices\nfoxglove_msgs/KeyValuePair[] metadata",
    "TextPrimitive": "geometry_msgs/Pose pose\nbool billboard\nfloat64 font_size\nbool scale_invariant\n"
    "foxglove_msgs/Color color\nstring text\nfoxglove_msgs/KeyValuePair[] metadata",
    "ModelPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nfoxglove_msgs/Color color\n"
    "bool use_embedded_materials\nstring url\nstring mime_type\nuint8[] data",
    "SceneEntity": "builtin_interfaces/Time timestamp\nstring frame_id\nstring id\n"
    "builtin_interfaces/Duration lifetime\nbool frame_locked\nfoxglove_msgs/KeyValuePair[] metadata\n"
    "foxglove_msgs/ArrowPrimitive[] arrows\nfoxglove_msgs/CubePrimitive[] cubes\n"
    "foxglove_msgs/SpherePrimitive[] spheres\nfoxglove_msgs/CylinderPrimitive[] cylinders\n"
    "foxglove_msgs/LinePrimitive[] lines\nfoxglove_msgs/TriangleListPrimitive[] triangles\n"
    "foxglove_msgs/TextPrimitive[] texts\nfoxglove_msgs/ModelPrimitive[] models",
    "SceneEntityDeletion": "builtin_interfaces/Time timestamp\nuint8 MATCHING_ID=0\nuint8 ALL=1\nuint8 type\n"
    "string id",
    "SceneUpdate": "foxglove_msgs/SceneEntityDeletion[] deletions\nfoxglove_msgs/SceneEntity[] entities",
    "CircleAnnotation": "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nfloat64 diameter\n"
    "float64 thickness\nfoxglove_msgs/Color fill_color\nfoxglove_msgs/Color outline_color",
    "PointsAnnotation": "builtin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 POINTS=1\nuint8 LINE_LOOP=2\n"
    "uint8 LINE_STRIP=3\nuint8 LINE_LIST=4\nuint8 type\nfoxglove_msgs/Point2[] points\n"
    "foxglove_msgs/Color outline_color\nfoxglove_msgs/Color[] outline_colors\nfoxglove_msgs/Color fill_color\n"
    "float64 thickness",
    "TextAnnotation": "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nstring text\n"
    "float64 font_size\nfoxglove_msgs/Color text_color\nfoxglove_msgs/Color background_color",
    "ImageAnnotations": "foxglove_msgs/CircleAnnotation[] circles\nfoxglove_msgs/PointsAnnotation[] points\n"
    "foxglove_msgs/TextAnnotation[] labels",
    "CompressedVideo": "builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format",
}

# bulletdrive_msgs (docs/formats.md) ------------------------------------------------------------------------
_BULLETDRIVE: dict[str, str] = {
    "LaneGroundTruth": (
        "# Exact lane-relative state of the host (bulletdrive design §3 sign conventions)\n"
        "std_msgs/Header header\n"
        "float64 s_m            # arc length along the track centerline [m]\n"
        "int32 lane             # ego lane index, 0 = rightmost\n"
        "float64 offset_m       # lateral offset, positive when the vehicle is left of the lane centre [m]\n"
        "float64 heading_rad    # vehicle yaw minus lane tangent [rad]\n"
        "float64 curvature_1pm  # lane-centre curvature, positive left [1/m]\n"
        "float64 lane_width_m   # ego lane width [m]"
    ),
    "PathEstimate": (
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


def extra_definitions() -> dict[str, str]:
    """The message definitions bulletdrive adds to the ROS 2 Humble store: ``pkg/msg/Name`` -> ros2msg text."""
    out = {f"foxglove_msgs/msg/{k}": v for k, v in _FOXGLOVE.items()}
    out.update({f"bulletdrive_msgs/msg/{k}": v for k, v in _BULLETDRIVE.items()})
    return out


@cache
def typestore(ros1: bool = False) -> Any:
    """A ``rosbags`` type store: ROS 2 Humble (``ros1``: ROS 1 Noetic, whose Header has ``seq``, for the
    message definitions of ROS 1 bags) plus :func:`extra_definitions`."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in extra_definitions().items():
        types.update(get_types_from_msg(text, name))
    if ros1:  # ROS 2 types Noetic lacks (tf2_msgs/msg/TFMessage, ...), on Noetic's Header
        types.update({k: v for k, v in typestore().fielddefs.items() if k not in ts.fielddefs})
    ts.register(types)
    return ts


@cache
def schema_text(name: str) -> str:
    """Full ros2msg text of ``name`` (``pkg/msg/Name``) with its dependencies, as stored in MCAP."""
    ts = typestore()
    if name not in ts.types:
        raise KeyError(f"no ros2msg definition for {name}")
    return ts.generate_msgdef(name, ros_version=2)[0]


@cache
def _encoder(name: str) -> Any:
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(name, schema_text(name))[name]


def plain(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into lists and Python numbers (what ``mcap_ros2``'s
    encoder accepts; ``bytes`` stay bytes)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (bytes, bytearray)):
        return value.tolist()
    return value


def encode(name: str, msg: dict[str, Any]) -> bytes:
    """CDR (little endian) payload of ``msg`` as message type ``name``, serialized by ``mcap_ros2``."""
    return bytes(_encoder(name)(plain(msg)))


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
