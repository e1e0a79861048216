"""Replay-vs-live figures for docs/results.md: collect frames with the simulator (TinyRenderer), record them
as a JPEG MCAP (`record_dataset`), run the CNN-PP pipeline live on the raw frames and through
`run_replay` on the log, and print the per-frame differences and both errors against ground truth.

The segmenter is a brightness threshold below the horizon (no trained weights are needed, the comparison
is about the log path: JPEG, decode, calibration from the log, time order), or ``--model CKPT``.

    python scripts/replay_equivalence.py --frames 24 [--track highway] [--model CKPT] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from bulletdrive.data.collect import run_collect
from bulletdrive.data.dataset import open_dataset
from bulletdrive.perception.evaluate import frame_odometry
from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.from_dataset import record_dataset
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera


class Threshold:
    def __init__(self, camera: Camera, blur_px: int = 5) -> None:
        self.camera, self.blur_px = camera, blur_px

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
        if self.blur_px > 1:
            g = cv2.GaussianBlur(g, (self.blur_px, self.blur_px), 0)
        prob = np.clip((g - 95.0) / 25.0, 0.0, 1.0)
        prob[: int(self.camera.horizon_v()) + 4] = 0.0
        return prob


def _mae(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.mean(np.abs(a[ok] - b[ok]))) if ok.any() else math.nan


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--track", default="highway")
    ap.add_argument("--model", default=None, help="checkpoint for a CNN segmenter (default: threshold)")
    ap.add_argument("--jpeg-quality", type=int, default=95)
    ap.add_argument("--blur-px", type=int, default=5, help="threshold segmenter pre-blur (0: raw pixels)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.model:
        from bulletdrive.models.segmenter import load_segmenter

        seg = load_segmenter(args.model)

        def make(cam: Camera) -> Perception:
            return Perception(cam, seg)
    else:

        def make(cam: Camera) -> Perception:
            return Perception(cam, Threshold(cam, args.blur_px))

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        data = run_collect(
            args.track,
            args.frames,
            d / "ds",
            renderer="tiny",
            agents=0,
            progress=False,
            contact_sheet=False,
            frames_per_unit=args.frames,
            frame_interval_s=0.1,
        )
        ds = open_dataset(data)
        live = make(ds.camera)
        lo, lk = [], []
        for i in range(len(ds)):
            # the motion between frames from the recorded poses, as replay reads it from /vehicle/odometry
            odo = frame_odometry(ds.frames[i - 1], ds.frames[i]) if i else None
            e = live.process(ds.image(i), t=ds.frames[i]["t"], odometry=odo)
            lo.append(e.offset_m if e.offset_available else math.nan)
            lk.append(e.curvature_1pm if e.curvature_available else math.nan)
        record_dataset(data, d / "sim.mcap", jpeg_quality=args.jpeg_quality, progress=False)
        m = run_replay(
            d / "sim.mcap", out=d / "rep", controller=None, progress=False, perception_factory=make
        )
        import csv

        with open(d / "rep" / "frames.csv") as f:
            rows = list(csv.DictReader(f))
    ro = [float(r["offset_m"]) if r["offset_available"] == "True" else math.nan for r in rows]
    rk = [float(r["curvature_1pm"]) if r["curvature_available"] == "True" else math.nan for r in rows]
    gt_o = [f["offset_m"] for f in ds.frames]
    gt_k = [f["curvature_1pm"] for f in ds.frames]
    out = {
        "frames": len(rows),
        "track": args.track,
        "segmenter": args.model or f"threshold (blur {args.blur_px} px)",
        "jpeg_quality": args.jpeg_quality,
        "avail_live": int(np.isfinite(lo).sum()),
        "avail_replay": int(np.isfinite(ro).sum()),
        "offset_diff_mae_m": _mae(ro, lo),
        "curvature_diff_mae_1pm": _mae(rk, lk),
        "live_mae_offset_m": _mae(lo, gt_o),
        "replay_mae_offset_m": m["mae_offset_m"],
        "live_mae_curvature_1pm": _mae(lk, gt_k),
        "replay_mae_curvature_1pm": m["mae_curvature_1pm"],
    }
    print(json.dumps(out, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
