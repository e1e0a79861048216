#!/usr/bin/env python
"""Produce the shipped segmentation weights (assets/models/{dsunet,unet}.safetensors).

Steps (each a `bulletdrive` command, printed before it runs, so the log is the recipe):
1. collect training frames on train-1..train-6 (with agents): the realistic randomised scene
   (`--scene realistic`: road textures, roadside distractors, light, camera effects, and per-unit camera
   intrinsics/mounts) at 16:9 (640x360, real highway cameras) and 4:3 (640x480) -> WORK/train_real_{169,43},
   and at 16:9 on the highway-like tracks train-7, train-8 with 10 agents -> WORK/train_highway_169,
   plus the plain scene (domain randomisation only) once with each renderer (EGL, what `auto` picks, and
   TinyRenderer) so the weights serve both -> WORK/train_{egl,tiny}
2. collect held-out test frames on track7 with agents (other seeds): EGL -> WORK/track7 (the headline
   figure) and TinyRenderer -> WORK/track7_tiny
3. for each model: train on all training sets with the `transfer` augmentation profile (photometric,
   affine warps, colour style, blur, JPEG; optionally starting from --init-dir weights) (time budget, checkpoints every few minutes; rerunning
   resumes), evaluate the best checkpoint on track7 at 640x480, convert to float16, evaluate again, and
   write the float16 checkpoint (with the track7 figures in its metadata) to assets/models/<model>.safetensors.
A summary goes to WORK/summary.json. Rerunning the same command continues where it stopped (collection
is resumable, training resumes from its .state.pt, finished models are skipped unless --retrain).

Example (2 shared CPU cores):
    nohup nice -n 5 python scripts/train_shipped.py --work /tmp/shipped > /tmp/train_shipped.log 2>&1 &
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

TRAIN_TRACKS = "train-1,train-2,train-3,train-4,train-5,train-6"
HIGHWAY_TRACKS = "train-7,train-8"  # many lanes, radii >= 400 m: what real highway cameras see


def sh(cmd: list[str]) -> None:
    """Run one `bulletdrive ...` command with this checkout's package (python -m bulletdrive in REPO)."""
    print("$ " + " ".join(cmd), flush=True)
    t0 = time.time()
    if cmd[0] == "bulletdrive":
        cmd = [sys.executable, "-m", "bulletdrive", *cmd[1:]]
    subprocess.run(cmd, check=True, cwd=REPO)
    print(f"  ({time.time() - t0:.0f} s)", flush=True)


def eval_seg(model: str, data: Path, out: Path, max_frames: int | None) -> dict:
    cmd = ["bulletdrive", "eval-seg", "--model", model, "--data", str(data), "--out", str(out), "--quiet"]
    if max_frames:
        cmd += ["--max-frames", str(max_frames)]
    sh(cmd)
    return json.loads((out / "metrics.json").read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bulletdrive_shipped"))
    ap.add_argument("--models", default="dsunet,unet")
    ap.add_argument("--train-frames", type=int, default=1800, help="plain-scene frames per renderer")
    ap.add_argument("--real-frames", type=int, default=1800, help="realistic-scene frames at 16:9")
    ap.add_argument("--real43-frames", type=int, default=600, help="realistic-scene frames at 4:3")
    ap.add_argument("--highway-frames", type=int, default=1000,
                    help="realistic-scene frames at 16:9 on the highway-like tracks train-7, train-8 (10 agents)")
    ap.add_argument("--scene", default="realistic", help="scene profile of the realistic sets")
    ap.add_argument("--augment", default="transfer", choices=("basic", "transfer"))
    ap.add_argument("--init-dir", type=Path, help="start each model from <init-dir>/<model>.safetensors")
    ap.add_argument("--test-frames", type=int, default=300)
    ap.add_argument("--test-tiny-frames", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget-dsunet", type=float, default=25.0, help="dsunet training minutes")
    ap.add_argument("--budget-unet", type=float, default=40.0, help="unet training minutes")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--input", default="128x256")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--epochs", type=int, default=100, help="upper bound; the time budget ends the run")
    ap.add_argument("--val-every", type=int, default=150)
    ap.add_argument("--eval-frames", type=int, help="score only the first N track7 frames")
    ap.add_argument("--fp32-eval-frames", type=int,
                    help="score the float32 checkpoint (for the float16 check) on only the first N frames")
    ap.add_argument("--assets", type=Path, default=REPO / "assets" / "models")
    ap.add_argument("--retrain", action="store_true", help="train again even if the final checkpoint exists")
    args = ap.parse_args()

    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    train_dirs = [work / "train_egl", work / "train_tiny"]
    test_dir, test_tiny = work / "track7", work / "track7_tiny"
    t_start = time.time()
    for d, renderer, seed in ((train_dirs[0], "egl", "2"), (train_dirs[1], "tiny", "1")):
        sh(["bulletdrive", "collect", "--tracks", TRAIN_TRACKS, "--frames", str(args.train_frames), "--out",
            str(d), "--workers", str(args.workers), "--seed", seed, "--agents", "6", "--renderer", renderer,
            "--quiet"])
    for name, tracks, res, seed, agents, n in (
            ("train_real_169", TRAIN_TRACKS, "640x360", "21", "6", args.real_frames),
            ("train_real_43", TRAIN_TRACKS, "640x480", "22", "6", args.real43_frames),
            ("train_highway_169", HIGHWAY_TRACKS, "640x360", "41", "10", args.highway_frames)):
        if n > 0:
            train_dirs.append(work / name)
            sh(["bulletdrive", "collect", "--tracks", tracks, "--frames", str(n), "--out", str(work / name),
                "--workers", str(args.workers), "--seed", seed, "--agents", agents, "--renderer", "egl",
                "--resolution", res, "--scene", args.scene, "--frames-per-unit", "25", "--quiet"])
    for d, renderer, seed, n in ((test_dir, "egl", "7", args.test_frames),
                                 (test_tiny, "tiny", "8", args.test_tiny_frames)):
        sh(["bulletdrive", "collect", "--tracks", "track7", "--frames", str(n), "--out", str(d), "--workers",
            str(args.workers), "--seed", seed, "--agents", "6", "--renderer", renderer, "--split", "test",
            "--quiet"])
    summary_path = work / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary["collect_s"] = summary.get("collect_s") or round(time.time() - t_start)

    from bulletdrive.io import write_json
    from bulletdrive.models.checkpoint import load_checkpoint, save_checkpoint

    for name in [m for m in args.models.split(",") if m]:
        budget = args.budget_dsunet if name == "dsunet" else args.budget_unet
        ckpt = work / f"{name}.safetensors"
        state = work / f"{name}.state.pt"
        done = (work / f"{name}.done").is_file() and not args.retrain
        t0 = time.time()
        if not done:
            cmd = ["bulletdrive", "train", "--model", name, "--data", *map(str, train_dirs), "--out", str(ckpt),
                   "--epochs", str(args.epochs), "--batch", str(args.batch), "--lr", str(args.lr),
                   "--input", args.input, "--time-budget", str(budget), "--val-every", str(args.val_every),
                   "--augment", args.augment, "--quiet"]
            if args.init_dir is not None and not (state.is_file() and not args.retrain):
                cmd += ["--init", str(args.init_dir / f"{name}.safetensors")]
            if state.is_file() and not args.retrain:
                cmd.append("--resume")
            sh(cmd)
            (work / f"{name}.done").write_text("trained\n")
        train_wall = time.time() - t0
        m32 = eval_seg(str(ckpt), test_dir, work / f"eval_{name}_fp32", args.fp32_eval_frames or args.eval_frames)
        model, meta = load_checkpoint(ckpt)
        half_tmp = work / f"{name}.fp16.safetensors"
        save_checkpoint(half_tmp, model, meta, half=True)
        m16 = eval_seg(str(half_tmp), test_dir, work / f"eval_{name}_fp16", args.eval_frames)
        m16t = eval_seg(str(half_tmp), test_tiny, work / f"eval_{name}_fp16_tiny", args.eval_frames)
        keys = ("frames", "accuracy", "precision", "recall", "f1")
        meta["metrics"] = dict(meta.get("metrics") or {})
        meta["metrics"]["track7"] = {**{k: m16[k] for k in keys}, "resolution": m16["resolution"],
                                     "data": str(test_dir), "renderer": "egl", "f1_fp32": m32["f1"],
                                     "f1_fp32_frames": m32["frames"]}
        meta["metrics"]["track7_tiny"] = {**{k: m16t[k] for k in keys}, "data": str(test_tiny),
                                          "renderer": "tiny"}
        meta.setdefault("training", {})["recipe"] = "scripts/train_shipped.py"
        meta["training"]["scene"] = args.scene
        meta["training"]["augment_profile"] = args.augment
        out = args.assets / f"{name}.safetensors"
        save_checkpoint(out, model, meta, half=True)
        m16_same = m16
        if m32["frames"] != m16["frames"]:  # the float16 check on the frames the float32 run scored
            m16_same = eval_seg(str(half_tmp), test_dir, work / f"eval_{name}_fp16_first", m32["frames"])
        summary[name] = {"fp32": {k: m32[k] for k in keys}, "fp16": {k: m16[k] for k in keys},
                         "fp16_on_fp32_frames": {k: m16_same[k] for k in keys},
                         "fp16_tiny": {k: m16t[k] for k in keys},
                         "f1_delta_fp16": m16_same["f1"] - m32["f1"], "size_bytes": out.stat().st_size,
                         "train_steps": meta["training"].get("steps"),
                         "train_seconds": meta["training"].get("train_seconds"),
                         "wall_s_this_run": round(train_wall), "budget_min": budget, "out": str(out)}
        write_json(summary_path, summary)
        print(f"{name}: track7 F1 fp32 {m32['f1']:.4f} fp16 {m16['f1']:.4f} (precision {m16['precision']:.4f},"
              f" recall {m16['recall']:.4f}); {out.stat().st_size / 1e6:.1f} MB -> {out}", flush=True)
    summary["total_wall_s"] = round(time.time() - t_start)
    write_json(summary_path, summary)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
