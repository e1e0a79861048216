"""The paper's lateral offset from RoI centroids (§III-A), expressed through the camera model.

In the RoI rows, x̄l and x̄r are the mean columns of the lane pixels of the left and right line; the paper's
Δ0 = cx − (x̄l + x̄r)/2 [px] (positive when the lane centre lies left of the image centre, i.e. when the
vehicle is RIGHT of the lane centre). bulletdrive converts it to metres and flips it to the convention of
design §3 (Δ > 0 when the vehicle is left of the lane centre), then applies the paper's correction α.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bulletdrive.perception.config import PerceptionConfig
from bulletdrive.sim.camera import Camera


@dataclass(frozen=True)
class RoiOffset:
    """Result of the RoI method for one frame."""

    available: bool
    offset_m: float = math.nan
    """α·Δ_metric, Δ > 0 when the vehicle is left of the lane centre [m]."""
    offset_metric_m: float = math.nan
    """Δ before the α correction [m]."""
    delta0_px: float = math.nan
    """The paper's Δ0 = cx − (x̄l + x̄r)/2 [px]."""
    x_left_px: float = math.nan
    x_right_px: float = math.nan
    reason: str = ""


def roi_offset(strip: np.ndarray, rows: tuple[int, int], camera: Camera, config: PerceptionConfig,
               theta: np.ndarray | None = None) -> RoiOffset:
    """Lateral offset from the probability rows ``strip`` = prob[r0:r1+1] (``rows`` = (r0, r1)).

    With ``config.roi_select == "ego_lines"`` and a valid parallel fit ``theta`` (a, b, c_l, c_r), only pixels
    within ``roi_ego_band_m`` of a fitted ego line on the ground count; otherwise the paper's halves u < cx and
    u > cx are used."""
    lane = strip >= config.threshold
    vs, us = np.nonzero(lane)
    if us.size == 0:
        return RoiOffset(False, reason="no lane pixels in the RoI")
    us = us.astype(float)
    vs = vs.astype(float) + rows[0]
    cx = camera.cx
    if config.roi_select == "ego_lines" and theta is not None and np.isfinite(theta).all():
        g = camera.pixel_to_ground(np.column_stack([us, vs]))
        a, b, cl, cr = theta
        base = a * g[:, 0] ** 2 + b * g[:, 0]
        half = 0.45 * abs(cl - cr)
        is_left = _near_line(g[:, 1], base + cl, half, config.roi_ego_band_m)
        is_right = _near_line(g[:, 1], base + cr, half, config.roi_ego_band_m)
    else:
        is_left, is_right = us < cx, us > cx
    if not is_left.any() or not is_right.any():
        side = "left" if not is_left.any() else "right"
        return RoiOffset(False, reason=f"no {side} lane pixels in the RoI")
    xl, xr = float(us[is_left].mean()), float(us[is_right].mean())
    vl, vr = float(vs[is_left].mean()), float(vs[is_right].mean())
    delta0 = cx - 0.5 * (xl + xr)
    if config.roi_to_metres == "lane_width":
        if xr - xl <= 0:
            return RoiOffset(False, delta0_px=delta0, x_left_px=xl, x_right_px=xr,
                             reason="RoI centroids in the wrong order")
        metric = -delta0 * config.lane_width_m / (xr - xl)
    else:
        gl, gr = camera.pixel_to_ground(np.array([[xl, vl], [xr, vr]]))
        if not (np.isfinite(gl).all() and np.isfinite(gr).all()):
            return RoiOffset(False, delta0_px=delta0, x_left_px=xl, x_right_px=xr,
                             reason="RoI above the horizon")
        metric = -0.5 * float(gl[1] + gr[1])
    return RoiOffset(True, config.alpha * metric, metric, delta0, xl, xr)


def _near_line(y: np.ndarray, y_line: np.ndarray, reach: float, band: float) -> np.ndarray:
    """Pixels of the paint nearest to a fitted line: the pixel closest to it (within ``reach``) anchors a band
    of ±``band`` on the ground. Anchoring on the paint, not on the fit, tolerates a fit that is off by tens of
    centimetres at the RoI (an uncalibrated camera makes real parallel lines look non-parallel)."""
    with np.errstate(invalid="ignore"):
        d = np.abs(y - y_line)
    d = np.where(np.isfinite(d), d, np.inf)
    k = int(np.argmin(d)) if len(d) else -1
    if k < 0 or not d[k] <= reach:
        return np.zeros(len(y), bool)
    with np.errstate(invalid="ignore"):
        return np.abs(y - y[k]) <= band
