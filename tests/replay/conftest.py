"""Fixtures for the replay tests: synthetic road frames drawn through the camera model, a cheap threshold
segmenter for the real CNN-PP pipeline, and a tiny fake perception for plumbing tests."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate


def road_frame(camera: Camera, offset_m: float, heading_rad: float, curvature_1pm: float,
               lane_width_m: float = 3.6, seed: int = 0) -> np.ndarray:
    """A flat road seen by ``camera``: noisy asphalt, the two solid ego lane lines (0.15 m) of a lane of
    curvature κ, the vehicle at lateral offset Δ and heading error ψ (design §3 signs)."""
    rng = np.random.default_rng(seed)
    h, w = camera.height, camera.width
    img = np.full((h, w, 3), 70, np.uint8)
    img += rng.integers(0, 20, size=(h, w, 1), dtype=np.uint8)
    img[: int(camera.horizon_v()) + 1] = (90, 110, 140)
    x = np.linspace(1.0, 60.0, 240)
    yc = -offset_m - math.tan(heading_rad) * x + 0.5 * curvature_1pm * x**2
    for side in (+1, -1):
        y = yc + side * 0.5 * lane_width_m
        edge_a = np.column_stack([x, y - 0.075, np.zeros_like(x)])
        edge_b = np.column_stack([x, y + 0.075, np.zeros_like(x)])
        uv_a, _ = camera.project_vehicle(edge_a)
        uv_b, _ = camera.project_vehicle(edge_b)
        poly = np.concatenate([uv_a, uv_b[::-1]])
        poly = poly[np.isfinite(poly).all(axis=1)]
        cv2.fillPoly(img, [np.round(poly * 8).astype(np.int32)], (235, 235, 230), cv2.LINE_AA, shift=3)
    return img


class ThresholdSegmenter:
    """Bright paint on dark asphalt: a smooth brightness ramp as the lane probability (a cheap, deterministic
    stand-in for the CNN that still sees JPEG artefacts the way a CNN would)."""

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
        prob = np.clip((g - 150.0) / 60.0, 0.0, 1.0)
        return prob


class FakePerception:
    """Plumbing stand-in: Δ from the mean brightness column of the lower half (deterministic, fast)."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self.frames = 0

    def process(self, rgb: np.ndarray, t: float = math.nan) -> PathEstimate:
        self.frames += 1
        g = rgb[rgb.shape[0] // 2:].astype(float).mean(axis=2)
        cols = np.arange(g.shape[1])
        u = float((g * cols).sum() / max(g.sum(), 1e-9))
        off = (self.camera.cx - u) / self.camera.width
        est = PathEstimate.from_ground_truth(off, 0.0, 0.0, t=t)
        est.offset_roi_m = off
        est.timings_ms = {"cnn": 1.0, "pp": 0.1, "total": 1.1}
        return est


@pytest.fixture
def make_road():
    return road_frame


@pytest.fixture
def threshold_segmenter():
    return ThresholdSegmenter()


@pytest.fixture
def fake_perception():
    return FakePerception


def sequence(n: int = 12) -> list[LaneGroundTruth]:
    """A slow drift across the lane into a left curve (Δ up to 0.3 m, κ up to 1/200 m), 10 Hz at 20 m/s."""
    out = []
    for i in range(n):
        s = i / max(n - 1, 1)
        out.append(LaneGroundTruth(s_m=2.0 * i, lane=1, offset_m=0.3 * math.sin(math.pi * s),
                                   heading_rad=-0.005 * math.cos(math.pi * s), curvature_1pm=s / 200.0,
                                   lane_width_m=3.6))
    return out


@pytest.fixture
def gt_sequence():
    return sequence
