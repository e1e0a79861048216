"""The steppable closed loop: `drive` is a loop over ClosedLoop.tick(); giving tick() the controller's own
steering reproduces the drive; the progress bar never overruns its total."""
from __future__ import annotations

import io
import warnings

import numpy as np
import pytest

from bulletdrive.drive.runner import ClosedLoop, DriveSetup, _Progress, run_drive_loop


def test_progress_bar_never_passes_its_total():
    """Laps are not whole metres and the last control step overshoots: no "clamping frac" TqdmWarning."""
    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bar = _Progress(2468.3, enabled=True, file=out)
        for d in (0.0, 10.4, 1200.9, 2468.2, 2468.31, 2470.0):
            bar.advance(d)
        bar.close()
    assert bar.n == bar.total == 2469
    assert "2469/2469 m" in out.getvalue()


def test_closed_loop_with_the_drives_steering_gives_the_same_trajectory():
    """A loop without a lateral controller, fed the steering commands a drive logged, drives the same
    trajectory bit for bit (one step implementation; the longitudinal controller runs in both)."""
    setup = DriveSetup(track="track7", agents=3, distance_m=80.0, seed=4, controller="pure_pursuit")
    ref = run_drive_loop("exact", setup, progress=False)
    steps = ref.log.arrays("steps")
    assert ref.metrics["completed"] and ref.metrics["lane_departures"] == 0
    with ClosedLoop("exact", setup, lateral=False) as loop:
        while loop.tick(steer=float(steps["steer_cmd"][loop.k // loop.ctrl_every])):
            pass
        res = loop.finish()
    got = res.log.arrays("steps")
    for key in ("t", "x", "y", "yaw", "speed", "steer", "accel", "gap", "lat_err"):
        np.testing.assert_array_equal(got[key], steps[key], err_msg=key)
    assert res.metrics["distance_m"] == ref.metrics["distance_m"]


def test_closed_loop_needs_steering_without_a_lateral_controller():
    with ClosedLoop("exact", DriveSetup(agents=0, distance_m=10.0), lateral=False) as loop:
        with pytest.raises(ValueError, match="steering"):
            loop.tick()
