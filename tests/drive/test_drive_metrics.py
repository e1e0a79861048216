"""Metrics from synthetic logs: dMAE/Avail definitions, dropout episodes, lane departures, the 11-frame
average."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.drive.metrics import DriveLog, moving_average
from bulletdrive.drive.report import format_table
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleState


def _gt(off, kap):
    return LaneGroundTruth(s_m=0.0, lane=1, offset_m=off, heading_rad=0.0, curvature_1pm=kap,
                           lane_width_m=3.6)


def test_drive_metrics_frames():
    log = DriveLog(lane_width_m=3.6, car_half_width_m=0.9)
    valid = [True, True, False, False, True, False, True, True]
    for i, ok in enumerate(valid):
        est = PathEstimate.from_ground_truth(0.1 + 0.02, 0.0, 0.01 + 0.001, t=0.1 * i) if ok else \
            PathEstimate(valid=False, reason="no lane pixels", t=0.1 * i)
        if ok and i == 0:
            est.offset_roi_m = 0.15
        log.add_frame(0.1 * i, _gt(0.1, 0.01), est, 5.0, blank=False)
    m = log.summary(1.8)
    assert m["frames"] == 8
    assert m["mae_offset_m"] == pytest.approx(0.02, abs=1e-12)
    assert m["mae_curvature_1pm"] == pytest.approx(0.001, abs=1e-12)
    assert m["avail_offset_pct"] == pytest.approx(62.5) and m["avail_curvature_pct"] == pytest.approx(62.5)
    assert m["mae_offset_roi_m"] == pytest.approx(0.05) and m["avail_offset_roi_pct"] == pytest.approx(12.5)
    assert m["perception_dropouts"] == 2 and m["perception_invalid_frames"] == 3


def test_drive_metrics_steps_departures():
    log = DriveLog(lane_width_m=3.6, car_half_width_m=0.9)
    errs = [0.0, 0.5, 0.95, 0.95, 0.2, -0.91, 0.0]   # body crosses a line twice (|e| + 0.9 > 1.8)
    for i, e in enumerate(errs):
        log.add_step(0.02 * i, VehicleState(vx=10.0, t=0.02 * i), e, float(i), 0.0, 0.0,
                     {"path_status": "fresh", "solve_ms": 0.2, "e_y": e + 0.01, "kappa": 0.011}, {}, 0.3,
                     None, 0.01)
    m = log.summary(1.8)
    assert m["lane_departures"] == 2
    assert m["lateral_error_max_m"] == pytest.approx(0.95)
    assert m["lateral_error_max_t_s"] == pytest.approx(0.04) and m["lateral_error_max_s_m"] == 2.0  # the first
    assert m["lateral_error_rms_m"] == pytest.approx(math.sqrt(np.mean(np.square(errs))))
    assert m["mpc_solve_ms_median"] == pytest.approx(0.2)
    assert m["mae_offset_tracked_m"] == pytest.approx(0.01)
    assert m["mae_curvature_tracked_1pm"] == pytest.approx(1e-3)
    assert "lateral error RMS [cm]" in format_table(m)


def test_drive_moving_average_ignores_gaps():
    x = np.array([1.0, np.nan, 3.0, 5.0, np.nan])
    avg = moving_average(x, 3)
    np.testing.assert_allclose(avg, [1.0, 2.0, 4.0, 4.0, 5.0])
    assert np.isnan(moving_average(np.array([np.nan, np.nan]), 11)).all()


def test_drive_metrics_name_the_worst_frame_when_and_where():
    log = DriveLog(lane_width_m=3.6, car_half_width_m=0.9)
    errors = [0.01, -0.30, 0.05, math.nan]        # frame 1 is the worst; frame 3 has no estimate (a far "error")
    for i, de in enumerate(errors):
        t = 0.1 * i
        est = PathEstimate(valid=False, reason="no lane pixels", t=t) if math.isnan(de) else \
            PathEstimate.from_ground_truth(0.2 + de, 0.0, 0.0, t=t)
        log.add_frame(t, _gt(0.2, 0.0), est, 5.0, blank=False)
    for i in range(8):                             # control steps every 0.05 s at s = 100 + 2 i
        log.add_step(0.05 * i, VehicleState(vx=40.0, t=0.05 * i), 0.0, 100.0 + 2.0 * i, 0.0, 0.0,
                     {"path_status": "fresh"}, {}, 0.3, None)
    m = log.summary(1.8)
    assert m["offset_error_max_m"] == pytest.approx(0.30)
    assert m["offset_error_max_t_s"] == pytest.approx(0.1) and m["offset_error_max_s_m"] == pytest.approx(104.0)
    assert "worst frame's Δ error [cm]" in format_table(m)


def test_drive_metrics_without_an_estimate_have_no_worst_frame():
    log = DriveLog(lane_width_m=3.6, car_half_width_m=0.9)
    log.add_frame(0.0, _gt(0.2, 0.0), PathEstimate(valid=False, reason="no lane pixels", t=0.0), 5.0, blank=True)
    assert "offset_error_max_m" not in log.summary(1.8)
