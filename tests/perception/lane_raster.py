"""A tiny lane rasteriser for perception tests: lane lines of a straight or constant-curvature road, seen from
a vehicle at a known offset and heading, projected through the one camera model and painted with a real
width. Independent of the simulator, so the pipeline can be checked against exact geometry."""
from __future__ import annotations

import math

import cv2
import numpy as np

from bulletdrive.sim.camera import Camera


def line_points_vehicle(d_m: float, kappa: float, offset_m: float, heading_rad: float,
                        s: np.ndarray) -> np.ndarray:
    """Vehicle-frame ground points (N, 2) of the lane line at lateral position ``d_m`` (left positive) of a
    road whose centre has curvature ``kappa`` [1/m], for a vehicle ``offset_m`` left of the lane centre with
    heading error ``heading_rad`` (yaw minus lane tangent), at arc lengths ``s`` of the centre line."""
    if abs(kappa) < 1e-12:
        px, py = s, np.zeros_like(s)
        nx, ny = np.zeros_like(s), np.ones_like(s)
    else:
        px, py = np.sin(kappa * s) / kappa, (1 - np.cos(kappa * s)) / kappa
        nx, ny = -np.sin(kappa * s), np.cos(kappa * s)
    gx, gy = px + d_m * nx, py + d_m * ny - offset_m
    c, sn = math.cos(heading_rad), math.sin(heading_rad)
    return np.column_stack([c * gx + sn * gy, -sn * gx + c * gy])


def paint_line(mask: np.ndarray, camera: Camera, d_m: float, kappa: float, offset_m: float, heading_rad: float,
               width_m: float = 0.15, s_range: tuple[float, float] = (-3.0, 90.0), dash: tuple[float, float] | None = None,
               dash_phase_m: float = 0.0, value: int = 1) -> None:
    """Paint one lane line (solid, or dashed with ``dash`` = (dash_m, gap_m)) into ``mask`` in place."""
    pieces = []
    if dash is None:
        pieces.append(s_range)
    else:
        period = dash[0] + dash[1]
        start = s_range[0] - ((s_range[0] - dash_phase_m) % period)
        while start < s_range[1]:
            pieces.append((max(start, s_range[0]), min(start + dash[0], s_range[1])))
            start += period
    min_x = camera.mount.x_m + 0.3
    for s0, s1 in pieces:
        if s1 <= s0:
            continue
        s = np.linspace(s0, s1, max(2, int((s1 - s0) / 0.2) + 1))
        lo = line_points_vehicle(d_m - width_m / 2, kappa, offset_m, heading_rad, s)
        hi = line_points_vehicle(d_m + width_m / 2, kappa, offset_m, heading_rad, s)
        keep = (lo[:, 0] > min_x) & (hi[:, 0] > min_x)
        if keep.sum() < 2:
            continue
        lo, hi = lo[keep], hi[keep]
        for i in range(len(lo) - 1):
            quad = np.array([lo[i], lo[i + 1], hi[i + 1], hi[i]])
            uv, _ = camera.project_vehicle(np.column_stack([quad, np.zeros(4)]))
            if not np.isfinite(uv).all():
                continue
            cv2.fillPoly(mask, [np.round(uv * 16).astype(np.int32)], value, lineType=cv2.LINE_8, shift=4)


def render_lane_mask(camera: Camera, kappa: float = 0.0, offset_m: float = 0.0, heading_rad: float = 0.0,
                     lane_width_m: float = 3.5, dashed: tuple[bool, bool] = (False, False),
                     extra_lines: int = 0, dash_phase_m: float = 0.0, ids: bool = False) -> np.ndarray:
    """(H, W) uint8 mask of the ego lane's two lines (1) and ``extra_lines`` further lines on each side (1, or
    per-line ids 1 ego-left, 2 ego-right, 3 next left, 4 next right, ... when ``ids``)."""
    mask = np.zeros((camera.height, camera.width), np.uint8)
    half = lane_width_m / 2
    lines = [(+half, dashed[0], 1), (-half, dashed[1], 2)]
    for k in range(1, extra_lines + 1):
        lines += [(half + k * lane_width_m, True, 1 + 2 * k), (-half - k * lane_width_m, True, 2 + 2 * k)]
    for d, is_dashed, lid in lines:
        paint_line(mask, camera, d, kappa, offset_m, heading_rad, dash=(3.0, 9.0) if is_dashed else None,
                   dash_phase_m=dash_phase_m, value=lid if ids else 1)
    return mask
