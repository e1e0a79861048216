"""Record bulletdrive runs as MCAP logs of ROS 2 messages (CDR), readable by Foxglove and ROS 2 tools.

Topics (design §12; message definitions in docs/formats.md):

==================================  ====================================  ==================================
topic                               type                                  content
==================================  ====================================  ==================================
``/camera/front/image/compressed``  sensor_msgs/msg/CompressedImage       JPEG or PNG camera frame
``/camera/front/camera_info``       sensor_msgs/msg/CameraInfo            K, P (plumb_bob, zero distortion)
``/vehicle/odometry``               nav_msgs/msg/Odometry                 host pose (world) and twist (body)
``/vehicle/speed_mps``              std_msgs/msg/Float64                  speed [m/s]
``/vehicle/steering_rad``           std_msgs/msg/Float64                  road-wheel steering angle [rad]
``/ground_truth/lane``              bulletdrive_msgs/msg/LaneGroundTruth  Δ, ψ, κ, lane index, lane width
``/perception/estimate``            bulletdrive_msgs/msg/PathEstimate     the run's CNN-PP estimate
==================================  ====================================  ==================================

The camera mount (vehicle-frame pose) is not part of CameraInfo; it is stored as MCAP metadata
``bulletdrive.camera`` (the :meth:`Camera.to_dict` JSON) so that replay rebuilds the exact camera model.
The file is written under a temporary name and renamed on :meth:`McapRecorder.close`.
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
from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.images import encode_rgb
from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleState

CAMERA_METADATA = "bulletdrive.camera"


@dataclass(frozen=True)
class Topics:
    """Topic names the recorder writes (defaults: design §12)."""

    image: str = "/camera/front/image/compressed"
    camera_info: str = "/camera/front/camera_info"
    odometry: str = "/vehicle/odometry"
    speed: str = "/vehicle/speed_mps"
    steering: str = "/vehicle/steering_rad"
    ground_truth: str = "/ground_truth/lane"
    estimate: str = "/perception/estimate"
    camera_frame: str = "camera_front"
    """frame_id of images and CameraInfo."""
    world_frame: str = "world"
    vehicle_frame: str = "base_link"


def seconds_to_ns(t: float) -> int:
    return int(round(t * 1e9))


def camera_info_msg(camera: Camera, t: float, frame_id: str) -> dict[str, Any]:
    """sensor_msgs/CameraInfo of ``camera`` (its distortion as plumb_bob / rational_polynomial; P = [K | 0])."""
    K = camera.K
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {
        "header": rs.header(t, frame_id),
        "height": camera.height,
        "width": camera.width,
        "distortion_model": "rational_polynomial" if len(camera.dist) == 8 else "plumb_bob",
        "d": np.array(camera.dist, dtype=float) if camera.dist else np.zeros(5),
        "k": K.ravel(),
        "r": np.eye(3).ravel(),
        "p": P.ravel(),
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
        "coeffs": list(est.coeffs),
        "center": list(est.center),
        "x_range_m": list(est.x_range_m),
        "roi_rows_px": [int(v) for v in getattr(est, "roi_rows_px", (-1, -1))],
        "roi_centroids_px": [float(v) for v in getattr(est, "roi_centroids_px", (math.nan, math.nan))],
        "cnn_ms": float(tm.get("cnn", math.nan)),
        "pp_ms": float(tm.get("pp", math.nan)),
        "total_ms": float(tm.get("total", math.nan)),
    }


class McapRecorder:
    """Writes one MCAP log of ROS 2 messages. Times ``t`` are seconds (simulated time for sim runs); they
    become MCAP log/publish times and header stamps in nanoseconds.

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
    ) -> None:
        if image_format not in ("jpeg", "png"):
            raise ValueError(f"image_format must be 'jpeg' or 'png', got {image_format!r}")
        self.path = Path(path)
        self.camera = camera
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.topics = topics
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
        self.closed = False
        self.message_count = 0

    # ------------------------------------------------------------------ low level
    def write(self, topic: str, schema: str, t: float, msg: dict[str, Any]) -> None:
        """Write one message of ROS 2 type ``schema`` (``pkg/msg/Name``) on ``topic`` at time ``t`` [s]."""
        if self.closed:
            raise ValueError(f"{self.path}: recorder is closed")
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
            data=rs.codec(schema).encode(msg),
            sequence=self._seq[topic],
        )
        self._seq[topic] += 1
        self.message_count += 1

    # ------------------------------------------------------------------ typed writers
    def write_image(
        self, t: float, rgb: np.ndarray, topic: str | None = None, image_format: str | None = None
    ) -> bytes:
        """Compress an (H, W, 3) uint8 RGB frame (JPEG or PNG) and write it; returns the compressed bytes."""
        fmt = image_format or self.image_format
        data = encode_rgb(rgb, fmt, self.jpeg_quality)
        self.write(
            topic or self.topics.image,
            rs.COMPRESSED_IMAGE,
            t,
            {"header": rs.header(t, self.topics.camera_frame), "format": fmt, "data": data},
        )
        return data

    def write_camera_info(self, t: float) -> None:
        self.write(
            self.topics.camera_info,
            rs.CAMERA_INFO,
            t,
            camera_info_msg(self.camera, t, self.topics.camera_frame),
        )

    def write_odometry(self, t: float, state: VehicleState) -> None:
        """nav_msgs/Odometry: pose of the CG in the world frame, twist in the vehicle frame."""
        msg = {
            "header": rs.header(t, self.topics.world_frame),
            "child_frame_id": self.topics.vehicle_frame,
            "pose": {
                "pose": {
                    "position": {"x": state.x, "y": state.y, "z": 0.0},
                    "orientation": rs.yaw_quaternion(state.yaw),
                }
            },
            "twist": {
                "twist": {
                    "linear": {"x": state.vx, "y": state.vy, "z": 0.0},
                    "angular": {"x": 0.0, "y": 0.0, "z": state.yaw_rate},
                }
            },
        }
        self.write(self.topics.odometry, rs.ODOMETRY, t, msg)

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
                "s_m": gt.s_m,
                "lane": int(gt.lane),
                "offset_m": gt.offset_m,
                "heading_rad": gt.heading_rad,
                "curvature_1pm": gt.curvature_1pm,
                "lane_width_m": gt.lane_width_m,
            },
        )

    def write_estimate(self, t: float, est: PathEstimate, topic: str | None = None) -> None:
        self.write(
            topic or self.topics.estimate,
            rs.PATH_ESTIMATE,
            t,
            estimate_msg(t, est, self.topics.vehicle_frame),
        )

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

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
