"""The fuzz suite through the CLI, in-process: every malformed input of the corpus gives exit 2 with one line
and no traceback, and writes nothing (or, where recovery is the documented behaviour, exit 0 with what was
refused reported on one line). Each replay case also stays under 1 GB of traced peak memory.

Adding a case is one line in :data:`CASES`: ``Case(id, argv builder, text the one line must contain)``; the
builder gets a :class:`Env` (the corpus, a valid log, a tiny checkpoint, a small dataset, a fresh ``out``)."""
from __future__ import annotations

import json
import math
import re
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from bulletdrive.cli import main
from bulletdrive.replay import ros2_schemas as rs

from .corpus import DROP, STRING_SCHEMA, Corpus, deep_json, jpeg_with_size, write_dataset

MEMORY_CAP_BYTES = 1 << 30


@dataclass
class Env:
    c: Corpus
    log: Path
    ckpt: Path
    data: Path
    out: Path
    tmp: Path

    def replay(self, log: Path | str, *extra: str) -> list[str]:
        """``bulletdrive replay`` of ``log`` with the tiny checkpoint on the plain torch runtime."""
        return ["replay", str(log), "--model", str(self.ckpt), "--runtime", "torch", "--controller", "none",
                "--quiet", "--out", str(self.out), *extra]

    def profile(self, toml: str) -> str:
        return str(self.c.text("profile.toml", toml))


@dataclass(frozen=True)
class Case:
    id: str
    argv: Callable[[Env], list[str]]
    needle: str
    expect: int = 2


def _renamed(schema: str, field: str, new: str) -> str:
    """The ros2msg text of ``schema`` with its first field ``field`` renamed ``new``."""
    text, n = re.subn(rf"^(\w+ ){field}\b", rf"\g<1>{new}", rs.schema_text(schema), count=1, flags=re.M)
    assert n == 1, (schema, field)
    return text


def _gt_renamed() -> str:
    return _renamed(rs.LANE_GROUND_TRUTH, "offset_m", "offset")


def _est_renamed() -> str:
    return _renamed(rs.PATH_ESTIMATE, "curvature_1pm", "kappa")


def _scene(e, text) -> list[str]:
    """``collect`` with the scene profile ``text``; nothing may be written."""
    return ["collect", "--tracks", "train-1", "--frames", "2", "--scene", str(e.c.text("scene.toml", text)),
            "--out", str(e.out / "data")]


def _gt_msg(**kw):
    return {"header": rs.header(1.0, "m"), "s_m": 1.0, "lane": 0, "offset": 0.1, "offset_m": 0.1,
            "heading_rad": 0.0, "curvature_1pm": 0.0, "lane_width_m": 3.5, **kw}


def _raw(width: int, height: int, step: int, data: bytes, encoding: str = "rgb8"):
    return lambda i: (rs.IMAGE, {"header": rs.header(1.0, "c"), "height": height, "width": width,
                                  "encoding": encoding, "is_bigendian": 0, "step": step, "data": data})


def _png_of_size(width: int, height: int) -> bytes:
    import cv2
    import numpy as np

    ok, buf = cv2.imencode(".png", np.zeros((height, width), np.uint8))
    return buf.tobytes()


def _compressed(data: bytes | Callable[[int], bytes], fmt: str = "jpeg"):
    return lambda i: (rs.COMPRESSED_IMAGE, {"header": rs.header(1.0, "c"), "format": fmt,
                                            "data": data(i) if callable(data) else data})


def _truncated_single_chunk(e: Env) -> list[str]:
    full = e.c.log("one-chunk.mcap", frames=4)
    cut = e.c.text("cut.mcap", full.read_bytes()[: full.stat().st_size // 2])
    return e.replay(cut)


def _track(e: Env, **changes) -> str:
    import json

    from bulletdrive.track.presets import preset_path

    d = json.loads(preset_path("track7").read_text())
    for k, v in changes.items():
        if k.startswith("spec."):
            d["spec"][k[5:]] = v
        elif k.startswith("start."):
            d["start"][k[6:]] = v
        else:
            d[k] = v
    return str(e.c.text("track.json", json.dumps(d).replace('"INF"', "1e999")))


def _track_curvier(e: Env) -> str:
    import json

    from bulletdrive.track.presets import preset_path

    d = json.loads(preset_path("track7").read_text())
    d["spec"]["min_radius_m"] = 2 / max(abs(k) for k in d["profile"]["kappa_1pm"])  # half the profile's
    return str(e.c.text("track.json", json.dumps(d)))


def _preset(e: Env, lateral: str = "", longitudinal: str = "") -> str:
    return str(e.c.text("preset.toml", f'type = "mpc"\n[lateral]\n{lateral}\n[longitudinal]\n{longitudinal}\n'))


def _drive(e: Env, *extra: str) -> list[str]:
    return ["drive", "--model", "oracle", "--agents", "0", "--distance", "20", "--quiet", "--report",
            str(e.out), *extra]


def _eval(e: Env, *extra: str) -> list[str]:
    return ["eval", "--model", "oracle", "--data", str(e.data), "--quiet", "--out", str(e.out), *extra]


def _state(e: Env, kind: str) -> list[str]:
    """``train --resume`` with a training state of the wrong shape (``kind``)."""
    import torch

    ckpt = e.tmp / "t.safetensors"
    st: object
    if kind == "list":
        st = [1, 2, 3]
    elif kind == "weights":
        st = {"model": "dsunet", "weights": {"conv.weight": torch.zeros(3)}, "optimizer": {}, "step": 0,
              "epoch": 0, "elapsed_s": 0.0, "history": {}, "best": {}, "rng": {}, "torch_rng": torch.get_rng_state()}
    else:
        st = {"model": "dsunet", "weights": "abc"}
    torch.save(st, e.tmp / "t.state.pt")
    return ["train", "--model", "dsunet", "--data", str(e.data), "--out", str(ckpt), "--resume", "--quiet",
            "--max-steps", "1", "--threads", "1"]


def _int8_corrupt(e: Env) -> list[str]:
    """The fast runtime with a corrupt copy of the shipped int8 file as the only one: refused with one warning,
    the next runtime used (the tiny checkpoint keeps the case cheap; tests/models cover a parseable file whose
    graph does not compile)."""
    from bulletdrive.models import fast
    from bulletdrive.resources import resource_dir

    bad = e.tmp / "int8"
    bad.mkdir()
    src = (resource_dir("models") / "dsunet.int8.onnx").read_bytes()
    (bad / "dsunet.int8.onnx").write_bytes(src[: len(src) // 3])
    e._restore = fast.int8_folders
    fast.int8_folders = lambda: [bad]
    fast._WARNED.clear()
    log = e.c.log("one-frame.mcap", frames=1)
    return e.replay(log)[:4] + ["--runtime", "fast"] + e.replay(log)[6:]


# fmt: off
CASES: list[Case] = [
    # --- MCAP: bulletdrive.camera metadata (item 1), degenerate and nonsensical cameras (item 3)
    Case("meta-no-K", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K=None))), "missing field 'K'"),
    Case("meta-no-mount", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(mount=None))), "missing field 'mount'"),
    Case("meta-K-string", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K="abc"))), "camera K"),
    Case("meta-K-2x2", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K=[[1, 0], [0, 1]]))), "3x3"),
    Case("meta-K-zeros", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K=[[0] * 3] * 3))), "focal"),
    Case("meta-width-0", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(width=0))), "width"),
    Case("meta-width-string", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(width="wide"))), "width"),
    Case("meta-mount-string", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(mount="front"))), "mount"),
    Case("meta-not-json", lambda e: e.replay(e.c.log(metadata="{nope")), "not valid JSON"),
    Case("meta-deep", lambda e: e.replay(e.c.log(metadata=deep_json())), "nested 10000 levels"),
    Case("meta-list", lambda e: e.replay(e.c.log(metadata="[1, 2]")), "expected a JSON object"),
    Case("meta-nan-focal", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K=[[math.nan, 0, 47.5], [0, math.nan, 35.5], [0, 0, 1]]))), "NaN"),
    Case("meta-negative-focal", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(K=[[-80, 0, 47.5], [0, -80, 35.5], [0, 0, 1]]))), "positive focal"),
    Case("meta-nan-pitch", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(**{"mount.pitch_rad": math.nan}))), "NaN"),
    Case("meta-inf-height", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(**{"mount.z_m": 1e999}))), "Infinity"),
    Case("meta-inf-literal", lambda e: e.replay(e.c.log(metadata=json.dumps(e.c.camera_dict(**{"mount.z_m": "INF"})).replace('"INF"', "1e999"))), "z_m"),
    Case("meta-negative-height", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(**{"mount.z_m": -1.3}))), "above the ground"),
    Case("meta-pitched-up", lambda e: e.replay(e.c.log(metadata=e.c.camera_dict(**{"mount.pitch_rad": -1.2}))), "no ground is visible"),
    Case("flag-negative-height", lambda e: e.replay(e.log, "--camera-height-m", "-1"), "--camera-height-m"),
    Case("flag-nan-pitch", lambda e: e.replay(e.log, "--camera-pitch-deg", "nan"), "--camera-pitch-deg"),
    Case("flag-pitched-up", lambda e: e.replay(e.log, "--camera-pitch-deg", "-80"), "no ground is visible"),
    # --- MCAP: CameraInfo, --camera files, profile cameras
    Case("caminfo-K-zeros", lambda e: e.replay(e.c.log(metadata=None, camera_info={"k": [0.0] * 9})), "CameraInfo"),
    Case("caminfo-K-inf", lambda e: e.replay(e.c.log(metadata=None, camera_info={"k": [math.inf] * 9})), "CameraInfo"),
    Case("caminfo-height-0", lambda e: e.replay(e.c.log(metadata=None, camera_info={"height": 0})), "height"),
    Case("camera-file-K-zeros", lambda e: e.replay(e.log, "--camera", str(e.c.json("cam.json", e.c.camera_dict(K=[[0] * 3] * 3)))), "--camera"),
    Case("camera-file-K-inf", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.json", '{"width": 96, "height": 72, "fov_y_deg": 60, "K": [[1e999, 0, 1], [0, 1e999, 1], [0, 0, 1]], "mount": {}}'))), "--camera"),
    Case("camera-file-height-0", lambda e: e.replay(e.log, "--camera", str(e.c.json("cam.json", e.c.camera_dict(height=0)))), "height"),
    Case("camera-file-deep", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.json", deep_json()))), "nested 10000"),
    Case("camera-file-folder", lambda e: e.replay(e.log, "--camera", str(e.c.folder("cams"))), "is a folder"),
    Case("camera-file-binary", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.json", b"\xff\xfe\x00garbage"))), "UTF-8"),
    Case("camera-toml-fx-0", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.toml", "width = 96\nheight = 72\nfx = 0.0\nfy = 80.0\ncx = 47.5\ncy = 35.5\n"))), "--camera"),
    Case("camera-toml-nan", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.toml", "width = 96\nheight = 72\nfx = nan\nfy = 80.0\ncx = 47.5\ncy = 35.5\n"))), "--camera"),
    Case("camera-yaml-deep", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.yaml", "a: " + "[" * 10000 + "]" * 10000 + "\n"))), "--camera"),
    Case("camera-yaml-garbage", lambda e: e.replay(e.log, "--camera", str(e.c.text("cam.yaml", "camera_matrix: [1, 2\n  - :"))), "YAML"),
    Case("camera-preset-unknown", lambda e: e.replay(e.log, "--camera", "no-such-camera"), "no such camera preset"),
    Case("profile-fx-0", lambda e: e.replay(e.log, "--profile", e.profile("[camera]\nwidth = 96\nheight = 72\nfx = 0.0\ncx = 47.5\ncy = 35.5\n")), "focal"),
    Case("profile-height-0", lambda e: e.replay(e.log, "--profile", e.profile("[camera]\nwidth = 96\nheight = 0\nfx = 80.0\ncx = 47.5\ncy = 35.5\n")), "height"),
    Case("profile-nan-fx", lambda e: e.replay(e.log, "--profile", e.profile("[camera]\nwidth = 96\nheight = 72\nfx = nan\n")), "finite"),
    Case("profile-invalid-utf8", lambda e: e.replay(e.log, "--profile", str(e.c.text("p.toml", b"name = \"\xff\xfe\"\n"))), "UTF-8"),
    Case("profile-folder", lambda e: e.replay(e.log, "--profile", str(e.c.folder("p.toml"))), "--profile"),
    # --- MCAP: side topics whose fields differ from the expected schema
    Case("gt-renamed-field", lambda e: e.replay(e.c.log(side=[("/gt", rs.LANE_GROUND_TRUTH, _gt_renamed(), [_gt_msg()])])), "no field 'offset_m'"),
    Case("estimate-renamed-field", lambda e: e.replay(e.c.log(side=[("/est", rs.PATH_ESTIMATE, _est_renamed(), [{"curvature_available": True}])])), "no field 'curvature_1pm'"),
    Case("odometry-other-type", lambda e: e.replay(e.c.log(side=[("/odo", "std_msgs/msg/Float64", None, [{"data": 1.0}])]), "--profile", e.profile('odometry_topic = "/odo"\n')), "no field 'pose'"),
    Case("speed-topic-string", lambda e: e.replay(e.c.log(side=[("/speed", *STRING_SCHEMA, [{"data": "12.5"}])]), "--profile", e.profile('[speed]\ntopic = "/speed"\n')), "not a number"),
    Case("speed-field-missing", lambda e: e.replay(e.c.log(side=[("/speed", "std_msgs/msg/Float64", None, [{"data": 1.0}])]), "--profile", e.profile('[speed]\ntopic = "/speed"\nfield = "twist.x"\n')), "no field 'twist.x'"),
    Case("protobuf-bad-descriptor", lambda e: e.replay(e.c.log(frames=2, image_channel={"schema": "foxglove.CompressedImage", "encoding": "protobuf", "message_encoding": "protobuf", "data": b"\x0a\xff\xff\xff garbage"})), "cannot read schema"),
    Case("time-2^63", lambda e: e.replay(e.c.log(t0_ns=2**63)), "log time"),
    Case("time-2038", lambda e: e.replay(e.c.log(t0_ns=2**31 * 10**9)), "log time"),
    Case("time-max-u64", lambda e: e.replay(e.c.log(frames=1, t0_ns=2**64 - 1)), "log time"),
    # --- MCAP: image payloads (caps, one-line decoder errors)
    Case("raw-step-2^32", lambda e: e.replay(e.c.log(image=_raw(1, 1, 2**32 - 1, b"\x00" * 12))), "row step"),
    Case("raw-8000x8000", lambda e: e.replay(e.c.log(frames=1, image=_raw(8000, 8000, 0, b"\x00" * 64))), "outside the limits"),
    Case("png-8000x8000", lambda e: e.replay(e.c.log(frames=1, image=_compressed(lambda i: _png_of_size(8000, 8000), "png"))), "outside the limits"),
    Case("raw-yuv-odd-width", lambda e: e.replay(e.c.log(image=_raw(3, 2, 0, b"\x00" * 12, "yuv422"))), "cannot be converted"),
    Case("jpeg-empty", lambda e: e.replay(e.c.log(image=_compressed(b""))), "empty jpeg"),
    Case("jpeg-65000x65000", lambda e: e.replay(e.c.log(image=_compressed(jpeg_with_size(65000, 65000)))), "outside the limits"),
    Case("jpeg-garbage", lambda e: e.replay(e.c.log(image=_compressed(b"\xff\xd8\xff" + b"\x00" * 40))), "corrupt jpeg"),
    Case("truncated-single-chunk", _truncated_single_chunk, "truncated"),
    # --- other log sources (ROS bags, rosbag2 folders, videos): unreadable ones are one line
    Case("bag-random-bytes", lambda e: e.replay(e.c.text("run.bag", bytes(range(256)) * 4)), "run.bag"),
    Case("db3-random-bytes", lambda e: e.replay(e.c.text("run.db3", bytes(range(256)) * 4)), "run.db3"),
    Case("rosbag2-empty-folder", lambda e: e.replay(e.c.folder("bag2")), "bag2"),
    Case("video-random-bytes", lambda e: e.replay(e.c.text("drive.mp4", bytes(range(256)) * 16)), "drive.mp4"),
    Case("video-empty", lambda e: e.replay(e.c.text("drive.mp4", b"")), "drive.mp4"),
    # --- --labels
    Case("labels-time-not-int", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", '{"lanes": [], "h_samples": [], "log_time_ns": "soon"}\n'))), "log_time_ns"),
    Case("labels-time-float", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", '{"lanes": [], "h_samples": [], "log_time_ns": 1.5}\n'))), "log_time_ns"),
    Case("labels-deep", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", deep_json() + "\n"))), "nested 10000"),
    Case("labels-lane-strings", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", '{"lanes": [["a"]], "h_samples": [1]}\n'))), "lanes"),
    Case("labels-not-object", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", "[1, 2]\n"))), "not an object"),
    Case("labels-binary", lambda e: e.replay(e.log, "--labels", str(e.c.text("l.json", b"\xff\xfe\xfd\n"))), "UTF-8"),
    # --- checkpoints (metadata of the wrong shape, NaN weights or normalisation, a huge input)
    Case("ckpt-meta-list", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta=[1, 2]))), "not a bulletdrive-segmenter"),
    Case("ckpt-version-string", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"format_version": "abc"}))), "format_version"),
    Case("ckpt-kwargs-list", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"kwargs": [1]}))), "kwargs"),
    Case("ckpt-no-transform", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"transform": DROP}))), "transform"),
    Case("ckpt-transform-height-0", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"transform": {"height": 0, "width": 64}}))), "transform"),
    Case("ckpt-output-tanh", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"output": "tanh"}))), "output"),
    Case("ckpt-logit-offset-string", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"logit_offset": "abc"}))), "logit_offset"),
    Case("ckpt-no-output-recovers", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"output": DROP}))), "", expect=0),
    Case("ckpt-huge-input", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"transform": {"height": 160000, "width": 320000}}))), "exceeds 2048"),
    Case("ckpt-nan-weights", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(nan_weights=True))), "NaN or inf"),
    Case("ckpt-nan-std", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(raw_meta='{"format": "bulletdrive-segmenter", "architecture": "dsunet", "transform": {"std": [NaN, 1, 1]}}'))), "not valid JSON"),
    Case("ckpt-zero-std", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"transform": {"height": 32, "width": 64, "std": [0, 1, 1]}}))), "std positive"),
    Case("ckpt-deep-meta", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(raw_meta=deep_json()))), "nested 10000"),
    Case("ckpt-huge-kwargs", lambda e: e.replay(e.log, "--model", str(e.c.checkpoint(meta={"kwargs": {"base": 10**9}}))), "kwargs"),
    Case("ckpt-random-bytes", lambda e: e.replay(e.log, "--model", str(e.c.text("r.safetensors", bytes(range(256)) * 8))), "not a readable safetensors"),
    Case("ckpt-truncated", lambda e: e.replay(e.log, "--model", str(e.c.text("t.safetensors", e.ckpt.read_bytes()[:5000]))), "checkpoint"),
    # --- track.json (NaN/inf numbers, deep nesting, a profile beyond its own spec) and track generate
    Case("track-nan-start", lambda e: ["track", "show", _track(e, **{"start.x_m": math.nan}), "--out", str(e.out / "t.png")], "not valid JSON"),
    Case("track-inf-start", lambda e: ["track", "show", _track(e, **{"start.heading_rad": "INF"}), "--out", str(e.out / "t.png")], "start.heading_rad"),
    Case("track-nan-length", lambda e: ["track", "show", _track(e, length_m=math.nan), "--out", str(e.out / "t.png")], "not valid JSON"),
    Case("track-inf-length", lambda e: ["track", "show", _track(e, length_m="INF"), "--out", str(e.out / "t.png")], "length_m"),
    Case("track-lane-width-0", lambda e: ["track", "show", _track(e, **{"spec.lane_width_m": 0}), "--out", str(e.out / "t.png")], "lane_width_m"),
    Case("track-curvier-than-spec", lambda e: ["track", "show", _track_curvier(e), "--out", str(e.out / "t.png")], "min_radius_m"),
    Case("track-profile-scalar", lambda e: ["track", "show", _track(e, profile={"s_m": 5, "kappa_1pm": 0}), "--out", str(e.out / "t.png")], "profile"),
    Case("track-deep", lambda e: ["track", "show", str(e.c.text("track.json", deep_json())), "--out", str(e.out / "t.png")], "nested 10000"),
    Case("track-binary", lambda e: ["track", "show", str(e.c.text("track.json", b"\xff\xd8\xff")), "--out", str(e.out / "t.png")], "UTF-8"),
    Case("xodr-garbage", lambda e: ["track", "show", str(e.c.text("road.xodr", bytes(range(256)) * 4)), "--out", str(e.out / "t.png")], "road.xodr"),
    Case("xodr-empty", lambda e: ["track", "show", str(e.c.text("road.xodr", b"")), "--out", str(e.out / "t.png")], "road.xodr"),
    Case("xodr-no-roads", lambda e: ["track", "show", str(e.c.text("road.xodr", '<?xml version="1.0"?><OpenDRIVE><header/></OpenDRIVE>')), "--out", str(e.out / "t.png")], "road.xodr"),
    Case("xodr-nan-length", lambda e: ["track", "show", str(e.c.text("road.xodr", '<?xml version="1.0"?><OpenDRIVE><header/><road id="1" length="nan" junction="-1"><planView><geometry s="0" x="0" y="0" hdg="0" length="nan"><line/></geometry></planView><lanes><laneSection s="0"><center><lane id="0" type="none"/></center><right><lane id="-1" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right></laneSection></lanes></road></OpenDRIVE>')), "--out", str(e.out / "t.png")], "road.xodr"),
    Case("track-elevation-1e300", lambda e: ["track", "generate", "--length", "1000", "--lanes", "2", "--elevation", "1e300", "--out", str(e.out)], "elevation_m"),
    # --- TOML configs: controller presets and perception configs
    Case("preset-target-speed-nan", lambda e: _drive(e, "--controller", _preset(e, longitudinal="target_speed_mps = nan")), "target_speed_mps"),
    Case("preset-target-speed-negative", lambda e: _drive(e, "--controller", _preset(e, longitudinal="target_speed_mps = -5.0")), "target_speed_mps"),
    Case("preset-q-lateral-nan", lambda e: _drive(e, "--controller", _preset(e, lateral="q_lateral = nan")), "q_lateral"),
    Case("preset-max-iter-0", lambda e: _drive(e, "--controller", _preset(e, lateral="max_iter = 0")), "max_iter"),
    Case("preset-horizon-100000", lambda e: _drive(e, "--controller", _preset(e, lateral="horizon_s = 100000.0")), "horizon_s"),
    Case("preset-dt-1e-5", lambda e: _drive(e, "--controller", _preset(e, lateral="dt_s = 1e-5")), "dt_s"),
    Case("preset-invalid-utf8", lambda e: _drive(e, "--controller", str(e.c.text("p.toml", b"type = \"\xff\"\n"))), "UTF-8"),
    Case("preset-type-table", lambda e: _drive(e, "--controller", str(e.c.text("p.toml", "[type]\nx = 1\n"))), "type"),
    Case("preset-folder", lambda e: _drive(e, "--controller", str(e.c.folder("preset.toml"))), "folder"),
    Case("perception-history-1e8", lambda e: _eval(e, "--config", str(e.c.text("p.toml", "history = 100000000\n"))), "history"),
    Case("perception-lane-width-0", lambda e: _eval(e, "--config", str(e.c.text("p.toml", 'roi_to_metres = "lane_width"\nlane_width_m = 0.0\n'))), "lane_width_m"),
    Case("perception-nan", lambda e: _eval(e, "--config", str(e.c.text("p.toml", "alpha = nan\n"))), "alpha"),
    Case("perception-deep-toml", lambda e: _eval(e, "--config", str(e.c.text("p.toml", "x = " + "[" * 10000 + "]" * 10000 + "\n"))), "TOML"),
    Case("perception-folder", lambda e: _eval(e, "--config", str(e.c.folder("p.toml"))), "folder"),
    # --- scene profiles (collect --scene, drive --scene)
    Case("scene-unknown-key", lambda e: _scene(e, "bogus = 1\n"), "bogus"),
    Case("scene-probability", lambda e: _scene(e, "[light]\nshadows_p = 2.0\n"), "shadows_p"),
    Case("scene-unordered-range", lambda e: _scene(e, "[camera]\nfov_y_deg = [60.0, 40.0]\n"), "fov_y_deg"),
    Case("scene-nan", lambda e: _scene(e, "[effects]\nnoise_std = nan\n"), "noise_std"),
    Case("scene-deep", lambda e: _scene(e, "x = " + "[" * 10000 + "]" * 10000 + "\n"), "TOML"),
    Case("scene-binary", lambda e: _scene(e, b"\xff\xfe = 1\n"), "UTF-8"),
    Case("scene-folder", lambda e: ["collect", "--tracks", "train-1", "--frames", "2", "--scene", str(e.c.folder("scene.toml")), "--out", str(e.out / "data")], "folder"),
    Case("scene-unknown-preset", lambda e: ["collect", "--tracks", "train-1", "--frames", "2", "--scene", "nosuch", "--out", str(e.out / "data")], "--scene"),
    # --- sweep specs
    Case("sweep-not-toml", lambda e: ["sweep", str(e.c.text("s.toml", "[[[\n")), "--out", str(e.out), "--quiet"], "TOML"),
    Case("sweep-deep", lambda e: ["sweep", str(e.c.text("s.toml", "x = " + "[" * 10000 + "]" * 10000 + "\n")), "--out", str(e.out), "--quiet"], "TOML"),
    Case("sweep-binary", lambda e: ["sweep", str(e.c.text("s.toml", b"\xff\xfe = 1\n")), "--out", str(e.out), "--quiet"], "UTF-8"),
    Case("sweep-folder", lambda e: ["sweep", str(e.c.folder("s.toml")), "--out", str(e.out), "--quiet"], "folder"),
    Case("sweep-unknown-key", lambda e: ["sweep", str(e.c.text("s.toml", "bogus_key = 1\n")), "--out", str(e.out), "--quiet"], "bogus_key"),
    # --- train --resume with a training state of the wrong shape
    Case("resume-state-list", lambda e: _state(e, "list"), "training state"),
    Case("resume-state-weights", lambda e: _state(e, "weights"), "do not fit"),
    Case("resume-state-fields", lambda e: _state(e, "fields"), "training state field"),
    # --- output paths: a file, under a file, under /proc (tests run as root: permissions do not stop a write)
    Case("out-replay-is-file", lambda e: e.replay(e.log)[:-1] + [str(e.c.file_blocker())], "is a file"),
    Case("out-replay-under-file", lambda e: e.replay(e.log)[:-1] + [str(e.c.file_blocker() / "o")], "is a file"),
    Case("out-replay-under-proc", lambda e: e.replay(e.log)[:-1] + ["/proc/bulletdrive-fuzz/o"], "/proc"),
    Case("out-track-is-file", lambda e: ["track", "generate", "--preset", "track7", "--out", str(e.c.file_blocker())], "is a file"),
    Case("out-track-under-file", lambda e: ["track", "generate", "--preset", "track7", "--out", str(e.c.file_blocker() / "t")], "is a file"),
    Case("out-track-under-proc", lambda e: ["track", "generate", "--preset", "track7", "--out", "/proc/bulletdrive/t"], "/proc"),
    Case("out-collect-under-file", lambda e: ["collect", "--frames", "2", "--out", str(e.c.file_blocker() / "d"), "--quiet"], "is a file"),
    Case("out-collect-under-proc", lambda e: ["collect", "--frames", "2", "--out", "/proc/bulletdrive/d", "--quiet"], "/proc"),
    Case("out-collect-is-file", lambda e: ["collect", "--frames", "2", "--out", str(e.c.file_blocker()), "--quiet"], "folder"),
    Case("out-eval-under-file", lambda e: _eval(e)[:-1] + [str(e.c.file_blocker() / "x")], "is a file"),
    Case("out-drive-report-under-proc", lambda e: _drive(e)[:-1] + ["/proc/bulletdrive/r"], "/proc"),
    # --- documented recovery: a corrupt shipped int8 model is refused, the next runtime used (exit 0)
    Case("int8-corrupt-recovers", _int8_corrupt, "refused", expect=0),
]
# fmt: on


@pytest.fixture(scope="module")
def env_base(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    c = Corpus(root / "corpus")
    data = write_dataset(root / "data")
    ckpt = c.checkpoint("tiny.safetensors")
    return c, c.log("valid.mcap", frames=2), ckpt, data


def _lines(err: str) -> list[str]:
    lines = [ln.split("\r")[-1] for ln in err.split("\n")]
    return [ln for ln in lines if ln.strip()]


def test_the_corpus_log_and_checkpoint_are_valid(env_base, tmp_path, capsys) -> None:
    """The base inputs replay cleanly: what the cases break is what they change."""
    c, log, ckpt, _ = env_base
    code = main(["replay", str(log), "--model", str(ckpt), "--runtime", "torch", "--controller", "none", "--quiet",
                 "--out", str(tmp_path / "o")])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "o" / "metrics.json").is_file()


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fuzz_case(case: Case, env_base, tmp_path, capsys, caplog, monkeypatch) -> None:
    c, log, ckpt, data = env_base
    monkeypatch.chdir(tmp_path)
    e = Env(c, log, ckpt, data, tmp_path / "out", tmp_path)
    argv = case.argv(e)
    replay = argv[0] == "replay"
    if replay:
        tracemalloc.start()
    try:
        code = main(argv)
    finally:
        peak = tracemalloc.get_traced_memory()[1] if replay else 0
        if replay:
            tracemalloc.stop()
        if hasattr(e, "_restore"):
            from bulletdrive.models import fast

            fast.int8_folders = e._restore
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = _lines(err)
    assert code == case.expect, err
    if case.expect == 2:
        assert len(lines) == 1, err
        assert lines[0].startswith(f"bulletdrive {argv[0]}: error: "), err
        assert case.needle in lines[0], err
        assert not e.out.exists() or not any(e.out.iterdir()), f"wrote {list(e.out.iterdir())}"
    elif case.needle:  # a recovery: exactly one warning (logging goes to stderr on the command line; caplog here)
        warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
        assert len(warnings) == 1 and case.needle in warnings[0] and "\n" not in warnings[0], warnings
    assert peak < MEMORY_CAP_BYTES, f"peak traced memory {peak / 2**20:.0f} MiB"
