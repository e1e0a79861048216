"""``--labels``: TuSimple lane labels give the image-space lateral error [px] on the frames they cover."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.labels import LabelFrame, label_center_px, match_labels
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth

from .conftest import ThresholdSegmenter

H_SAMPLES = list(range(240, 480, 10))


def _tusimple_lanes(
    cam: Camera, offset_m: float, curvature_1pm: float, width: float = 3.6
) -> list[list[int]]:
    """The two ego lines of road_frame() in TuSimple form (x per h_samples row, -2 where absent)."""
    x = np.linspace(1.0, 80.0, 4000)
    yc = -offset_m + 0.5 * curvature_1pm * x**2
    lanes = []
    for side in (+1, -1):
        uv, _ = cam.project_vehicle(np.column_stack([x, yc + side * width / 2, np.zeros_like(x)]))
        ok = np.isfinite(uv).all(axis=1)
        u, v = uv[ok, 0], uv[ok, 1]
        order = np.argsort(v)
        xs = np.interp(H_SAMPLES, v[order], u[order], left=-2, right=-2)
        lanes.append([int(round(a)) if 0 <= a < cam.width else -2 for a in xs])
    return lanes


def _log(tmp_path, make_road, cam, n=4, offset=0.25, curv=0.002):
    path = tmp_path / "l.mcap"
    with McapRecorder(path, cam, image_format="png") as rec:
        for i in range(n):
            rec.write_image(0.1 * i, make_road(cam, offset, 0.0, curv, seed=i))
            rec.write_ground_truth(0.1 * i, LaneGroundTruth(0.0, 1, offset, 0.0, curv, 3.6))
    return path


def test_labels_give_pixel_error_on_covered_frames(tmp_path, make_road) -> None:
    cam = Camera()
    log = _log(tmp_path, make_road, cam)
    lanes = _tusimple_lanes(cam, 0.25, 0.002)
    lab = tmp_path / "label_data.json"
    # frames 1 and 3 only, matched by frame_index
    lab.write_text(
        "".join(
            json.dumps({"lanes": lanes, "h_samples": H_SAMPLES, "raw_file": f"f{i}.png", "frame_index": i})
            + "\n"
            for i in (1, 3)
        )
    )
    m = run_replay(
        log,
        labels=lab,
        out=tmp_path / "o",
        controller=None,
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)),
    )
    assert m["label_matching"] == "frame_index" and m["label_frames"] == 2 and m["labels_unmatched"] == 0
    assert m["label_offset_roi_px_frames"] == 2 and m["label_offset_roi_px_mae"] < 2.0
    assert m["label_path_px_frames"] == 2 and m["label_path_px_mae"] < 3.0
    rows = (tmp_path / "o" / "frames.csv").read_text().splitlines()
    header = rows[0].split(",")
    k = header.index("label_roi_px")
    assert [r.split(",")[k] == "" for r in rows[1:]] == [True, False, True, False]


def test_a_wrong_label_shows_as_error(tmp_path, make_road) -> None:
    """Labels of a lane 0.5 m further left: the image-space error grows by the projected 0.5 m."""
    cam = Camera()
    log = _log(tmp_path, make_road, cam, n=3)
    lanes = _tusimple_lanes(cam, 0.25 - 0.5, 0.002)
    lab = tmp_path / "label_data.json"
    lab.write_text(
        "".join(
            json.dumps({"lanes": lanes, "h_samples": H_SAMPLES, "raw_file": "x"}) + "\n" for _ in range(3)
        )
    )
    m = run_replay(
        log,
        labels=lab,
        controller=None,
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)),
    )
    assert m["label_matching"] == "order" and m["label_frames"] == 3
    v = 340.0
    ground = cam.pixel_to_ground(np.array([[cam.cx, v]]))[0]
    uv, _ = cam.project_vehicle(np.array([[ground[0], 0.5, 0.0]]))
    expected_px = cam.cx - uv[0, 0]  # 0.5 m at the RoI distance, in pixels
    assert m["label_offset_roi_px_mae"] == pytest.approx(expected_px, abs=2.5)


def test_match_rules() -> None:
    lb = [LabelFrame([], [], "a", 1_000_500, None), LabelFrame([], [], "b", 3_000_000_000, None)]
    got, rule = match_labels(lb, [0, 1_000_000, 2_000_000])
    assert rule == "log_time_ns" and set(got) == {1}
    got, rule = match_labels([LabelFrame([], [], "a", None, None)] * 5, [0, 1, 2])
    assert rule == "order" and sorted(got) == [0, 1, 2]
    lab = LabelFrame([[100, 110, -2], [500, 490, 480], [900, 950, -2]], [300, 310, 320], "x", None, None)
    assert label_center_px(lab, 305.0, 320.0) == pytest.approx((105 + 495) / 2)
    assert math.isnan(label_center_px(lab, 330.0, 320.0))


def test_real_tusimple_labels(real_data, tmp_path) -> None:
    """The six real TuSimple frames in a log, labels matched by order: every frame is covered."""
    root = real_data / "tusimple_0601"
    labels = [
        json.loads(line) for line in (root / "label_data.json").read_text().splitlines() if line.strip()
    ]
    cam = Camera().scaled(1280, 720)
    log = tmp_path / "tusimple.mcap"
    with McapRecorder(log, cam, image_format="png") as rec:
        for i, lb in enumerate(labels):
            rgb = cv2.cvtColor(cv2.imread(str(root / lb["raw_file"])), cv2.COLOR_BGR2RGB)
            rec.write_image(0.1 * i, rgb)
    m = run_replay(
        log,
        labels=root / "label_data.json",
        controller=None,
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c, low=150.0, span=30.0)),
    )
    assert m["frames"] == 6 and m["label_frames"] == 6 and m["label_matching"] == "order"
    assert m["ground_truth"] is False
    assert m["label_path_px_frames"] >= 4 and m["label_path_px_mae"] > 0  # uncalibrated camera: plumbing only
