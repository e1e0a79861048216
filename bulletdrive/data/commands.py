"""CLI: ``bulletdrive collect`` (thin: parses arguments and calls :func:`run_collect`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bulletdrive.cli_options import DefaultsHelpFormatter, add_json, add_quiet, add_renderer



def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "collect",
        help="drive on track presets and write an exactly labelled lane dataset",
        description="Drive a host car (ground-truth driver with random offsets, heading pulses and lane "
        "changes) among agent cars, render the ego camera and write RGB frames with exact lane labels "
        "(ego-lane mask, per-line ids, TuSimple lanes, ground truth). Deterministic for a seed whatever the "
        "worker count; resumable: rerun the same command after an interruption.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--tracks",
        default="train-1,train-2,train-3,train-4,train-5,train-6",
        help="comma-separated track presets or track.json paths",
    )
    p.add_argument("--frames", type=int, required=True, help="total number of frames (split over the tracks)")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder")
    p.add_argument("--workers", type=int, default=1, help="worker processes (one PyBullet client each)")
    p.add_argument(
        "--backend",
        default="local",
        choices=["local", "ray"],
        help="local: this process or --workers processes; ray: one Ray task per work unit (the tasks return "
        "the files, this process writes them: same bytes as a local run)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the cluster (HOST:6379, or auto for the one this machine joined); "
        "default: a new local Ray instance",
    )
    p.add_argument("--seed", type=int, default=0, help="run seed")
    add_renderer(p)
    p.add_argument("--resolution", default=None,
                   help="image size WIDTHxHEIGHT (default 640x480, or the --camera's own size)")
    p.add_argument("--camera", default=None, metavar="PRESET|FILE",
                   help="camera preset (bulletdrive camera list) or camera file: intrinsics, lens distortion, mount")
    p.add_argument("--agents", type=int, default=6, help="agent cars around the host")
    p.add_argument(
        "--format",
        default="native",
        choices=["native", "tusimple"],
        help="tusimple also writes label_data.json with the images under clips/",
    )
    p.add_argument("--image-format", default="png", choices=["png", "jpg"], help="image file type")
    p.add_argument("--frames-per-unit", type=int, default=50, help="frames per work unit (one World each)")
    p.add_argument("--interval", type=float, default=0.2, help="simulated seconds between frames")
    p.add_argument("--split", default="train", help="split name recorded in every frame")
    p.add_argument(
        "--no-randomize",
        action="store_true",
        help="no domain randomisation: the scene profile's [randomization] section off (track colours and "
        "paint, default light, nominal camera)",
    )
    p.add_argument("--scene", default="plain", metavar="plain|realistic|FILE.toml",
                   help="scene profile: the plain preset, the realistic randomised scene or a TOML profile")
    add_quiet(p)
    add_json(p, help="print a JSON summary on stdout")
    p.set_defaults(func=handle_collect)


def handle_collect(args: argparse.Namespace) -> int:
    from bulletdrive.data.collect import STATE_DIR, run_collect

    out = run_collect(
        tracks=args.tracks,
        frames=args.frames,
        out=args.out,
        workers=args.workers,
        seed=args.seed,
        renderer=args.renderer,
        resolution=args.resolution if args.resolution or args.camera else "640x480",
        camera=args.camera,
        agents=args.agents,
        format=args.format,
        progress=not args.quiet,
        image_format=args.image_format,
        frames_per_unit=args.frames_per_unit,
        frame_interval_s=args.interval,
        split=args.split,
        randomize=not args.no_randomize,
        backend=args.backend,
        address=args.address,
        scene=args.scene,
    )
    info = json.loads((out / STATE_DIR / "last_run.json").read_text())
    summary = {
        "out": str(out),
        "frames": info["frames"],
        "produced": info["produced"],
        "collect_fps": info["fps"],
        "elapsed_s": info["elapsed_s"],
        "workers": info["workers"],
        "backend": info.get("backend", "local"),
        "renderer": info["renderer"],
    }
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    elif not args.quiet:
        print(
            f"collected {summary['frames']} frames into {out} ({summary['produced']} new, "
            f"{summary['collect_fps']:.1f} frames/s, renderer {summary['renderer']})",
            file=sys.stderr,
        )
    return 0
