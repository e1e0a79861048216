"""The one video module: every video bulletdrive writes is H.264 (yuv420p, even width and height) in MP4
through PyAV, which browsers and Foxglove play; H.264 Annex B packets for ``foxglove_msgs/CompressedVideo``
(one frame per message, no B-frames); decoding of such packets and of any video file PyAV reads.

PyAV (``av``) is imported lazily so that ``import bulletdrive`` stays light.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.errors import BadInput
from bulletdrive.io import AtomicOutput, CloseOrAbort

CODEC = "h264"
PIX_FMT = "yuv420p"
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm", ".m4v")


def even_size(width: int, height: int) -> tuple[int, int]:
    """The largest even (width, height) not above the given one (yuv420p needs even sizes) [px]."""
    return max(2, int(width) // 2 * 2), max(2, int(height) // 2 * 2)


def _fit(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """``rgb`` as contiguous uint8 of exactly ``height`` x ``width`` (resized when the size differs)."""
    img = np.ascontiguousarray(rgb[..., :3], dtype=np.uint8)
    if img.shape[:2] != (height, width):
        import cv2

        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    return img


class VideoSink(CloseOrAbort):
    """H.264 MP4 writer (libx264, yuv420p, constant frame rate ``fps``), written to a temporary name and
    renamed on :meth:`close` so no half-written video looks complete. The size is fixed by ``size``
    (width, height) [px], or by the first frame; odd sizes are rounded down to even, other frames resized.

    >>> with VideoSink("out.mp4", fps=10) as sink:      # doctest: +SKIP
    ...     sink.write(rgb)
    """

    def __init__(self, path: str | Path, fps: float = 10.0, size: tuple[int, int] | None = None,
                 crf: int = 23, flag: str = "--video") -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".mov", ".mkv"):
            raise BadInput(f"{flag} {self.path}: expected a .mp4 file name (H.264 video)")
        if not (fps > 0 and math.isfinite(fps)):
            raise BadInput(f"{flag}: frame rate must be positive, got {fps}")
        self._out = AtomicOutput(self.path, suffix=f".tmp{self.path.suffix}")  # fsync + rename on close
        self.tmp = self._out.tmp
        self.fps, self.crf = fps, crf
        self.size = even_size(*size) if size else None
        self.frames = 0
        self._container: Any = None
        self._stream: Any = None

    def _open(self, width: int, height: int) -> None:
        import av

        self.size = self.size or even_size(width, height)
        self._container = av.open(str(self.tmp), mode="w", format="mp4" if self.path.suffix.lower() != ".mkv"
                                  else "matroska")
        rate = Fraction(self.fps).limit_denominator(1000)
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width, self._stream.height = self.size
        self._stream.pix_fmt = PIX_FMT
        self._stream.options = {"crf": str(self.crf), "preset": "veryfast"}

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        import av

        if self._container is None:
            self._open(rgb.shape[1], rgb.shape[0])
        w, h = self.size  # type: ignore[misc]
        frame = av.VideoFrame.from_ndarray(_fit(rgb, w, h), format="rgb24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self, path: str | Path | None = None) -> Path:
        """Flush the encoder, finish the MP4 and rename it to its final name (``path`` when given, e.g. a
        ``*.partial`` name for an incomplete run); returns the path."""
        if path is not None:
            self.path = self._out.path = Path(path)
        if self._container is None:
            self._out.discard()
            raise BadInput(f"{self.path}: no frame was written, so there is no video")
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None
        return self._out.commit()

    def abort(self) -> None:
        """Drop the video: nothing is left at ``path``."""
        if self._container is not None:
            try:
                self._container.close()
            except Exception:  # noqa: BLE001 - a broken half-written file is deleted anyway
                pass
            self._container = None
        self._out.discard()


class H264Encoder:
    """Frames -> H.264 Annex B access units, one per frame, no B-frames, every ``gop`` frames an IDR
    keyframe carrying SPS/PPS (what ``foxglove_msgs/CompressedVideo`` requires)."""

    def __init__(self, width: int, height: int, fps: float = 10.0, crf: int = 23, gop: int = 30) -> None:
        import av

        if width % 2 or height % 2:
            raise ValueError(f"H.264 yuv420p needs even sizes, got {width}x{height}")
        self.width, self.height = width, height
        self._ctx = av.CodecContext.create("libx264", "w")
        self._ctx.width, self._ctx.height = width, height
        self._ctx.pix_fmt = PIX_FMT
        self._ctx.time_base = Fraction(1, 1000)
        self._ctx.framerate = Fraction(fps).limit_denominator(1000)
        self._ctx.options = {"crf": str(crf), "preset": "veryfast", "tune": "zerolatency", "bf": "0",
                             "g": str(gop), "x264-params": "repeat-headers=1:annexb=1"}
        self._ctx.open()
        self.frames = 0

    def encode(self, rgb: np.ndarray, t_s: float | None = None) -> bytes:
        """The access unit of one (H, W, 3) uint8 RGB frame (exactly one packet: zero-latency, no B-frames)."""
        import av

        frame = av.VideoFrame.from_ndarray(_fit(rgb, self.width, self.height), format="rgb24")
        frame.pts = self.frames if t_s is None else int(round(t_s * 1000))
        self.frames += 1
        packets = self._ctx.encode(frame)
        if len(packets) != 1:
            raise RuntimeError(f"libx264 returned {len(packets)} packets for one frame (expected 1)")
        return bytes(packets[0])


class H264Decoder:
    """H.264 Annex B access units (one frame each, as in CompressedVideo) -> RGB frames."""

    def __init__(self, codec: str = CODEC) -> None:
        import av

        self._ctx = av.CodecContext.create(codec, "r")
        self._ctx.options = {"flags": "low_delay"}

    def decode(self, data: bytes) -> np.ndarray | None:
        """RGB (H, W, 3) uint8 of the frame in ``data``; None while the decoder waits for a keyframe.
        Raises ValueError on corrupt data."""
        import av

        try:
            frames = self._ctx.decode(av.Packet(bytes(data)))
        except av.FFmpegError as e:
            raise ValueError(f"corrupt H.264 data ({e})") from None
        return frames[-1].to_ndarray(format="rgb24") if frames else None


def probe(path: str | Path) -> dict[str, Any]:
    """Codec, pixel format, size, frame count and duration [s] of the first video stream of ``path``."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = s.frames or sum(1 for _ in c.demux(s) if _.size)
        dur = float(s.duration * s.time_base) if s.duration is not None else (
            float(c.duration / 1e6) if c.duration else math.nan)
        return {"codec": s.codec_context.name, "pix_fmt": s.codec_context.pix_fmt or s.format.name,
                "width": s.codec_context.width, "height": s.codec_context.height, "frames": int(frames),
                "duration_s": dur, "fps": float(s.average_rate) if s.average_rate else math.nan}


def read_frames(path: str | Path) -> Iterator[tuple[float, np.ndarray]]:
    """(presentation time [s], RGB (H, W, 3) uint8) of every frame of the first video stream of ``path``.
    Raises ValueError (with what PyAV said) on a file or frame that cannot be decoded."""
    import av

    try:
        container = av.open(str(path))
    except (av.FFmpegError, OSError) as e:
        raise ValueError(f"not a readable video ({e})") from None
    with container:
        if not container.streams.video:
            raise ValueError("the file has no video stream")
        s = container.streams.video[0]
        tb = float(s.time_base) if s.time_base else 0.0
        n = 0
        try:
            for frame in container.decode(s):
                t = float(frame.pts * tb) if frame.pts is not None else n / float(s.average_rate or 30)
                n += 1
                yield t, frame.to_ndarray(format="rgb24")
        except av.FFmpegError as e:
            raise ValueError(f"corrupt video after {n} frames ({e})") from None


class PanelVideo:
    """The paper's Fig. 2 panels (camera, probability map, top-down fit) of every perception frame as an
    H.264 MP4 (``drive --video``), at ``scale`` times the two-by-two panel grid size."""

    def __init__(self, path: str | Path, camera: Any, fps: float = 10.0, scale: float = 0.5) -> None:
        self.camera = camera
        size = (int(2 * camera.width * scale), int(2 * camera.height * scale))
        self.sink = VideoSink(path, fps=fps, size=size, flag="--video")
        self.path = self.sink.path

    def write(self, rgb: np.ndarray, prob: np.ndarray | None, est: Any) -> None:
        from bulletdrive.perception import render_panels

        self.sink.write(render_panels(rgb, prob, est, self.camera))

    def close(self) -> Path:
        return self.sink.close()

    def abort(self) -> None:
        self.sink.abort()
