"""Replay benchmark: frames/s of ``run_replay`` and the share of time spent outside the CNN (log read +
image decode + annotated-MCAP write), on a JPEG log of synthetic 640x480 road frames drawn through the
camera model, with the DSUNet architecture (randomly initialised weights: CNN time does not depend on them)
at the default network input (128x256).

    python scripts/bench_replay.py --frames 60 [--threads 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from bulletdrive.models.checkpoint import save_checkpoint
from bulletdrive.models.registry import create_model
from bulletdrive.models.segmenter import load_segmenter
from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate


def road(camera: Camera, offset_m: float, curvature_1pm: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.full((camera.height, camera.width, 3), 70, np.uint8) + rng.integers(
        0, 20, (camera.height, camera.width, 1), dtype=np.uint8
    )
    img[: int(camera.horizon_v()) + 1] = (90, 110, 140)
    x = np.linspace(1.0, 60.0, 240)
    for side in (1, -1):
        y = -offset_m + 0.5 * curvature_1pm * x**2 + side * 1.8
        a, _ = camera.project_vehicle(np.column_stack([x, y - 0.075, 0 * x]))
        b, _ = camera.project_vehicle(np.column_stack([x, y + 0.075, 0 * x]))
        poly = np.concatenate([a, b[::-1]])
        cv2.fillPoly(img, [np.round(poly[np.isfinite(poly).all(1)]).astype(np.int32)], (235, 235, 230))
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    ap.add_argument("--runtime", default="torch", help="segmenter runtime (torch, torch-fused, onnxruntime)")
    ap.add_argument("--plumbing-only", action="store_true", help="skip the CNN runs (read/decode/write only)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cam = Camera()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        ckpt = save_checkpoint(d / "dsunet.safetensors", create_model("dsunet"), {"architecture": "dsunet"})
        log = d / "bench.mcap"
        with McapRecorder(log, cam, image_format="jpeg") as rec:
            rec.write_camera_info(0.0)
            for i in range(args.frames):
                rec.write_image(0.1 * i, road(cam, 0.3 * math.sin(i / 10), 0.002, i))
        results = {}
        runs = () if args.plumbing_only else (("annotated", True), ("no_annotate", False))
        if runs:
            seg = load_segmenter(ckpt, args.runtime)
            seg.predict(np.zeros((480, 640, 3), np.uint8))  # warm-up
        for name, annotate in runs:
            m = run_replay(
                log,
                out=d / name,
                annotate=annotate,
                controller=None,
                progress=False,
                perception_factory=lambda c: Perception(c, seg),
            )
            results[name] = {
                k: m[k]
                for k in (
                    "frames",
                    "replay_fps",
                    "decode_ms_median",
                    "cnn_ms_median",
                    "pp_ms_median",
                    "write_ms_median",
                    "overhead_pct_of_cnn",
                )
            }

        # the plumbing alone: a perception that costs nothing, to price read + decode + annotated write
        class _Null:
            def process(self, rgb: np.ndarray, t: float = math.nan, odometry: tuple | None = None) -> PathEstimate:
                est = PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=t)
                est.timings_ms = {"cnn": 0.0, "pp": 0.0, "total": 0.0}
                return est

        with tempfile.TemporaryDirectory() as d2:
            m = run_replay(
                log,
                out=Path(d2) / "null",
                controller=None,
                progress=False,
                perception_factory=lambda c: _Null(),
            )
            results["plumbing_only"] = {
                k: m[k] for k in ("frames", "replay_fps", "decode_ms_median", "write_ms_median")
            }
    out = {
        "machine": f"{platform.processor() or platform.machine()}, torch threads {args.threads}, "
        f"{torch.get_num_threads()} used",
        "runtime": args.runtime,
        **results,
    }
    print(json.dumps(out, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
