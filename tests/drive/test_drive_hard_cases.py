"""Scripted hard cases of the closed loop (bulletdrive.drive.scenarios): each must end with 0 lane departures,
0 collisions and a true lateral error of at most 25 cm, and the situation it scripts must really have happened.
The traffic cases run DSUNet (runtime ``fast``: what the camera shows matters), the injected faults the oracle.
"""
from __future__ import annotations

import numpy as np
import pytest

from bulletdrive.drive.scenarios import SCENARIOS, WrongBurst, run_scenario, wrong_estimate
from bulletdrive.resources import resource_dir
from bulletdrive.types import PathEstimate

MAX_LATERAL_M = 0.25


def _needs_dsunet() -> None:
    if not (resource_dir("models") / "dsunet.safetensors").is_file():
        pytest.skip("no shipped DSUNet weights (scripts/train_shipped.py makes them)")


def _kept_lane(m: dict) -> None:
    assert m["completed"], m["end_reason"]
    assert m["lane_departures"] == 0 and m["collisions"] == 0
    assert m["lateral_error_max_m"] <= MAX_LATERAL_M, m["lateral_error_max_m"]


def test_drive_scenarios_wrong_estimate_is_the_estimate_moved():
    est = PathEstimate.from_ground_truth(0.1, 0.02, 0.01, t=1.0)
    bad = wrong_estimate(est, 0.9, 0.05, 2.0)
    assert bad.offset_m == pytest.approx(0.1 - 0.9) and bad.heading_rad == pytest.approx(0.07)
    assert bad.curvature_1pm == pytest.approx(0.02) and bad.center[2] == pytest.approx(est.center[2] + 0.9)
    assert bad.valid and bad.t == 1.0 and est.offset_m == pytest.approx(0.1)   # the original is unchanged


@pytest.mark.slow
def test_drive_hard_case_close_cut_in():
    _needs_dsunet()
    r = run_scenario("cut_in", model="dsunet")
    _kept_lane(r.metrics)
    sc = r.extra["scenario"]
    assert sc.done                                          # the agent did cut in ...
    g = r.log.arrays("steps")
    gap = g["gap"].astype(float)
    assert np.isfinite(gap).any() and 0.0 < gap.min() < 12.0  # ... close ahead of the host (bumper gap [m])


@pytest.mark.slow
def test_drive_hard_case_long_vehicle_alongside():
    _needs_dsunet()
    r = run_scenario("long_vehicle", model="dsunet")
    _kept_lane(r.metrics)
    sc = r.extra["scenario"]
    assert sc.dx > 12.0                                     # it came from 14 m behind and passed the host
    assert r.metrics["avail_offset_pct"] > 90.0


@pytest.mark.slow
def test_drive_hard_case_lead_lane_change_on_curve():
    _needs_dsunet()
    r = run_scenario("lead_lane_change_curve", model="dsunet")
    _kept_lane(r.metrics)
    assert r.extra["scenario"].done
    g = r.log.arrays("steps")
    gap = g["gap"].astype(float)
    assert np.isfinite(gap[: len(gap) // 3]).all() and not np.isfinite(gap[-10:]).any()  # led, then gone


@pytest.mark.slow
def test_drive_hard_case_burst_of_wrong_frames():
    sc = WrongBurst()
    r = run_scenario(sc, model="oracle")
    _kept_lane(r.metrics)
    assert len(sc.replaced) == sc.frames == 8
    assert r.metrics["path_outliers"] >= sc.frames - 1      # seen as disagreeing with the tracked path


@pytest.mark.slow
def test_drive_hard_case_camera_blackout_on_curve():
    r = run_scenario("blackout_curve", model="oracle")
    _kept_lane(r.metrics)
    f, g = r.log.arrays("frames"), r.log.arrays("steps")
    assert f["blank"].astype(bool).sum() == 12
    k = np.abs(g["gt_kappa"].astype(float))
    t = g["t"].astype(float)
    during = (t >= 4.5) & (t < 5.7)
    assert k[during].min() > 1 / 70                         # blind in the tightest curve (R ≈ 62 m)
    assert set(g["path_status"][during][5:]) == {"held"}


def test_drive_scenarios_registry_and_bad_name():
    from bulletdrive.errors import BadInput

    assert set(SCENARIOS) == {"cut_in", "long_vehicle", "lead_lane_change_curve", "wrong_burst",
                              "blackout_curve"}
    with pytest.raises(BadInput, match="scenario"):
        run_scenario("no_such_case")


def test_drive_scenarios_world_hooks_scripted_lane_change_and_long_body():
    """The two world hooks the scenarios use: an agent with its own body (a long vehicle) and a scripted lane
    change (the agent then makes no decisions of its own)."""
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track
    from bulletdrive.types import VehicleParams

    with World(load_track("track7"), WorldConfig(n_agents=0, scenery=False, renderer="tiny")) as w:
        host = w.spawn_host(0.0, 1)
        truck = w.spawn_agent(30.0, 0, 15.0, desired_speed_mps=15.0, params=VehicleParams(length_m=12.0))
        assert truck.params.length_m == 12.0 and host.params.length_m == 4.5
        w.traffic.script_lane(truck.index, 1, w.t, 30.0)
        assert w.traffic.lane_change_log[-1][1:] == (truck.index, 0, 1)
        w.step(500)                                          # 5 s: the 4 s manoeuvre is done
        _, d = w.lane_coordinates()
        assert abs(d[truck.index] - w.track.lane_center_d(1)) < 0.3
        assert w.lane_changes == 1
