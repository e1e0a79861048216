"""The paper's Fig. 2 as one picture: (a) camera input, (b) lane probability with the RoI, (c) the top-down
view with the clusters and the parallel fit, (d) lines (blue) and path (green) mapped back onto the camera view
with Δ and κ printed. Drawn with OpenCV; returns RGB uint8."""
from __future__ import annotations

import math

import cv2
import numpy as np

from bulletdrive.perception.config import PerceptionConfig
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate

BLUE = (40, 110, 255)
GREEN = (40, 220, 60)
YELLOW = (255, 220, 0)
RED = (255, 60, 60)
GREY = (150, 150, 150)
WHITE = (255, 255, 255)
CLUSTER_LEFT = (0, 200, 255)
CLUSTER_RIGHT = (255, 80, 200)


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, color=WHITE) -> None:
    th = max(1, round(scale * 2))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), th + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, th, cv2.LINE_AA)


def _polyline(img: np.ndarray, uv: np.ndarray, color, thickness: int) -> None:
    ok = np.isfinite(uv).all(axis=1)
    if ok.sum() >= 2:
        pts = np.round(uv[ok] * 4).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, color, thickness, cv2.LINE_AA, shift=2)


def project_line(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """Vehicle-frame ground points (N, 2) -> pixels (N, 2) (NaN behind the camera): the inverse mapping."""
    if len(xy) == 0:
        return np.zeros((0, 2))
    uv, depth = camera.project_vehicle(np.column_stack([xy, np.zeros(len(xy))]))
    uv[depth <= 0.1] = np.nan
    return uv


def probability_panel(prob: np.ndarray, estimate: PathEstimate, camera: Camera, config: PerceptionConfig) -> np.ndarray:
    """(b): the probability map in grey with the RoI rows, the image centre and the RoI centroids."""
    H, W = camera.height, camera.width
    p = np.nan_to_num(np.asarray(prob, dtype=np.float32), nan=0.0)
    if p.shape != (H, W):
        p = cv2.resize(p, (W, H), interpolation=cv2.INTER_LINEAR)
    grey = (np.clip(p, 0, 1) * 255).astype(np.uint8)
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)
    r0, r1 = estimate.roi_rows_px if estimate.roi_rows_px[0] >= 0 else config.roi_row_range(H)
    cv2.rectangle(img, (0, r0), (W - 1, r1), YELLOW, max(1, H // 240))
    cx = round(camera.cx)
    cv2.line(img, (cx, r0 - H // 20), (cx, r1 + H // 20), RED, max(1, H // 240))
    for x in estimate.roi_centroids_px:
        if math.isfinite(x):
            cv2.circle(img, (round(x), (r0 + r1) // 2), max(3, H // 80), GREEN, -1, cv2.LINE_AA)
    return img


def topdown_panel(estimate: PathEstimate, size: tuple[int, int], config: PerceptionConfig) -> np.ndarray:
    """(c): the metric top-down view (x up to ``x_max_m``, y ±8 m), clusters, fitted lines and the path."""
    H, W = size
    img = np.full((H, W, 3), 25, np.uint8)
    x_max = config.x_max_m
    y_half = 8.0
    sx, sy = (H - 1) / x_max, (W - 1) / (2 * y_half)

    def to_px(xy: np.ndarray) -> np.ndarray:
        return np.column_stack([(W - 1) / 2 - xy[:, 1] * sy, (H - 1) - xy[:, 0] * sx])

    scale = H / 480
    for x in np.arange(0, x_max + 1e-9, 5.0):
        v = round((H - 1) - x * sx)
        cv2.line(img, (0, v), (W - 1, v), (60, 60, 60), 1)
        _text(img, f"{x:.0f} m", (4, max(12, v - 3)), 0.35 * scale, GREY)
    for pts, color in ((estimate.points_other, GREY), (estimate.points_left, CLUSTER_LEFT),
                       (estimate.points_right, CLUSTER_RIGHT)):
        if len(pts):
            for u, v in np.round(to_px(np.asarray(pts)[:, :2])).astype(int):
                cv2.circle(img, (int(u), int(v)), max(1, int(2 * scale)), color, -1)
    if estimate.valid:
        _polyline(img, to_px(estimate.left_line), BLUE, max(1, int(2 * scale)))
        _polyline(img, to_px(estimate.right_line), BLUE, max(1, int(2 * scale)))
        _polyline(img, to_px(estimate.center_line), GREEN, max(1, int(2 * scale)))
    car = to_px(np.array([[0.0, 0.0]]))[0]
    cv2.drawMarker(img, (int(car[0]), int(min(car[1], H - 4))), RED, cv2.MARKER_TRIANGLE_UP, int(14 * scale), 2)
    _text(img, "top-down view (IPM)", (8, int(22 * scale)), 0.55 * scale)
    return img


def overlay_panel(rgb: np.ndarray, estimate: PathEstimate, camera: Camera) -> np.ndarray:
    """(d): lines (blue) and path (green) projected back to the camera view, with Δ, ψ and κ printed."""
    img = np.ascontiguousarray(rgb).copy()
    H = img.shape[0]
    th = max(2, H // 160)
    if estimate.valid:
        _polyline(img, project_line(camera, estimate.left_line), BLUE, th)
        _polyline(img, project_line(camera, estimate.right_line), BLUE, th)
        _polyline(img, project_line(camera, estimate.center_line), GREEN, th)
    s = H / 480

    def fmt(v: float, f: str) -> str:
        return format(v, f) if math.isfinite(v) else "n/a"

    lines = [f"Delta = {fmt(estimate.offset_m, '+.3f')} m ({estimate.offset_source or '-'})",
             f"Delta RoI = {fmt(estimate.offset_roi_m, '+.3f')} m",
             f"kappa = {fmt(estimate.curvature_1pm, '+.5f')} 1/m",
             f"psi = {fmt(math.degrees(estimate.heading_rad) if math.isfinite(estimate.heading_rad) else math.nan, '+.2f')} deg"]
    if not estimate.valid:
        lines.append(f"invalid: {estimate.reason}"[:60])
    for k, line in enumerate(lines):
        _text(img, line, (int(8 * s), int((24 + 24 * k) * s)), 0.6 * s, RED if k == 4 else WHITE)
    return img


def render_panels(rgb: np.ndarray | None, prob: np.ndarray | None, estimate: PathEstimate, camera: Camera,
                  config: PerceptionConfig | None = None) -> np.ndarray:
    """The four panels (a)-(d) of the paper's Fig. 2 in a 2x2 grid: (2H, 2W, 3) RGB uint8 at the camera's
    resolution H x W per panel. ``rgb`` None shows the probability as the input; ``prob`` None shows black."""
    config = config or PerceptionConfig()
    H, W = camera.height, camera.width
    if prob is None:
        prob = np.zeros((H, W), np.float32)
    if rgb is None:
        p = np.clip(np.nan_to_num(np.asarray(prob, np.float32)), 0, 1)
        rgb = cv2.cvtColor((p * 255).astype(np.uint8), cv2.COLOR_GRAY2RGB)
    rgb = np.asarray(rgb, dtype=np.uint8)
    if rgb.shape[:2] != (H, W):
        rgb = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA)
    a = rgb.copy()
    b = probability_panel(prob, estimate, camera, config)
    c = topdown_panel(estimate, (H, W), config)
    d = overlay_panel(rgb, estimate, camera)
    s = H / 480
    for img, label in ((a, "(a) input"), (b, "(b) lane probability + RoI"), (c, "(c)"), (d, "(d)")):
        if label not in ("(c)", "(d)"):
            _text(img, label, (int(8 * s), H - int(10 * s)), 0.55 * s)
        else:
            _text(img, label, (W - int(40 * s), H - int(10 * s)), 0.55 * s)
    return np.vstack([np.hstack([a, b]), np.hstack([c, d])])
