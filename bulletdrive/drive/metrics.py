"""Closed-loop metrics (design §11, keys of design §14): perception errors against ground truth at every
camera frame (dMAE of Δ and κ, Avail), the true lateral error of the host to its lane centre at every control
step (RMS, max), lane departures, timing, and how perception dropouts were handled."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletdrive.metrics import mae, moving_average  # noqa: F401 - moving_average: re-exported (drive.report)
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleState


def _median(xs: list[float]) -> float:
    a = np.asarray([x for x in xs if x is not None and math.isfinite(x)], dtype=float)
    return float(np.median(a)) if a.size else math.nan


def _worst_frame(t: np.ndarray, err: np.ndarray, ok: np.ndarray, t_steps: np.ndarray,
                 s_steps: np.ndarray) -> dict[str, float]:
    """The camera frame with the largest |Δ error| among those with an estimate: ``offset_error_max_m``, its
    time ``offset_error_max_t_s`` and arc length ``offset_error_max_s_m`` (of the control step at or after
    it; NaN without steps). Empty when no frame has an estimate."""
    if not ok.any():
        return {}
    j = int(np.argmax(np.where(ok, np.abs(err), -np.inf)))
    s = math.nan
    if len(t_steps):
        s = float(s_steps[min(int(np.searchsorted(t_steps, t[j])), len(t_steps) - 1)])
    return {"offset_error_max_m": float(abs(err[j])), "offset_error_max_t_s": float(t[j]),
            "offset_error_max_s_m": s}


@dataclass
class DriveLog:
    """Per-frame and per-control-step records of one drive."""

    lane_width_m: float
    car_half_width_m: float
    frames: dict[str, list[Any]] = field(default_factory=lambda: {
        k: [] for k in ("t", "gt_offset", "gt_heading", "gt_curvature", "gt_lane", "valid", "offset",
                        "offset_available", "offset_roi", "curvature", "curvature_available", "heading",
                        "cnn_ms", "pp_ms", "total_ms", "render_ms", "blank", "reason", "offset_source")})
    steps: dict[str, list[Any]] = field(default_factory=lambda: {
        k: [] for k in ("t", "x", "y", "yaw", "speed", "lat_err", "s", "steer_cmd", "steer", "accel",
                        "path_status", "solve_ms", "fallback", "control_ms", "gap", "tracked_e_y",
                        "tracked_kappa", "gt_kappa")})

    def add_frame(self, t: float, gt: LaneGroundTruth, est: PathEstimate, render_ms: float,
                  blank: bool) -> None:
        f = self.frames
        tm = est.timings_ms or {}
        f["t"].append(t)
        f["gt_offset"].append(gt.offset_m)
        f["gt_heading"].append(gt.heading_rad)
        f["gt_curvature"].append(gt.curvature_1pm)
        f["gt_lane"].append(gt.lane)
        f["valid"].append(bool(est.valid))
        f["offset"].append(est.offset_m)
        f["offset_available"].append(bool(est.offset_available) and math.isfinite(est.offset_m))
        f["offset_roi"].append(est.offset_roi_m)
        f["curvature"].append(est.curvature_1pm)
        f["curvature_available"].append(bool(est.curvature_available) and math.isfinite(est.curvature_1pm))
        f["heading"].append(est.heading_rad)
        f["cnn_ms"].append(float(tm.get("cnn", math.nan)))
        f["pp_ms"].append(float(tm.get("pp", math.nan)))
        f["total_ms"].append(float(tm.get("total", math.nan)))
        f["render_ms"].append(render_ms)
        f["blank"].append(bool(blank))
        f["reason"].append(est.reason or "")
        f["offset_source"].append(est.offset_source or "")

    def add_step(self, t: float, st: VehicleState, lat_err: float, s: float, steer_cmd: float, accel: float,
                 rec: dict[str, Any], lon_rec: dict[str, Any], control_ms: float, gap: float | None,
                 gt_kappa: float = math.nan) -> None:
        g = self.steps
        g["t"].append(t)
        g["x"].append(st.x)
        g["y"].append(st.y)
        g["yaw"].append(st.yaw)
        g["speed"].append(st.vx)
        g["lat_err"].append(lat_err)
        g["s"].append(s)
        g["steer_cmd"].append(steer_cmd)
        g["steer"].append(st.steer)
        g["accel"].append(accel)
        g["path_status"].append(rec.get("path_status", ""))
        g["solve_ms"].append(rec.get("solve_ms", math.nan))
        g["fallback"].append(bool(rec.get("fallback", False)))
        g["control_ms"].append(control_ms)
        g["gap"].append(math.inf if gap is None else gap)
        g["tracked_e_y"].append(float(rec.get("e_y", math.nan)))
        g["tracked_kappa"].append(float(rec.get("kappa", math.nan)))
        g["gt_kappa"].append(gt_kappa)

    def arrays(self, which: str) -> dict[str, np.ndarray]:
        src = self.frames if which == "frames" else self.steps
        return {k: np.asarray(v) for k, v in src.items()}

    def summary(self, half_lane_m: float) -> dict[str, Any]:
        """The metric keys of design §14 that come from the log (the runner adds the rest)."""
        f = self.arrays("frames")
        g = self.arrays("steps")
        n = len(f["t"])
        out: dict[str, Any] = {"frames": n}
        if n:
            off_ok = f["offset_available"].astype(bool)
            kap_ok = f["curvature_available"].astype(bool)
            roi = f["offset_roi"].astype(float)
            roi_ok = np.isfinite(roi)
            out.update(
                mae_offset_m=mae(f["offset"].astype(float), f["gt_offset"].astype(float), off_ok),
                mae_curvature_1pm=mae(f["curvature"].astype(float), f["gt_curvature"].astype(float), kap_ok),
                avail_offset_pct=100.0 * off_ok.mean(), avail_curvature_pct=100.0 * kap_ok.mean(),
                mae_offset_roi_m=mae(roi, f["gt_offset"].astype(float), roi_ok),
                avail_offset_roi_pct=100.0 * roi_ok.mean(),
                perception_ms_median=_median(list(f["total_ms"])), cnn_ms_median=_median(list(f["cnn_ms"])),
                pp_ms_median=_median(list(f["pp_ms"])), render_ms_median=_median(list(f["render_ms"])),
                offset_source=_most_common([s for s in f["offset_source"] if s]),
                perception_invalid_frames=int((~f["valid"].astype(bool)).sum()),
                camera_blank_frames=int(f["blank"].astype(bool).sum()))
            d_err = f["offset"].astype(float) - f["gt_offset"].astype(float)
            out.update(_worst_frame(f["t"].astype(float), d_err, off_ok, g["t"].astype(float),
                                    g["s"].astype(float)))
            valid = f["valid"].astype(bool)
            # A dropout is a run of consecutive frames without a valid estimate.
            starts = valid[:-1] & ~valid[1:] if n > 1 else np.zeros(0, bool)
            out["perception_dropouts"] = int(starts.sum() + (0 if valid[0] else 1))
        else:
            out.update(mae_offset_m=math.nan, mae_curvature_1pm=math.nan, avail_offset_pct=0.0,
                       avail_curvature_pct=0.0, mae_offset_roi_m=math.nan, avail_offset_roi_pct=0.0,
                       perception_ms_median=math.nan, perception_dropouts=0)
        m = len(g["t"])
        if m:
            e = g["lat_err"].astype(float)
            k = int(np.argmax(np.abs(e)))  # the worst control step: when and where
            out.update(lateral_error_rms_m=float(np.sqrt(np.mean(e**2))),
                       lateral_error_max_m=float(np.abs(e[k])), lateral_error_mean_m=float(np.mean(e)),
                       lateral_error_max_t_s=float(g["t"][k]), lateral_error_max_s_m=float(g["s"][k]))
            # Departure: the body crosses a line of the host's lane (rising edges count).
            out_of_lane = np.abs(e) + self.car_half_width_m > half_lane_m
            out["lane_departures"] = int((out_of_lane[1:] & ~out_of_lane[:-1]).sum() + int(out_of_lane[0]))
            dt = np.diff(g["t"].astype(float), append=g["t"][-1])
            status = g["path_status"]
            usable = (status == "fresh") | (status == "held")
            out.update(path_held_s=float(dt[status == "held"].sum()),
                       path_lost_s=float(dt[status == "lost"].sum()),
                       mpc_solve_ms_median=_median(list(g["solve_ms"])),
                       control_ms_median=_median(list(g["control_ms"])),
                       min_gap_m=float(np.min(g["gap"].astype(float))) if m else math.inf,
                       mae_offset_tracked_m=mae(g["tracked_e_y"].astype(float), e, usable),
                       mae_curvature_tracked_1pm=mae(g["tracked_kappa"].astype(float),
                                                      g["gt_kappa"].astype(float), usable),
                       max_speed_kph=3.6 * float(np.max(g["speed"])))
        else:
            out.update(lateral_error_rms_m=math.nan, lateral_error_max_m=math.nan, lane_departures=0,
                       mpc_solve_ms_median=math.nan)
        return out


def _most_common(xs: list[str]) -> str:
    if not xs:
        return ""
    vals, counts = np.unique(np.asarray(xs), return_counts=True)
    return str(vals[int(np.argmax(counts))])


