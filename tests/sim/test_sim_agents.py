"""Agents: IDM and speed-profile building blocks, an overtaking manoeuvre, determinism, and 10 simulated
minutes of 6 agents on track7 (no collisions, >= 10 lane changes, <= 67 km/h, never off the road)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.sim.agents import SpeedProfile, idm_accel, quintic
from bulletdrive.sim.driver import GroundTruthDriver
from bulletdrive.sim.world import World, WorldConfig
from bulletdrive.track import load_track

A, B, S0, T = 1.5, 2.0, 3.0, 1.2


@pytest.fixture(scope="module")
def track7():
    return load_track("track7")


def test_idm_free_road_and_equilibrium() -> None:
    assert (
        idm_accel(np.array([0.0]), np.array([15.0]), np.array([np.inf]), np.array([0.0]), A, B, S0, T)[0] == A
    )
    assert (
        idm_accel(np.array([15.0]), np.array([15.0]), np.array([np.inf]), np.array([0.0]), A, B, S0, T)[0]
        == 0
    )
    v, v0 = 10.0, 15.0
    s_eq = (S0 + v * T) / math.sqrt(1 - (v / v0) ** 4)  # equilibrium gap behind a leader at the same speed
    acc = idm_accel(
        np.array([v, v, v]), np.full(3, v0), np.array([s_eq, 0.5 * s_eq, 2 * s_eq]), np.zeros(3), A, B, S0, T
    )
    assert acc[0] == pytest.approx(0.0, abs=1e-12)
    assert acc[1] < -1.0 and acc[2] > 0.0
    # Closing in on a slower leader brakes harder than following it at equal speed.
    closing = idm_accel(np.array([v]), np.array([v0]), np.array([s_eq]), np.array([3.0]), A, B, S0, T)[0]
    assert closing < -0.5


def test_quintic_profile_is_smooth() -> None:
    t = np.linspace(0.0, 1.0, 1001)
    y = quintic(t)
    assert y[0] == 0.0 and y[-1] == 1.0 and np.all(np.diff(y) >= 0)
    dy = np.gradient(y, t)
    assert dy[0] == pytest.approx(0.0, abs=1e-2) and dy[-1] == pytest.approx(0.0, abs=1e-2)
    assert dy.max() == pytest.approx(1.875, rel=1e-3)  # peak lateral rate of the quintic step
    assert quintic(np.array([-1.0, 2.0])).tolist() == [0.0, 1.0]


def test_speed_profile_limits_lateral_acceleration_and_braking(track7) -> None:
    prof = SpeedProfile(track7, lat_accel_mps2=3.0, decel_mps2=1.5, v_max_mps=30.0)
    s = np.arange(len(prof.v)) * prof.step_m
    k = np.abs(track7.curvature(s))
    k_lane = k / (1 - k * track7.road_half_width_m)
    assert np.all(prof.v**2 * k_lane <= 3.0 + 1e-9)
    # Between samples the limit never has to drop faster than the braking allowance (wrapping the loop).
    v_next = np.roll(prof.v, -1)
    assert np.all(prof.v**2 <= v_next**2 + 2 * 1.5 * prof.step_m + 1e-9)
    assert prof.v.max() == pytest.approx(30.0)
    assert prof(np.array([s[5] + track7.length_m])) == prof.v[5]  # wraps


def _run_overtake(track7):
    """A slow host (8 m/s, lane 0) and a fast agent behind it in the same lane on track7."""
    w = World(track7, WorldConfig(renderer="tiny", scenery=False, n_agents=0))
    host = w.spawn_host(2400.0, 0, speed_mps=8.0)
    agent = w.spawn_agent(2340.0, 0, speed_mps=16.0, desired_speed_mps=16.0)
    drv = GroundTruthDriver(track7, host.params, target_speed_mps=8.0)
    lanes, ds = [], []
    for _ in range(600):  # 60 s
        host.command(*drv.update(w, host, 0.1))
        w.step(10)
        s, d = w.lane_coordinates()
        lanes.append(int(track7.lane_at(s[agent.id], d[agent.id])))
        ds.append(float(d[agent.id]))
    return w, host, agent, lanes, np.array(ds)


def test_agent_overtakes_a_slow_car_and_returns_right(track7) -> None:
    w, host, agent, lanes, d = _run_overtake(track7)
    with w:
        log = [(a, b) for _, i, a, b in w.traffic.lane_change_log if i == agent.id]
        assert log[:2] == [(0, 1), (1, 0)]  # out to the left, back to the right after passing
        s = w.lane_coordinates()[0]
        assert (s[agent.id] - s[host.id]) % track7.length_m < 0.5 * track7.length_m  # it is ahead now
        assert w.contact_events == []
        # The manoeuvre is smooth: the lateral offset changes by less than 0.3 m per 0.1 s.
        assert np.abs(np.diff(d)).max() < 0.3
        assert lanes[-1] == 0


def test_agents_are_deterministic(track7) -> None:
    def run(seed: int) -> np.ndarray:
        with World(track7, WorldConfig(renderer="tiny", scenery=False, seed=seed)) as w:
            w.spawn_agents()
            w.step(3000)
            return np.array([[v.state.x, v.state.y, v.state.yaw, v.state.vx] for v in w.vehicles])

    np.testing.assert_array_equal(run(11), run(11))


@pytest.mark.slow
def test_six_agents_ten_minutes_on_track7(track7) -> None:
    cfg = WorldConfig(renderer="tiny", scenery=False, seed=0)
    vmax = 67.0 / 3.6
    with World(track7, cfg) as w:
        agents = w.spawn_agents()
        assert len(agents) == 6
        ids = [a.id for a in agents]
        half_w = 0.5 * agents[0].params.width_m
        lanes_prev = None
        observed_changes = 0
        speed_max = 0.0
        d_abs_max = 0.0
        for _ in range(6000):  # 10 simulated minutes, sampled at 10 Hz (the world checks contacts every step)
            w.step(10)
            s, d = w.lane_coordinates()
            s, d = s[ids], d[ids]
            lanes = np.asarray(track7.lane_at(s, d))
            assert np.all(lanes >= 0), f"an agent left the road at t={w.t:.2f}"
            d_abs_max = max(d_abs_max, float(np.abs(d).max()))
            speed_max = max(speed_max, float(w.speeds()[ids].max()))
            if lanes_prev is not None:
                observed_changes += int(np.count_nonzero(lanes != lanes_prev))
            lanes_prev = lanes
        assert w.t == pytest.approx(600.0)
        assert w.contact_events == [] and w.contacts() == []
        assert w.lane_changes >= 10
        assert observed_changes >= 10  # the lane changes really happened (CG crossed a lane line)
        assert speed_max <= vmax
        assert d_abs_max + half_w <= track7.road_half_width_m  # bodies stay inside the edge lines
