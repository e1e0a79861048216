"""OpenDRIVE import on the real sample files in ../shared/data/opendrive (skipped when absent): exact
curvature and lane geometry, marks per s-interval in the model, the meshes and the labels, lane-count changes
with agents and a ground-truth host that never drive into a lane that ends, elevation/superelevation poses and
label IoU, and the Town04 --auto highway loop."""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.track.road import MIN_USABLE_WIDTH_M, road_from_xodr

REPO = Path(__file__).resolve().parents[2]
SAMPLES = Path(os.environ.get("BULLETDRIVE_SHARED", REPO.parent / "shared")) / "data" / "opendrive"
PAINT_LIFT_M = 0.005


@pytest.fixture(scope="module")
def samples() -> Path:
    if not (SAMPLES / "curve_r100.xodr").is_file():
        pytest.skip(f"OpenDRIVE samples not found at {SAMPLES} (set BULLETDRIVE_SHARED or check out ../shared)")
    return SAMPLES


def _line_mesh_dashes(track, name: str) -> list[tuple[float, float]]:
    """(s_start, s_end) of the separate paint pieces of a line mesh, from its vertices projected on the road."""
    from bulletdrive.track.mesh import track_meshes

    meshes = track_meshes(track)
    m = meshes.named_lines()[name]
    s, _ = track.frenet(np.asarray(m.vertices)[:, :2])
    s = np.unique(np.round(np.sort(s), 4))
    cut = np.flatnonzero(np.diff(s) > 3.0) + 1  # mesh stations are <= 2 m apart
    return [(float(a[0]), float(a[-1])) for a in np.split(s, cut)]


def test_curve_r100_geometry_lane_width_and_dashes(samples) -> None:
    tr = road_from_xodr(samples / "curve_r100.xodr")
    assert tr.length_m == pytest.approx(500.0 + 157.07963267948969 + 100.0, abs=1e-9)
    s_straight = np.concatenate([np.linspace(0, 499.9, 50), np.linspace(657.2, 757.0, 20)])
    s_arc = np.linspace(500.1, 657.0, 40)
    assert np.max(np.abs(np.asarray(tr.curvature(s_straight)))) <= 1e-9
    assert np.max(np.abs(np.asarray(tr.curvature(s_arc)) - 0.01)) <= 1e-9
    assert np.max(np.abs(np.asarray(tr.lane_curvature(0, s_arc)) - 0.01 / (1 + 0.01 * 1.535))) <= 1e-9
    assert tr.n_lanes == 1 and tr.lane_width(0, 300.0) == pytest.approx(3.07, abs=1e-12)
    # the end of the arc lands where the file's next geometry record starts
    assert np.allclose(tr.pose(657.07963267948969)[:2], [600.0, 100.0], atol=1e-9)
    # centre line (line 1 = left of the host lane): 4 m dashes, 8 m gaps, in the model and in the mesh
    pieces = sorted((p.s0, p.s1) for p in tr.mark_pieces(1))
    assert all(b - a == pytest.approx(4.0, abs=1e-9) for a, b in pieces[:-1])
    assert all(b2 - a2 == pytest.approx(12.0, abs=1e-9) for (a2, _), (b2, _) in zip(pieces, pieces[1:]))
    dashes = _line_mesh_dashes(tr, "line_1")
    assert len(dashes) == len(pieces)
    for (a, b), (pa, pb) in zip(dashes, pieces):
        assert abs(a - pa) < 0.01 and abs(b - pb) < 0.01
    assert len(_line_mesh_dashes(tr, "line_0")) == 1  # solid edge


def _file_marks(path: Path, lane_id: int) -> list[tuple[float, str]]:
    root = ET.parse(path).getroot()
    lane = [ln for ln in root.iter("lane") if ln.get("id") == str(lane_id)][0]
    return [(float(m.get("sOffset")), m.get("type")) for m in lane.findall("roadMark")]


def test_straight_roadmarks_types_per_interval(samples) -> None:
    path = samples / "straight_500m_roadmarks.xodr"
    tr = road_from_xodr(path)
    # host lane = right lane -1: line 0 carries lane -1's marks, line 1 the centre lane's, line 2 lane 1's
    for j, lane_id in ((0, -1), (1, 0), (2, 1)):
        recs = _file_marks(path, lane_id)
        ends = [a for a, _ in recs[1:]] + [tr.length_m]
        for (a, kind), b in zip(recs, ends):
            for s in (a + 0.1, 0.5 * (a + b), b - 0.1):
                assert tr.mark_type(j, s) == kind, (j, s)
            # paint inside [a, b] only: pieces of this record start/end within 0.1 m of the record's ends
            inside = [p for p in tr.mark_pieces(j) if p.type == kind and p.s0 >= a - 0.1 and p.s1 <= b + 0.1]
            assert inside, (j, kind)
            assert min(p.s0 for p in inside) == pytest.approx(a, abs=0.1)
            n_stripes = 2 if " " in kind else 1
            assert len({round(p.offset_m, 3) for p in inside}) == n_stripes, (j, kind)
            if kind == "solid":
                assert max(p.s1 for p in inside) == pytest.approx(b, abs=0.1)
    # the meshes: every stripe edge of every line starts and ends where the records say (within 0.1 m)
    for j in (0, 1, 2):
        mesh, model = _mesh_stripes(tr, j), _model_stripes(tr, j)
        assert set(mesh) == set(model), j
        for off in model:
            assert len(mesh[off]) == len(model[off]), (j, off)
            for (a, b), (ma, mb) in zip(model[off], mesh[off]):
                assert abs(a - ma) < 0.1 and abs(b - mb) < 0.1, (j, off, a, b, ma, mb)


def _merge(iv: list[tuple[float, float]], gap: float = 3.0) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted(iv):
        if out and a - out[-1][1] <= gap:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _model_stripes(track, j: int) -> dict[float, list[tuple[float, float]]]:
    """{edge offset from the line [m, 2 decimals]: merged s-intervals} of the painted stripes of line j."""
    out: dict[float, list] = {}
    for p in track.mark_pieces(j):
        for e in (p.offset_m - 0.5 * p.width_m, p.offset_m + 0.5 * p.width_m):
            out.setdefault(round(e, 2), []).append((p.s0, p.s1))
    return {k: _merge(v) for k, v in out.items()}


def _mesh_stripes(track, j: int) -> dict[float, list[tuple[float, float]]]:
    """The same from the vertices of the line's mesh (projected onto the road with Track.frenet)."""
    from bulletdrive.track.mesh import track_meshes

    m = track_meshes(track).lines[j]
    s, d = track.frenet(np.asarray(m.vertices)[:, :2])
    off = np.round(d - np.asarray(track.line_d_at(j, s)), 2)
    out = {}
    for o in np.unique(off):
        ss = np.sort(s[off == o])
        cut = np.flatnonzero(np.diff(ss) > 3.0) + 1
        out[float(o)] = _merge([(float(a[0]), float(a[-1])) for a in np.split(ss, cut)])
    return out


def test_two_plus_one_lane_count_changes_and_nobody_enters_an_ending_lane(samples) -> None:
    from bulletdrive.sim.driver import GroundTruthDriver
    from bulletdrive.sim.world import World, WorldConfig

    tr = road_from_xodr(samples / "two_plus_one.xodr")
    counts = {len([g for g in range(tr.n_lanes) if tr.lane_usable(g, s)]) for s in np.arange(0.0, 500.0, 5.0)}
    assert counts == {1, 2}
    assert tr.lane_usable(1, 250.0) and not tr.lane_usable(1, 20.0)
    with World(tr, WorldConfig(renderer="tiny", scenery=False, n_agents=0, seed=2)) as w:
        host = w.spawn_host(15.0, 1 if tr.lane_usable(1, 15.0) else 0, speed_mps=14.0)
        w.spawn_agent(40.0, 0, 13.0, desired_speed_mps=13.0)
        w.spawn_agent(200.0, 1, 12.0, desired_speed_mps=12.0)  # in the passing lane, which ends at ~375 m
        drv = GroundTruthDriver(tr, host.params, target_speed_mps=16.0)
        drv.set_lane(0)
        bad = []
        for k in range(int(32.0 / 0.05)):
            if k == 40:
                drv.set_lane(1)  # a requested change into the passing lane (only once it exists)
            host.command(*drv.update(w, host, 0.05))
            w.step(round(0.05 / w.config.dt_s))
            s_all, d_all = w.lane_coordinates()
            for i, v in enumerate(w.vehicles):
                s, d = float(s_all[i]), float(d_all[i])
                if s > 480.0:
                    continue
                lane = int(tr.lane_at(s, d))
                if lane < 0 or tr.lane_width(lane, s) < MIN_USABLE_WIDTH_M - 0.8:
                    bad.append((round(w.t, 2), i, round(s, 1), round(d, 2), lane))
        assert not bad, bad[:5]
        assert not w.contact_events
        assert float(w.lane_coordinates()[0][host.index]) > 300.0


def _projected_mask(track, cam, T, j: int, s_host: float, reach_m: float = 80.0) -> np.ndarray:
    """The painted stripes of line j (Track.mark_pieces) projected through the camera model."""
    S, shift = 5, 4
    hi = np.zeros((cam.height * S, cam.width * S), np.uint8)
    for pc in track.mark_pieces(j):
        a, b = max(pc.s0, s_host + 1.5), min(pc.s1, s_host + reach_m)
        if b <= a:
            continue
        s = np.linspace(a, b, max(2, int(math.ceil((b - a) / 0.1)) + 1))
        d = np.asarray(track.line_d_at(j, s)) + pc.offset_m
        edges = []
        for dd in (d - 0.5 * pc.width_m, d + 0.5 * pc.width_m):
            pose = np.asarray(track.pose(s, dd))
            pts = np.column_stack([pose[:, 0], pose[:, 1], pose[:, 2] + PAINT_LIFT_M])
            edges.append((cam.project_world(pts, T)[0] + 0.5) * S - 0.5)
        left, right = edges
        for k in range(len(s) - 1):
            q = np.array([left[k], left[k + 1], right[k + 1], right[k]])
            if np.isnan(q).any() or np.abs(q).max() > 1e6:
                continue
            cv2.fillConvexPoly(hi, np.round(q * (1 << shift)).astype(np.int32), 1, lineType=cv2.LINE_8, shift=shift)
    return np.ascontiguousarray(hi[S // 2 :: S, S // 2 :: S])


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return float((a & b).sum() / max(1, (a | b).sum()))


@pytest.mark.slow
@pytest.mark.parametrize("name,s", [("curves_elevation", 560.0), ("crest-curve", 150.0), ("velodrome", 560.0),
                                    ("curve_r100", 470.0)])
def test_poses_carry_elevation_and_labels_match_projected_geometry(samples, name: str, s: float) -> None:
    from bulletdrive.sim.camera import Camera
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track.opendrive import eval_polys

    tr = road_from_xodr(samples / f"{name}.xodr")
    road = tr.od.roads[tr.legs[0].road]
    ss = np.linspace(0.0, tr.length_m, 50)
    assert np.allclose(tr.pose(ss)[:, 2], eval_polys(road.elevation, ss), atol=1e-12)
    assert np.allclose(tr.bank(ss), eval_polys(road.superelevation, ss), atol=1e-12)
    if name == "velodrome":
        assert float(np.min(tr.bank(ss))) < -1.0  # the banked turns (-60 deg)
    if name != "curve_r100":
        assert tr.has_relief
    lane = tr.default_lane
    with World(tr, WorldConfig(renderer="tiny", n_agents=0, seed=1)) as w:
        host = w.spawn_host(s, lane, speed_mps=0.0)
        cam = Camera()
        T = host.pose_matrix()
        gt = w.ground_truth(host)
        assert gt.lane == lane and abs(gt.offset_m) < 1e-6
        z_road = float(tr.pose(gt.s_m, float(tr.lane_d(lane, gt.s_m)))[2])
        assert abs(T[2, 3] - z_road) < 1.0  # the car sits on the elevated road
        res = Renderer(w, cam, w.render_kind).render(T)
        labels = make_labels(w, host, cam, res.seg)
    expected = np.zeros_like(labels.mask)
    for j in (lane, lane + 1):
        expected |= _projected_mask(tr, cam, T, j, gt.s_m)
    assert expected.sum() > 300
    assert _iou(labels.mask, expected) >= 0.9, name


def test_town04_auto_finds_the_closed_highway_loop(samples) -> None:
    from bulletdrive.track.commands import run_import

    res = run_import(samples / "carla_Town04.xodr", None)
    assert res["closed"] and res["length_m"] > 2500.0
    tr = road_from_xodr(samples / "carla_Town04.xodr")
    assert tr.closed and tr.closure_error_m() < 0.05
    junction_roads = [lg.road for lg in tr.legs if tr.od.roads[lg.road].junction != "-1"]
    assert len(junction_roads) >= 8  # through the junctions of the loop
    assert tr.max_abs_curvature <= 1.0 / 50.0 + 1e-12
    # a lane present along the whole loop (the host's default lane)
    assert bool(np.all(tr.lane_usable(tr.default_lane, np.arange(0.0, tr.length_m, 2.0))))


@pytest.mark.slow
def test_collect_on_an_imported_road(samples, tmp_path) -> None:
    """`collect --tracks road.xodr`: labelled frames on an imported road with agents (the 2+1 road)."""
    import json

    from bulletdrive.data.collect import run_collect

    out = run_collect(out=tmp_path / "ds", tracks=str(samples / "two_plus_one.xodr"), frames=4,
                      resolution=(160, 120), agents=2, frames_per_unit=2, renderer="tiny", seed=3, progress=False)
    recs = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert len(recs) == 4
    tr = road_from_xodr(samples / "two_plus_one.xodr")
    for r in recs:
        assert tr.lane_usable(int(r["lane"]), float(r["s"]))
        assert abs(r["lane_width_m"] - float(tr.lane_width(int(r["lane"]), float(r["s"])))) < 1e-9
