"""CLI: ``bulletdrive replay LOG.mcap`` (replay through CNN-PP), ``replay --info LOG.mcap`` (what a log
holds),
``replay --record-dataset DIR --out LOG.mcap`` (a sim log from a collected dataset)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bulletdrive.cli_options import add_json, add_quiet, add_runtime, command_line
from bulletdrive.errors import BadInput
from bulletdrive.io import dumps_json

EPILOG = """\
examples:
  bulletdrive replay --info ../shared/data/real/mcap/comma2k19_rav4_seg40_ros2.mcap
  bulletdrive replay ../shared/data/real/mcap/comma2k19_rav4_seg40_ros2.mcap --out runs/replay-comma
  bulletdrive replay run.mcap --model dsunet --labels label_data.json --out runs/replay --json
  bulletdrive replay --record-dataset data/track7 --out runs/track7.mcap
  bulletdrive replay replay/udacity_p4_seg0_3s.mcap --out runs/udacity      # a shipped sample log
  bulletdrive replay dashcam.mp4 --camera udacity --speed-mps 25            # a plain video + camera
  bulletdrive replay run.bag                                                # ROS 1 bag / ROS 2 bag folder
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="replay an MCAP log (ROS 2 / Foxglove images) through CNN-PP; --info lists a log",
        description="Run the CNN-PP perception on every camera frame of an MCAP log in log-time order; "
        "report "
        "lateral offset and curvature error where the log has ground truth, else the estimates, Avail and "
        "timing; write metrics.json, frames.csv and an annotated MCAP for Foxglove.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        nargs="?",
        help="the log: MCAP, ROS 1 .bag, ROS 2 bag folder (sqlite3/mcap) or a video file (with --camera)",
    )
    p.add_argument(
        "--info", action="store_true", help="list topics, schemas, counts and time range, then exit"
    )
    p.add_argument(
        "--record-dataset",
        metavar="DIR",
        help="instead of replaying: write the collected dataset DIR as a bulletdrive MCAP to --out",
    )
    p.add_argument(
        "--image-format",
        choices=("jpeg", "png", "h264"),
        default="jpeg",
        help="image compression for --record-dataset (default jpeg; h264: foxglove_msgs/CompressedVideo)",
    )
    p.add_argument("--model", default="dsunet", help="dsunet | unet | a checkpoint path (default dsunet)")
    add_runtime(p, "fast", help="fast: OpenVINO int8 / bf16 / float32 by weights and CPU, as for drive")
    p.add_argument("--camera-topic", metavar="T", help="camera topic (default: found by schema)")
    p.add_argument(
        "--profile",
        metavar="NAME|PATH",
        help="replay profile (replay/NAME.toml or a TOML file; default: matched by topics)",
    )
    p.add_argument(
        "--camera",
        metavar="FILE",
        help="camera overriding the log's: a preset (e.g. udacity) or a camera file (TOML/JSON/YAML, "
        "docs/formats.md 'Camera files'; dataset.json's camera JSON too), distortion included",
    )
    p.add_argument(
        "--speed-mps",
        type=float,
        metavar="V",
        help="video files: constant speed [m/s] standing in for odometry",
    )
    p.add_argument("--camera-height-m", type=float, metavar="M", help="override the camera height [m]")
    p.add_argument(
        "--camera-pitch-deg",
        type=float,
        metavar="DEG",
        help="override the camera pitch, positive looking down [deg]",
    )
    p.add_argument(
        "--labels", metavar="FILE", help="TuSimple label_data.json: image-space lateral error [px]"
    )
    p.add_argument(
        "--controller",
        default="mpc",
        help="controller preset compared with the logged steering (default mpc; 'none' to skip)",
    )
    p.add_argument("--no-annotate", action="store_true", help="do not write annotated.mcap")
    p.add_argument(
        "--no-odometry",
        action="store_true",
        help="do not feed the logged vehicle motion (nav_msgs/Odometry poses) to the perception's line memory",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default runs/replay/<log name>); with --record-dataset: the MCAP path",
    )
    add_json(p, help="print the metrics JSON on stdout")
    add_quiet(p)
    p.set_defaults(func=handle)


def _load_camera(spec: str):
    """``--camera PRESET|FILE``: a camera preset or file (bulletdrive.cameras: TOML/JSON camera file, the
    ``Camera.to_dict`` JSON of dataset.json, an OpenCV or ROS calibration), distortion included."""
    from bulletdrive.cameras import load_camera

    return load_camera(spec, where="--camera")


def _log_path(log: str) -> str:
    """``log``, or the shipped sample log of that name (``replay/NAME``) when ``log`` does not exist."""
    from bulletdrive.resources import resource_dir

    if Path(log).exists():
        return log
    cand = resource_dir("replay") / Path(log).name
    return str(cand) if cand.exists() and Path(log).parent.name in ("", "replay") else log


def handle(args: argparse.Namespace) -> int:
    if args.record_dataset:
        if not args.out:
            raise BadInput("--record-dataset needs --out LOG.mcap")
        from bulletdrive.replay.from_dataset import record_dataset

        summary = record_dataset(
            args.record_dataset, args.out, image_format=args.image_format, progress=not args.quiet
        )
        print(dumps_json(summary) if args.json else f"wrote {summary['frames']} frames to {summary['path']}")
        return 0
    if not args.log:
        raise BadInput("replay: give a LOG.mcap (or --record-dataset DIR)")
    args.log = _log_path(args.log)
    if args.info:
        from bulletdrive.replay.sources import open_log

        info = open_log(args.log).info()
        print(dumps_json(info) if args.json else format_info(info))
        return 0
    from bulletdrive.replay.replay import run_replay

    out = args.out or str(Path("runs") / "replay" / Path(args.log).stem)
    metrics = run_replay(
        log=args.log,
        model=args.model,
        camera_topic=args.camera_topic,
        profile=args.profile,
        labels=args.labels,
        out=out,
        controller=None if args.controller == "none" else args.controller,
        runtime=args.runtime,
        camera=_load_camera(args.camera) if args.camera else None,
        annotate=not args.no_annotate,
        progress=not args.quiet,
        camera_height_m=args.camera_height_m,
        camera_pitch_deg=args.camera_pitch_deg,
        odometry=not args.no_odometry,
        speed_mps=args.speed_mps,
        command=command_line(),
    )
    if args.json:
        print(dumps_json(metrics))
    else:
        print(format_metrics(metrics), file=sys.stderr if args.quiet else sys.stdout)
    return 0


def _ns(t: int | None) -> str:
    return "-" if t is None else f"{t * 1e-9:.3f}"


def format_info(info: dict[str, Any]) -> str:
    lines = [
        f"{info['log']}: {info['bytes']} bytes, profile {info['profile'] or '-'}, "
        f"{info['messages']} messages, {'indexed' if info['indexed'] else 'not indexed (read as a stream)'}",
        f"time {_ns(info['start_ns'])} .. {_ns(info['end_ns'])} s"
        + (f" ({info['duration_s']:.3f} s)" if info["duration_s"] is not None else ""),
    ]
    if info["fault"]:
        lines.append(f"FAULT: {info['fault']}")
    w = max([len(t["topic"]) for t in info["topics"]] + [5])
    s = max([len(t["schema"]) for t in info["topics"]] + [6])
    lines.append(f"{'topic':<{w}}  {'schema':<{s}}  {'encoding':<12}  {'count':>7}  first..last [s]")
    for t in info["topics"]:
        lines.append(
            f"{t['topic']:<{w}}  {t['schema']:<{s}}  {t['message_encoding']:<12}  {t['count']:>7}  "
            f"{_ns(t['start_ns'])}..{_ns(t['end_ns'])}"
        )
    if info["metadata"]:
        lines.append("metadata: " + ", ".join(info["metadata"]))
    return "\n".join(lines)


def _candidates(m: dict[str, Any], key: str) -> str:
    names = (m.get("vehicle_topic_candidates") or {}).get(key)
    return f" (unmapped candidates: {', '.join(names)}; map one in a --profile)" if names else ""


def format_metrics(m: dict[str, Any]) -> str:
    def f(v: Any, fmt: str = ".4f") -> str:
        return "n/a" if v is None else format(v, fmt)

    lines = [
        f"replay {m['log']}: {m['frames']} frames from {m['camera_topic']} ({m['camera_schema']}, "
        f"{m['camera_encoding']}), model {m['model']}, profile {m['profile'] or '-'}",
        f"camera: {m['camera_source']}",
    ]
    if m["ground_truth"]:
        lines.append(f"ground truth: {m['ground_truth_source']}")
        lines.append(
            f"MAE offset {f(m['mae_offset_m'])} m ({m['offset_source']}), RoI {f(m['mae_offset_roi_m'])} m,"
            f" curvature {f(m['mae_curvature_1pm'], '.5f')} 1/m"
        )
    else:
        lines.append("no ground truth in this log: estimates, Avail and timing only")
        lines.append(
            f"mean offset {f(m['offset_m_mean'])} m, mean curvature {f(m['curvature_1pm_mean'], '.5f')} 1/m"
        )
    lines.append(
        f"Avail offset {f(m['avail_offset_pct'], '.1f')} %, RoI {f(m['avail_offset_roi_pct'], '.1f')} %, "
        f"curvature {f(m['avail_curvature_pct'], '.1f')} %"
    )
    if m.get("recorded_estimate_topic"):
        lines.append(
            f"recorded estimates {m['recorded_estimate_topic']}: replay - recorded MAE offset "
            f"{f(m['recorded_offset_diff_mae_m'])} m, curvature "
            f"{f(m['recorded_curvature_diff_mae_1pm'], '.6f')} 1/m; the recorded run's own MAE offset "
            f"{f(m['recorded_mae_offset_m'])} m, curvature "
            f"{f(m['recorded_mae_curvature_1pm'], '.5f')} 1/m"
        )
    for key in ("speed", "steering"):
        s = m.get(key)
        lines.append(
            f"{key}: {s['topic']} ({s['count']} samples, mean {f(s['mean'])}, min {f(s['min'])}, "
            f"max {f(s['max'])})"
            if s
            else f"{key}: no topic" + _candidates(m, key)
        )
    if m.get("steer_cmd_frames"):
        lines.append(
            f"controller {m['controller']} vs logged steering: MAE {f(m['steer_cmd_mae_rad'])} rad over "
            f"{m['steer_cmd_frames']} frames"
        )
    elif m.get("controller_note"):
        lines.append(f"controller: {m['controller_note']}")
    if "label_frames" in m:
        lines.append(
            f"labels ({m['label_matching']}): {m['label_frames']} frames, RoI centre error "
            f"{f(m['label_offset_roi_px_mae'], '.2f')} px, path error {f(m['label_path_px_mae'], '.2f')} px"
        )
    lines.append(
        f"timing: {f(m['replay_fps'], '.2f')} frames/s, decode {f(m['decode_ms_median'], '.2f')} ms, "
        f"CNN {f(m['cnn_ms_median'], '.1f')} ms, PP {f(m['pp_ms_median'], '.1f')} ms, "
        f"write {f(m['write_ms_median'], '.2f')} ms (median); overhead "
        f"{f(m['overhead_pct_of_cnn'], '.1f')} % of CNN time"
    )
    lf = m.get("label_free")
    if lf:
        lines.append(
            f"label-free: ego lane {f(lf['ego_lane_pct'], '.1f')} % of frames (both lines seen "
            f"{f(lf['two_lines_pct'], '.1f')} %), lane width {f(lf['lane_width_m_median'], '.2f')} m median, IQR "
            f"{f(lf['lane_width_m_iqr'], '.3f')} m, {f(lf['lane_width_within_pct'], '.1f')} % within "
            f"±{lf['lane_width_band_m']} m; Δ jitter {f(lf['offset_jitter_m_median'], '.3f')} m median, "
            f"{f(lf['offset_jitter_m_p95'], '.3f')} m p95; line fit residual L/R "
            f"{f(lf['line_residual_left_m_median'], '.3f')}/{f(lf['line_residual_right_m_median'], '.3f')} m; "
            f"|Δ RoI − Δ fit| {f(lf['offset_roi_fit_diff_m_median'], '.3f')} m median"
        )
    if m["frames_skipped"]:
        lines.append(f"skipped {m['frames_skipped']} frames: {'; '.join(m['skipped'][:3])}")
    return "\n".join(lines)
