"""``bulletdrive drive``: the closed loop from the command line (a thin wrapper of :func:`run_drive`)."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from bulletdrive.cli_options import add_json, add_quiet, add_renderer, add_runtime, command_line
from bulletdrive.errors import BadInput

DESCRIPTION = """\
Drive the host with CNN-PP perception and a controller in the loop among agents that change lanes, on a
track preset; print the metrics (dMAE of Δ and κ, Avail, true lateral error, departures, collisions,
timing, real-time factor). With no flags: DSUNet on track7 with 6 agents, one lap, MPC.
Exit code 0 when the distance was completed, 1 when the run ended early (left the road, stood still),
2 on bad input."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("drive", help="closed-loop lane keeping with CNN-PP + controller among agents",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="dsunet",
                   help="perception: dsunet, unet (shipped weights), oracle (ground-truth masks), exact (the "
                        "exact lane path, no camera) or a checkpoint path (default: dsunet)")
    p.add_argument("--track", default="track7", help="track preset or track.json path (default: track7)")
    p.add_argument("--agents", type=int, default=6, help="number of agent cars (default: 6)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--laps", type=float, default=None, help="laps to drive (default: 1)")
    g.add_argument("--distance", type=float, default=None, metavar="M", help="distance to drive [m]")
    p.add_argument("--controller", default="mpc",
                   help="controller preset (mpc, pure_pursuit, stanley) or a TOML path (default: mpc)")
    p.add_argument("--seed", type=int, default=0, help="seed of agents' placement and behaviour")
    p.add_argument("--camera-hz", type=float, default=10.0,
                   help="camera and perception rate [Hz] (default 10)")
    add_renderer(p)
    p.add_argument("--camera", default=None, metavar="PRESET|FILE",
                   help="host camera: preset (bulletdrive camera list) or camera file, scaled to 640 px wide")
    p.add_argument("--perception-config", default=None, metavar="TOML", help="perception config file")
    add_runtime(p, "fast", help="fast: OpenVINO int8 where an int8 file of the weights is installed, else "
                "OpenVINO bf16 on CPUs with bf16 units, float32 elsewhere")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write metrics.json, CSV logs, Fig. 4, the trajectory map and report.md here")
    p.add_argument("--video", default=None, metavar="FILE", help="write the Fig. 2 panels per frame (.mp4)")
    p.add_argument("--record", default=None, metavar="FILE.mcap", help="record an MCAP log (ROS 2 messages)")
    p.add_argument("--scene", default="plain", metavar="plain|realistic|FILE.toml",
                   help="scene profile (default: plain, the original scene)")
    p.add_argument("--record-format", default="jpeg", choices=("jpeg", "png", "h264"),
                   help="camera frames of --record: jpeg / png CompressedImage, or h264 CompressedVideo "
                        "(about 4x smaller than JPEG 95; default: jpeg)")
    add_json(p, help="print the metrics as JSON on stdout")
    add_quiet(p, help="no progress bar and no table")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from bulletdrive.drive.report import format_table
    from bulletdrive.drive.runner import run_drive
    from bulletdrive.io import dumps_json

    if args.agents < 0:
        raise BadInput(f"--agents: expected >= 0, got {args.agents}")
    if args.laps is not None and not args.laps > 0:
        raise BadInput(f"--laps: expected a positive number, got {args.laps}")
    if args.distance is not None and not args.distance > 0:
        raise BadInput(f"--distance: expected a positive number of metres, got {args.distance}")
    metrics = run_drive(model=args.model, track=args.track, agents=args.agents,
                        laps=1.0 if args.laps is None else args.laps, distance_m=args.distance,
                        controller=args.controller, seed=args.seed, report=args.report, video=args.video,
                        record=args.record, record_format=args.record_format, camera_hz=args.camera_hz,
                        renderer=args.renderer,
                        progress=not args.quiet, perception_config=args.perception_config,
                        runtime=args.runtime, camera=args.camera, scene=args.scene,
                        command=command_line())
    if args.json:
        print(dumps_json(metrics))
        if not args.quiet:
            print(format_table(metrics), file=sys.stderr)
    elif not args.quiet:
        print(format_table(metrics))
    return 0 if metrics.get("completed") else 1
