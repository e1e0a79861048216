"""CNN-PP on lane masks rendered from known geometry (straight and constant-curvature lanes, offsets, headings):
κ within 5% or 5e-4 1/m, Δ within 3 cm, ψ within 0.5°, signs right."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.perception import Perception, PerceptionConfig
from bulletdrive.sim.camera import Camera, CameraMount

from .lane_raster import render_lane_mask

CAM = Camera()
CASES = [(r, off, hd) for r in (0.0, 100.0, -100.0, 300.0, -300.0) for off in (0.0, 1.0, -1.0) for hd in (0.0, 3.0, -3.0)]


def _kappa_tol(kappa: float) -> float:
    return max(0.05 * abs(kappa), 5e-4)


@pytest.fixture(scope="module")
def perception() -> Perception:
    return Perception(CAM)


@pytest.mark.parametrize("radius,offset,heading_deg", CASES)
def test_geometry_recovered(perception: Perception, radius: float, offset: float, heading_deg: float) -> None:
    kappa = 0.0 if radius == 0 else 1.0 / radius
    mask = render_lane_mask(CAM, kappa, offset, math.radians(heading_deg))
    perception.reset()
    est = perception.process(np.zeros((CAM.height, CAM.width, 3), np.uint8), t=1.5, gt_mask=mask)
    assert est.valid, est.reason
    assert est.t == 1.5
    assert est.offset_source == "fit" and est.offset_available and est.curvature_available
    assert abs(est.curvature_1pm - kappa) <= _kappa_tol(kappa)
    assert abs(est.offset_m - offset) <= 0.03
    assert abs(est.heading_rad - math.radians(heading_deg)) <= math.radians(0.5)
    assert abs(est.lane_width_m - 3.5) <= 0.1
    if kappa:
        assert np.sign(est.curvature_1pm) == np.sign(kappa)
    if offset:
        assert np.sign(est.offset_m) == np.sign(offset)
        assert np.sign(est.offset_roi_m) == np.sign(offset) or heading_deg * offset < 0
        # The paper's Δ0 is positive when the lane centre is left of the image centre (vehicle right of it).
        assert np.sign(est.offset_roi_px) == -np.sign(offset)
    # The centre path passes -Δ at x = 0 and the two lines bound it.
    assert abs(est.center_y(0.0) + est.offset_fit_m) < 0.05
    assert np.all(est.left_line[:, 1] > est.center_line[:, 1])
    assert np.all(est.right_line[:, 1] < est.center_line[:, 1])
    assert 2.0 < est.x_range_m[0] < 4.0 and est.x_range_m[1] > 18.0
    assert est.timings_ms["pp"] > 0 and "cnn" in est.timings_ms


@pytest.mark.parametrize("heading_deg", [0.0, 3.0, -3.0])
def test_roi_offset_through_camera_model(heading_deg: float) -> None:
    """With α = 1 the RoI estimate is the lane-centre offset at the RoI distance: exact for a straight lane
    without heading, off by tan(ψ)·x_roi with heading (what the paper's α partly absorbs)."""
    p = Perception(CAM, config=PerceptionConfig(alpha=1.0))
    x_roi = CAM.pixel_to_ground(np.array([[CAM.cx, 340.0]]))[0, 0]
    for offset in (-1.0, 0.0, 0.7):
        p.reset()
        est = p.process_probability(render_lane_mask(CAM, 0.0, offset, math.radians(heading_deg)))
        expect = offset + math.tan(math.radians(heading_deg)) * x_roi
        assert est.offset_roi_m == pytest.approx(expect, abs=0.02)
        assert est.roi_rows_px == (336, 344)
        xl, xr = est.roi_centroids_px
        assert xl < CAM.cx < xr
        assert est.offset_roi_px == pytest.approx(CAM.cx - 0.5 * (xl + xr))


def test_alpha_scales_roi_and_lane_width_conversion() -> None:
    mask = render_lane_mask(CAM, 0.0, 0.8, 0.0)
    e1 = Perception(CAM, config=PerceptionConfig(alpha=1.0)).process_probability(mask)
    e6 = Perception(CAM, config=PerceptionConfig(alpha=0.6)).process_probability(mask)
    ew = Perception(CAM, config=PerceptionConfig(alpha=1.0, roi_to_metres="lane_width")).process_probability(mask)
    assert e6.offset_roi_m == pytest.approx(0.6 * e1.offset_roi_m, rel=1e-9)
    assert e1.offset_roi_m == pytest.approx(0.8, abs=0.02)
    assert ew.offset_roi_m == pytest.approx(0.8, abs=0.03)


def test_dashed_lines_and_neighbour_lanes() -> None:
    """Dashed ego lines among further lane lines: the ego pair is still found and grown over the dashes."""
    p = Perception(CAM)
    for phase in (0.0, 4.0, 8.0):
        for offset, kappa in ((0.5, 1 / 150), (-0.6, -1 / 200), (0.0, 0.0)):
            p.reset()
            mask = render_lane_mask(CAM, kappa, offset, 0.0, dashed=(True, True), extra_lines=1,
                                    dash_phase_m=phase)
            est = p.process_probability(mask)
            assert est.valid, est.reason
            # One frame, no odometry, the nearest paint x_s ahead: Δ is an extrapolation over x_s. Allow 3 cm
            # where paint starts within 4 m, 7 cm otherwise. (The default far-field weighting, chosen on track7
            # sequences, costs single dash-only frames: with weight_far_m = 15, fit_x_max_m = 30 this case stays
            # within 4.5 cm; sequences with odometry do far better, see the line-memory test.)
            assert abs(est.offset_fit_m - offset) <= (0.03 if est.x_range_m[0] < 4.0 else 0.07)
            assert abs(est.lane_width_m - 3.5) <= 0.15
            assert abs(est.curvature_raw_1pm - kappa) <= max(0.1 * abs(kappa), 1e-3)
            assert len(est.points_other) > 0  # the neighbour lines were seen and left out


def test_other_resolution_and_mount() -> None:
    """Pixel steps scale with the image: a 1280x720 camera with another mount gives the same geometry."""
    cam = Camera(width=1280, height=720, fov_y_deg=50.0, mount=CameraMount(x_m=1.0, z_m=1.5, pitch_rad=0.08))
    p = Perception(cam)
    mask = render_lane_mask(cam, 1 / 200, -0.7, math.radians(2.0))
    est = p.process_probability(mask)
    assert est.valid, est.reason
    assert p.roi_rows == (504, 516)
    assert abs(est.offset_m + 0.7) <= 0.03
    assert abs(est.curvature_1pm - 1 / 200) <= _kappa_tol(1 / 200)
    assert abs(est.heading_rad - math.radians(2.0)) <= math.radians(0.5)


def test_curvature_point_start_is_the_paper_choice() -> None:
    """κ at the paper's x_s overestimates |κ| on a tight curve seen at a heading; the mean point does not."""
    mask = render_lane_mask(CAM, 1 / 100, 1.0, math.radians(-3.0))
    start = Perception(CAM, config=PerceptionConfig(curvature_point="start")).process_probability(mask)
    mean = Perception(CAM).process_probability(mask)
    assert abs(mean.curvature_raw_1pm - 0.01) < abs(start.curvature_raw_1pm - 0.01)
    assert start.curvature_raw_1pm > 0.01
