"""CLI: ``bulletdrive eval`` (static CNN-PP evaluation, the paper's Table 3 static half) and
``bulletdrive calibrate`` (fit α and β against ground truth)."""
from __future__ import annotations

import argparse
import sys

from bulletdrive.cli_options import add_json, add_quiet, add_runtime, command_line
from bulletdrive.io import dumps_json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval", help="static CNN-PP evaluation on a recorded sequence (sMAE and Avail of κ and Δ)",
        description="Run the CNN-PP pipeline over a recorded dataset in frame order and report the static half "
        "of the paper's Table 3: sMAE of κ [1/m] and Δ [m], Avail [%] of κ and Δ, for the default lateral "
        "estimate and the paper's RoI method. Writes metrics.json, frames.csv, fig4.png into --out.")
    p.add_argument("--model", required=True, help="dsunet | unet | oracle (ground-truth masks) | checkpoint path")
    p.add_argument("--data", required=True, help="dataset folder (bulletdrive collect output or TuSimple)")
    p.add_argument("--out", default=None, help="output folder (default runs/eval-<model>-<data>)")
    p.add_argument("--config", default=None, help="perception TOML (default: built-in defaults)")
    add_runtime(p, "torch")
    p.add_argument("--panels", default=None, help="write the paper's Fig. 2 panels as PNGs into this folder")
    p.add_argument("--video", default=None, help="write the Fig. 2 panels as an MP4 video (H.264)")
    p.add_argument("--limit", type=int, default=None, help="only the first N frames")
    p.add_argument("--camera", default=None, metavar="PRESET|FILE",
                   help="camera of frames without a camera model (TuSimple/CULane): perception and the labels' "
                   "ego-lane offset use it, so the offset error is in metres")
    p.add_argument("--nominal-camera", action="store_true",
                   help="use the dataset's nominal camera for every frame instead of each frame's recorded mount")
    p.add_argument("--no-odometry", action="store_true",
                   help="do not give the pipeline the vehicle's recorded motion between frames (line memory off)")
    add_json(p, help="print the metrics as JSON on stdout")
    add_quiet(p)
    p.set_defaults(func=_eval)

    c = subparsers.add_parser(
        "calibrate", help="fit the RoI correction α (and curvature scale β) against ground truth",
        description="Run CNN-PP over a recorded dataset with α = β = 1 and fit α (Δ = α·Δ_RoI) and β "
        "(κ = β·κ0) by least squares against the recorded ground truth; writes a perception TOML.")
    c.add_argument("--data", required=True, help="dataset folder with ground truth (bulletdrive collect output)")
    c.add_argument("--out", required=True, help="perception TOML to write")
    c.add_argument("--model", default="oracle", help="dsunet | unet | oracle | checkpoint path (default oracle)")
    c.add_argument("--config", default=None, help="base perception TOML (other parameters are kept)")
    add_runtime(c, "torch")
    c.add_argument("--limit", type=int, default=None, help="only the first N frames")
    c.add_argument("--no-beta", action="store_true", help="fit α only, keep β")
    c.add_argument("--nominal-camera", action="store_true", help="as for eval")
    c.add_argument("--no-odometry", action="store_true", help="as for eval")
    add_json(c)
    add_quiet(c)
    c.set_defaults(func=_calibrate)


def _eval(args: argparse.Namespace) -> int:
    from bulletdrive.errors import BadInput
    from bulletdrive.perception.evaluate import run_eval

    if args.limit is not None and args.limit < 1:
        raise BadInput("--limit: expected a positive number of frames")
    metrics = run_eval(model=args.model, data=args.data, out=args.out, config=args.config, runtime=args.runtime,
                       panels=args.panels, video=args.video, limit=args.limit, frame_camera=not args.nominal_camera,
                       odometry=not args.no_odometry,
                       progress=not args.quiet, print_table=True, camera=args.camera,
                       command=command_line())
    if args.json:
        print(dumps_json(metrics))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from bulletdrive.errors import BadInput
    from bulletdrive.perception.evaluate import run_calibrate

    if args.limit is not None and args.limit < 1:
        raise BadInput("--limit: expected a positive number of frames")
    result = run_calibrate(data=args.data, out=args.out, model=args.model, config=args.config,
                           runtime=args.runtime, limit=args.limit, fit_beta=not args.no_beta,
                           progress=not args.quiet, frame_camera=not args.nominal_camera,
                           odometry=not args.no_odometry)
    if args.json:
        print(dumps_json(result))
    else:
        print(f"alpha = {result['alpha']:.4f} ({result['frames_alpha']} frames), beta = {result['beta']:.4f} "
              f"({result['frames_beta']} frames) -> {args.out}", file=sys.stderr)
    return 0
