"""Fixtures for the replay tests: synthetic road frames drawn through the camera model, a cheap threshold
segmenter for the real CNN-PP pipeline, and a tiny fake perception for plumbing tests."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate


def road_frame(
    camera: Camera,
    offset_m: float,
    heading_rad: float,
    curvature_1pm: float,
    lane_width_m: float = 3.6,
    seed: int = 0,
) -> np.ndarray:
    """A flat road seen by ``camera``: noisy asphalt, the two solid ego lane lines (0.15 m) of a lane of
    curvature κ, the vehicle at lateral offset Δ and heading error ψ (design §3 signs)."""
    rng = np.random.default_rng(seed)
    h, w = camera.height, camera.width
    img = np.full((h, w, 3), 70, np.uint8)
    img += rng.integers(0, 20, size=(h, w, 1), dtype=np.uint8)
    img[: int(camera.horizon_v()) + 1] = (90, 110, 140)
    x = np.linspace(1.0, 60.0, 240)
    yc = -offset_m - math.tan(heading_rad) * x + 0.5 * curvature_1pm * x**2
    for side in (+1, -1):
        y = yc + side * 0.5 * lane_width_m
        edge_a = np.column_stack([x, y - 0.075, np.zeros_like(x)])
        edge_b = np.column_stack([x, y + 0.075, np.zeros_like(x)])
        uv_a, _ = camera.project_vehicle(edge_a)
        uv_b, _ = camera.project_vehicle(edge_b)
        poly = np.concatenate([uv_a, uv_b[::-1]])
        poly = poly[np.isfinite(poly).all(axis=1)]
        cv2.fillPoly(img, [np.round(poly * 8).astype(np.int32)], (235, 235, 230), cv2.LINE_AA, shift=3)
    return img


class ThresholdSegmenter:
    """Bright paint on dark asphalt: a brightness ramp below the horizon as the lane probability, after a
    5x5 Gaussian blur (a cheap, deterministic stand-in for the CNN; like a CNN's output, and unlike a raw
    per-pixel threshold, it is smooth in the input, so JPEG noise moves it slightly instead of flipping
    pixels across the 0.5 threshold)."""

    def __init__(
        self, camera: Camera | None = None, low: float = 95.0, span: float = 25.0, blur_px: int = 5
    ) -> None:
        self.camera, self.low, self.span, self.blur_px = camera, low, span, blur_px

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
        if self.blur_px > 1:
            g = cv2.GaussianBlur(g, (self.blur_px, self.blur_px), 0)
        prob = np.clip((g - self.low) / self.span, 0.0, 1.0)
        if self.camera is not None:
            prob[: max(0, int(self.camera.horizon_v()) + 4)] = 0.0
        return prob


class FakePerception:
    """Plumbing stand-in: Δ from the mean brightness column of the lower half (deterministic, fast)."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self.frames = 0

    def process(self, rgb: np.ndarray, t: float = math.nan, odometry: tuple | None = None) -> PathEstimate:
        self.frames += 1
        g = rgb[rgb.shape[0] // 2 :].astype(float).mean(axis=2)
        cols = np.arange(g.shape[1])
        u = float((g * cols).sum() / max(g.sum(), 1e-9))
        off = (self.camera.cx - u) / self.camera.width
        est = PathEstimate.from_ground_truth(off, 0.0, 0.0, t=t)
        est.offset_roi_m = off
        est.timings_ms = {"cnn": 1.0, "pp": 0.1, "total": 1.1}
        return est


@pytest.fixture
def make_road():
    return road_frame


@pytest.fixture
def threshold_segmenter():
    return ThresholdSegmenter()


@pytest.fixture
def fake_perception():
    return FakePerception


def sequence(n: int = 12) -> list[LaneGroundTruth]:
    """A slow drift across the lane into a left curve (Δ up to 0.3 m, κ up to 1/200 m), 10 Hz at 20 m/s."""
    out = []
    for i in range(n):
        s = i / max(n - 1, 1)
        out.append(
            LaneGroundTruth(
                s_m=2.0 * i,
                lane=1,
                offset_m=0.3 * math.sin(math.pi * s),
                heading_rad=-0.005 * math.cos(math.pi * s),
                curvature_1pm=s / 200.0,
                lane_width_m=3.6,
            )
        )
    return out


@pytest.fixture
def gt_sequence():
    return sequence


# ---------------------------------------------------------------------------------------------- log writers
ENCODINGS = (
    "ros2-jpeg",
    "ros2-png",
    "ros2-rgb8",
    "ros2-bgr8",
    "ros2-mono8",
    "foxglove-compressed-protobuf",
    "foxglove-compressed-json",
    "foxglove-raw-protobuf",
    "foxglove-raw-json",
)


def write_image_log(
    path,
    frames: list[np.ndarray],
    kind: str,
    topic: str = "/cam/image",
    times_s: list[float] | None = None,
    extra: bool = True,
) -> None:
    """An MCAP with ``frames`` on ``topic`` in one of :data:`ENCODINGS` (plus, if ``extra``, an unrelated
    Float64 topic, so camera detection must go by schema)."""
    from mcap.writer import Writer

    from bulletdrive.replay import foxglove as fx
    from bulletdrive.replay import ros2_schemas as rs

    pb_class = None
    from bulletdrive.replay.images import encode_raw, encode_rgb

    times_s = times_s or [0.05 * i for i in range(len(frames))]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2" if kind.startswith("ros2") else "", library="bulletdrive tests")
        if kind.startswith("ros2"):
            name = rs.COMPRESSED_IMAGE if kind in ("ros2-jpeg", "ros2-png") else rs.IMAGE
            sid = w.register_schema(name, "ros2msg", rs.schema_text(name).encode())
            cid = w.register_channel(topic, "cdr", sid)
        else:
            name = fx.COMPRESSED_IMAGE if "compressed" in kind else fx.RAW_IMAGE
            if kind.endswith("protobuf"):
                from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
                from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
                from mcap_protobuf.schema import build_file_descriptor_set

                pb_class = CompressedImage if "compressed" in kind else RawImage
                fds = build_file_descriptor_set(pb_class).SerializeToString()
                sid = w.register_schema(name, "protobuf", fds)
                cid = w.register_channel(topic, "protobuf", sid)
            else:
                sid = w.register_schema(name, "jsonschema", _json_schema(name))
                cid = w.register_channel(topic, "json", sid)
        if extra:
            fid = w.register_channel(
                "/other/value",
                "cdr",
                w.register_schema(rs.FLOAT64, "ros2msg", rs.schema_text(rs.FLOAT64).encode()),
            )
        for i, (img, t) in enumerate(zip(frames, times_s)):
            ns = int(round(t * 1e9))
            h, wd = img.shape[:2]
            if kind in ("ros2-jpeg", "ros2-png"):
                fmt = kind.split("-")[1]
                data = rs.encode(name, 
                    {"header": rs.header(t, "cam"), "format": fmt, "data": encode_rgb(img, fmt)}
                )
            elif kind.startswith("ros2"):
                enc = kind.split("-")[1]
                raw, step = encode_raw(img, enc)
                data = rs.encode(name, 
                    {
                        "header": rs.header(t, "cam"),
                        "height": h,
                        "width": wd,
                        "encoding": enc,
                        "is_bigendian": 0,
                        "step": step,
                        "data": raw,
                    }
                )
            else:
                ts = {"sec": ns // 10**9, "nsec": ns % 10**9}
                if "compressed" in kind:
                    msg = {
                        "timestamp": ts,
                        "frame_id": "cam",
                        "data": encode_rgb(img, "png"),
                        "format": "png",
                    }
                else:
                    raw, step = encode_raw(img, "rgb8")
                    msg = {
                        "timestamp": ts,
                        "frame_id": "cam",
                        "width": wd,
                        "height": h,
                        "encoding": "rgb8",
                        "step": step,
                        "data": raw,
                    }
                data = _encode_protobuf(pb_class, msg) if kind.endswith("protobuf") else _encode_json(msg)
            w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=i)
            if extra:
                w.add_message(
                    fid,
                    log_time=ns + 1,
                    data=rs.encode(rs.FLOAT64, {"data": float(i)}),
                    publish_time=ns + 1,
                )
        w.finish()


def _encode_protobuf(cls, msg: dict) -> bytes:
    kw = dict(msg)
    ts = kw.pop("timestamp")
    m = cls(**kw)
    m.timestamp.seconds, m.timestamp.nanos = int(ts["sec"]), int(ts["nsec"])
    return m.SerializeToString()


def _json_schema(name: str) -> bytes:
    """``jsonschema`` of foxglove.CompressedImage / RawImage as Foxglove publishes it (bytes as base64)."""
    import json

    time = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
    props = {"timestamp": time, "frame_id": {"type": "string"},
             "data": {"type": "string", "contentEncoding": "base64"}}
    if name.endswith("CompressedImage"):
        props["format"] = {"type": "string"}
    else:
        props.update({k: {"type": "integer"} for k in ("width", "height", "step")}, encoding={"type": "string"})
    return json.dumps({"title": name, "type": "object", "properties": props}).encode()


def _encode_json(msg: dict) -> bytes:
    import base64
    import json

    out = dict(msg)
    out["data"] = base64.b64encode(bytes(out["data"])).decode("ascii")
    return json.dumps(out).encode()


class RecordingPerception(FakePerception):
    """FakePerception that also keeps the frames it saw."""

    def __init__(self, camera: Camera) -> None:
        super().__init__(camera)
        self.seen: list[np.ndarray] = []
        self.times: list[float] = []
        self.odometry: list[tuple | None] = []

    def process(self, rgb: np.ndarray, t: float = math.nan, odometry: tuple | None = None) -> PathEstimate:
        self.seen.append(rgb)
        self.times.append(t)
        self.odometry.append(odometry)
        return super().process(rgb, t)


@pytest.fixture
def write_log():
    return write_image_log


@pytest.fixture
def recording_perception():
    """A factory for run_replay(perception_factory=...) that remembers the instances it made."""
    made: list[RecordingPerception] = []

    def factory(camera: Camera) -> RecordingPerception:
        made.append(RecordingPerception(camera))
        return made[-1]

    factory.made = made
    return factory


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """A randomly initialised DSUNet checkpoint with a 32x64 network input (plumbing only: CLI semantics
    with a real model file, cheap on CPU)."""
    import torch

    from bulletdrive.models.checkpoint import save_checkpoint
    from bulletdrive.models.registry import create_model
    from bulletdrive.models.transform import InputTransform

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny-dsunet.safetensors"
    save_checkpoint(
        path,
        create_model("dsunet"),
        {"architecture": "dsunet", "transform": InputTransform(height=32, width=64)},
    )
    return path
