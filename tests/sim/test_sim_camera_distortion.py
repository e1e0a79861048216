"""Brown–Conrady distortion in the one camera model: agreement with OpenCV, the distort/undistort round trip,
IPM through a distorted camera, the pinhole render + remap, and labels of a distorted render against the
lane geometry projected through the same model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bulletdrive.sim.camera import Camera, CameraMount

# The Udacity camera's calibration (bulletdrive calibrate-camera on udacity_p4/camera_cal, 17 images).
UDACITY_K = np.array([[1156.457, 0.0, 671.319], [0.0, 1151.267, 389.217], [0.0, 0.0, 1.0]])
UDACITY_D = (-0.24667, -0.025441, -0.00067024, 0.00013403, 0.010666)
STRONG_D = (-0.35, 0.12, 0.002, -0.001, -0.02)


def udacity(width: int = 1280, height: int = 720) -> Camera:
    return Camera.from_intrinsics(UDACITY_K, 1280, 720, dist=UDACITY_D).scaled(width, height)


def _grid(cam: Camera, n: int = 60) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(-0.5, cam.width - 0.5, n), np.linspace(-0.5, cam.height - 0.5, n))
    return np.column_stack([u.ravel(), v.ravel()])


@pytest.mark.parametrize("dist", [UDACITY_D, STRONG_D, (-0.1, 0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.001)])
def test_distort_undistort_round_trip_under_005_px(dist) -> None:
    cam = Camera.from_intrinsics(UDACITY_K, 1280, 720, dist=dist)
    uv = _grid(cam)
    ideal = cam.undistort_pixels(uv)
    assert np.isfinite(ideal).all()
    back = cam.distort_pixels(ideal)
    assert np.max(np.abs(back - uv)) <= 0.05
    assert np.max(np.abs(back - uv)) < 1e-6  # measured ~1e-10 px
    # and the other way: ideal pixels of the render camera's extent
    rc = cam.render_camera()
    ideal2 = _grid(rc, 40) - np.array([rc.cx - cam.cx, rc.cy - cam.cy])
    d = cam.distort_pixels(ideal2)
    ok = np.isfinite(d).all(axis=1)
    assert ok.mean() > 0.9
    assert np.max(np.abs(cam.undistort_pixels(d[ok]) - ideal2[ok])) <= 0.05


def test_projection_matches_opencv() -> None:
    cam = udacity().with_mount(CameraMount(pitch_rad=0.03, roll_rad=0.01, yaw_rad=-0.02))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(5, 60, 300), rng.uniform(-6, 6, 300), rng.uniform(0, 3, 300)])
    uv, depth = cam.project_vehicle(pts)
    R = cam.mount.rotation()
    t = np.array([cam.mount.x_m, cam.mount.y_m, cam.mount.z_m])
    pc = (pts - t) @ R
    ref, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), cam.K, np.array(cam.dist))
    ref = ref.reshape(-1, 2)
    inside = cam.in_image(ref)
    assert inside.sum() > 100
    assert np.max(np.abs(uv[inside] - ref[inside])) < 1e-6
    # undistort_pixels agrees with cv2.undistortPoints (iterated to convergence)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    cv_ideal = cv2.undistortPoints(ref[inside].reshape(-1, 1, 2), cam.K, np.array(cam.dist), P=cam.K,
                                   criteria=crit).reshape(-1, 2)
    assert np.max(np.abs(cam.undistort_pixels(ref[inside]) - cv_ideal)) < 1e-4


def test_ipm_through_distortion_to_the_mm() -> None:
    cam = udacity(640, 360).with_mount(CameraMount(z_m=1.2, pitch_rad=0.04))
    rng = np.random.default_rng(2)
    ground = np.column_stack([rng.uniform(6, 50, 200), rng.uniform(-5, 5, 200), np.zeros(200)])
    uv, _ = cam.project_vehicle(ground)
    keep = cam.in_image(uv)
    back = cam.pixel_to_ground(uv[keep])
    assert keep.sum() > 100 and np.max(np.abs(back - ground[keep, :2])) < 1e-3
    # the homography works on ideal pixels: undistort first
    h = np.column_stack([cam.undistort_pixels(uv[keep]), np.ones(keep.sum())]) @ np.linalg.inv(
        cam.ground_homography()).T
    assert np.max(np.abs(h[:, :2] / h[:, 2:] - ground[keep, :2])) < 1e-3


def test_perception_row_grid_undistorts() -> None:
    from bulletdrive.perception.config import PerceptionConfig
    from bulletdrive.perception.lanes import RowGrid

    cam = udacity(640, 360)
    grid = RowGrid(cam, PerceptionConfig())
    ground = np.array([[10.0, 1.8, 0.0], [20.0, -1.8, 0.0], [8.0, 3.0, 0.0]])
    uv, _ = cam.project_vehicle(ground)
    assert np.max(np.abs(grid.to_ground(uv) - ground[:, :2])) < 1e-3


def test_distortion_validation_and_dict_round_trip() -> None:
    with pytest.raises(ValueError, match="coefficients"):
        Camera(dist=(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="finite"):
        Camera(dist=(float("nan"), 0, 0, 0, 0))
    assert Camera(dist=(0, 0, 0, 0, 0)).dist == () and not Camera(dist=(0, 0, 0, 0)).distorted
    cam = udacity(640, 360)
    again = Camera.from_dict(cam.to_dict())
    assert again == cam and again.dist == cam.dist
    assert Camera.from_dict(Camera().to_dict()).dist == ()
    with pytest.raises(ValueError, match="fisheye"):
        Camera(dist=(-1.5, 0, 0, 0, 0)).render_camera()


def test_render_camera_and_maps_cover_the_image() -> None:
    cam = udacity(640, 360)
    rc = cam.render_camera()
    assert rc.dist == () and rc.fx == cam.fx and rc.width > cam.width and rc.height > cam.height
    mx, my = cam.remap_maps()
    assert mx.shape == (360, 640) and mx.dtype == np.float32
    assert mx.min() >= 0 and my.min() >= 0 and mx.max() <= rc.width - 1 and my.max() <= rc.height - 1
    assert cam.remap_maps()[0] is mx  # built once per camera
    # a point's pixel in the render camera maps back to its distorted pixel
    pts = np.array([[12.0, 1.5, 0.0], [30.0, -3.0, 0.0], [9.0, -2.5, 0.0]])
    uv_d, _ = cam.project_vehicle(pts)
    uv_r, _ = rc.project_vehicle(pts)
    r, c = np.round(uv_d[:, 1]).astype(int), np.round(uv_d[:, 0]).astype(int)
    exp = uv_r + (np.column_stack([c, r]) - uv_d)  # the map at integer pixels, to first order
    assert np.max(np.abs(np.column_stack([mx[r, c], my[r, c]]) - exp)) < 0.05


def test_distorted_render_labels_match_projected_geometry() -> None:
    """Labels of a distorted render (pinhole render with margin + nearest remap of the segmentation) against
    the paint projected through the same distorted camera: IoU >= 0.9."""
    from bulletdrive.sim.labels import make_labels, line_label_id
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track
    from tests.sim.test_sim_labels import _find_s, _iou, _place, near_rows, projected_line_mask

    track = load_track("train-1")
    cam = udacity(640, 360)
    with World(track, WorldConfig(renderer="tiny", n_agents=0, seed=3)) as world:
        for sign, lane, offset in ((0, 1, 0.3), (1, 0, -0.4)):
            s = _find_s(track, sign)
            s = track.dash_intervals(1, s + 4.0, s + 20.0)[0][0] - 5.0
            host = _place(world, track, s, lane, offset)
            T = host.pose_matrix()
            res = Renderer(world, cam, "tiny").render(T)
            assert res.rgb.shape == (360, 640, 3) and res.seg.shape == (360, 640)
            labels = make_labels(world, host, cam, res.seg)
            gt = world.ground_truth(host)
            expected = np.zeros_like(labels.mask)
            for j in (lane, lane + 1):
                pm = projected_line_mask(track, cam, T, j, gt.s_m)
                expected |= pm
                assert _iou((labels.lanes == line_label_id(j, lane))[near_rows(cam)], pm[near_rows(cam)]) >= 0.85
            assert expected.sum() > 500
            assert _iou(labels.mask, expected) >= 0.9, (sign, lane)
            # the pinhole projection would not match: distortion moves the paint by pixels
            pin = np.zeros_like(expected)
            for j in (lane, lane + 1):
                pin |= projected_line_mask(track, cam.pinhole(), T, j, gt.s_m)
            assert _iou(labels.mask, pin) < _iou(labels.mask, expected) - 0.1
