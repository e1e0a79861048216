"""Labels from the segmentation: agreement with the lane geometry projected through the camera model, no
labels behind an occluding car, id conventions, TuSimple sampling and exact ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bulletdrive.sim.camera import Camera
from bulletdrive.sim.labels import (
    default_h_samples,
    lane_id_image,
    line_label_id,
    make_labels,
    tusimple_from_lanes,
)
from bulletdrive.sim.render import Renderer
from bulletdrive.types import VehicleState

PAINT_LIFT_M = 0.005  # lane paint sits this far above the road (bulletdrive.track.mesh)


@pytest.fixture(scope="module")
def track():
    from bulletdrive.track import load_track

    return load_track("train-1")


def _find_s(track, sign: int, span_m: float = 45.0) -> float:
    """Arc length where the centerline curvature has ``sign`` (0: straight) over the next ``span_m``."""
    for s in np.arange(0.0, track.length_m - span_m, 1.0):
        k = np.asarray(track.curvature(np.linspace(s, s + span_m, 30)))
        if (sign == 0 and np.all(np.abs(k) < 1e-9)) or (sign != 0 and np.all(sign * k > 4e-3)):
            return float(s + 5.0)
    raise AssertionError(f"train-1 has no stretch with curvature sign {sign}")


def projected_line_mask(
    track, cam: Camera, T: np.ndarray, j: int, s_host: float, reach_m: float = 120.0
) -> np.ndarray:
    """Rasterise the painted strips of line ``j`` (paint width, dashes) projected through the camera model:
    a pixel is set when its centre lies inside the projected paint (5x5 supersampled grid, centre sample)."""
    S = 5
    hi = np.zeros((cam.height * S, cam.width * S), np.uint8)
    s0, s1 = s_host + 1.5, s_host + reach_m
    intervals = track.dash_intervals(j, s0, s1) if track.is_dashed(j) else [(s0, s1)]
    half = 0.5 * track.spec.line_width_m
    d = track.line_d(j)
    shift = 4
    for a, b in intervals:
        s = np.linspace(a, b, max(2, int(math.ceil((b - a) / 0.1)) + 1))
        edges = []
        for dd in (d - half, d + half):
            pose = np.asarray(track.pose(s, np.full_like(s, dd)))
            pts = np.column_stack([pose[:, 0], pose[:, 1], pose[:, 2] + PAINT_LIFT_M])
            edges.append((cam.project_world(pts, T)[0] + 0.5) * S - 0.5)
        left, right = edges
        for k in range(len(s) - 1):
            quad = np.array([left[k], left[k + 1], right[k + 1], right[k]])
            if np.isnan(quad).any() or np.abs(quad).max() > 1e6:
                continue
            cv2.fillConvexPoly(
                hi, np.round(quad * (1 << shift)).astype(np.int32), 1, lineType=cv2.LINE_8, shift=shift
            )
    return np.ascontiguousarray(hi[S // 2 :: S, S // 2 :: S])


def near_rows(cam: Camera, T_unused: np.ndarray | None = None, reach_m: float = 30.0) -> slice:
    """Image rows that show the flat road closer than ``reach_m`` ahead of the camera (paint >= ~2 px)."""
    v = cam.project_vehicle(np.array([[cam.mount.x_m + reach_m, 0.0, 0.0]]))[0][0, 1]
    return slice(int(math.ceil(v)), cam.height)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return float((a & b).sum() / max(1, (a | b).sum()))


@pytest.fixture(scope="module", params=["tiny", "egl"])
def world(track, request):
    """An agent-free world prepared for each renderer (labels must be exact with both)."""
    from bulletdrive.sim.world import World, WorldConfig

    w = World(track, WorldConfig(renderer=request.param, n_agents=0, seed=3))
    assert w.render_kind == request.param
    yield w
    w.close()


def _place(world, track, s: float, lane: int, offset: float, yaw_err: float = 0.0):
    """Teleport (or spawn) the host to (s, lane centre + offset) with heading error ``yaw_err``."""
    x, y, _, heading = np.asarray(track.pose(s, track.lane_center_d(lane) + offset), dtype=float)
    if world.host is None:
        world.spawn_host(s, lane, offset, speed_mps=0.0)
    world.host.state = VehicleState(x=x, y=y, yaw=heading + yaw_err, t=world.t)
    return world.host


CASES = {
    "straight": (0, 1, 0.0, 0.0),
    "left curve": (1, 1, 0.0, 0.0),
    "right curve": (-1, 1, 0.0, 0.0),
    "off-centre": (0, 0, 0.7, 0.03),
    "off-centre left curve": (1, 2, -0.6, -0.02),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ego_mask_matches_projected_geometry(world, track, case: str) -> None:
    sign, lane, offset, yaw_err = CASES[case]
    s = _find_s(track, sign)
    s = track.dash_intervals(1, s + 4.0, s + 20.0)[0][0] - 5.0  # a dash starts 5 m ahead of the CG
    host = _place(world, track, s, lane, offset, yaw_err)
    cam = Camera()
    T = host.pose_matrix()
    res = Renderer(world, cam, world.render_kind).render(T)
    labels = make_labels(world, host, cam, res.seg)
    gt = world.ground_truth(host)
    assert gt.lane == lane and abs(gt.offset_m - offset) < 1e-3
    rows = near_rows(cam)  # within 30 m, where paint is at least ~2 px wide
    expected = np.zeros_like(labels.mask)
    for j in (lane, lane + 1):
        pm = projected_line_mask(track, cam, T, j, gt.s_m)
        expected |= pm
        want = line_label_id(j, lane)
        assert _iou((labels.lanes == want)[rows], pm[rows]) >= 0.85, (case, j)
    assert expected[rows].sum() > 500
    assert _iou(labels.mask[rows], expected[rows]) >= 0.9, case
    # Over the whole image, thin far paint included (measured 0.93-0.97).
    assert _iou(labels.mask, expected) >= 0.9, case
    # Other lines carry the other ids, never 1 or 2.
    for j in range(track.n_lanes + 1):
        if j not in (lane, lane + 1):
            pm = projected_line_mask(track, cam, T, j, gt.s_m).astype(bool)
            if pm.sum() > 200:
                assert np.mean(labels.mask[pm]) < 0.05


def test_car_on_a_line_hides_it(track) -> None:
    from bulletdrive.sim.world import World, WorldConfig

    s = _find_s(track, 0)
    s = track.dash_intervals(1, s + 10.0, s + 30.0)[0][0] - 10.0  # a dash of line 1 spans s+10..s+13 m
    with World(track, WorldConfig(renderer="tiny", n_agents=1, seed=5)) as w:
        host = w.spawn_host(s, 1, 0.0, speed_mps=0.0)
        (agent,) = w.spawn_agents(1, rng=np.random.default_rng(0))
        cam = Camera()
        r = Renderer(w, cam, "tiny")
        # Park the agent far away first: the reference render without occlusion.
        far = np.asarray(track.pose(s + 400.0, track.lane_center_d(0)), dtype=float)
        agent.state = VehicleState(x=far[0], y=far[1], yaw=far[3], t=w.t)
        T = host.pose_matrix()
        free = make_labels(w, host, cam, r.render(T).seg)
        # Now straddling the ego-right line (line 1) over that dash.
        on_line = np.asarray(track.pose(s + 12.5, track.line_d(1)), dtype=float)
        agent.state = VehicleState(x=on_line[0], y=on_line[1], yaw=on_line[3], t=w.t)
        res = r.render(T)
        hidden = make_labels(w, host, cam, res.seg)
    car = res.seg == agent.body_id
    assert car.sum() > 1000
    # Where the car is, there is no label; everywhere else the labels are those of the free view.
    assert hidden.lanes[car].max() == 0
    assert np.array_equal(hidden.lanes[~car], free.lanes[~car])
    covered = (free.lanes == 2) & car
    assert covered.sum() > 20  # the car really hides ego-right paint
    assert (hidden.lanes == 2).sum() == (free.lanes == 2).sum() - covered.sum()


def test_line_ids_follow_the_convention() -> None:
    # Host in lane 2 of 5: lines 3 (ego-left), 2 (ego-right), 4 (next left), 1 (next right), 5, 0.
    assert [line_label_id(j, 2) for j in (3, 2, 4, 1, 5, 0)] == [1, 2, 3, 4, 5, 6]
    seg = np.array([[-1, 10, 11], [12, 13, 99]])
    ids = lane_id_image(seg, {10: 0, 11: 1, 12: 2, 13: 3}, lane=1)
    assert ids.tolist() == [[0, 4, 2], [1, 3, 0]]


def test_tusimple_samples_are_row_centroids() -> None:
    lanes = np.zeros((40, 60), np.uint8)
    lanes[10, 5:8] = 1  # centroid 6
    lanes[20, 9:13] = 1  # centroid 10.5 -> 11
    lanes[20, 40:42] = 2  # 40.5 -> 41
    lanes[30, 44:47] = 2
    out, ids = tusimple_from_lanes(lanes, [10, 20, 30], line_order=[1, 2])
    assert ids == [1, 2]
    assert out == [[6, 11, -2], [-2, 41, 45]]
    # A line seen in one sample row only is dropped (min_points=2).
    lanes[30, 20:22] = 3
    out, ids = tusimple_from_lanes(lanes, [10, 20, 30])
    assert ids == [1, 2]


def test_default_h_samples() -> None:
    cam = Camera()
    hs = default_h_samples(cam)
    assert hs[-1] == 470 and all(b - a == 10 for a, b in zip(hs, hs[1:]))
    assert cam.horizon_v() < hs[0] < cam.horizon_v() + 20
    assert default_h_samples(cam.scaled(1280, 720))[-1] == 705


def test_ground_truth_is_exact(world, track) -> None:
    s = _find_s(track, 1)
    host = _place(world, track, s, 2, -0.4, 0.05)
    gt = make_labels(world, host, Camera().scaled(160, 120), np.full((120, 160), -1, np.int32)).gt
    ss, dd = track.frenet(np.array([[host.state.x, host.state.y]]))
    assert abs(gt.offset_m - (dd[0] - track.lane_center_d(2))) < 1e-3
    assert abs(gt.offset_m - (-0.4)) < 1e-3
    assert abs(gt.s_m - s) < 1e-3
    assert gt.curvature_1pm == pytest.approx(
        float(track.curvature_at(ss[0], track.lane_center_d(2))), abs=1e-12
    )
    assert gt.heading_rad == pytest.approx(0.05, abs=1e-6)
