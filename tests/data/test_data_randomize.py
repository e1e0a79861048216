"""Domain randomisation and the host's manoeuvre schedule: seeded, within their ranges, applied to the
world, and covering off-centre poses, heading pulses and lane changes."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from bulletdrive.data.drive_plan import HostManoeuvres
from bulletdrive.data.randomize import DomainRandomization, UnitRandomization
from bulletdrive.sim.camera import Camera


@pytest.fixture(scope="module")
def track():
    from bulletdrive.track import load_track

    return load_track("train-1")


def test_draws_are_seeded_and_in_range(track) -> None:
    dr = DomainRandomization()
    cam = Camera()
    a = [dr.draw_frame(np.random.default_rng(3), cam) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = dr.draw_frame(rng, cam)
        m, m0 = f.camera.mount, cam.mount
        assert (
            abs(m.z_m - m0.z_m) <= dr.mount_jitter_m
            and abs(m.pitch_rad - m0.pitch_rad) <= dr.mount_jitter_rad
        )
        d = np.array(f.lighting.direction)
        assert abs(np.linalg.norm(d) - 1) < 1e-6
        assert (
            math.radians(dr.light_elevation_deg[0]) - 1e-6
            <= math.asin(d[2])
            <= math.radians(dr.light_elevation_deg[1]) + 1e-6
        )
        assert dr.ambient[0] <= f.lighting.ambient <= dr.ambient[1]
        u = dr.draw_unit(rng, track)
        assert u.paint_width_m in dr.paint_widths_m
        assert dr.asphalt_tone[0] <= u.asphalt_tone <= dr.asphalt_tone[1]


def test_paint_width_variant_keeps_the_geometry(track) -> None:
    u = UnitRandomization(asphalt_tone=1.0, paint_width_m=0.2, paint_brightness=1.0, paint_yellow=0.0)
    wide = u.track_for(track)
    assert wide.spec.line_width_m == 0.2
    s = np.linspace(0, track.length_m, 50)
    assert np.allclose(wide.pose(s, 1.0), track.pose(s, 1.0), atol=1e-9)


def test_apply_multiplies_colours(track) -> None:
    from bulletdrive.sim.world import World, WorldConfig

    with World(track, WorldConfig(renderer="tiny", n_agents=0)) as w:
        road = w.scenery_bodies["road"]
        line = next(iter(w.line_bodies))
        before = {b: p.getVisualShapeData(b, physicsClientId=w.client)[0][7] for b in (road, line)}
        UnitRandomization(
            asphalt_tone=0.5, paint_width_m=0.15, paint_brightness=0.8, paint_yellow=0.25
        ).apply(w)
        after = {b: p.getVisualShapeData(b, physicsClientId=w.client)[0][7] for b in (road, line)}
    assert np.allclose(after[road][:3], np.array(before[road][:3]) * 0.5)
    assert np.allclose(after[line][:3], np.array(before[line][:3]) * [0.8, 0.8, 0.6])


def test_with_contrast_raises_paint_then_lowers_the_tone() -> None:
    u = UnitRandomization(asphalt_tone=1.0, paint_width_m=0.15, paint_brightness=0.6, paint_yellow=0.0)
    assert u.with_contrast(80.0, 230.0, 1.3) is u  # dark asphalt: already met
    assert u.with_contrast(160.0, 230.0, 0.0) is u  # no bound
    raised = u.with_contrast(160.0, 230.0, 1.3)  # pale concrete: brightness up to 1.3 * 160 / 230
    assert raised.paint_brightness == pytest.approx(1.3 * 160 / 230) and raised.asphalt_tone == 1.0
    capped = u.with_contrast(200.0, 230.0, 1.3)  # even full paint is too dim: the road gets darker
    assert capped.paint_brightness == 1.0 and capped.asphalt_tone == pytest.approx(230 / (1.3 * 200))
    for v in (raised, capped):
        assert 230.0 * v.paint_brightness == pytest.approx(1.3 * (200.0 if v is capped else 160.0) * v.asphalt_tone)


class _Driver:
    def __init__(self) -> None:
        self.calls: list[tuple[str, float]] = []

    def set_offset(self, v: float) -> None:
        self.calls.append(("offset", v))

    def set_lane(self, k: int) -> None:
        self.calls.append(("lane", k))


def test_manoeuvres_cover_offsets_pulses_and_lane_changes(track) -> None:
    plans = [HostManoeuvres(track, np.random.default_rng(k), 60.0) for k in range(20)]
    offsets = [e.value for pl in plans for e in pl.events if e.kind == "offset"]
    lanes = [e for pl in plans for e in pl.events if e.kind == "lane"]
    assert max(np.abs(offsets)) <= plans[0].max_offset_m + 1e-12
    assert np.std(offsets) > 0.3 * plans[0].max_offset_m
    assert len(lanes) > 10 and all(0 <= e.value < track.n_lanes for e in lanes)
    assert all(pl.pulses for pl in plans)
    pl = plans[0]
    pulse = pl.pulses[0]
    mid = 0.5 * (pulse.t0 + pulse.t1)
    assert pl.steer_bias(mid) == pytest.approx(pulse.steer_rad)
    assert pl.steer_bias(pulse.t1 + 1e-9) == 0.0 or any(q.t0 <= pulse.t1 < q.t1 for q in pl.pulses[1:])
    d = _Driver()
    pl.apply(60.0, d)
    assert len(d.calls) >= len(pl.events)
    # Deterministic from the generator.
    again = HostManoeuvres(track, np.random.default_rng(0), 60.0)
    assert [(e.t, e.kind, e.value) for e in again.events] == [(e.t, e.kind, e.value) for e in pl.events]
    # Consecutive lane changes move one lane at a time.
    for plan in plans:
        lane = plan.lane0
        for e in plan.events:
            if e.kind == "lane":
                assert abs(e.value - lane) == 1
                lane = e.value


def test_collect_without_randomisation(tmp_path) -> None:
    from bulletdrive.data.collect import run_collect
    from bulletdrive.data.dataset import open_dataset
    from bulletdrive.sim.render import Lighting

    out = run_collect(
        tracks="train-1",
        frames=2,
        out=tmp_path / "ds",
        resolution=(160, 120),
        agents=0,
        renderer="tiny",
        progress=False,
        randomize=False,
        contact_sheet=False,
    )
    data = open_dataset(out)
    for i in range(len(data)):
        r = data.frames[i]["randomization"]
        assert r["asphalt_tone"] == 1.0 and r["paint_brightness"] == 1.0 and r["paint_yellow"] == 0.0
        assert r["paint_width_m"] == 0.15
        assert r["lighting"] == Lighting().to_dict()
        assert data.camera_for(i) == data.camera
