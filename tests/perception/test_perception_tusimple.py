"""Real frames: TuSimple 1280x720 with masks rasterised from the labels (every labelled lane, so the pipeline
must find the ego pair itself), an uncalibrated camera (default mount). The pipeline picks the two labelled
lanes nearest the image centre at the bottom, and its Δ0 [px] matches the label-derived value within 3 px."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.perception import Perception, PerceptionConfig
from bulletdrive.perception.render import project_line, render_panels
from bulletdrive.sim.camera import Camera

THICKNESS_PX = 12


def _bottom_x(xs: np.ndarray, ys: np.ndarray, height: int) -> float:
    """x where a labelled lane reaches the bottom row (line through its two lowest points)."""
    (x1, y1), (x2, y2) = (xs[-2], ys[-2]), (xs[-1], ys[-1])
    return float(x2 + (x2 - x1) * ((height - 1) - y2) / (y2 - y1))


def _frames(real_data: Path) -> list[dict]:
    root = real_data / "tusimple_0601"
    if not (root / "label_data.json").is_file():
        pytest.skip(f"{root}/label_data.json not found")
    return [dict(json.loads(line), root=root) for line in (root / "label_data.json").read_text().splitlines()
            if line.strip()]


def _label_image(rec: dict, shape: tuple[int, int]) -> tuple[np.ndarray, int, int]:
    """Per-lane id image (id = index + 1) and the ids of the ego-left / ego-right lanes."""
    h, w = shape
    ids = np.zeros((h, w), np.uint8)
    bottoms = {}
    for k, lane in enumerate(rec["lanes"]):
        pts = np.array([(x, y) for x, y in zip(lane, rec["h_samples"]) if x >= 0], float)
        if len(pts) < 2:
            continue
        cv2.polylines(ids, [np.round(pts).astype(np.int32).reshape(-1, 1, 2)], False, k + 1, THICKNESS_PX)
        bottoms[k + 1] = _bottom_x(pts[:, 0], pts[:, 1], h)
    cx = (w - 1) / 2
    left = max((i for i, x in bottoms.items() if x < cx), key=lambda i: bottoms[i])
    right = min((i for i, x in bottoms.items() if x >= cx), key=lambda i: bottoms[i])
    return ids, left, right


@pytest.fixture(scope="module")
def tusimple(real_data: Path) -> list[tuple[dict, np.ndarray, np.ndarray, int, int]]:
    out = []
    for rec in _frames(real_data):
        rgb = cv2.cvtColor(cv2.imread(str(rec["root"] / rec["raw_file"])), cv2.COLOR_BGR2RGB)
        ids, left, right = _label_image(rec, rgb.shape[:2])
        out.append((rec, rgb, ids, left, right))
    return out


def test_ego_pair_and_delta0_on_real_frames(tusimple) -> None:
    assert len(tusimple) == 6
    cam = Camera(width=1280, height=720)  # no calibration is published for TuSimple: default mount
    # The mask shows every labelled lane, so the RoI takes only the pixels of the ego lines it found.
    p = Perception(cam, config=PerceptionConfig(roi_select="ego_lines"))
    r0, r1 = p.roi_rows
    assert (r0, r1) == (504, 516)
    for rec, rgb, ids, left, right in tusimple:
        p.reset()
        est = p.process_probability((ids > 0).astype(np.float32))
        assert est.valid, (rec["raw_file"], est.reason)
        # The clusters chosen as the ego lines lie on the labelled ego lanes.
        grown = cv2.dilate(ids, np.ones((5, 5), np.uint8))
        for pts, want in ((est.points_left, left), (est.points_right, right)):
            uv = np.round(project_line(cam, pts)).astype(int)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < 1280) & (uv[:, 1] >= 0) & (uv[:, 1] < 720)
            got = grown[uv[inside, 1], uv[inside, 0]]
            assert len(got) >= 10 and np.mean(got == want) >= 0.95, (rec["raw_file"], want, np.bincount(got))
        # Δ0 from the label: the centroids of the two ego lanes' pixels in the RoI rows.
        band = ids[r0:r1 + 1]
        cols = np.arange(1280)[None, :].repeat(band.shape[0], 0)
        xl, xr = cols[band == left].mean(), cols[band == right].mean()
        delta0 = cam.cx - 0.5 * (xl + xr)
        assert abs(est.offset_roi_px - delta0) <= 3.0, (rec["raw_file"], est.offset_roi_px, delta0)
        assert est.offset_available and np.isfinite(est.offset_roi_m)
        assert np.sign(est.offset_roi_m) == -np.sign(delta0) or abs(delta0) < 1


def test_panels_on_a_real_frame(tusimple) -> None:
    _, rgb, ids, _, _ = tusimple[0]
    cam = Camera(width=1280, height=720)
    p = Perception(cam)
    prob = (ids > 0).astype(np.float32)
    est = p.process_probability(prob)
    img = render_panels(rgb, prob, est, cam, p.config)
    assert img.shape == (1440, 2560, 3) and img.dtype == np.uint8
    assert np.array_equal(img[:720, :1280][:650], rgb[:650])  # (a) is the input (label text at the bottom)
    overlay = img[720:, 1280:].astype(int)
    changed = np.abs(overlay - rgb.astype(int)).sum(axis=2) > 60
    assert changed[400:].mean() > 0.005  # the projected lines and path are drawn on (d)
