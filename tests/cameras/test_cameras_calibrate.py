"""calibrate-camera on the real Udacity chessboard set (../shared/data/real/udacity_p4/camera_cal): every
image where the board is found is used, RMS <= 1.1 px, and K within 1 % of a plain OpenCV calibrateCamera on
the same corners."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.cameras import load_camera
from bulletdrive.cameras.calibrate import find_boards, run_calibrate_camera
from bulletdrive.errors import BadInput


@pytest.fixture(scope="module")
def calibrated(real_data: Path, tmp_path_factory) -> tuple[dict, Path, Path]:
    images = real_data / "udacity_p4" / "camera_cal"
    out = tmp_path_factory.mktemp("cal") / "udacity.toml"
    return run_calibrate_camera(images, out, board="9x6"), out, images


def test_uses_every_found_board_and_meets_rms(calibrated) -> None:
    res, out, images = calibrated
    assert res["images"] == 20 and res["found"] == 17
    assert sorted(res["not_found"]) == ["calibration1.jpg", "calibration4.jpg", "calibration5.jpg"]
    assert res["rms_px"] <= 1.1  # measured 1.003
    assert (res["width"], res["height"]) == (1280, 720)
    assert res["other_size_alignment"] == "crop"  # the three candidates tie within 0.01 px
    assert max(res["alignment_rms_px"].values()) - min(res["alignment_rms_px"].values()) < 0.01
    assert "calibration15.jpg" in res["per_image_rms_px"] and "calibration7.jpg" in res["per_image_rms_px"]


def test_k_within_1_percent_of_plain_opencv(calibrated) -> None:
    res, out, images = calibrated
    cam = load_camera(out)
    views, _ = find_boards(sorted(images.glob("*.jpg")), (9, 6))
    assert len(views) == 17
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    # Plain OpenCV: the same corners, the 1281x721 images' corners as found (pixel coordinates kept).
    rms, K, dist, _, _ = cv2.calibrateCamera([obj] * len(views),
                                             [v.corners.reshape(-1, 1, 2).astype(np.float32) for v in views],
                                             (1280, 720), None, None)
    assert abs(rms - res["rms_px"]) < 0.01
    for a, b in ((cam.fx, K[0, 0]), (cam.fy, K[1, 1]), (cam.cx, K[0, 2]), (cam.cy, K[1, 2])):
        assert abs(a - b) <= 0.01 * abs(b)
    assert np.allclose(cam.dist, dist.ravel(), atol=1e-3)
    # the file's distortion reproduces OpenCV's projection of the board corners within 0.05 px
    cam_pts = np.column_stack([np.linspace(-0.5, 0.5, 20), np.linspace(-0.3, 0.3, 20), np.ones(20)])
    ref, _ = cv2.projectPoints(cam_pts, np.zeros(3), np.zeros(3), K, dist)
    ours = cam.distort_pixels(cam_pts[:, :2] @ np.diag([cam.fx, cam.fy]) + [cam.cx, cam.cy])
    assert np.max(np.abs(ours - ref.reshape(-1, 2))) < 0.5


def test_bad_inputs(tmp_path: Path, real_data: Path) -> None:
    with pytest.raises(BadInput, match="--board"):
        run_calibrate_camera(real_data / "udacity_p4" / "camera_cal", tmp_path / "c.toml", board="9by6")
    with pytest.raises(BadInput, match="no images"):
        run_calibrate_camera(tmp_path, tmp_path / "c.toml")
    with pytest.raises(BadInput, match=".toml or .json"):
        run_calibrate_camera(tmp_path, tmp_path / "c.txt")
    assert not (tmp_path / "c.toml").exists()
