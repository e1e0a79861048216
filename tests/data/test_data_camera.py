"""Collecting through a real camera model (``collect --camera``): the dataset records the camera (intrinsics,
distortion, mount) and its labels are those of the distorted render; and the CULane reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bulletdrive.data.collect import run_collect
from bulletdrive.data.dataset import open_dataset
from bulletdrive.errors import BadInput


def test_collect_with_a_distorted_camera_preset(tmp_path: Path) -> None:
    from bulletdrive.cameras import load_camera

    out = run_collect(tracks="train-1", frames=2, out=tmp_path / "ds", renderer="tiny", resolution=(256, 144),
                      agents=0, progress=False, frames_per_unit=2, camera="udacity", randomize=False,
                      contact_sheet=False)
    ds = open_dataset(out)
    want = load_camera("udacity", 256, 144)
    assert ds.camera.dist == want.dist and ds.camera.distorted
    assert np.allclose(ds.camera.K, want.K) and ds.camera.mount == want.mount
    assert ds.image(0).shape == (144, 256, 3) and ds.mask(0).any()


def test_collect_bad_camera_exits_cleanly(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="--camera nosuch"):
        run_collect(tracks="train-1", frames=2, out=tmp_path / "ds", renderer="tiny", agents=0, progress=False,
                    camera="nosuch")
    assert not (tmp_path / "ds").exists()


def test_culane_reader(real_data: Path) -> None:
    ds = open_dataset(real_data / "culane_night")
    assert ds.kind == "culane" and len(ds) == 10
    img, mask = ds.image(0), ds.mask(0)
    assert img.shape == (590, 1640, 3) and mask.shape == (590, 1640)
    pts, ids = ds.lane_points(0)
    assert len(pts) == len(ids) >= 2 and {1, 2} <= set(ids)
    assert all(np.all(np.diff(p[:, 1]) >= 0) for p in pts)  # top to bottom


def test_culane_bad_label(tmp_path: Path) -> None:
    from bulletdrive.data.culane import read_lines_file

    (tmp_path / "a.lines.txt").write_text("1 2 3\n")
    with pytest.raises(BadInput, match="x y pairs"):
        read_lines_file(tmp_path / "a.lines.txt")


def test_tusimple_label_offset_through_a_camera() -> None:
    """The ego-lane offset from labelled lane points (flat ground through the camera) recovers the true one."""
    from bulletdrive.data.tusimple import label_offset_m
    from bulletdrive.sim.camera import Camera, CameraMount

    cam = Camera(width=1280, height=720, fov_y_deg=35.0, mount=CameraMount(z_m=1.6, pitch_rad=0.05),
                 dist=(-0.2, 0.03, 0.0, 0.0, 0.0))
    for offset in (-0.4, 0.0, 0.55):
        pts = []
        for y in (1.85 - offset, -1.85 - offset):  # lane centre at y = -offset in the vehicle frame
            x = np.linspace(4, 60, 80)
            uv, _ = cam.project_vehicle(np.column_stack([x, np.full_like(x, y), np.zeros_like(x)]))
            pts.append(uv[cam.in_image(uv)])
        assert abs(label_offset_m(pts, [1, 2], cam) - offset) < 1e-3
    assert np.isnan(label_offset_m([pts[0]], [1], cam))
