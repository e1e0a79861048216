"""Ground-truth host driver: offset and lane-change commands, gap keeping, and a lap of track7 among 6
agents with |Δ| < 0.3 m and no collision."""

from __future__ import annotations

import numpy as np
import pytest

from bulletdrive.sim.driver import GroundTruthDriver
from bulletdrive.sim.world import World, WorldConfig
from bulletdrive.track import load_track

CONTROL_DT = 0.05


@pytest.fixture(scope="module")
def track7():
    return load_track("track7")


def _drive(world: World, host, driver: GroundTruthDriver, seconds: float, every=None):
    """Run the driver at 20 Hz; returns samples (t, gt) every 0.1 s."""
    out = []
    steps = round(CONTROL_DT / world.config.dt_s)
    for k in range(round(seconds / CONTROL_DT)):
        host.command(*driver.update(world, host, CONTROL_DT))
        world.step(steps)
        if k % 2 == 1:
            out.append((world.t, world.ground_truth(host)))
            if every is not None:
                every(world)
    return out


def test_offset_and_lane_change_commands(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False, n_agents=0)) as w:
        host = w.spawn_host(100.0, 1, speed_mps=15.0)
        drv = GroundTruthDriver(track7, host.params, target_speed_mps=15.0)
        samples = _drive(w, host, drv, 5.0)
        assert max(abs(g.offset_m) for _, g in samples) < 0.05
        drv.set_offset(0.6)
        samples = _drive(w, host, drv, 6.0)
        assert samples[-1][1].offset_m == pytest.approx(0.6, abs=0.05)
        drv.set_offset(0.0)
        drv.set_lane(2)
        samples = _drive(w, host, drv, 8.0)
        lanes = [g.lane for _, g in samples]
        assert lanes[0] == 1 and lanes[-1] == 2 and drv.lane == 2
        assert abs(samples[-1][1].offset_m) < 0.05
        # Smooth: the lateral position relative to the road changes by < 0.25 m per 0.1 s.
        d = np.array([track7.lane_center_d(g.lane) + g.offset_m for _, g in samples])
        assert np.abs(np.diff(d)).max() < 0.25
        with pytest.raises(ValueError):
            drv.set_lane(3)


def test_keeps_its_gap_behind_a_slower_agent(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False, n_agents=0)) as w:
        host = w.spawn_host(1000.0, 0, speed_mps=15.0)
        agent = w.spawn_agent(1060.0, 0, speed_mps=9.0, desired_speed_mps=9.0)
        drv = GroundTruthDriver(track7, host.params)
        gaps = []
        _drive(w, host, drv, 40.0, every=lambda _w: gaps.append(drv.last_gap_m))
        assert w.contact_events == []
        assert min(gaps) > drv.cfg.min_gap_m
        # Settled behind the agent (which has no reason to change lanes): same speed, never passed it.
        assert host.state.vx == pytest.approx(agent.state.vx, abs=0.5)
        assert max(gaps) < 60.0 and agent.state.vx < 9.0 + 1e-9


@pytest.mark.slow
def test_ground_truth_driver_laps_track7_among_six_agents(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False, seed=0)) as w:
        host = w.spawn_host(0.0, 1, speed_mps=15.0)
        w.spawn_agents()
        drv = GroundTruthDriver(track7, host.params)
        s_prev, dist, max_offset, max_speed = 0.0, 0.0, 0.0, 0.0
        steps = round(CONTROL_DT / w.config.dt_s)
        k = 0
        while dist < track7.length_m:
            host.command(*drv.update(w, host, CONTROL_DT))
            w.step(steps)
            k += 1
            if k % 2 == 0:
                gt = w.ground_truth(host)
                max_offset = max(max_offset, abs(gt.offset_m))
                dist += (gt.s_m - s_prev) % track7.length_m
                s_prev = gt.s_m
                max_speed = max(max_speed, host.state.vx)
            assert w.t < 600.0, "no lap in 10 minutes"
        assert max_offset < 0.3
        assert w.contact_events == []
        assert max_speed <= 70.0 / 3.6 + 1e-6
        assert w.lane_changes >= 1  # the agents were really interacting around the host


def test_host_lane_change_is_announced_to_agents(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False, n_agents=0)) as w:
        host = w.spawn_host(1000.0, 0, speed_mps=12.0)
        drv = GroundTruthDriver(track7, host.params, target_speed_mps=12.0)
        host.command(*drv.update(w, host, CONTROL_DT))
        assert w.snapshot().claim[host.id] == -1
        drv.set_lane(1)
        host.command(*drv.update(w, host, CONTROL_DT))
        assert w.snapshot().claim[host.id] == 1  # claimed while moving over
        _drive(w, host, drv, 6.0)
        assert w.snapshot().claim[host.id] == -1  # released once in the new lane


def test_lane_change_waits_for_a_safe_gap(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False, n_agents=0)) as w:
        host = w.spawn_host(1000.0, 0, speed_mps=12.0)
        agent = w.spawn_agent(
            1002.0, 1, speed_mps=14.0, desired_speed_mps=14.0
        )  # alongside, in the target lane
        drv = GroundTruthDriver(track7, host.params, target_speed_mps=12.0)
        host.command(*drv.update(w, host, CONTROL_DT))
        drv.set_lane(1)
        started = None
        for k in range(400):  # 20 s
            host.command(*drv.update(w, host, CONTROL_DT))
            if started is None and drv.requested_lane is None:
                started = w.t
                s, _ = w.lane_coordinates()
                ahead = (s[agent.id] - s[host.id]) % track7.length_m
                assert ahead - host.params.length_m >= drv.cfg.lane_change_gap_m  # only once it had passed
            w.step(5)
        assert started is not None and started > 1.0
        assert w.ground_truth(host).lane == 1
        assert w.contact_events == []
