"""The realistic scene in a World and in collect: new objects are never paint and hide the paint behind
them (labels from the same segmentation), nothing stands on the road, and datasets are byte-identical for a
seed whatever the worker count."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from bulletdrive.scene import PRESETS
from bulletdrive.scene.session import SceneUnit
from bulletdrive.sim.camera import Camera

SMALL_SCENE = dataclasses.replace(PRESETS["realistic"], name="test-small", variants=1)


@pytest.fixture(scope="module")
def track():
    from bulletdrive.track import load_track

    return load_track("train-1")


def test_scenery_bodies_labels_and_hood(track) -> None:
    import pybullet as p

    from bulletdrive.scene.scenery import MARKER, variant_dir
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig

    su = SceneUnit.draw(SMALL_SCENE, np.random.SeedSequence(4), track, Camera().scaled(160, 120))
    with World(su.track_for(track), su.world_config(WorldConfig(renderer="auto", n_agents=2))) as w:
        host = w.spawn_host(40.0, 0)
        w.spawn_agents(2)
        assert [v.params.length_m for v in w.agents] == [ln for ln, _, _ in su.agent_shapes[:2]]
        su.dress(w)
        extra = {n: b for n, b in w.scenery_bodies.items() if not n.startswith("line_")}
        assert {"road", "ground"} <= set(extra) and len(extra) >= 3  # verges, barriers, props ...
        assert not set(extra.values()) & set(w.line_bodies)  # new objects are never paint
        assert len(w.line_bodies) == track.n_lanes + 1
        cam = su.camera
        r = Renderer(w, cam, w.render_kind)
        T = host.pose_matrix()
        res = r.render(T, depth=True)
        fr, fx = su.draw_frame()
        done = su.finish(res, w, host, cam, T, fx)
        for out in (res, done):
            lab = make_labels(w, host, cam, out.seg)
            on_line = np.isin(out.seg, list(w.line_bodies))
            assert lab.mask.any() and (lab.lanes > 0).sum() == on_line.sum()  # exactly the visible paint
        assert (done.seg == -1).sum() >= (res.seg == -1).sum()  # only the hood (if any) is cleared
        r.close()
        del p
    # nothing of the scenery stands on the road (Frenet offset beyond the road edge)
    files = json.loads((variant_dir(track, SMALL_SCENE, su.variant) / MARKER).read_text())["files"]
    edge = track.road_half_width_m + track.spec.shoulder_m
    import trimesh

    for name, f in files.items():
        if name in ("road", "ground") or name.startswith("verge"):
            continue
        v = trimesh.load(variant_dir(track, SMALL_SCENE, su.variant) / f, force="mesh", process=False).vertices
        low = v[v[:, 2] < 2.5]  # gantry beams pass high over the road
        if len(low):
            _, d = track.frenet(low[::7, :2])
            assert np.abs(d).min() >= edge - 0.02, name


@pytest.mark.parametrize("min_contrast", [1.3, 0.0])
def test_labelled_paint_is_brighter_than_the_road(track, min_contrast) -> None:
    """The worst draw for contrast (pale concrete, dim paint, bright tone): with the profile's bound the
    labelled paint renders brighter than the lanes beside it; without it the same draw renders darker."""
    from bulletdrive.data.randomize import DomainRandomization
    from bulletdrive.scene.scenery import variant_contrast
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig

    base = PRESETS["realistic"]
    prof = dataclasses.replace(
        base, name="test-contrast", variants=1,
        road=dataclasses.replace(base.road, concrete_p=1.0, tone=(1.25, 1.25), patches=(0.0, 0.0),
                                 cracks=(0.0, 0.0), tyre=(0.0, 0.0), tar_seams_p=0.0),
        paint=dataclasses.replace(base.paint, wear=(0.0, 0.0), dots_p=0.0, min_contrast=min_contrast),
        randomization=dataclasses.replace(DomainRandomization(), paint_brightness=(0.6, 0.6),
                                          asphalt_tone=(1.15, 1.15)))
    su = SceneUnit.draw(prof, np.random.SeedSequence(1), track, Camera().scaled(320, 240))
    with World(su.track_for(track), su.world_config(WorldConfig(renderer="auto", n_agents=0))) as w:
        host = w.spawn_host(40.0, 0)
        su.dress(w)
        road_luma, paint_luma = variant_contrast(w.track, prof, su.variant)
        ratio = paint_luma * su.unit_dr.paint_brightness / (road_luma * su.unit_dr.asphalt_tone)
        r = Renderer(w, su.camera, w.render_kind)
        res = r.render(host.pose_matrix())
        r.close()
        grey = res.rgb.astype(float) @ (0.299, 0.587, 0.114)
        paint = np.isin(res.seg, list(w.line_bodies))
        road = res.seg == w.scenery_bodies["road"]
    rows = np.flatnonzero(paint.any(axis=1) & road.any(axis=1))
    assert len(rows) > 20
    gain = np.median([grey[i][paint[i]].mean() / grey[i][road[i]].mean() for i in rows])
    if min_contrast:
        assert ratio == pytest.approx(1.3) and su.unit_dr.paint_brightness > 0.6
        assert gain > 1.15
    else:
        assert ratio < 1.0 and su.unit_dr.paint_brightness == 0.6
        assert gain < 1.0


@pytest.mark.slow
def test_realistic_collect_is_byte_identical_across_workers(tmp_path) -> None:
    from bulletdrive.data.collect import run_collect

    kw = dict(tracks="train-1", frames=4, resolution=(160, 120), agents=2, frames_per_unit=2, seed=5,
              progress=False, contact_sheet=False, scene=SMALL_SCENE)
    a = run_collect(out=tmp_path / "a", workers=1, **kw)
    b = run_collect(out=tmp_path / "b", workers=2, **kw)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and ".collect" not in p.parts)
    assert len(files) >= 13
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    rec = [json.loads(x) for x in (a / "frames.jsonl").read_text().splitlines()]
    assert all(r["randomization"]["scene"] == "test-small" for r in rec)


@pytest.mark.slow
def test_drive_on_the_realistic_scene(tmp_path) -> None:
    """A short oracle drive on a realistic scene (from a TOML profile) completes, renders through the scene's
    effects and keeps the camera its perception is calibrated to."""
    from bulletdrive.drive.runner import run_drive

    prof = tmp_path / "scene.toml"
    prof.write_text('base = "realistic"\nvariants = 1\n')
    m = run_drive(model="oracle", track="track7", agents=2, distance_m=20.0, progress=False, scene=str(prof))
    assert m["completed"] and m["frames"] >= 5


def test_botts_dots_variant_replaces_the_dashes_and_is_labelled(track) -> None:
    import trimesh

    from bulletdrive.scene.scenery import MARKER, variant_dir
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track.geometry import BOTTS_DOT_M, BOTTS_SPACING_M

    dots = dataclasses.replace(SMALL_SCENE, name="test-dots",
                               paint=dataclasses.replace(SMALL_SCENE.paint, dots_p=1.0))
    su = SceneUnit.draw(dots, np.random.SeedSequence(4), track, Camera().scaled(160, 120))
    vdir = variant_dir(track, dots, su.variant)
    paint = json.loads((vdir / MARKER).read_text())["paint"]
    dashed = [j for j in range(track.n_lanes + 1) if track.is_dashed(j)]
    assert paint["dots"] and sorted(map(int, paint["dots_lines"])) == dashed and dashed
    j = dashed[0]
    v = trimesh.load(vdir / paint["dots_lines"][str(j)], force="mesh", process=False).vertices
    s, d = track.frenet(v[:, :2])
    assert np.abs(d - track.line_d(j)).max() <= 0.5 * BOTTS_DOT_M + 1e-3   # on the line, 10 cm wide
    centres = np.sort(s.reshape(-1, 4).mean(axis=1))
    gaps = np.diff(centres)
    assert np.median(gaps) == pytest.approx(BOTTS_SPACING_M, abs=1e-3)  # every 1.22 m ...
    assert len(centres) >= 0.9 * track.length_m / BOTTS_SPACING_M      # ... over the whole line
    with World(su.track_for(track), su.world_config(WorldConfig(renderer="auto", n_agents=0))) as w:
        host = w.spawn_host(40.0, 0)
        su.dress(w)
        assert len(w.line_bodies) == track.n_lanes + 1
        cam = su.camera
        r = Renderer(w, cam, w.render_kind)
        res = r.render(host.pose_matrix(), depth=True)
        lab = make_labels(w, host, cam, res.seg)
        assert (lab.lanes > 0).sum() == np.isin(res.seg, list(w.line_bodies)).sum() > 0  # dots are labelled
        r.close()
