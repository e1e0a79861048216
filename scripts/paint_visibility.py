#!/usr/bin/env python
"""How much of a dataset's labelled paint a camera can see, and (with --model) how much of each part a network finds.

A labelled paint pixel is compared with the mean grey level of the unlabelled pixels in a 31-pixel window of its
row: within +-10 / 255 it is *invisible*, more than 10 below it *darker* than the road beside it (paint should be
brighter), else *visible*. Reports the share of each over every --stride-th frame, the frames with more than half
their labelled paint invisible, and with --model the network's recall on each part (threshold 0.5).

    python scripts/paint_visibility.py DATASET [--model dsunet] [--stride 5] [--json]

The figures in docs/results.md ("Recipe r8", "Recipe r9") come from this script.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def contrast(rgb: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Grey level minus the mean of the unlabelled pixels in a 31-pixel row window (per pixel)."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    k = np.ones((1, 31), np.float32)
    bg = cv2.filter2D(np.where(label, 0, grey), -1, k) / np.maximum(cv2.filter2D((~label).astype(np.float32), -1, k), 1)
    return grey - bg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", type=Path, help="a bulletdrive dataset folder (frames.jsonl, images/, masks/)")
    ap.add_argument("--model", help="also score a model's recall on each part (name or weight file)")
    ap.add_argument("--stride", type=int, default=5, help="every N-th frame")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    frames = [json.loads(line) for line in (a.data / "frames.jsonl").read_text().splitlines() if line.strip()]
    seg = None
    if a.model:
        from bulletdrive.models.segmenter import load_segmenter

        seg = load_segmenter(a.model)
    n = {"visible": 0, "invisible": 0, "darker": 0}
    hit = dict.fromkeys(n, 0)
    mostly_invisible = used = 0
    for fr in frames[:: a.stride]:
        rgb = np.asarray(Image.open(a.data / fr["files"]["image"]).convert("RGB"))
        label = np.asarray(Image.open(a.data / fr["files"]["mask"])) > 0
        if not label.any():
            continue
        used += 1
        c = contrast(rgb, label)
        parts = {"invisible": label & (np.abs(c) < 10), "darker": label & (c <= -10), "visible": label & (c >= 10)}
        pred = seg.predict(rgb) > 0.5 if seg is not None else None
        for k, m in parts.items():
            n[k] += int(m.sum())
            if pred is not None:
                hit[k] += int((m & pred).sum())
        mostly_invisible += int(parts["invisible"].sum() > 0.5 * label.sum())
    total = max(sum(n.values()), 1)
    out = {"data": str(a.data), "frames": used, "labelled_px": sum(n.values()),
           "share": {k: round(v / total, 4) for k, v in n.items()}, "frames_mostly_invisible": mostly_invisible}
    if seg is not None:
        out["model"] = a.model
        out["recall"] = {k: round(hit[k] / max(n[k], 1), 4) for k in n}
    if a.json:
        print(json.dumps(out))
    else:
        print(f"{a.data}: {used} frames, {out['labelled_px']} labelled paint pixels")
        for k in n:
            line = f"  {k:9s} {100 * out['share'][k]:5.1f} %"
            if seg is not None:
                line += f"  recall {out['recall'][k]:.3f}"
            print(line)
        print(f"  frames with more than half their labelled paint invisible: {mostly_invisible} of {used}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
