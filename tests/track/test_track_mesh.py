"""Track meshes: content (paint only where painted, lifted above the road), byte-identical files, the cache,
and that PyBullet loads the OBJ files (with their textures) and renders road and lines."""
from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import trimesh

from bulletdrive.sim.camera import Camera, vehicle_pose_matrix
from bulletdrive.track import TrackSpec, generate_track
from bulletdrive.track.mesh import (MAX_STEP_M, PAINT_LIFT_M, mesh_cache_dir, mesh_files, stations, track_meshes,
                                    write_meshes)

SPEC = TrackSpec(seed=21, length_m=1100.0, lanes=3, lane_width_m=3.5, min_radius_m=45.0, name="mesh-test")


@pytest.fixture(scope="module")
def track():
    return generate_track(SPEC)


@pytest.fixture(scope="module")
def meshes(track):
    return track_meshes(track)


def test_stations_adapt_to_curvature(track):
    s = stations(track)
    assert s[0] == 0.0 and s[-1] == track.length_m and np.all(np.diff(s) > 0)
    step = np.diff(s)
    assert step.max() <= MAX_STEP_M + 1e-9
    mid = 0.5 * (s[1:] + s[:-1])
    k = np.abs(track.curvature(mid))
    assert step[k > 0.8 * track.max_abs_curvature].mean() < step[k == 0].mean()
    # chord error at the road edge stays within a few millimetres
    edge = track.road_half_width_m + track.spec.shoulder_m
    a, b, m = (track.pose(x, edge)[:, :2] for x in (s[:-1], s[1:], mid))
    e, f = b - a, m - a
    sag = np.abs(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]) / np.linalg.norm(b - a, axis=1)
    assert sag.max() < 0.01


def test_road_covers_the_road_and_lines_sit_on_it(track, meshes):
    road = meshes.road
    s, d = track.frenet(road.vertices[:, :2])
    edge = track.road_half_width_m + track.spec.shoulder_m
    assert np.max(np.abs(np.abs(d) - edge) * (np.abs(d) > track.road_half_width_m + 1e-6)) < 1e-3
    assert np.all(road.face_normals[:, 2] > 0.99)  # facing up
    assert road.area == pytest.approx(track.length_m * 2 * edge, rel=2e-3)
    assert set(meshes.lines) == set(range(track.n_lanes + 1))
    w = track.spec.line_width_m
    for j, mesh in meshes.lines.items():
        assert np.all(mesh.face_normals[:, 2] > 0.99)
        assert np.allclose(mesh.vertices[:, 2], PAINT_LIFT_M, atol=1e-9)
        sj, dj = track.frenet(mesh.vertices[:, :2])
        assert np.max(np.abs(np.abs(dj - track.line_d(j)) - w / 2)) < 1e-3
        # painted length along the offset curve: integral of (1 - kappa d) ds over the painted intervals
        painted = 0.0
        for a, b in track.dash_intervals(j):
            x = np.linspace(a, b, max(3, int((b - a) / 0.5)))
            painted += np.trapezoid(1 - track.curvature(x) * track.line_d(j), x)
        assert mesh.area == pytest.approx(painted * w, rel=2e-3)
        if track.is_dashed(j):
            period = track.dash_period_m
            phase = np.mod(sj, period)
            assert np.all((phase <= track.spec.dash_m + 1e-3) | (phase >= period - 1e-3))


def test_write_meshes_is_byte_identical(track, tmp_path):
    a = write_meshes(track, tmp_path / "a")
    b = write_meshes(generate_track(SPEC), tmp_path / "b")
    assert set(a) == {"road", "ground"} | {f"line_{j}" for j in range(4)}
    assert set(b) == set(a)
    files_a = sorted(f.name for f in (tmp_path / "a").iterdir())
    assert files_a == sorted(f.name for f in (tmp_path / "b").iterdir())
    assert {"asphalt.png", "paint.png", "ground.png", "road.mtl", "meshes.json"} <= set(files_a)
    for name in files_a:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    loaded = trimesh.load(a["line_1"], force="mesh")
    assert len(loaded.faces) == len(track_meshes(track).lines[1].faces)


def test_mesh_cache(track, tmp_path, monkeypatch):
    monkeypatch.setenv("BULLETDRIVE_CACHE", str(tmp_path / "cache"))
    d1 = mesh_cache_dir(track)
    assert d1.parent == tmp_path / "cache" / "tracks" and (d1 / "road.obj").is_file()
    mtime = (d1 / "road.obj").stat().st_mtime_ns
    assert mesh_cache_dir(generate_track(SPEC)) == d1
    assert (d1 / "road.obj").stat().st_mtime_ns == mtime  # reused, not rebuilt
    files = mesh_files(track)
    assert files["line_0"] == d1 / "line_0.obj"
    other = mesh_cache_dir(generate_track(SPEC.replace(seed=22)))
    assert other != d1
    assert not [p for p in d1.parent.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_pybullet_loads_and_renders_the_meshes(track, tmp_path):
    paths = write_meshes(track, tmp_path)
    c = p.connect(p.DIRECT)
    try:
        body = {}
        for name, f in paths.items():
            vs = p.createVisualShape(p.GEOM_MESH, fileName=str(f), physicsClientId=c)
            assert vs >= 0
            body[name] = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vs, physicsClientId=c)
        cam = Camera().scaled(320, 240)
        s0 = float(track.s_knots[0] + 1.0)  # on the start straight
        x, y, _, h = track.pose(s0, track.lane_center_d(1))
        T = vehicle_pose_matrix(x, y, h)
        _, _, rgb, _, seg = p.getCameraImage(320, 240, viewMatrix=cam.view_matrix(T),
                                             projectionMatrix=cam.projection_matrix(),
                                             renderer=p.ER_TINY_RENDERER, physicsClientId=c)
        rgb = np.reshape(rgb, (240, 320, 4))[..., :3].astype(float)
        seg = np.reshape(seg, (240, 320))
        road, ground = seg == body["road"], seg == body["ground"]
        assert road.sum() > 5000 and ground.sum() > 1000
        assert 40 < rgb[road].mean() < 110  # textured dark asphalt, not the untextured white
        assert rgb[ground][:, 1].mean() > rgb[ground][:, 2].mean() + 10  # greenish grass
        for j in range(track.n_lanes + 1):
            line = seg == body[f"line_{j}"]
            assert line.sum() > 10, f"line {j} not visible"
            assert rgb[line].mean() > 150  # white paint
        # lines appear where the camera model projects them: the solid left edge 8 m ahead, and the left
        # ego separator in the middle of its second dash (and not in the gap before it)
        period = track.dash_period_m
        for j, s_at, painted in ((3, s0 + 8.0, True), (2, period + 1.5, True), (2, period - 3.0, False)):
            uv, depth = cam.project_world(track.pose(np.array([s_at]), track.line_d(j))[:, :3], T)
            u, v = np.round(uv[0]).astype(int)
            assert depth[0] > 0 and cam.in_image(uv)[0]
            window = seg[v - 1:v + 2, u - 1:u + 2]
            assert np.any(window == body[f"line_{j}"]) == painted, (j, s_at)
    finally:
        p.disconnect(physicsClientId=c)
