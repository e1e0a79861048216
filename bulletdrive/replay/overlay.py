"""The annotated frame of a replay: the estimated ego lines (green) and centre path (blue) projected into
the camera image, the RoI rows, and the figures of the frame as text. Used for the annotated MCAP."""

from __future__ import annotations

import math

import cv2
import numpy as np

from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate


def _polyline(img: np.ndarray, camera: Camera, line_xy: np.ndarray, color: tuple[int, int, int]) -> None:
    if len(line_xy) < 2:
        return
    pts = np.column_stack([line_xy[:, 0], line_xy[:, 1], np.zeros(len(line_xy))])
    uv, depth = camera.project_vehicle(pts)
    ok = np.isfinite(uv).all(axis=1) & (depth > 0) & (np.abs(uv) < 1e5).all(axis=1)
    if ok.sum() >= 2:
        cv2.polylines(img, [np.round(uv[ok]).astype(np.int32)], False, color, 2, cv2.LINE_AA)


def draw_overlay(
    rgb: np.ndarray, est: PathEstimate, camera: Camera, gt: LaneGroundTruth | None = None
) -> np.ndarray:
    """A copy of ``rgb`` with the estimate drawn on it."""
    img = np.ascontiguousarray(rgb).copy()
    r0, r1 = getattr(est, "roi_rows_px", (-1, -1))
    if r0 >= 0:
        band = img[r0 : r1 + 1]
        band[:] = (0.6 * band + 0.4 * np.array([255, 200, 0])).astype(np.uint8)
    _polyline(img, camera, np.asarray(est.left_line), (0, 255, 0))
    _polyline(img, camera, np.asarray(est.right_line), (0, 255, 0))
    _polyline(img, camera, np.asarray(est.center_line), (0, 128, 255))

    def f(v: float, scale: float, unit: str) -> str:
        return f"{v * scale:+.3f}{unit}" if math.isfinite(v) else "n/a"

    lines = [
        f"offset {f(est.offset_m, 1, ' m')} ({est.offset_source or '-'})  "
        f"curv {f(est.curvature_1pm, 1000, ' 1/km')}"
    ]
    if gt is not None:
        lines.append(f"gt     {f(gt.offset_m, 1, ' m')}        curv {f(gt.curvature_1pm, 1000, ' 1/km')}")
    if not est.valid and est.reason:
        lines.append(est.reason[:60])
    scale = max(0.4, img.shape[1] / 1400)
    box_h = int((18 + 20 * len(lines)) * scale / 0.45)
    box_w = min(img.shape[1], int(560 * scale / 0.45))
    img[:box_h, :box_w] = (0.35 * img[:box_h, :box_w]).astype(np.uint8)  # dark backing for the text
    for i, text in enumerate(lines):
        y = int((18 + 20 * i) * scale / 0.45)
        cv2.putText(img, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img
