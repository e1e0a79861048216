#!/usr/bin/env python
"""Make the int8 model of a checkpoint for the ``openvino-int8`` runtime (bulletdrive.models.quantize):
calibrate activation ranges on camera frames of recorded datasets (spread evenly over them), write a QDQ
ONNX file that records the weights' SHA-256, and optionally compare segmentation F1 against float32.

    python scripts/quantize_int8.py --model dsunet --calib /tmp/shipped/train_egl,/tmp/shipped/train_tiny \\
        --frames 64 --out assets/models/dsunet.int8.onnx [--eval /tmp/shipped/track7 --eval-frames 300]
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from bulletdrive.models.checkpoint import load_checkpoint
    from bulletdrive.models.frames import open_lane_data
    from bulletdrive.models.quantize import quantize_int8, write_int8_model
    from bulletdrive.models.segmenter import resolve_checkpoint
    from bulletdrive.models.transform import InputTransform

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="shipped model name or checkpoint path")
    ap.add_argument("--calib", required=True, help="comma-separated dataset folders for calibration")
    ap.add_argument("--frames", type=int, default=64, help="calibration frames in all")
    ap.add_argument("--out", required=True, help="output .int8.onnx file")
    ap.add_argument("--eval", default=None, help="dataset folder: F1 of float32 (onnxruntime) vs int8")
    ap.add_argument("--eval-frames", type=int, default=300)
    a = ap.parse_args(argv)
    ckpt = resolve_checkpoint(a.model)
    model, meta = load_checkpoint(ckpt)
    tr = InputTransform.from_dict(meta["transform"])
    sets = [open_lane_data(d) for d in a.calib.split(",")]
    per = max(1, a.frames // len(sets))
    calib = []
    for ds in sets:
        for i in np.linspace(0, len(ds) - 1, per).round().astype(int):
            calib.append(tr.preprocess(ds.image(int(i)))[None])
    info = {"checkpoint": ckpt.name, "architecture": meta["architecture"], "calibration_data": a.calib}
    data = quantize_int8(model, meta["output"], (tr.height, tr.width), calib, info,
                         logit_offset=float(meta.get("logit_offset", 0.0)))
    out = write_int8_model(a.out, data)
    print(f"wrote {out} ({len(data) / 1e6:.1f} MB, {len(calib)} calibration frames)", file=sys.stderr)
    if a.eval:
        import os

        from bulletdrive.models.evaluation import run_eval_seg

        os.environ["BULLETDRIVE_INT8_DIR"] = str(out.parent)
        res = {}
        for rt in ("onnxruntime", "openvino-bf16", "openvino-int8"):
            r = run_eval_seg(str(ckpt), a.eval, runtime=rt, max_frames=a.eval_frames, progress=False)
            res[rt] = {k: r[k] for k in ("frames", "accuracy", "precision", "recall", "f1", "seconds")}
            print(rt, json.dumps(res[rt]), file=sys.stderr, flush=True)
        print(json.dumps({"model": str(ckpt), "eval": a.eval, "runtimes": res,
                          "f1_drop_bf16": res["onnxruntime"]["f1"] - res["openvino-bf16"]["f1"],
                          "f1_drop_int8": res["onnxruntime"]["f1"] - res["openvino-int8"]["f1"]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
