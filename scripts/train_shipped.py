#!/usr/bin/env python
"""Produce the shipped segmentation weights: assets/models/{dsunet,unet}.safetensors and dsunet.int8.onnx.

Every step is a `bulletdrive` command (or a script of scripts/), printed before it runs, so the log is the
recipe. Rerunning the same command continues where it stopped: collection is resumable, a training stage
resumes from its .state.pt, finished stages are skipped (unless --retrain).

1. Collect (WORK/<set>; seeds and sizes in SETS below): the plain scene with each renderer (EGL and
   TinyRenderer, 1800 frames each, 640x480) and, on scenery version 3, the realistic scene three ways:
   through highway cameras (scenes/highway_cameras.toml, 640x360, train-7, train-8, train-3, 10 agents),
   through its own camera ranges (640x360) and through cameras like the drive camera
   (scenes/drive_cameras.toml, 640x480); plus 400 more plain frames. Held out (track7, other seeds):
   plain with EGL (300) and TinyRenderer (100), and the realistic scene through the default drive camera
   exactly (scenes/drive_camera_fixed.toml, 200: set T7R10 of docs/results.md).
2. Train DSUNet in three stages (STAGES below: recipe r9 of docs/results.md): `plain` from scratch at
   128x256 on the plain frames (25 min), `r7` from it at 192x384 with the crop at 0.30 H on the highway,
   realistic and plain sets (75 min, lr 2e-4, the `transfer` augmentation), `r9` from that with the
   drive-camera set added (60 min, lr 1e-4). UNet: the `plain` stage (40 min). Budgets count training-step
   time; on the 2-core AMX VM a 192x384 DSUNet step of batch 4 takes ~2 s.
3. Score the last stage's best checkpoint on the held-out sets, convert it to float16, score again, and
   write the float16 file (the figures in its metadata) to assets/models/<model>.safetensors; for DSUNet
   also the int8 model of the `fast` runtime (scripts/quantize_int8.py, calibrated on the training sets).
A summary goes to WORK/summary.json.

Example (2 CPU cores; about 3 h for DSUNet, 1 h for UNet):
    nohup python scripts/train_shipped.py --work /tmp/shipped > /tmp/train_shipped.log 2>&1 &
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

T16 = "train-1,train-2,train-3,train-4,train-5,train-6"
SCENES = REPO / "scenes"

# name -> `bulletdrive collect` arguments (besides --out, --workers, --quiet)
SETS: dict[str, list[str]] = {
    "train_egl": ["--tracks", T16, "--frames", "1800", "--seed", "2", "--agents", "6", "--renderer", "egl"],
    "train_tiny": ["--tracks", T16, "--frames", "1800", "--seed", "1", "--agents", "6", "--renderer", "tiny"],
    "highway": ["--tracks", "train-7,train-8,train-3", "--frames", "1200", "--resolution", "640x360",
                "--seed", "71", "--frames-per-unit", "10", "--agents", "10",
                "--scene", str(SCENES / "highway_cameras.toml")],
    "realistic": ["--tracks", T16, "--frames", "500", "--resolution", "640x360", "--scene", "realistic",
                  "--seed", "73", "--frames-per-unit", "25"],
    "plain": ["--tracks", T16, "--frames", "400", "--seed", "74"],
    "drive_cameras": ["--tracks", T16 + ",train-7,train-8", "--frames", "900", "--seed", "81",
                      "--frames-per-unit", "25", "--scene", str(SCENES / "drive_cameras.toml")],
    "track7": ["--tracks", "track7", "--frames", "300", "--seed", "7", "--agents", "6", "--renderer", "egl",
               "--split", "test"],
    "track7_tiny": ["--tracks", "track7", "--frames", "100", "--seed", "8", "--agents", "6",
                    "--renderer", "tiny", "--split", "test"],
    "track7_realistic": ["--tracks", "track7", "--frames", "200", "--seed", "9", "--agents", "6",
                         "--frames-per-unit", "25", "--split", "test",
                         "--scene", str(SCENES / "drive_camera_fixed.toml")],
}
TESTS = ("track7", "track7_tiny", "track7_realistic")

# model -> stages in order; each starts from the previous stage's checkpoint (the first from scratch)
_PLAIN = {"data": ["train_egl", "train_tiny"], "input": "128x256", "lr": 1e-3, "val_every": 80,
          "augment": "basic", "extra": []}
_R7 = {"data": ["highway", "realistic", "plain"], "input": "192x384", "lr": 2e-4, "minutes": 75,
       "val_every": 150, "augment": "transfer", "extra": ["--crop-top", "0.30", "--val-frames", "60"]}
STAGES: dict[str, list[tuple[str, dict]]] = {
    "dsunet": [("plain", {**_PLAIN, "minutes": 25}), ("r7", _R7),
               ("r9", {**_R7, "data": [*_R7["data"], "drive_cameras"], "lr": 1e-4, "minutes": 60})],
    "unet": [("plain", {**_PLAIN, "minutes": 40})],
}


def sh(cmd: list[str]) -> None:
    """Run one `bulletdrive ...` command (or a scripts/*.py) with this checkout's package."""
    print("$ " + " ".join(cmd), flush=True)
    t0 = time.time()
    if cmd[0] == "bulletdrive":
        cmd = [sys.executable, "-m", "bulletdrive", *cmd[1:]]
    elif cmd[0].endswith(".py"):
        cmd = [sys.executable, *cmd]
    subprocess.run(cmd, check=True, cwd=REPO)
    print(f"  ({time.time() - t0:.0f} s)", flush=True)


def eval_seg(model: str, data: Path, out: Path, max_frames: int | None) -> dict:
    cmd = ["bulletdrive", "eval-seg", "--model", model, "--data", str(data), "--out", str(out), "--quiet"]
    if max_frames:
        cmd += ["--max-frames", str(max_frames)]
    sh(cmd)
    return json.loads((out / "metrics.json").read_text())


def train_stages(name: str, work: Path, args: argparse.Namespace) -> tuple[Path, dict]:
    """Run ``name``'s stages; the last stage's checkpoint and its stage settings."""
    init: Path | None = None
    for stage, s in STAGES[name]:
        ckpt, state, done = (work / f"{name}_{stage}{ext}" for ext in (".safetensors", ".state.pt", ".done"))
        if not done.is_file() or args.retrain:
            cmd = ["bulletdrive", "train", "--model", name, "--data", *(str(work / d) for d in s["data"]),
                   "--out", str(ckpt), "--epochs", "100", "--batch", "4", "--lr", str(s["lr"]),
                   "--input", s["input"], "--time-budget", str(s["minutes"] * args.budget_scale),
                   "--val-every", str(s["val_every"]), "--augment", s["augment"], *s["extra"], "--quiet"]
            if state.is_file() and not args.retrain:
                cmd.append("--resume")
            elif init is not None:
                cmd += ["--init", str(init)]
            sh(cmd)
            done.write_text("trained\n")
        init = ckpt
    return init, s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bulletdrive_shipped"))
    ap.add_argument("--models", default="dsunet,unet")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget-scale", type=float, default=1.0,
                    help="multiply every stage's time budget (0.004 with --frames-scale 0.01: a quick check)")
    ap.add_argument("--frames-scale", type=float, default=1.0,
                    help="multiply every set's frame count (with --budget-scale: a quick check)")
    ap.add_argument("--eval-frames", type=int, help="score only the first N frames of each held-out set")
    ap.add_argument("--assets", type=Path, default=REPO / "assets" / "models")
    ap.add_argument("--retrain", action="store_true", help="train again even if a stage has finished")
    args = ap.parse_args()

    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    models = [m for m in args.models.split(",") if m]
    needed = {d for m in models for _, s in STAGES[m] for d in s["data"]} | set(TESTS)
    t_start = time.time()
    for name in [n for n in SETS if n in needed]:
        a = list(SETS[name])
        i = a.index("--frames") + 1
        a[i] = str(max(2, round(int(a[i]) * args.frames_scale)))
        sh(["bulletdrive", "collect", *a, "--out", str(work / name), "--workers", str(args.workers),
            "--quiet"])
    summary_path = work / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary["collect_s"] = summary.get("collect_s") or round(time.time() - t_start)

    from bulletdrive.io import write_json
    from bulletdrive.models.checkpoint import load_checkpoint, save_checkpoint

    keys = ("frames", "accuracy", "precision", "recall", "f1")
    for name in models:
        t0 = time.time()
        ckpt, last = train_stages(name, work, args)
        train_wall = time.time() - t0
        model, meta = load_checkpoint(ckpt)
        m32 = eval_seg(str(ckpt), work / "track7", work / f"eval_{name}_fp32", args.eval_frames)
        half = work / f"{name}.fp16.safetensors"
        save_checkpoint(half, model, meta, half=True)
        meta["metrics"] = dict(meta.get("metrics") or {})
        for test in TESTS:
            m = eval_seg(str(half), work / test, work / f"eval_{name}_fp16_{test}", args.eval_frames)
            meta["metrics"][test] = {**{k: m[k] for k in keys}, "resolution": m["resolution"],
                                     "data": str(work / test)}
        meta["metrics"]["track7"]["f1_fp32"] = m32["f1"]
        meta.setdefault("training", {})["recipe"] = "scripts/train_shipped.py"
        meta["training"]["stages"] = [{"stage": st, **{k: v for k, v in s.items() if k != "extra"},
                                       "extra": " ".join(s["extra"])} for st, s in STAGES[name]]
        out = args.assets / f"{name}.safetensors"
        save_checkpoint(out, model, meta, half=True)
        summary[name] = {"fp32_track7": {k: m32[k] for k in keys},
                         **{f"fp16_{t}": {k: meta["metrics"][t][k] for k in keys} for t in TESTS},
                         "f1_delta_fp16": meta["metrics"]["track7"]["f1"] - m32["f1"],
                         "size_bytes": out.stat().st_size, "train_steps": meta["training"].get("steps"),
                         "train_seconds": meta["training"].get("train_seconds"),
                         "wall_s_this_run": round(train_wall), "out": str(out)}
        if name == "dsunet":  # the `fast` runtime's int8 model of exactly these weights
            int8 = args.assets / "dsunet.int8.onnx"
            sh([str(REPO / "scripts" / "quantize_int8.py"), "--model", str(out), "--frames", "64", "--out",
                str(int8), "--calib", ",".join(str(work / d) for d in last["data"])])
            summary[name]["int8"] = str(int8)
        write_json(summary_path, summary)
        f1 = {t: meta["metrics"][t]["f1"] for t in TESTS}
        print(f"{name}: track7 F1 fp32 {m32['f1']:.4f} fp16 {f1['track7']:.4f}, realistic track7 "
              f"{f1['track7_realistic']:.4f}; {out.stat().st_size / 1e6:.1f} MB -> {out}", flush=True)
    summary["total_wall_s"] = round(time.time() - t_start)
    write_json(summary_path, summary)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
