"""Oncoming agents on the opposite carriageway of an imported OpenDRIVE road (curve_r100, skipped without
../shared): they keep their lane driving against s, re-enter at the far end of an open road, and never touch
the host, which keeps its own lane."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = Path(os.environ.get("BULLETDRIVE_SHARED", REPO.parent / "shared")) / "data" / "opendrive" / "curve_r100.xodr"


@pytest.mark.skipif(not SAMPLE.is_file(), reason=f"OpenDRIVE sample not found at {SAMPLE} (check out ../shared)")
def test_oncoming_agents_keep_the_opposite_lane() -> None:
    from bulletdrive.errors import BadInput
    from bulletdrive.sim.driver import GroundTruthDriver
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track
    from bulletdrive.track.road import road_from_xodr

    tr = road_from_xodr(SAMPLE)
    assert tr.n_opposite == 1
    assert np.allclose(tr.opposite_lane_d(0, [10.0, 600.0]), 1.535)
    with World(tr, WorldConfig(renderer="tiny", scenery=False, n_agents=0, seed=2)) as w:
        host = w.spawn_host(20.0, 0, speed_mps=14.0)
        onc = w.spawn_oncoming(3, np.random.default_rng(1))
        s_start = {v.index: float(w.lane_coordinates()[0][v.index]) for v in onc}
        drv = GroundTruthDriver(tr, host.params, target_speed_mps=15.0)
        worst, host_worst, moved_back = 0.0, 0.0, set()
        for _ in range(int(30 / 0.05)):
            host.command(*drv.update(w, host, 0.05))
            w.step(5)
            s, d = w.lane_coordinates()
            for v in onc:
                worst = max(worst, abs(d[v.index] - float(tr.opposite_lane_d(0, s[v.index]))))
                if s[v.index] < s_start[v.index] - 50.0:
                    moved_back.add(v.index)
            host_worst = max(host_worst, abs(d[host.index] - float(tr.lane_d(0, s[host.index]))))
        assert worst < 0.5 and host_worst < 0.3
        assert moved_back == {v.index for v in onc}  # they drive against s
        assert not w.contact_events
    with World(load_track("track7"), WorldConfig(renderer="tiny", scenery=False, n_agents=0)) as w:
        with pytest.raises(BadInput, match="no opposite carriageway"):
            w.spawn_oncoming(1)
