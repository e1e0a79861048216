"""Closed loop in CI time: oracle perception among agents stays in lane; a 1 s camera blackout is held on the
last path, slows the car, recovers, and is reported."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bulletdrive.drive.runner import DriveSetup, run_drive, run_drive_loop

DESIGN_KEYS = {"model", "track", "frames", "mae_offset_m", "mae_curvature_1pm", "avail_offset_pct",
               "avail_curvature_pct", "mae_offset_roi_m", "avail_offset_roi_pct", "lateral_error_rms_m",
               "lateral_error_max_m", "lane_departures", "collisions", "distance_m", "completed",
               "mean_speed_kph", "realtime_factor", "mpc_solve_ms_median", "perception_ms_median",
               "perception_dropouts"}


@pytest.mark.slow
def test_drive_oracle_short_stretch_with_agents_stays_in_lane(tmp_path):
    m = run_drive(model="oracle", track="track7", agents=6, distance_m=250.0, seed=0, report=tmp_path / "rep",
                  progress=False)
    assert DESIGN_KEYS <= set(m)
    assert m["completed"] and m["distance_m"] >= 250.0
    assert m["lane_departures"] == 0 and m["collisions"] == 0
    assert m["lateral_error_max_m"] < 0.25 and m["lateral_error_rms_m"] < 0.05
    assert m["frames"] >= 120 and m["avail_offset_pct"] > 90.0
    assert m["mae_offset_m"] < 0.05 and m["mae_curvature_1pm"] < 0.002
    # timings are reported, not judged here (benchmarks do that): just present and positive
    assert 0 < m["mpc_solve_ms_median"] < math.inf and 0 < m["realtime_factor"] < math.inf
    rep = tmp_path / "rep"
    for name in ("metrics.json", "report.md", "fig4.png", "trajectory.png", "frames.csv", "steps.csv"):
        assert (rep / name).is_file(), name
    on_disk = json.loads((rep / "metrics.json").read_text())
    assert on_disk["lateral_error_rms_m"] == pytest.approx(m["lateral_error_rms_m"])
    assert "![Fig. 4](fig4.png)" in (rep / "report.md").read_text()


@pytest.fixture(scope="module")
def blackout():
    setup = DriveSetup(track="track7", agents=0, distance_m=330.0, blank_camera=((10.0, 11.0),))
    return run_drive_loop("oracle", setup, progress=False)


@pytest.mark.slow
def test_drive_camera_blackout_held_slowed_recovered_reported(blackout):
    m = blackout.metrics
    f, g = blackout.log.arrays("frames"), blackout.log.arrays("steps")
    assert m["completed"] and m["lane_departures"] == 0
    blank = f["blank"].astype(bool)
    assert blank.sum() == 10 and not f["valid"][blank].any()
    assert m["perception_dropouts"] >= 1 and m["camera_blank_frames"] == 10
    t = g["t"].astype(float)
    status = g["path_status"]
    during = (t >= 10.05) & (t < 11.0)
    assert set(status[during]) == {"held"}            # held the last path, never "lost"
    assert m["path_held_s"] >= 0.9
    e = np.abs(g["lat_err"].astype(float))
    assert e[during].max() < 0.25                     # kept its lane on the held path
    v = g["speed"].astype(float)
    v_before = v[np.argmin(np.abs(t - 10.0))]
    v_end = v[np.argmin(np.abs(t - 11.0))]
    assert v_end < v_before - 1.0                     # slowed down while blind
    after = t > 11.3
    assert set(status[after & (t < 13.0)]) <= {"fresh", "held"} and "fresh" in set(status[after])
    assert v[np.argmin(np.abs(t - 14.0))] > v_end + 0.5   # speeding up again
    assert e[after].max() < 0.25
    assert not any(math.isnan(x) for x in g["steer_cmd"].astype(float))


def test_drive_same_seed_same_run():
    """Simulated time is decoupled from wall time: two runs with the same seed give identical logs."""
    setup = DriveSetup(track="track7", agents=3, distance_m=40.0, seed=5)
    a, b = (run_drive_loop("oracle", setup, progress=False) for _ in range(2))
    for key in ("lateral_error_rms_m", "lateral_error_max_m", "mae_offset_m", "mae_curvature_1pm", "frames",
                "distance_m", "sim_time_s"):
        assert a.metrics[key] == b.metrics[key], key
    np.testing.assert_array_equal(a.log.arrays("steps")["steer_cmd"], b.log.arrays("steps")["steer_cmd"])
