"""Replay figures: the metrics dict (design §14 keys and replay's own) and the per-frame CSV."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.io import atomic_write_text
from bulletdrive.perception.fitting import line_rms_residual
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
    "lines_observed",
    "fit_residual_left_m",
    "fit_residual_right_m",
)
WIDTH_BAND_M = 0.3
"""Half-width of the band around the median lane width that ``lane_width_within_pct`` counts [m]."""


def line_residuals(est: Any) -> tuple[float, float]:
    """RMS lateral distance [m] of the left / right ego line's top-down points to the parallel fit
    (y = a x² + b x + c_left / c_right); NaN for a side without points or without a fit."""
    return (line_rms_residual(est.coeffs, est.points_left, True),
            line_rms_residual(est.coeffs, est.points_right, False))


def _q(v: np.ndarray, q: float) -> float | None:
    return float(np.quantile(v, q)) if len(v) else None


def label_free_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures that say whether a replay can be trusted without ground truth (design: label-free quality):

    - ``ego_lane_pct``: frames with a valid estimate [%]; ``two_lines_pct``: frames where both ego lines were
      seen in the image (not one placed at the remembered lane width) [%];
    - ``lane_width_m_median`` / ``_iqr`` / ``_std``, and ``lane_width_within_pct``: frames whose estimated lane
      width lies within ±``WIDTH_BAND_M`` of the median [%] (a real lane keeps its width; a wandering width
      means wrong lines or a wrong camera height/pitch);
    - ``offset_jitter_m_median`` / ``_p95``: |Δ_k − Δ_(k−1)| between consecutive frames with Δ [m], and the
      same for κ (``curvature_jitter_1pm_*``): a vehicle cannot jump sideways between frames;
    - left/right line agreement: ``line_residual_left_m_median`` / ``_right_``: RMS distance of each line's
      points to the shared parallel fit [m], and ``offset_roi_fit_diff_m_median``: |Δ_RoI − Δ_fit| [m],
      two independent Δ estimates from the same lines.
    """
    valid = [bool(r["valid"]) for r in rows]
    width = np.asarray([r["lane_width_m"] for r in rows if r["valid"] and math.isfinite(r["lane_width_m"])],
                       float)
    off = np.asarray([r["offset_m"] if r["offset_available"] else math.nan for r in rows], float)
    kap = np.asarray([r["curvature_1pm"] if r["curvature_available"] else math.nan for r in rows], float)
    d_off, d_kap = np.abs(np.diff(off)), np.abs(np.diff(kap))
    d_off, d_kap = d_off[np.isfinite(d_off)], d_kap[np.isfinite(d_kap)]
    med_w = float(np.median(width)) if len(width) else None

    def finite(key: str) -> np.ndarray:
        v = np.asarray([float(r.get(key, math.nan)) for r in rows], float)
        return v[np.isfinite(v)]

    roi_fit = np.abs(np.asarray([r["offset_roi_m"] - r["offset_fit_m"] for r in rows], float))
    roi_fit = roi_fit[np.isfinite(roi_fit)]
    return {
        "frames": len(rows),
        "ego_lane_pct": _pct(valid),
        "two_lines_pct": _pct([int(r.get("lines_observed", 0)) >= 2 for r in rows]),
        "lane_width_m_median": med_w,
        "lane_width_m_iqr": (_q(width, 0.75) - _q(width, 0.25)) if len(width) else None,
        "lane_width_m_std": float(np.std(width)) if len(width) else None,
        "lane_width_band_m": WIDTH_BAND_M,
        "lane_width_within_pct": 100.0 * float(np.mean(np.abs(width - med_w) <= WIDTH_BAND_M))
        if len(width)
        else None,
        "offset_jitter_m_median": _q(d_off, 0.5),
        "offset_jitter_m_p95": _q(d_off, 0.95),
        "curvature_jitter_1pm_median": _q(d_kap, 0.5),
        "curvature_jitter_1pm_p95": _q(d_kap, 0.95),
        "line_residual_left_m_median": _q(finite("fit_residual_left_m"), 0.5),
        "line_residual_right_m_median": _q(finite("fit_residual_right_m"), 0.5),
        "offset_roi_fit_diff_m_median": _q(roi_fit, 0.5),
    }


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
    """The metrics dict of a replay (design §14 keys, in this order; null where the log cannot say):
    source, accuracy against ground truth, availability, vehicle and controller, timing (``wall`` [s]),
    then the label-free figures and the label comparison (``label_summary``)."""
    est_off = [r["offset_m"] if r["offset_available"] else math.nan for r in rows]
    est_k = [r["curvature_1pm"] if r["curvature_available"] else math.nan for r in rows]
    m: dict[str, Any] = {
        **_source_keys(mlog, prof, model, cam_ch, cam_src, aux, rows, fault, skipped),
        **_accuracy_keys(aux, rows, est_off, est_k),
        **_availability_keys(rows, est_off, est_k),
        **_vehicle_keys(aux, rows, controller, ctrl_note),
        **_timing_keys(rows, wall),
    }
    m["label_free"] = label_free_figures(rows)
    if label_summary is not None:
        m.update(label_summary)
    return m


def _col(rows: list[dict[str, Any]], k: str) -> list[float]:
    """Column ``k`` of ``rows`` as floats (None -> NaN)."""
    return [float(r[k]) if r[k] is not None else math.nan for r in rows]


def _source_keys(
    mlog: McapLog, prof: ReplayProfile, model: str, cam_ch, cam_src: str, aux: SideData,
    rows: list[dict[str, Any]], fault: str | None, skipped: list[str],
) -> dict[str, Any]:
    """What was replayed: model, log, frames, completeness, camera, odometry and ground-truth sources."""
    has_gt = aux.has_ground_truth
    return {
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
    }


def _accuracy_keys(
    aux: SideData, rows: list[dict[str, Any]], est_off: list[float], est_k: list[float]
) -> dict[str, Any]:
    """MAE of the estimates against the log's ground truth and against its recorded estimate."""
    has_gt, rec = aux.has_ground_truth, aux.estimate_topic
    gt_off, gt_k = _col(rows, "gt_offset_m"), _col(rows, "gt_curvature_1pm")
    return {
        "mae_offset_m": _mae(est_off, gt_off) if has_gt else None,
        "mae_curvature_1pm": _mae(est_k, gt_k) if has_gt else None,
        "mae_offset_roi_m": _mae(_col(rows, "offset_roi_m"), gt_off) if has_gt else None,
        "mae_heading_rad": _mae(_col(rows, "heading_rad"), _col(rows, "gt_heading_rad")) if has_gt else None,
        "recorded_estimate_topic": rec or None,
        "recorded_offset_diff_mae_m": _mae(est_off, _col(rows, "rec_offset_m")) if rec else None,
        "recorded_curvature_diff_mae_1pm": _mae(est_k, _col(rows, "rec_curvature_1pm")) if rec else None,
        "recorded_mae_offset_m": _mae(_col(rows, "rec_offset_m"), gt_off) if rec and has_gt else None,
        "recorded_mae_curvature_1pm": _mae(_col(rows, "rec_curvature_1pm"), gt_k) if rec and has_gt else None,
    }


def _availability_keys(
    rows: list[dict[str, Any]], est_off: list[float], est_k: list[float]
) -> dict[str, Any]:
    """Avail [%] of offset, curvature and ROI offset, the offset's source and the mean estimates."""
    return {
        "avail_offset_pct": _pct([bool(r["offset_available"]) for r in rows]),
        "avail_curvature_pct": _pct([bool(r["curvature_available"]) for r in rows]),
        "avail_offset_roi_pct": _pct([math.isfinite(r["offset_roi_m"]) for r in rows]),
        "offset_source": next((r["offset_source"] for r in rows if r["offset_source"]), None),
        "offset_m_mean": _nanmean(est_off),
        "curvature_1pm_mean": _nanmean(est_k),
    }


def _vehicle_keys(
    aux: SideData, rows: list[dict[str, Any]], controller: str | None, ctrl_note: str | None
) -> dict[str, Any]:
    """The logged speed and steering statistics and the controller comparison."""
    return {
        "speed": {**aux.series["speed"].stats(), "unit": "m/s"} if "speed" in aux.series else None,
        "steering": {**aux.series["steering"].stats(), "unit": "rad (road wheel, positive left)"}
        if "steering" in aux.series
        else None,
        "vehicle_topics_missing": aux.missing,
        "vehicle_topic_candidates": aux.candidates,
        "controller": controller if controller else None,
        "steer_cmd_frames": int(np.isfinite(_col(rows, "steer_cmd_rad")).sum()) if rows else 0,
        "steer_cmd_mae_rad": _mae(_col(rows, "steer_cmd_rad"), _col(rows, "steer_rad")),
        "controller_note": _controller_note(ctrl_note, controller, aux, rows),
    }


def _timing_keys(rows: list[dict[str, Any]], wall: float) -> dict[str, Any]:
    """Frame rate over ``wall`` [s], per-stage median times [ms] and the decode+write overhead [% of CNN]."""
    cnn = [x for x in _col(rows, "cnn_ms") if math.isfinite(x)]
    cnn_total = sum(cnn) if cnn else sum(_col(rows, "perception_ms"))
    overhead = sum(_col(rows, "decode_ms")) + sum(_col(rows, "write_ms"))
    return {
        "replay_fps": len(rows) / wall if wall > 0 and rows else None,
        "wall_s": wall,
        "decode_ms_median": _median(_col(rows, "decode_ms")),
        "cnn_ms_median": _median(_col(rows, "cnn_ms")),
        "pp_ms_median": _median(_col(rows, "pp_ms")),
        "perception_ms_median": _median(_col(rows, "perception_ms")),
        "write_ms_median": _median(_col(rows, "write_ms")),
        "overhead_pct_of_cnn": 100.0 * overhead / cnn_total if cnn_total > 0 else None,
    }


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


LABEL_FREE_ROWS = [
    ("ego_lane_pct", "ego lane found [%]", "{:.1f}", 1.0),
    ("two_lines_pct", "both ego lines seen [%]", "{:.1f}", 1.0),
    ("lane_width_m_median", "lane width median [m]", "{:.2f}", 1.0),
    ("lane_width_m_iqr", "lane width IQR [cm]", "{:.1f}", 100.0),
    ("lane_width_within_pct", "lane width within ±0.3 m of median [%]", "{:.1f}", 1.0),
    ("offset_jitter_m_median", "Δ jitter frame to frame, median [cm]", "{:.2f}", 100.0),
    ("offset_jitter_m_p95", "Δ jitter frame to frame, p95 [cm]", "{:.2f}", 100.0),
    ("line_residual_left_m_median", "left line fit residual [cm]", "{:.2f}", 100.0),
    ("line_residual_right_m_median", "right line fit residual [cm]", "{:.2f}", 100.0),
    ("offset_roi_fit_diff_m_median", "|Δ RoI − Δ fit| median [cm]", "{:.2f}", 100.0),
]


def report_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, value) rows of a replay's report: the design §14 table, then the label-free figures."""
    from bulletdrive.drive.report import metric_rows

    rows = [("log", str(m["log"])), ("frames", str(m["frames"])), ("camera", str(m["camera_source"]))]
    rows += metric_rows(m)
    lf = m.get("label_free") or {}
    for key, label, fmt, scale in LABEL_FREE_ROWS:
        v = lf.get(key)
        rows.append((label, "n/a" if v is None or not math.isfinite(v) else fmt.format(v * scale)))
    return rows


def write_report(out: Path, m: dict[str, Any], rows: list[dict[str, Any]], command: str = "",
                 video: Path | None = None) -> None:
    """``fig4.png`` (κ and Δ per frame; red ground truth where the log has it), ``report.md`` and
    ``report.html`` (metrics, label-free figures, Fig. 4, the overlay video) into ``out``."""
    from bulletdrive.drive.report import relative_link, write_html_report
    from bulletdrive.io import atomic_write_bytes
    from bulletdrive.perception.evaluate import fig4_png

    title = f"Replay report: {Path(str(m['log'])).name} ({m['model']})"
    if rows:
        atomic_write_bytes(out / "fig4.png", fig4_png(rows, f"{m['model']}-PP replay of {Path(str(m['log'])).name}"))
    table = report_rows(m)
    has_video = video is not None and Path(video).is_file()
    md = [f"# {title}", ""]
    if command:
        md += ["Command:", "", f"    {command}", ""]
    md += ["| metric | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in table] + [""]
    if rows:
        md += ["## Fig. 4: curvature κ and lateral offset Δ per frame", "", "![Fig. 4](fig4.png)", ""]
    if has_video:
        md += ["## Overlay video", "", f"[{relative_link(video, out)}]({relative_link(video, out)})", ""]
    atomic_write_text(out / "report.md", "\n".join(md))
    write_html_report(out, title, command, table, [("Fig. 4: curvature κ and lateral offset Δ per frame",
                                                    "fig4.png")], video if has_video else None,
                      m.get("ground_truth_note") or "")
