"""Record bulletdrive runs as MCAP logs of ROS 2 messages (CDR), ready for Foxglove (and Rerun, ROS 2 tools).

Topics (design §12; message definitions in docs/formats.md):

==================================  ====================================  ======================================
topic                               type                                  content
==================================  ====================================  ======================================
``/tf_static``                      tf2_msgs/msg/TFMessage                base_link -> camera_front (mount pose),
                                                                          camera_front -> camera_front_optical
``/tf``                             tf2_msgs/msg/TFMessage                world -> base_link, every odometry step
``/camera/front/image/compressed``  sensor_msgs/msg/CompressedImage       JPEG or PNG frame (optical frame)
``/camera/front/video``             foxglove_msgs/msg/CompressedVideo     H.264 frame instead (``h264`` format)
``/camera/front/camera_info``       sensor_msgs/msg/CameraInfo            K, P (plumb_bob, zero distortion)
``/camera/front/annotations``       foxglove_msgs/msg/ImageAnnotations    estimate projected into the image, text
``/vehicle/odometry``               nav_msgs/msg/Odometry                 host pose (world) and twist (body)
``/vehicle/speed_mps``              std_msgs/msg/Float64                  speed [m/s]
``/vehicle/steering_rad``           std_msgs/msg/Float64                  road-wheel steering angle [rad]
``/ground_truth/lane``              bulletdrive_msgs/msg/LaneGroundTruth  Δ, ψ, κ, lane index, lane width
``/ground_truth/lane_lines``        foxglove_msgs/msg/SceneUpdate         painted lines in world (written once)
``/perception/estimate``            bulletdrive_msgs/msg/PathEstimate     the run's CNN-PP estimate
``/perception/lines``               foxglove_msgs/msg/SceneUpdate         estimated ego lines in base_link
==================================  ====================================  ======================================

The camera mount (vehicle-frame pose) is stored as MCAP metadata ``bulletdrive.camera`` (the
:meth:`Camera.to_dict` JSON) so that replay rebuilds the exact camera model, and as ``/tf_static`` so that
Foxglove places the camera. Pixel coordinates in ImageAnnotations use Foxglove's convention (origin at the
top-left corner of the top-left pixel), i.e. bulletdrive's pixel-centre coordinates + 0.5 px. Encoding is
``mcap_ros2``'s; the file is written under a temporary name and renamed on :meth:`McapRecorder.close`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer

from bulletdrive import __version__
from bulletdrive.io import CloseOrAbort
from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.images import encode_rgb
from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleState

CAMERA_METADATA = "bulletdrive.camera"
IMAGE_FORMATS = ("jpeg", "png", "h264")


@dataclass(frozen=True)
class Topics:
    """Topic and frame names the recorder writes (defaults: design §12)."""

    image: str = "/camera/front/image/compressed"
    video: str = "/camera/front/video"
    camera_info: str = "/camera/front/camera_info"
    annotations: str = "/camera/front/annotations"
    odometry: str = "/vehicle/odometry"
    speed: str = "/vehicle/speed_mps"
    steering: str = "/vehicle/steering_rad"
    ground_truth: str = "/ground_truth/lane"
    lane_lines: str = "/ground_truth/lane_lines"
    estimate: str = "/perception/estimate"
    estimate_lines: str = "/perception/lines"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    camera_frame: str = "camera_front"
    """The camera body frame (ISO 8855 axes: x forward, y left, z up) at the mount pose."""
    optical_frame: str = "camera_front_optical"
    """frame_id of images, CameraInfo and video: x right, y down, z forward (OpenCV / ROS optical)."""
    world_frame: str = "world"
    vehicle_frame: str = "base_link"


def seconds_to_ns(t: float) -> int:
    return int(round(t * 1e9))


def _quaternion(R: np.ndarray) -> dict[str, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return {"x": x, "y": y, "z": z, "w": w}


def transform(t: float, parent: str, child: str, T: np.ndarray) -> dict[str, Any]:
    """geometry_msgs/TransformStamped: the pose of ``child`` in ``parent`` (4x4 ``T``: child -> parent)."""
    return {
        "header": rs.header(t, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3])},
            "rotation": _quaternion(T[:3, :3]),
        },
    }


def camera_transforms(camera: Camera, topics: Topics, t: float = 0.0) -> list[dict[str, Any]]:
    """base_link -> camera body frame (mount position, yaw/pitch/roll) -> optical frame (x right, y down)."""
    from bulletdrive.sim.camera import _CV_IN_VEHICLE

    T_vc = camera.T_vehicle_camera  # optical -> vehicle
    T_body = np.eye(4)
    T_body[:3, :3] = T_vc[:3, :3] @ _CV_IN_VEHICLE.T
    T_body[:3, 3] = T_vc[:3, 3]
    T_opt = np.eye(4)
    T_opt[:3, :3] = _CV_IN_VEHICLE
    return [
        transform(t, topics.vehicle_frame, topics.camera_frame, T_body),
        transform(t, topics.camera_frame, topics.optical_frame, T_opt),
    ]


def camera_info_msg(camera: Camera, t: float, frame_id: str, distortion: Any = None) -> dict[str, Any]:
    """sensor_msgs/CameraInfo of ``camera`` (P = [K | 0]); ``distortion``: OpenCV-order coefficients
    (default: the camera model's own, zeros for a pinhole), plumb_bob (5) or rational_polynomial (8)."""
    K = camera.K
    P = np.zeros((3, 4))
    P[:, :3] = K
    if distortion is None:
        distortion = tuple(getattr(camera, "dist", ()) or ())
    d = [float(v) for v in distortion]
    d = d + [0.0] * (5 - len(d)) if len(d) < 5 else d
    return {
        "header": rs.header(t, frame_id),
        "height": camera.height,
        "width": camera.width,
        "distortion_model": "rational_polynomial" if len(d) == 8 else "plumb_bob",
        "d": d,
        "k": [float(v) for v in K.ravel()],
        "r": [float(v) for v in np.eye(3).ravel()],
        "p": [float(v) for v in P.ravel()],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def estimate_msg(t: float, est: PathEstimate, frame_id: str) -> dict[str, Any]:
    tm = est.timings_ms or {}
    return {
        "header": rs.header(t, frame_id),
        **est.summary(),
        "heading_available": bool(getattr(est, "heading_available", False)),
        "coeffs": [float(v) for v in est.coeffs],
        "center": [float(v) for v in est.center],
        "x_range_m": [float(v) for v in est.x_range_m],
        "roi_rows_px": [int(v) for v in getattr(est, "roi_rows_px", (-1, -1))],
        "roi_centroids_px": [float(v) for v in getattr(est, "roi_centroids_px", (math.nan, math.nan))],
        "cnn_ms": float(tm.get("cnn", math.nan)),
        "pp_ms": float(tm.get("pp", math.nan)),
        "total_ms": float(tm.get("total", math.nan)),
    }


GREEN = {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}
BLUE = {"r": 0.0, "g": 0.5, "b": 1.0, "a": 1.0}
WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
YELLOW = {"r": 1.0, "g": 0.85, "b": 0.0, "a": 1.0}
_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
LINE_STRIP, LINE_LIST = 0, 2  # foxglove_msgs/LinePrimitive
POINTS_LINE_STRIP = 3  # foxglove_msgs/PointsAnnotation


def _line(points: np.ndarray, kind: int, color: dict, thickness: float, scale_invariant: bool = False) -> dict:
    return {"type": kind, "pose": _IDENTITY_POSE, "thickness": thickness, "scale_invariant": scale_invariant,
            "points": [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2]) if len(p) > 2 else 0.0}
                       for p in points],
            "color": color}


def _entity(t: float, frame_id: str, eid: str, lines: list[dict], frame_locked: bool, **meta: str) -> dict:
    return {"timestamp": rs.stamp(t), "frame_id": frame_id, "id": eid,
            "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": frame_locked,
            "metadata": [{"key": k, "value": v} for k, v in meta.items()], "lines": lines}


def lane_lines_scene(track: Any, t: float, frame_id: str, step_m: float = 1.0) -> dict[str, Any]:
    """foxglove_msgs/SceneUpdate of every painted line of ``track`` in the world frame: entity
    ``lane_line_<j>`` per line j; solid lines as one LINE_STRIP, dashed separators as a LINE_LIST of the
    dashes' segments (~``step_m`` long) [m]."""
    entities = []
    n_lines = track.n_lanes + 1
    for j in range(n_lines):
        if not track.is_dashed(j):
            pts = track.line_polyline(j, step_m=step_m)
            prim = _line(pts, LINE_STRIP, WHITE, 0.15)
        else:
            segs = []
            for a, b in track.dash_intervals(j):
                p = track.line_polyline(j, a, b, step_m=step_m)
                segs.extend(np.repeat(p, 2, axis=0)[1:-1])  # consecutive points as segment pairs
            prim = _line(np.asarray(segs).reshape(-1, 3), LINE_LIST, WHITE, 0.15)
        entities.append(_entity(t, frame_id, f"lane_line_{j}", [prim], False,
                                kind="dashed" if track.is_dashed(j) else "solid", track=track.name))
    return {"deletions": [], "entities": entities}


def estimate_lines_scene(est: PathEstimate, t: float, frame_id: str) -> dict[str, Any]:
    """foxglove_msgs/SceneUpdate of the estimated ego lines (green) and centre path (blue) in ``frame_id``
    (base_link), entity ``ego_lines`` replaced every frame (empty when the estimate has no lines)."""
    lines = []
    for pts, color in ((est.left_line, GREEN), (est.right_line, GREEN), (est.center_line, BLUE)):
        p = np.asarray(pts, float).reshape(-1, 2)
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) >= 2:
            lines.append(_line(np.column_stack([p, np.zeros(len(p))]), LINE_STRIP, color, 0.12))
    return {"deletions": [], "entities": [_entity(t, frame_id, "ego_lines", lines, True)]}


def _fmt(v: float, scale: float, unit: str) -> str:
    return f"{v * scale:+.3f}{unit}" if math.isfinite(v) else "n/a"


def estimate_text(est: PathEstimate) -> str:
    """One line: Δ [m], κ [1/km] and validity of an estimate."""
    state = "valid" if est.valid else f"invalid ({est.reason or '-'})"
    return f"Δ {_fmt(est.offset_m, 1, ' m')}  κ {_fmt(est.curvature_1pm, 1000, ' 1/km')}  {state}"


def image_annotations(est: PathEstimate, camera: Camera, t: float) -> dict[str, Any]:
    """foxglove_msgs/ImageAnnotations: the estimated lines and centre path projected into the image as
    LINE_STRIPs, and :func:`estimate_text` at the top left. Foxglove's pixel origin is the corner of the
    top-left pixel, so bulletdrive's pixel-centre coordinates are shifted by +0.5 px."""
    stamp = rs.stamp(t)
    points = []
    for pts, color in ((est.left_line, GREEN), (est.right_line, GREEN), (est.center_line, BLUE)):
        p = np.asarray(pts, float).reshape(-1, 2)
        if len(p) < 2:
            continue
        uv, depth = camera.project_vehicle(np.column_stack([p, np.zeros(len(p))]))
        ok = np.isfinite(uv).all(axis=1) & (depth > 0) & (np.abs(uv) < 1e5).all(axis=1)
        if ok.sum() < 2:
            continue
        points.append({"timestamp": stamp, "type": POINTS_LINE_STRIP,
                       "points": [{"x": float(u) + 0.5, "y": float(v) + 0.5} for u, v in uv[ok]],
                       "outline_color": color, "outline_colors": [],
                       "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}, "thickness": 2.0})
    size = max(12.0, camera.height / 24)
    label = {"timestamp": stamp, "position": {"x": 8.0, "y": 8.0 + size}, "text": estimate_text(est),
             "font_size": size, "text_color": WHITE if est.valid else YELLOW,
             "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.6}}
    return {"circles": [], "points": points, "labels": [label]}


class McapRecorder(CloseOrAbort):
    """Writes one MCAP log of ROS 2 messages. Times ``t`` are seconds (simulated time for sim runs); they
    become MCAP log/publish times and header stamps in nanoseconds. ``image_format`` "jpeg"/"png" writes
    CompressedImage frames, "h264" foxglove_msgs/CompressedVideo (one Annex B access unit per frame).

    >>> with McapRecorder("run.mcap", camera) as rec:          # doctest: +SKIP
    ...     rec.write_camera_info(0.0); rec.write_image(0.0, rgb)
    """

    def __init__(
        self,
        path: str | Path,
        camera: Camera,
        image_format: str = "jpeg",
        jpeg_quality: int = 95,
        topics: Topics = Topics(),
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        fps: float = 10.0,
    ) -> None:
        if image_format not in IMAGE_FORMATS:
            raise ValueError(f"image_format must be one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
        self.path = Path(path)
        self.camera = camera
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.topics = topics
        self.fps = fps
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._tmp = Path(tmp)
        self._file: BinaryIO = os.fdopen(fd, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
            compression
        ]
        self._writer = Writer(self._file, compression=comp, chunk_size=chunk_size)
        self._writer.start(profile="ros2", library=f"bulletdrive {__version__}")
        self._writer.add_metadata(CAMERA_METADATA, {"camera": json.dumps(camera.to_dict())})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._video: Any = None
        self.closed = False
        self.message_count = 0
        self.image_bytes = 0
        """Bytes of image / video payloads written (for the file-size comparison of formats)."""
        self._static_written = False

    # ------------------------------------------------------------------ low level
    def write(self, topic: str, schema: str, t: float, msg: dict[str, Any]) -> None:
        """Write one message of ROS 2 type ``schema`` (``pkg/msg/Name``) on ``topic`` at time ``t`` [s]."""
        if self.closed:
            raise ValueError(f"{self.path}: recorder is closed")
        if not self._static_written:
            self._static_written = True
            self.write(self.topics.tf_static, rs.TF_MESSAGE, t,
                       {"transforms": camera_transforms(self.camera, self.topics, t)})
        if schema not in self._schemas:
            self._schemas[schema] = self._writer.register_schema(
                name=schema, encoding="ros2msg", data=rs.schema_text(schema).encode()
            )
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[schema]
            )
            self._seq[topic] = 0
        ns = seconds_to_ns(t)
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=ns,
            publish_time=ns,
            data=rs.encode(schema, msg),
            sequence=self._seq[topic],
        )
        self._seq[topic] += 1
        self.message_count += 1

    # ------------------------------------------------------------------ typed writers
    def write_image(
        self, t: float, rgb: np.ndarray, topic: str | None = None, image_format: str | None = None
    ) -> bytes:
        """Compress an (H, W, 3) uint8 RGB frame (JPEG, PNG or an H.264 access unit) and write it; returns
        the compressed bytes."""
        fmt = image_format or self.image_format
        frame = self.topics.optical_frame
        if fmt == "h264":
            from bulletdrive.video import H264Encoder, even_size

            if self._video is None:
                w, h = even_size(rgb.shape[1], rgb.shape[0])
                if (w, h) != (rgb.shape[1], rgb.shape[0]):
                    raise ValueError(f"h264 recording needs even image sizes, got {rgb.shape[1]}x{rgb.shape[0]}")
                self._video = H264Encoder(w, h, fps=self.fps)
            data = self._video.encode(rgb)
            self.write(topic or self.topics.video, rs.COMPRESSED_VIDEO, t,
                       {"timestamp": rs.stamp(t), "frame_id": frame, "data": data, "format": "h264"})
        else:
            data = encode_rgb(rgb, fmt, self.jpeg_quality)
            self.write(topic or self.topics.image, rs.COMPRESSED_IMAGE, t,
                       {"header": rs.header(t, frame), "format": fmt, "data": data})
        self.image_bytes += len(data)
        return data

    def write_camera_info(self, t: float, distortion: Any = None) -> None:
        self.write(
            self.topics.camera_info,
            rs.CAMERA_INFO,
            t,
            camera_info_msg(self.camera, t, self.topics.optical_frame, distortion),
        )

    def write_tf(self, t: float, x: float, y: float, yaw: float, z: float = 0.0) -> None:
        """/tf world -> base_link: the vehicle at (x, y, z) [m] with yaw [rad] (ISO 8855)."""
        from bulletdrive.sim.camera import vehicle_pose_matrix

        T = vehicle_pose_matrix(x, y, yaw, z)
        self.write(self.topics.tf, rs.TF_MESSAGE, t,
                   {"transforms": [transform(t, self.topics.world_frame, self.topics.vehicle_frame, T)]})

    def write_odometry(self, t: float, state: VehicleState) -> None:
        """nav_msgs/Odometry (pose of the CG in the world frame, twist in the vehicle frame) and /tf."""
        msg = {
            "header": rs.header(t, self.topics.world_frame),
            "child_frame_id": self.topics.vehicle_frame,
            "pose": {
                "pose": {
                    "position": {"x": state.x, "y": state.y, "z": 0.0},
                    "orientation": rs.yaw_quaternion(state.yaw),
                },
                "covariance": [0.0] * 36,
            },
            "twist": {
                "twist": {
                    "linear": {"x": state.vx, "y": state.vy, "z": 0.0},
                    "angular": {"x": 0.0, "y": 0.0, "z": state.yaw_rate},
                },
                "covariance": [0.0] * 36,
            },
        }
        self.write(self.topics.odometry, rs.ODOMETRY, t, msg)
        self.write_tf(t, state.x, state.y, state.yaw)

    def write_vehicle(self, t: float, speed_mps: float, steer_rad: float) -> None:
        """Speed [m/s] and road-wheel steering angle [rad] as two std_msgs/Float64 topics."""
        self.write(self.topics.speed, rs.FLOAT64, t, {"data": float(speed_mps)})
        self.write(self.topics.steering, rs.FLOAT64, t, {"data": float(steer_rad)})

    def write_ground_truth(self, t: float, gt: LaneGroundTruth) -> None:
        self.write(
            self.topics.ground_truth,
            rs.LANE_GROUND_TRUTH,
            t,
            {
                "header": rs.header(t, self.topics.vehicle_frame),
                "s_m": float(gt.s_m),
                "lane": int(gt.lane),
                "offset_m": float(gt.offset_m),
                "heading_rad": float(gt.heading_rad),
                "curvature_1pm": float(gt.curvature_1pm),
                "lane_width_m": float(gt.lane_width_m),
            },
        )

    def write_lane_lines(self, t: float, track: Any) -> None:
        """The track's painted lines as one SceneUpdate in the world frame (call once)."""
        self.write(self.topics.lane_lines, rs.SCENE_UPDATE, t,
                   lane_lines_scene(track, t, self.topics.world_frame))

    def write_estimate(self, t: float, est: PathEstimate, topic: str | None = None) -> None:
        """The PathEstimate, its lines as a SceneUpdate in base_link and its ImageAnnotations."""
        self.write(
            topic or self.topics.estimate,
            rs.PATH_ESTIMATE,
            t,
            estimate_msg(t, est, self.topics.vehicle_frame),
        )
        self.write(self.topics.estimate_lines, rs.SCENE_UPDATE, t,
                   estimate_lines_scene(est, t, self.topics.vehicle_frame))
        self.write(self.topics.annotations, rs.IMAGE_ANNOTATIONS, t, image_annotations(est, self.camera, t))

    # ------------------------------------------------------------------ life cycle
    def close(self) -> Path:
        """Finish the MCAP (summary, index) and rename it to its final name; returns the path."""
        if not self.closed:
            self.closed = True
            self._writer.finish()
            self._file.close()
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self._tmp, 0o666 & ~umask)  # mkstemp creates 0600; a log is an ordinary file
            os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the log: nothing is left at ``path``."""
        if not self.closed:
            self.closed = True
            self._file.close()
            self._tmp.unlink(missing_ok=True)
