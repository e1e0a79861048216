"""Geometry properties of generated tracks and of the shipped presets: closure, exact curvature, frenet
round trips to the millimetre, lanes and lines, no self-intersection."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bulletdrive.track import TrackSpec, generate_track, list_presets, load_track

SEED_SPECS = [
    TrackSpec(seed=s, length_m=L, lanes=n, lane_width_m=w, min_radius_m=r)
    for s, L, n, w, r in [(1, 1500.0, 1, 3.5, 50.0), (2, 2500.0, 3, 3.6, 60.0), (3, 3000.0, 5, 3.3, 80.0),
                          (4, 1200.0, 2, 3.9, 40.0)]
]


def _tracks():
    return [generate_track(s) for s in SEED_SPECS] + [load_track(n) for n in list_presets()]


TRACKS = _tracks()
IDS = [t.name for t in TRACKS]


def _ds(track, a, b):
    """Signed smallest arc-length difference a - b on a loop [m]."""
    L = track.length_m
    return (np.asarray(a) - np.asarray(b) + L / 2) % L - L / 2


@pytest.mark.parametrize("track", TRACKS, ids=IDS)
def test_loop_closes_with_continuous_heading(track):
    assert track.closure_error_m() < 1e-3
    p0, p1 = track.pose(0.0), track.pose(track.length_m - 1e-9)
    assert math.hypot(p1[0] - p0[0], p1[1] - p0[1]) < 1e-3
    assert abs(track.heading_closure_error_rad()) < 1e-9
    # heading just before the end equals heading at 0 (mod 2 pi)
    dth = (track.heading(track.length_m - 1e-6) - track.heading(1e-6) + math.pi) % (2 * math.pi) - math.pi
    assert abs(dth) < 1e-6
    # curvature is continuous across s = 0
    assert abs(track.curvature(track.length_m - 1e-6) - track.curvature(1e-6)) < 1e-6


@pytest.mark.parametrize("track", TRACKS, ids=IDS)
def test_curvature_matches_finite_differences_of_pose(track):
    rng = np.random.default_rng(0)
    s = np.concatenate([rng.uniform(0, track.length_m, 3000), track.s_knots[1:-1] + 0.01,
                        track.s_knots[1:-1] - 0.01])
    h = 0.02
    xm, x0, xp = track.pose(s - h)[:, :2], track.pose(s)[:, :2], track.pose(s + h)[:, :2]
    d1, d2 = (xp - xm) / (2 * h), (xp - 2 * x0 + xm) / (h * h)
    kappa_fd = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    assert np.max(np.abs(kappa_fd - track.curvature(s))) < 1e-5
    # unit speed and heading = direction of motion
    assert np.max(np.abs(np.hypot(d1[:, 0], d1[:, 1]) - 1.0)) < 1e-6
    th = track.pose(s)[:, 3]
    assert np.max(np.abs(np.sin(np.arctan2(d1[:, 1], d1[:, 0]) - th))) < 1e-6
    # heading derivative is the curvature
    dth = (track.heading(s + h) - track.heading(s - h)) / (2 * h)
    assert np.max(np.abs(dth - track.curvature(s))) < 1e-5


@pytest.mark.parametrize("track", TRACKS, ids=IDS)
def test_offset_curve_curvature_and_heading(track):
    s = np.random.default_rng(1).uniform(0, track.length_m, 1000)
    h, d = 0.02, track.road_half_width_m
    for dd in (-d, d):
        xm, x0, xp = (track.pose(s + k * h, dd)[:, :2] for k in (-1, 0, 1))
        d1, d2 = (xp - xm) / (2 * h), (xp - 2 * x0 + xm) / (h * h)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        kappa_fd = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed ** 3
        assert np.max(np.abs(kappa_fd - track.curvature_at(s, dd))) < 1e-5
        assert np.max(np.abs(speed - (1 - track.curvature(s) * dd))) < 1e-5  # chord vs arc: h^2 k^2 / 6


@pytest.mark.parametrize("track", TRACKS, ids=IDS)
def test_frenet_round_trip_to_the_millimetre(track):
    rng = np.random.default_rng(2)
    n = 4000
    s = rng.uniform(0, track.length_m, n)
    hw = track.road_half_width_m
    d = np.concatenate([rng.uniform(-hw, hw, n - 2000), np.full(1000, hw), np.full(1000, -hw)])
    s = np.concatenate([s[:-8], track.s_knots[[0, 1, 2, 3]], [0.0, 1e-7, track.length_m - 1e-7, 0.5]])
    xy = track.pose(s, d)[:, :2]
    s2, d2 = track.frenet(xy)
    assert np.max(np.abs(_ds(track, s2, s))) < 1e-3
    assert np.max(np.abs(d2 - d)) < 1e-3
    assert np.all((s2 >= 0) & (s2 < track.length_m))


@pytest.mark.parametrize("track", TRACKS, ids=IDS)
def test_curvature_bounded_and_no_self_intersection(track):
    assert track.max_abs_curvature <= 1.0 / track.spec.min_radius_m * (1 + 1e-12)
    s = np.arange(0, track.length_m, 1.0)
    assert np.max(np.abs(track.curvature(s))) <= 1.0 / track.spec.min_radius_m * (1 + 1e-12)
    # any two centerline points far apart along s are at least a road width (plus shoulders) apart
    xy = track.pose(s)[:, :2]
    clearance = 2 * (track.road_half_width_m + track.spec.shoulder_m)
    pairs = cKDTree(xy).query_pairs(clearance, output_type="ndarray")
    if len(pairs):
        ds = np.abs(_ds(track, s[pairs[:, 0]], s[pairs[:, 1]]))
        assert np.all(ds < clearance * math.pi / 2 + 2)


def test_lanes_and_lines_follow_the_conventions():
    track = generate_track(TrackSpec(seed=5, length_m=2000, lanes=3, lane_width_m=3.5, min_radius_m=60))
    assert track.road_half_width_m == pytest.approx(5.25)
    assert [track.line_d(j) for j in range(4)] == pytest.approx([-5.25, -1.75, 1.75, 5.25])
    assert [track.lane_center_d(k) for k in range(3)] == pytest.approx([-3.5, 0.0, 3.5])
    assert [track.is_dashed(j) for j in range(4)] == [False, True, True, False]
    assert track.lane_at(10.0, -3.5) == 0 and track.lane_at(10.0, 0.1) == 1 and track.lane_at(10.0, 5.0) == 2
    assert track.lane_at(10.0, 5.3) == -1 and track.lane_at(10.0, -6.0) == -1
    assert list(track.lane_at(np.zeros(3), np.array([-4.0, 0.0, 4.0]))) == [0, 1, 2]
    with pytest.raises(ValueError):
        track.lane_center_d(3)
    with pytest.raises(ValueError):
        track.line_d(4)
    pts = track.line_polyline(3, 100.0, 200.0, step_m=1.0)
    assert pts.shape == (101, 3)
    s, d = track.frenet(pts[:, :2])
    assert np.max(np.abs(d - 5.25)) < 1e-6 and np.max(np.abs(s - np.linspace(100, 200, 101))) < 1e-6


def test_dash_intervals():
    track = load_track("track7")
    p = track.dash_period_m
    assert abs(p - 12.0) < 0.05 and abs(track.length_m / p - round(track.length_m / p)) < 1e-9
    dashes = track.dash_intervals(1, 0.0, track.length_m)
    lengths = np.array([b - a for a, b in dashes])
    assert np.allclose(lengths, 3.0) and len(dashes) == round(track.length_m / p)
    starts = np.array([a for a, _ in dashes])
    assert np.allclose(np.diff(starts), p)
    # clipped at the ends of the query window
    part = track.dash_intervals(2, 1.0, 14.0)
    assert part[0] == pytest.approx((1.0, 3.0)) and part[1] == pytest.approx((p, 14.0)) and len(part) == 2
    assert track.dash_intervals(0, 5.0, 50.0) == [(5.0, 50.0)]
    assert track.dash_intervals(3, 5.0, 50.0) == [(5.0, 50.0)]


def test_flat_by_default_and_optional_elevation_and_banking():
    flat = load_track("track7")
    assert np.all(flat.pose(np.arange(0, 100.0), 3.0)[:, 2] == 0.0)
    spec = TrackSpec(seed=9, length_m=2000, lanes=2, lane_width_m=3.5, min_radius_m=60, elevation_m=8.0,
                     banking_rad=0.05)
    hilly = generate_track(spec)
    s = np.linspace(0, hilly.length_m, 2001)
    z = hilly.pose(s)[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-9) and z.max() == pytest.approx(8.0, abs=1e-3)
    assert abs(z[0] - z[-1]) < 1e-9
    k = hilly.curvature(s)
    i = int(np.argmax(k))
    assert hilly.bank(s[i]) == pytest.approx(-0.05 * k[i] / hilly.max_abs_curvature)
    # on a left turn the right (outer) edge is higher than the left one
    if k[i] > 0:
        assert hilly.pose(s[i], -3.5)[2] > hilly.pose(s[i], 3.5)[2]
    # xy of the banked road is unchanged; frenet still round trips
    xy = hilly.pose(s[:500], 3.0)[:, :2]
    s2, d2 = hilly.frenet(xy)
    assert np.max(np.abs(d2 - 3.0)) < 1e-6


def test_open_track():
    track = generate_track(TrackSpec(seed=3, length_m=1500, lanes=2, lane_width_m=3.5, min_radius_m=60,
                                     closed=False))
    assert track.length_m == pytest.approx(1500.0)
    s = np.linspace(0, 1500, 301)
    s2, d2 = track.frenet(track.pose(s, 2.0)[:, :2])
    assert np.max(np.abs(s2 - s)) < 1e-3 and np.max(np.abs(d2 - 2.0)) < 1e-3


def test_track7_figures():
    track = load_track("track7")
    assert abs(track.length_m - 3919.0) <= 0.5
    assert track.n_lanes == 3 and track.closed
    assert track.spec.min_radius_m == pytest.approx(60.0)
    k_max = np.max(np.abs(track.curvature(track.s_knots)))
    assert abs(k_max - 1 / 60.0) <= 0.01 / 60.0
    assert track.closure_error_m() < 1e-3


def test_highway_is_gentle_and_training_tracks_vary():
    hw = load_track("highway")
    assert hw.n_lanes == 4 and hw.max_abs_curvature <= 1 / 600.0 + 1e-12
    train = [load_track(f"train-{i}") for i in range(1, 7)]
    assert {t.n_lanes for t in train} >= {2, 3, 4}
    assert all(3.3 <= t.lane_width_m <= 3.9 and 1500 <= t.length_m <= 3000 + 1e-6 for t in train)
    assert len({round(t.max_abs_curvature, 5) for t in train}) >= 5


def test_highway_like_training_tracks_are_wide_and_gentle():
    for name, lanes in (("train-7", 5), ("train-8", 4)):
        t = load_track(name)
        assert t.n_lanes == lanes and t.max_abs_curvature <= 1 / 400.0 + 1e-12
        assert 3.5 <= t.lane_width_m <= 3.75 and t.closure_error_m() < 1e-3
