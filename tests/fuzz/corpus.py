"""The fuzz corpus: malformed inputs of every kind bulletdrive reads, generated at test time (small: a few KB
each), and the builders the cases in ``test_fuzz_cli.py`` use.

A :class:`Corpus` writes into one folder. ``log(...)`` writes an MCAP log of ROS 2 messages with whatever is
wrong with it (metadata, CameraInfo, side topics of another shape, odd times, raw/compressed payloads);
``text`` / ``json`` write any other file; ``checkpoint(...)`` a safetensors checkpoint with the given
metadata or weights."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.sim.camera import Camera


def _encoder(schema: str, text: str):
    """CDR encoder for ros2msg ``text`` of ``schema`` (``mcap_ros2``, as the recorder uses)."""
    from mcap_ros2._dynamic import serialize_dynamic

    enc = serialize_dynamic(schema, text)[schema]
    return lambda msg: bytes(enc(rs.plain(msg)))

CAM = Camera(width=96, height=72)
"""The camera of the corpus logs (small: the cases are about input handling, not perception)."""

STRING_SCHEMA = ("std_msgs/msg/String", "string data")


def deep_json(levels: int = 10_000) -> str:
    """JSON nested ``levels`` deep (arrays)."""
    return "[" * levels + "]" * levels


def road(seed: int = 0) -> np.ndarray:
    """A plain road-like frame for ``CAM`` (asphalt, two bright lines)."""
    rng = np.random.default_rng(seed)
    img = np.full((CAM.height, CAM.width, 3), 70, np.uint8) + rng.integers(0, 10, (CAM.height, CAM.width, 1),
                                                                           dtype=np.uint8)
    img[: CAM.height // 2] = (90, 110, 140)
    for x0 in (20, 76):
        cv2.line(img, (CAM.width // 2 + (x0 - 48) // 4, CAM.height // 2), (x0, CAM.height - 1), (235, 235, 230), 2)
    return img


def jpeg(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def jpeg_with_size(width: int, height: int) -> bytes:
    """A valid small JPEG whose start-of-frame header claims ``width`` x ``height``."""
    data = bytearray(jpeg(road()))
    i = data.find(b"\xff\xc0")
    data[i + 5 : i + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


class _Log:
    """Thin MCAP writer: ROS 2 schemas by name (or custom ros2msg text), one channel per topic."""

    def __init__(self, path: Path, chunk_size: int = 1 << 20, compression: str = "zstd") -> None:
        self.f = open(path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}[compression]
        self.w = Writer(self.f, chunk_size=chunk_size, compression=comp)
        self.w.start(profile="ros2", library="bulletdrive fuzz corpus")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.codecs: dict[str, Any] = {}

    def channel(self, topic: str, schema: str, text: str | None = None, encoding: str = "ros2msg",
                message_encoding: str = "cdr", data: bytes | None = None) -> int:
        if topic not in self.channels:
            key = f"{schema}|{text}|{encoding}"
            if key not in self.schemas:
                raw = data if data is not None else (text or rs.schema_text(schema)).encode()
                self.schemas[key] = self.w.register_schema(schema, encoding, raw)
            self.channels[topic] = self.w.register_channel(topic, message_encoding, self.schemas[key])
            if encoding == "ros2msg":
                self.codecs[topic] = _encoder(schema, text or rs.schema_text(schema))
        return self.channels[topic]

    def message(self, topic: str, t_ns: int, msg: dict[str, Any] | None = None, payload: bytes | None = None) -> None:
        data = payload if payload is not None else self.codecs[topic](msg)
        self.w.add_message(self.channels[topic], log_time=t_ns, publish_time=min(t_ns, 2**64 - 1), data=data)

    def close(self) -> None:
        self.w.finish()
        self.f.close()


class Corpus:
    """Writes malformed inputs into ``root``; every builder returns the path it wrote."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._n = 0

    def path(self, name: str) -> Path:
        self._n += 1
        return self.root / f"{self._n:03d}-{name}"

    # ------------------------------------------------------------------ plain files
    def text(self, name: str, text: str | bytes) -> Path:
        p = self.path(name)
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        return p

    def json(self, name: str, obj: Any) -> Path:
        return self.text(name, json.dumps(obj))

    def folder(self, name: str) -> Path:
        p = self.path(name)
        p.mkdir()
        return p

    def file_blocker(self) -> Path:
        """A plain file: an output path "under" it cannot be created."""
        return self.text("blocker", "not a folder\n")

    # ------------------------------------------------------------------ MCAP logs
    def log(
        self,
        name: str = "log.mcap",
        frames: int = 3,
        metadata: Any = "default",
        camera_info: dict[str, Any] | None = None,
        side: list[tuple[str, str, str | None, list[dict[str, Any]]]] = (),
        image: Any = None,
        t0_ns: int = 1_000_000_000,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        image_channel: dict[str, Any] | None = None,
    ) -> Path:
        """A log of ``frames`` compressed camera frames of :data:`CAM` plus, optionally: ``metadata`` (the
        ``bulletdrive.camera`` JSON: "default" the exact camera, None none, a dict / str written as given),
        one ``camera_info`` message (fields override a valid CameraInfo), ``side`` topics (topic, schema,
        ros2msg text or None for the shipped one, messages), ``image(i) -> (schema, msg)`` for custom camera
        messages, ``image_channel`` (keyword arguments of the camera channel, e.g. a protobuf schema)."""
        p = self.path(name)
        log = _Log(p, chunk_size=chunk_size, compression=compression)
        if metadata is not None:
            md = CAM.to_dict() if metadata == "default" else metadata
            log.w.add_metadata("bulletdrive.camera", {"camera": md if isinstance(md, str) else json.dumps(md)})
        if camera_info is not None:
            log.channel("/camera/front/camera_info", rs.CAMERA_INFO)
            from bulletdrive.replay.record import camera_info_msg

            log.message("/camera/front/camera_info", t0_ns, {**camera_info_msg(CAM, 1.0, "cam"),
                                                               **camera_info})
        for topic, schema, text, msgs in side:
            log.channel(topic, schema, text)
            for k, m in enumerate(msgs):
                log.message(topic, t0_ns + k * 100_000_000, m)
        for i in range(frames):
            t = t0_ns + i * 100_000_000
            if image_channel is not None:
                log.channel("/camera/front/image", **image_channel)
                log.message("/camera/front/image", t, payload=image(i) if image else b"\x00" * 16)
                continue
            schema, msg = image(i) if image else (rs.COMPRESSED_IMAGE, {
                "header": rs.header(min(t * 1e-9, 2e9), "cam"), "format": "jpeg", "data": jpeg(road(i))})
            log.channel("/camera/front/image", schema)
            log.message("/camera/front/image", t, msg)
        log.close()
        return p

    def camera_dict(self, **changes: Any) -> dict[str, Any]:
        """:data:`CAM` as ``Camera.to_dict`` with top-level or ``mount.`` fields changed (None removes)."""
        d = json.loads(json.dumps(CAM.to_dict()))
        for k, v in changes.items():
            target, key = (d["mount"], k[6:]) if k.startswith("mount.") else (d, k)
            if v is None:
                target.pop(key, None)
            else:
                target[key] = v
        return d

    # ------------------------------------------------------------------ checkpoints
    def checkpoint(self, name: str = "ckpt.safetensors", meta: Any = "default", tensors: dict | None = None,
                   nan_weights: bool = False, raw_meta: str | None = None) -> Path:
        """A tiny DSUNet checkpoint (32x64 input) with ``meta`` merged into (or, for a non-dict, replacing)
        the valid metadata; ``raw_meta`` the metadata string as is; ``nan_weights`` one weight set to NaN."""
        import torch
        from safetensors.torch import save

        from bulletdrive.models.registry import create_model

        torch.manual_seed(0)
        model = create_model("dsunet")
        state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
        if nan_weights:
            k = next(k for k, v in state.items() if v.is_floating_point() and v.ndim == 4)
            state[k].view(-1)[0] = math.nan
        if tensors is not None:
            state = tensors
        base = {"format": "bulletdrive-segmenter", "format_version": 1, "architecture": "dsunet", "kwargs": {},
                "output": "sigmoid", "dtype": "float32", "logit_offset": 0.0,
                "transform": {"crop_top": 0.4, "crop_bottom": 1.0, "height": 32, "width": 64,
                              "mean": [0.5, 0.5, 0.5], "std": [0.25, 0.25, 0.25]}}
        if raw_meta is None:
            if meta == "default":
                m: Any = base
            elif isinstance(meta, dict):
                m = {**base, **meta}
                m = {k: v for k, v in m.items() if v is not _DROP}
            else:
                m = meta
            raw_meta = json.dumps(m)
        p = self.path(name)
        p.write_bytes(save(state, metadata={"bulletdrive": raw_meta}))
        return p


_DROP = object()
"""In ``Corpus.checkpoint(meta=...)``: remove this key from the valid metadata."""
DROP = _DROP


def flip_bytes(data: bytes, rng: np.random.Generator, n: int) -> bytes:
    """``data`` with ``n`` random bytes replaced by random values (positions and values from ``rng``)."""
    buf = bytearray(data)
    for pos in rng.integers(0, len(buf), n):
        buf[int(pos)] = int(rng.integers(0, 256))
    return bytes(buf)


def write_dataset(root: Path, frames: int = 4, camera: Camera = Camera(width=160, height=120)) -> Path:
    """A minimal bulletdrive dataset (``frames`` plain road frames, empty masks, ground truth) for the commands
    that need one to reach the input under test (``eval --config``, ``train --resume``)."""
    for sub in ("images", "masks", "lanes"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    recs = []
    for k in range(frames):
        files = {"image": f"images/{k:06d}.png", "mask": f"masks/{k:06d}.png", "lanes": f"lanes/{k:06d}.png"}
        rgb = np.full((camera.height, camera.width, 3), 70 + k, np.uint8)
        cv2.imwrite(str(root / files["image"]), rgb)
        cv2.imwrite(str(root / files["mask"]), np.zeros((camera.height, camera.width), np.uint8))
        cv2.imwrite(str(root / files["lanes"]), np.zeros((camera.height, camera.width), np.uint8))
        recs.append({"id": k, "track": "synthetic", "unit": 0, "split": "train", "t": 0.1 * k, "offset_m": 0.0,
                     "heading_rad": 0.0, "curvature_1pm": 0.0, "lane_width_m": 3.5, "files": files})
    (root / "frames.jsonl").write_text("".join(json.dumps(f) + "\n" for f in recs))
    (root / "dataset.json").write_text(json.dumps({"format": "bulletdrive-lanes", "version": 1,
                                                   "camera": camera.to_dict(), "frames": frames}))
    return root
