"""A plain video file (MP4/MOV/MKV/AVI/WebM, any codec PyAV decodes) as a replay log: the frames on
``/video/image`` (sensor_msgs/msg/Image, rgb8) at their presentation times, and, with a constant speed
(``--speed-mps``), ``/video/speed_mps`` (std_msgs/msg/Float64) and ``/video/odometry`` (nav_msgs/msg/Odometry:
straight ahead at that speed) at every frame time, standing in for the vehicle's odometry. The camera model
comes from ``--camera`` (no calibration travels in a video file). Profile: ``replay/video.toml``."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput
from bulletdrive.replay.reader import ChannelInfo, LogFault, McapLog

IMAGE_TOPIC = "/video/image"
SPEED_TOPIC = "/video/speed_mps"
ODOMETRY_TOPIC = "/video/odometry"


class VideoLog(McapLog):
    """A video file opened for replay; same interface as :class:`McapLog`."""

    def __init__(self, path: str | Path, speed_mps: float | None = None) -> None:  # noqa: D107
        import av

        self.path = Path(path)
        if not self.path.is_file():
            what = "not a file (a folder?)" if self.path.exists() else "no such file"
            raise BadInput(f"{self.path}: {what}, expected a video file")
        self.size = self.path.stat().st_size
        if self.size == 0:
            raise BadInput(f"{self.path}: empty file (0 bytes), expected a video file")
        if speed_mps is not None and not (math.isfinite(speed_mps) and speed_mps >= 0):
            raise BadInput(f"--speed-mps: expected a speed >= 0 [m/s], got {speed_mps}")
        self.speed_mps = speed_mps
        self.metadata: dict[str, dict[str, str]] = {}
        self.fault: str | None = None
        self.indexed = True
        self.profile = "video"
        self._buffer = None
        try:
            with av.open(str(self.path)) as c:
                if not c.streams.video:
                    raise BadInput(f"{self.path}: the file has no video stream")
                s = c.streams.video[0]
                self.codec = s.codec_context.name
                self.width, self.height = s.codec_context.width, s.codec_context.height
                tb = float(s.time_base)
                # Packets outside the container's edit list (an MP4 cut without re-encoding) are demuxed with
                # the discard flag and never decoded: they are not frames of this video.
                pts = sorted(p.pts for p in c.demux(s) if p.size and p.pts is not None and not p.is_discard)
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001 - PyAV/FFmpeg errors of all kinds mean: not a readable video
            raise BadInput(f"{self.path}: not a readable video ({type(e).__name__}: {e})") from None
        if not pts or not self.width:
            raise BadInput(f"{self.path}: no video frames (codec {self.codec or '-'})")
        self._times_ns = [int(round((p - pts[0]) * tb * 1e9)) for p in pts]
        t0, t1 = self._times_ns[0], self._times_ns[-1]
        n = len(pts)
        self.channels = {1: ChannelInfo(1, IMAGE_TOPIC, "video", "sensor_msgs/msg/Image", self.codec, b"", n,
                                        t0, t1, decoder=self._image)}
        if speed_mps is not None:
            v = float(speed_mps)
            self.channels[2] = ChannelInfo(2, SPEED_TOPIC, "constant", "std_msgs/msg/Float64", "", b"", n, t0, t1,
                                           decoder=lambda _: {"data": v})
            self.channels[3] = ChannelInfo(3, ODOMETRY_TOPIC, "constant", "nav_msgs/msg/Odometry", "", b"", n, t0,
                                           t1, decoder=self._odometry)

    def _image(self, data: bytes) -> dict[str, Any]:
        return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "video"}, "height": self.height,
                "width": self.width, "encoding": "rgb8", "is_bigendian": 0, "step": 3 * self.width, "data": data}

    def _odometry(self, data: bytes) -> dict[str, Any]:
        t = int.from_bytes(data, "little", signed=True) * 1e-9
        x = float(self.speed_mps or 0.0) * t
        return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "world"}, "child_frame_id": "base_link",
                "pose": {"pose": {"position": {"x": x, "y": 0.0, "z": 0.0},
                                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
                "twist": {"twist": {"linear": {"x": float(self.speed_mps or 0.0), "y": 0.0, "z": 0.0},
                                    "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}}}

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[ChannelInfo, int, bytes]]:
        """Per frame time: the frame (decoded RGB bytes, if wanted), then the constant side topics."""
        wanted = [c for c in self.channels.values() if c.topic in set(topics)]
        side = [c for c in wanted if c.topic != IMAGE_TOPIC]
        if not any(c.topic == IMAGE_TOPIC for c in wanted):
            for t in self._times_ns:
                for c in side:
                    yield c, t, t.to_bytes(8, "little", signed=True)
            return
        from bulletdrive.video import read_frames

        k = 0
        try:
            for _, rgb in read_frames(self.path):
                t = self._times_ns[min(k, len(self._times_ns) - 1)]
                k += 1
                yield self.channels[1], t, rgb.tobytes()
                for c in side:
                    yield c, t, t.to_bytes(8, "little", signed=True)
        except ValueError as e:
            self.fault = f"video is corrupt after {k} of {len(self._times_ns)} frames ({e})"
            raise LogFault(self.fault) from None
