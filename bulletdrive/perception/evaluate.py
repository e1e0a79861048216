"""Static evaluation of CNN-PP on a recorded sequence (the static half of the paper's Table 3) and the
calibration of α and β against ground truth.

``run_eval`` feeds the frames of a dataset through one :class:`Perception` in frame order (the history, RLS and
Kalman state carry over between consecutive frames and are reset where a new recording unit or track starts),
compares Δ and κ with the recorded ground truth and writes ``metrics.json`` (design §14 keys), ``frames.csv``,
the paper's Fig. 4 (``fig4.png``) and, on request, the Fig. 2 panels (PNG folder or MP4 video).
"""
from __future__ import annotations

import csv
import io
import logging
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.errors import BadInput, WorkFailed, one_line
from bulletdrive.io import (atomic_write_bytes, atomic_write_text, check_output_path, dumps_json,
                            write_incomplete, write_json)
from bulletdrive.metrics import mae, moving_average, percent
from bulletdrive.perception.config import PerceptionConfig, config_to_toml, load_perception_config
from bulletdrive.perception.memory import odometry_between
from bulletdrive.perception.pipeline import Perception, make_perception
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate

log = logging.getLogger(__name__)

CSV_COLUMNS = ("index", "id", "track", "t", "gt_offset_m", "gt_heading_rad", "gt_curvature_1pm", "valid", "reason",
               "offset_m", "offset_source", "offset_roi_m", "offset_roi_px", "offset_fit_m", "heading_rad",
               "curvature_1pm", "curvature_raw_1pm", "lane_width_m", "offset_available", "curvature_available",
               "lines_observed", "x_start_m", "x_end_m", "pp_ms", "cnn_ms")


def _config(config: PerceptionConfig | str | Path | None) -> PerceptionConfig:
    if isinstance(config, PerceptionConfig):
        return config
    return load_perception_config(config)


def _open(data: str | Path):
    from bulletdrive.data.dataset import open_dataset  # lazy: keeps `import bulletdrive.perception` light

    ds = open_dataset(data)
    if len(ds) == 0:
        raise BadInput(f"{data}: the dataset has no frames")
    return ds


def _camera(ds: Any) -> Camera:
    if ds.camera is not None:
        return ds.camera
    h, w = ds.image(0).shape[:2]
    log.info("dataset has no camera model: assuming an uncalibrated %dx%d camera with the default mount", w, h)
    return Camera(width=w, height=h)


def _given_camera(ds: Any, spec: str | Path) -> Camera:
    """The ``--camera`` preset/file for ``ds``'s frames (scaled to their size at the same aspect ratio); a
    dataset that derives ground truth from labels (TuSimple, CULane) is told about it."""
    from bulletdrive.cameras import load_camera

    cam = load_camera(spec)
    h, w = ds.image(0).shape[:2]
    if (cam.width, cam.height) != (w, h):
        if abs(cam.width / cam.height - w / h) > 0.01:
            raise BadInput(f"--camera {spec}: a {cam.width}x{cam.height} camera cannot describe {w}x{h} frames")
        cam = cam.scaled(w, h)
    if hasattr(ds, "set_camera"):
        ds.set_camera(cam)
    return cam


def _float(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


def _sequence_key(frame: dict[str, Any]) -> tuple[Any, Any]:
    return frame.get("track"), frame.get("unit")


def frame_odometry(prev: dict[str, Any], cur: dict[str, Any]) -> tuple[float, float, float] | None:
    """(speed, yaw rate, sideslip) over the interval between two frame records, from their recorded poses: what
    wheel odometry, a gyro and a sideslip estimate give a real car."""
    try:
        p0, p1 = prev["pose"], cur["pose"]
        return odometry_between(float(prev["t"]), float(p0["x"]), float(p0["y"]), float(p0["yaw"]),
                                float(cur["t"]), float(p1["x"]), float(p1["y"]), float(p1["yaw"]))
    except (KeyError, TypeError, ValueError):
        return None


def iterate_estimates(ds: Any, perception: Perception, model: str, limit: int | None = None,
                      progress: bool = True, frame_camera: bool = False, need_rgb: bool = True,
                      odometry: bool = True
                      ) -> Iterator[tuple[int, np.ndarray | None, np.ndarray | None, PathEstimate]]:
    """Run ``perception`` over ``ds`` in frame order; yields (index, rgb, prob, estimate). The state is reset
    where the (track, unit) of the frames changes, time goes backwards or frames have no time stamp. With
    ``odometry``, the vehicle's motion between frames (from the recorded poses) feeds the line memory."""
    from tqdm import tqdm

    n = len(ds) if limit is None else min(limit, len(ds))
    prev_key, prev_t = None, -math.inf
    oracle = model == "oracle"
    for i in tqdm(range(n), desc=f"eval {model}", unit="frame", disable=not progress, file=sys.stderr):
        frame = ds.frames[i]
        t = _float(frame.get("t"))
        key = _sequence_key(frame)
        # Frames without a time stamp (TuSimple) are independent pictures, not a sequence.
        reset = key != prev_key or not math.isfinite(t) or t <= prev_t
        if reset:
            perception.reset()
        prev_key, prev_t = key, t if math.isfinite(t) else prev_t
        if frame_camera:
            cam = ds.camera_for(i)
            if cam is not None and cam != perception.camera:
                perception.set_camera(cam)
        rgb = ds.image(i) if need_rgb or not oracle else None  # the oracle reads only masks unless drawing
        odo = frame_odometry(ds.frames[i - 1], frame) if odometry and i > 0 and not reset else None
        est = perception.process(rgb, t=t, gt_mask=ds.mask(i) if oracle else None, odometry=odo)
        yield i, rgb, perception.last_prob, est


def summarise(rows: list[dict[str, Any]], model: str, track: str) -> dict[str, Any]:
    """Design §14 metrics (plus extras) from the per-frame rows."""
    def col(k: str) -> np.ndarray:
        return np.array([_float(r[k]) for r in rows], dtype=float)

    off, roi, fit = col("offset_m"), col("offset_roi_m"), col("offset_fit_m")
    kap, gt_off, gt_kap = col("curvature_1pm"), col("gt_offset_m"), col("gt_curvature_1pm")
    psi, gt_psi = col("heading_rad"), col("gt_heading_rad")
    off_ok, roi_ok, fit_ok, kap_ok = np.isfinite(off), np.isfinite(roi), np.isfinite(fit), np.isfinite(kap)
    pp, cnn = col("pp_ms"), col("cnn_ms")
    sources = [r["offset_source"] for r in rows if r["offset_source"]]
    return {
        "model": model, "track": track, "frames": len(rows),
        "mae_offset_m": mae(off, gt_off, off_ok), "mae_curvature_1pm": mae(kap, gt_kap, kap_ok),
        "avail_offset_pct": percent(off_ok), "avail_curvature_pct": percent(kap_ok),
        "mae_offset_roi_m": mae(roi, gt_off, roi_ok), "avail_offset_roi_pct": percent(roi_ok),
        "mae_offset_fit_m": mae(fit, gt_off, fit_ok), "avail_offset_fit_pct": percent(fit_ok),
        "mae_heading_rad": mae(psi, gt_psi, np.isfinite(psi)),
        "offset_source_counts": {s: sources.count(s) for s in sorted(set(sources))},
        "valid_pct": percent(np.array([bool(r["valid"]) for r in rows])),
        "pp_ms_median": float(np.median(pp)) if len(pp) else math.nan,
        "cnn_ms_median": float(np.nanmedian(cnn)) if np.isfinite(cnn).any() else math.nan,
        "ground_truth": bool(np.isfinite(gt_off).any()),
    }


def _row(i: int, frame: dict[str, Any], gt: dict[str, Any], est: PathEstimate) -> dict[str, Any]:
    return {"index": i, "id": frame.get("id", i), "track": frame.get("track", ""), "t": est.t,
            "gt_offset_m": _float(gt.get("offset_m")), "gt_heading_rad": _float(gt.get("heading_rad")),
            "gt_curvature_1pm": _float(gt.get("curvature_1pm")), "valid": int(est.valid), "reason": est.reason,
            "offset_m": est.offset_m, "offset_source": est.offset_source, "offset_roi_m": est.offset_roi_m,
            "offset_roi_px": est.offset_roi_px, "offset_fit_m": est.offset_fit_m, "heading_rad": est.heading_rad,
            "curvature_1pm": est.curvature_1pm, "curvature_raw_1pm": est.curvature_raw_1pm,
            "lane_width_m": est.lane_width_m, "offset_available": int(est.offset_available),
            "curvature_available": int(est.curvature_available), "lines_observed": est.lines_observed,
            "x_start_m": est.x_range_m[0], "x_end_m": est.x_range_m[1], "pp_ms": est.timings_ms.get("pp", math.nan),
            "cnn_ms": est.timings_ms.get("cnn", math.nan)}


def csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) and math.isfinite(v) else
                        ("" if isinstance(v, float) else v)) for k, v in r.items()})
    return buf.getvalue()


def fig4_png(rows: list[dict[str, Any]], title: str, average: int = 11) -> bytes:
    """The paper's Fig. 4: κ and Δ per frame, ground truth red, estimate blue (dotted), ``average``-frame means."""
    from matplotlib.figure import Figure  # an Agg-rendered figure: no pyplot, no process-wide backend

    idx = np.array([r["index"] for r in rows])
    fig = Figure(figsize=(10, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, est_key, gt_key, label in ((axes[0], "curvature_1pm", "gt_curvature_1pm", "κ [1/m]"),
                                       (axes[1], "offset_m", "gt_offset_m", "Δ [m]")):
        gt = moving_average(np.array([_float(r[gt_key]) for r in rows]), average)
        est = moving_average(np.array([_float(r[est_key]) for r in rows]), average)
        ax.plot(idx, gt, color="red", lw=1.5, label="ground truth")
        ax.plot(idx, est, color="blue", lw=1.2, ls=":", label="estimate")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"{title} ({average}-frame averages)")
    axes[1].set_xlabel("frame")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def table3_text(m: dict[str, Any]) -> str:
    """The static half of the paper's Table 3 for one model."""
    def f(v: Any, fmt: str) -> str:
        return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"

    name = f"{m['model']}-PP"
    w = max(len(name), 12)
    lines = [f"{'':<14}{name:>{w}}", f"{'':<14}{'sMAE':>{w}}",
             f"{'κ (1/m)':<14}{f(m['mae_curvature_1pm'], '.4f'):>{w}}",
             f"{'Δ (m)':<14}{f(m['mae_offset_m'], '.4f'):>{w}}",
             f"{'Δ RoI (m)':<14}{f(m['mae_offset_roi_m'], '.4f'):>{w}}",
             f"{'':<14}{'Avail (%)':>{w}}",
             f"{'κ':<14}{f(m['avail_curvature_pct'], '.2f'):>{w}}",
             f"{'Δ':<14}{f(m['avail_offset_pct'], '.2f'):>{w}}",
             f"{'Δ RoI':<14}{f(m['avail_offset_roi_pct'], '.2f'):>{w}}",
             (f"track {m['track']}, {m['frames']} frames, Δ from {m.get('offset_source_counts', {})}, "
              f"PP {f(m['pp_ms_median'], '.2f')} ms median")]
    return "\n".join(lines)


EVAL_FILES = ["frames.csv", "fig4.png", "config.toml", "report.html", "metrics.json"]
"""Files :func:`run_eval` writes into ``out``."""


def _video_sink(ds: Any, video: str | Path) -> Any:
    """A :class:`~bulletdrive.video.VideoSink` at the dataset's frame rate (median of the first 50 frame
    intervals, clipped to 1-60 [Hz]; 10 Hz when the frames carry no times)."""
    from bulletdrive.video import VideoSink

    dt = np.diff([_float(f.get("t")) for f in ds.frames[:50]])
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return VideoSink(Path(video), float(np.clip(1.0 / np.median(dt), 1, 60)) if len(dt) else 10.0)


def run_eval(model: str, data: str | Path, out: str | Path | None = None,
             config: PerceptionConfig | str | Path | None = None, runtime: str = "torch",
             panels: str | Path | None = None, video: str | Path | None = None, limit: int | None = None,
             frame_camera: bool = True, odometry: bool = True, progress: bool = True,
             print_table: bool = True, camera: str | Path | None = None,
             command: str = "") -> dict[str, Any]:
    """Static CNN-PP evaluation of ``model`` (dsunet|unet|oracle|checkpoint) on the dataset ``data``.

    ``camera`` (preset name or camera file) describes frames without a camera model (TuSimple, CULane): the
    perception uses it, and the labelled ego pair gives the ground-truth offset Δ through it (flat ground),
    so ``mae_offset_m`` is the ego-lane offset error [m] on real frames.

    Writes ``metrics.json``, ``frames.csv``, ``fig4.png`` and ``config.toml`` into ``out`` (default
    ``runs/eval-<model>-<data>``); ``panels`` a folder of Fig. 2 PNGs, ``video`` an MP4 of them. Returns the
    metrics (design §14 keys). ``frame_camera`` (default) uses each frame's recorded camera mount, where the
    dataset records one (`collect` jitters the mount per frame: the calibration of that car); False uses the
    nominal camera of dataset.json for every frame (an uncalibrated mount). ``odometry`` (default) gives the
    pipeline the vehicle's speed and yaw rate between frames (from the recorded poses) for its line memory."""
    import cv2

    from bulletdrive.perception.render import render_panels

    model_name = Path(str(model)).stem if str(model) not in ("dsunet", "unet", "oracle") else str(model)
    out = Path(out) if out else Path("runs") / f"eval-{model_name}-{Path(str(data)).resolve().name}"
    check_output_path(out, "--out", folder=True)
    cfg = _config(config)
    ds = _open(data)
    camera_spec = camera
    camera = _camera(ds) if camera_spec is None else _given_camera(ds, camera_spec)
    perception = make_perception(str(model), camera, cfg, runtime)
    panels_dir = Path(panels) if panels else None
    sink = _video_sink(ds, video) if video else None
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        drawing = panels_dir is not None or sink is not None
        for i, rgb, prob, est in iterate_estimates(ds, perception, str(model), limit, progress, frame_camera,
                                                   need_rgb=drawing, odometry=odometry):
            rows.append(_row(i, ds.frames[i], ds.ground_truth(i), est))
            if panels_dir is not None or sink is not None:
                img = render_panels(rgb, prob, est, perception.camera, cfg)
                if panels_dir is not None:
                    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
                    if not ok:
                        raise WorkFailed("cv2.imencode(.png) failed for a panel image")
                    atomic_write_bytes(panels_dir / f"{rows[-1]['id']:06d}.png" if isinstance(rows[-1]["id"], int)
                                       else panels_dir / f"{i:06d}.png", buf.tobytes())
                if sink is not None:
                    sink.write(img)
    except BaseException as e:
        if sink is not None:
            sink.abort()
        if isinstance(e, Exception) and not (isinstance(e, BadInput) and not rows):
            write_incomplete(out, f"at frame {len(rows)}: {type(e).__name__}: {one_line(e)}", EVAL_FILES,
                             {"model": model_name, "data": str(data), "frames": len(rows)})
        raise
    if sink is not None:
        sink.close()
    tracks = sorted({str(r["track"]) for r in rows if r["track"] != ""})
    track = ",".join(Path(t).stem if t.endswith(".json") else t for t in tracks) or Path(str(data)).name
    metrics = summarise(rows, model_name, track)
    metrics.update({"data": str(data), "complete": True, "runtime": runtime if model != "oracle" else "",
                    "frame_camera": frame_camera, "odometry": odometry, "wall_s": time.perf_counter() - t0,
                    "camera": {"width": camera.width, "height": camera.height,
                               "spec": str(camera_spec) if camera_spec is not None else None}})
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "frames.csv", csv_text(rows))
    atomic_write_bytes(out / "fig4.png", fig4_png(rows, f"{model_name}-PP on {track}"))
    atomic_write_text(out / "config.toml", config_to_toml(cfg, "perception config used by this eval"))
    from bulletdrive.drive.report import metric_rows, write_html_report

    write_html_report(out, f"Eval report: {model_name}-PP on {track}", command, metric_rows(metrics),
                      [("Fig. 4: curvature κ and lateral offset Δ per frame", "fig4.png")], video)
    write_json(out / "metrics.json", metrics)
    if print_table:
        print(table3_text(metrics), file=sys.stderr)
    return metrics


def run_calibrate(data: str | Path, out: str | Path, model: str = "oracle",
                  config: PerceptionConfig | str | Path | None = None, runtime: str = "torch",
                  limit: int | None = None, fit_beta: bool = True, progress: bool = True,
                  frame_camera: bool = True, odometry: bool = True) -> dict[str, Any]:
    """Fit α (and β) by least squares against the ground truth of ``data``; write a perception TOML ``out``.

    α minimises Σ(α·Δ_roi,metric − Δ_gt)² over frames with an RoI estimate; β minimises Σ(β·κ0 − κ_gt)² over
    frames with a fit (κ0 before the Kalman filter). Other parameters are kept from ``config``."""
    base = _config(config)
    probe = replace(base, alpha=1.0, beta=1.0)
    ds = _open(data)
    if not any(math.isfinite(_float(ds.ground_truth(i).get("offset_m"))) for i in range(min(len(ds), 20))):
        raise BadInput(f"{data}: frames carry no ground truth offset_m/curvature_1pm to calibrate against")
    perception = make_perception(str(model), _camera(ds), probe, runtime)
    r, g_off, k0, g_kap = [], [], [], []
    for i, _, _, est in iterate_estimates(ds, perception, str(model), limit, progress, frame_camera,
                                          need_rgb=False, odometry=odometry):
        gt = ds.ground_truth(i)
        go, gk = _float(gt.get("offset_m")), _float(gt.get("curvature_1pm"))
        if math.isfinite(est.offset_roi_m) and math.isfinite(go):
            r.append(est.offset_roi_m)
            g_off.append(go)
        if math.isfinite(est.curvature_raw_1pm) and math.isfinite(gk):
            k0.append(est.curvature_raw_1pm)
            g_kap.append(gk)
    r_a, go_a, k_a, gk_a = map(np.asarray, (r, g_off, k0, g_kap))
    if len(r_a) < 2 or float(r_a @ r_a) < 1e-12:
        raise WorkFailed(f"{data}: too few frames with an RoI offset to fit alpha ({len(r_a)})")
    alpha = float(r_a @ go_a / (r_a @ r_a))
    beta = base.beta
    if fit_beta:
        if len(k_a) < 2 or float(k_a @ k_a) < 1e-12:
            raise WorkFailed(f"{data}: too few frames with a curvature to fit beta ({len(k_a)})")
        beta = float(k_a @ gk_a / (k_a @ k_a))
    fitted = replace(base, alpha=alpha, beta=beta)
    result = {
        "alpha": alpha, "beta": beta, "frames": len(ds) if limit is None else min(limit, len(ds)),
        "frames_alpha": len(r_a), "frames_beta": len(k_a), "model": str(model), "data": str(data),
        "mae_offset_roi_m_before": float(np.mean(np.abs(base.alpha * r_a - go_a))),
        "mae_offset_roi_m_after": float(np.mean(np.abs(alpha * r_a - go_a))),
        "mae_curvature_raw_1pm_before": float(np.mean(np.abs(base.beta * k_a - gk_a))) if len(k_a) else math.nan,
        "mae_curvature_raw_1pm_after": float(np.mean(np.abs(beta * k_a - gk_a))) if len(k_a) else math.nan,
    }
    header = (f"bulletdrive perception config calibrated by `bulletdrive calibrate --data {data} --model {model}`\n"
              f"alpha fitted on {len(r_a)} frames: RoI sMAE {result['mae_offset_roi_m_before']:.4f} m -> "
              f"{result['mae_offset_roi_m_after']:.4f} m; beta on {len(k_a)} frames")
    atomic_write_text(Path(out), config_to_toml(fitted, header))
    log.debug("calibration: %s", dumps_json(result))
    return result
