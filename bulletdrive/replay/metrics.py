"""Replay figures: the metrics dict (design §14 keys and replay's own) and the per-frame CSV."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.io import atomic_write_text
from bulletdrive.replay.profile import ReplayProfile
from bulletdrive.replay.reader import McapLog
from bulletdrive.replay.sidedata import SideData

CSV_COLUMNS = (
    "index",
    "log_time_ns",
    "t_s",
    "valid",
    "reason",
    "offset_m",
    "offset_source",
    "offset_roi_m",
    "offset_roi_px",
    "offset_fit_m",
    "heading_rad",
    "curvature_1pm",
    "curvature_raw_1pm",
    "lane_width_m",
    "offset_available",
    "curvature_available",
    "gt_offset_m",
    "gt_heading_rad",
    "gt_curvature_1pm",
    "gt_lane",
    "speed_mps",
    "steer_rad",
    "steer_cmd_rad",
    "label_roi_px",
    "label_path_px",
    "rec_offset_m",
    "rec_curvature_1pm",
    "decode_ms",
    "cnn_ms",
    "pp_ms",
    "perception_ms",
    "write_ms",
)


def _mae(a: list[float], b: list[float]) -> float | None:
    x, y = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(x) & np.isfinite(y)
    return float(np.mean(np.abs(x[ok] - y[ok]))) if ok.any() else None


def _pct(flags: list[bool]) -> float | None:
    return 100.0 * float(np.mean(flags)) if flags else None


def _median(v: list[float]) -> float | None:
    a = np.asarray([x for x in v if math.isfinite(x)], float)
    return float(np.median(a)) if len(a) else None


def replay_metrics(
    mlog: McapLog,
    prof: ReplayProfile,
    model: str,
    cam_ch,
    cam_src: str,
    aux: SideData,
    rows: list[dict[str, Any]],
    wall: float,
    fault: str | None,
    skipped: list[str],
    label_summary: dict[str, Any] | None,
    ctrl_note: str | None,
    controller: str | None,
) -> dict[str, Any]:
    def col(k: str) -> list[float]:
        return [float(r[k]) if r[k] is not None else math.nan for r in rows]

    has_gt = aux.has_ground_truth
    est_off = [r["offset_m"] if r["offset_available"] else math.nan for r in rows]
    est_k = [r["curvature_1pm"] if r["curvature_available"] else math.nan for r in rows]
    cnn = [x for x in col("cnn_ms") if math.isfinite(x)]
    cnn_total = sum(cnn) if cnn else sum(col("perception_ms"))
    overhead = sum(col("decode_ms")) + sum(col("write_ms"))
    m: dict[str, Any] = {
        "model": model,
        "track": None,
        "log": str(mlog.path),
        "frames": len(rows),
        "complete": fault is None,
        "error": fault,
        "frames_skipped": len(skipped),
        "skipped": skipped[:10],
        "profile": prof.name or None,
        "camera_topic": cam_ch.topic,
        "camera_schema": cam_ch.schema_name,
        "camera_encoding": cam_ch.message_encoding,
        "camera_source": cam_src,
        "odometry_topic": aux.odometry_topic or None,
        "odometry_frames": sum(bool(r["odometry"]) for r in rows),
        "ground_truth": has_gt,
        "ground_truth_source": aux.ground_truth_source(),
        "ground_truth_note": None
        if has_gt
        else "no ground truth in this log: estimates, Avail and timing only",
        "mae_offset_m": _mae(est_off, col("gt_offset_m")) if has_gt else None,
        "mae_curvature_1pm": _mae(est_k, col("gt_curvature_1pm")) if has_gt else None,
        "mae_offset_roi_m": _mae(col("offset_roi_m"), col("gt_offset_m")) if has_gt else None,
        "mae_heading_rad": _mae(col("heading_rad"), col("gt_heading_rad")) if has_gt else None,
        "recorded_estimate_topic": aux.estimate_topic or None,
        "recorded_offset_diff_mae_m": _mae(est_off, col("rec_offset_m")) if aux.estimate_topic else None,
        "recorded_curvature_diff_mae_1pm": _mae(est_k, col("rec_curvature_1pm"))
        if aux.estimate_topic
        else None,
        "recorded_mae_offset_m": _mae(col("rec_offset_m"), col("gt_offset_m"))
        if aux.estimate_topic and has_gt
        else None,
        "recorded_mae_curvature_1pm": _mae(col("rec_curvature_1pm"), col("gt_curvature_1pm"))
        if aux.estimate_topic and has_gt
        else None,
        "avail_offset_pct": _pct([bool(r["offset_available"]) for r in rows]),
        "avail_curvature_pct": _pct([bool(r["curvature_available"]) for r in rows]),
        "avail_offset_roi_pct": _pct([math.isfinite(r["offset_roi_m"]) for r in rows]),
        "offset_source": next((r["offset_source"] for r in rows if r["offset_source"]), None),
        "offset_m_mean": _nanmean(est_off),
        "curvature_1pm_mean": _nanmean(est_k),
        "speed": {**aux.series["speed"].stats(), "unit": "m/s"} if "speed" in aux.series else None,
        "steering": {**aux.series["steering"].stats(), "unit": "rad (road wheel, positive left)"}
        if "steering" in aux.series
        else None,
        "vehicle_topics_missing": aux.missing,
        "vehicle_topic_candidates": aux.candidates,
        "controller": controller if controller else None,
        "steer_cmd_frames": int(np.isfinite(col("steer_cmd_rad")).sum()) if rows else 0,
        "steer_cmd_mae_rad": _mae(col("steer_cmd_rad"), col("steer_rad")),
        "controller_note": _controller_note(ctrl_note, controller, aux, rows),
        "replay_fps": len(rows) / wall if wall > 0 and rows else None,
        "wall_s": wall,
        "decode_ms_median": _median(col("decode_ms")),
        "cnn_ms_median": _median(col("cnn_ms")),
        "pp_ms_median": _median(col("pp_ms")),
        "perception_ms_median": _median(col("perception_ms")),
        "write_ms_median": _median(col("write_ms")),
        "overhead_pct_of_cnn": 100.0 * overhead / cnn_total if cnn_total > 0 else None,
    }
    if label_summary is not None:
        m.update(label_summary)
    return m


def _controller_note(
    note: str | None, controller: str | None, aux: SideData, rows: list[dict[str, Any]]
) -> str | None:
    if note:
        return note
    if not controller:
        return "controller comparison off"
    if "steering" not in aux.series:
        return "no logged steering to compare with"
    if "speed" not in aux.series:
        return "no logged speed: the controller needs it"
    if not any(math.isfinite(r["steer_cmd_rad"]) for r in rows):
        return "no frame had a valid estimate and a logged speed to run the controller on"
    return None


def _nanmean(v: list[float]) -> float | None:
    a = np.asarray(v, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else None


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {
                k: (
                    ""
                    if isinstance(r[k], float) and not math.isfinite(r[k])
                    else (repr(r[k]) if isinstance(r[k], float) else ("" if r[k] is None else r[k]))
                )
                for k in CSV_COLUMNS
            }
        )
    atomic_write_text(path, buf.getvalue())
