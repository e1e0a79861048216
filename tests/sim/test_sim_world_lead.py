"""World.lead_vehicle: the one "radar" of the host's longitudinal control and of the ground-truth driver."""
from __future__ import annotations

import pytest

from bulletdrive.sim.world import World, WorldConfig
from bulletdrive.track import load_track


def test_lead_vehicle_nearest_ahead_in_the_lanes_used():
    """On the straight start of track7: the nearest car ahead in the host's lane, or in the lane it keeps or
    moves into; never a car behind or one in another lane; the gap is bumper to bumper."""
    track = load_track("track7")
    with World(track, WorldConfig(n_agents=0, renderer="tiny", scenery=False)) as w:
        host = w.spawn_host(20.0, 1)
        assert w.lead_vehicle(host, 1) is None                       # alone
        w.spawn_agent(5.0, 1, 10.0)                                   # behind, same lane
        right = w.spawn_agent(50.0, 0, 10.0)                          # ahead, right lane
        ahead = w.spawn_agent(80.0, 1, 12.0)                          # ahead, same lane
        half_lengths = 0.5 * (host.params.length_m + ahead.params.length_m)
        lead = w.lead_vehicle(host, 1)
        assert lead.index == ahead.index
        assert lead.gap_m == pytest.approx(60.0 - half_lengths, abs=1e-6)
        assert lead.speed_mps == pytest.approx(float(w.speeds()[ahead.index]))
        assert w.lead_vehicle(host).index == ahead.index              # no lane given: the lanes it occupies
        into_right = w.lead_vehicle(host, 0)                          # the lane it moves into counts too
        assert into_right.index == right.index and into_right.gap_m == pytest.approx(30.0 - half_lengths)
        occ = w.lane_occupancy(0.2)
        assert occ.shape == (4, track.n_lanes) and occ[host.index].tolist() == [False, True, False]
