"""OpenDRIVE import on small synthetic files (tests/track/data, always present): exact clothoid, poly3 and
paramPoly3 geometry, routes, track.json v2 round trip, v1 still read, and bad input (exit 2, nothing written)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

from bulletdrive.errors import BadInput
from bulletdrive.track import Track, load_track
from bulletdrive.track.opendrive import parse_route, parse_xodr
from bulletdrive.track.road import RoadTrack, road_from_xodr

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[2]


def test_spiral_curvature_is_linear_and_positions_match_numeric_integration() -> None:
    tr = road_from_xodr(DATA / "spiral.xodr", route="1")
    k0, k1, L, x0, y0, h0 = 0.004, -0.019, 80.0, 10.0, -5.0, 0.3
    s = np.linspace(0.0, L, 161)
    assert np.max(np.abs(np.asarray(tr.curvature(s)) - (k0 + (k1 - k0) * s / L))) <= 1e-9
    assert tr.length_m == pytest.approx(L, abs=1e-12)

    def theta(u: float) -> float:
        return h0 + k0 * u + 0.5 * (k1 - k0) / L * u * u

    for si in (0.0, 7.3, 33.0, 61.5, 80.0):
        x = x0 + quad(lambda u: math.cos(theta(u)), 0.0, si, epsabs=1e-13, epsrel=1e-13)[0]
        y = y0 + quad(lambda u: math.sin(theta(u)), 0.0, si, epsabs=1e-13, epsrel=1e-13)[0]
        p = tr.pose(si)
        assert math.hypot(p[0] - x, p[1] - y) <= 1e-3
        assert math.hypot(p[0] - x, p[1] - y) <= 1e-9  # in fact exact (Fresnel closed form)
        assert p[3] == pytest.approx(theta(si), abs=1e-12)


def _closed_form(coef_u, coef_v, p, x0, y0, hdg):
    u = np.polyval(coef_u[::-1], p)
    v = np.polyval(coef_v[::-1], p)
    c, s = math.cos(hdg), math.sin(hdg)
    return np.stack([x0 + c * u - s * v, y0 + s * u + c * v], axis=-1)


@pytest.mark.parametrize("road,pmax", [("1", 1.0), ("2", 45.0)])
def test_parampoly3_matches_its_closed_form_and_finite_difference_curvature(road: str, pmax: float) -> None:
    od = parse_xodr(DATA / "parampoly3.xodr")
    g = od.roads[road].geometry[0]
    cu, cv = np.array(g.params[:4]), np.array(g.params[4:])
    tr = road_from_xodr(DATA / "parampoly3.xodr", route=road)
    # arc length along the closed form, scaled so that the record length maps to p = pmax
    speed = lambda p: math.hypot(*(np.polyval(np.polyder(c[::-1]), p) for c in (cu, cv)))  # noqa: E731
    total = quad(speed, 0.0, pmax, epsabs=1e-12, epsrel=1e-12)[0]
    for p in np.linspace(0.0, pmax, 9):
        s = g.length * quad(speed, 0.0, p, epsabs=1e-12, epsrel=1e-12)[0] / total
        want = _closed_form(cu, cv, p, g.x, g.y, g.hdg)
        assert np.hypot(*(tr.pose(s)[:2] - want)) <= 1e-6
    # curvature vs central finite differences of the track's own positions (h = 1 cm)
    h = 0.01
    for s in np.linspace(1.0, g.length - 1.0, 7):
        a, b, c = (np.asarray(tr.pose(v))[:2] for v in (s - h, s, s + h))
        d1, d2 = (c - a) / (2 * h), (c - 2 * b + a) / (h * h)
        k_fd = (d1[0] * d2[1] - d1[1] * d2[0]) / np.hypot(*d1) ** 3
        assert abs(float(tr.curvature(s)) - k_fd) <= 1e-6
        th = math.atan2(d1[1], d1[0])
        assert abs((float(tr.heading(s)) - th + math.pi) % (2 * math.pi) - math.pi) <= 1e-6


def test_poly3_follows_its_polynomial() -> None:
    tr = road_from_xodr(DATA / "poly3.xodr", route="1")
    for s in np.linspace(0.0, 50.0, 11):
        x, y = tr.pose(s)[:2]
        assert y == pytest.approx(0.004 * x * x - 0.00005 * x ** 3, abs=1e-9)
    # arc length is exact: integral of sqrt(1 + v'^2) du up to the end point equals the record length
    x_end = tr.pose(50.0)[0]
    arc = quad(lambda u: math.sqrt(1 + (0.008 * u - 0.00015 * u * u) ** 2), 0, x_end, epsabs=1e-12)[0]
    assert arc == pytest.approx(50.0, abs=1e-9)


def test_lane_centre_curvature_is_exact_with_a_varying_offset() -> None:
    """Lane centres with a cubic lane offset: the closed-form curvature matches finite differences."""
    tr = road_from_xodr(REPO / "tests" / "track" / "data" / "spiral.xodr", route="1")
    h = 0.01
    for s in (10.0, 40.0, 70.0):
        pts = [np.asarray(tr.pose(v, tr.lane_d(0, v)))[:2] for v in (s - h, s, s + h)]
        d1, d2 = (pts[2] - pts[0]) / (2 * h), (pts[2] - 2 * pts[1] + pts[0]) / (h * h)
        k_fd = (d1[0] * d2[1] - d1[1] * d2[0]) / np.hypot(*d1) ** 3
        assert abs(float(tr.lane_curvature(0, s)) - k_fd) <= 1e-6


def test_route_through_linked_roads_and_track_json_round_trip(tmp_path) -> None:
    tr = road_from_xodr(DATA / "two_roads.xodr")  # --auto: the longest chain is A -> B
    assert [(lg.road, lg.sign) for lg in tr.legs] == [("A", 1), ("B", 1)] and not tr.closed
    assert tr.length_m == pytest.approx(200.0)
    assert tr.n_lanes == 1 and tr.lane_width(0, 150.0) == pytest.approx(3.5)
    assert tr.lane_d(0, 150.0) == pytest.approx(-1.75)
    # yellow broken centre line, solid white edges
    assert {pc.colour for pc in tr.mark_pieces(1)} == {"yellow"} and tr.mark_type(1, 50.0) == "broken"
    assert {pc.colour for pc in tr.mark_pieces(0)} == {"white"} and tr.mark_type(0, 150.0) == "solid"
    path = tr.save(tmp_path / "t")
    data = json.loads(path.read_text())
    assert data["version"] == 2 and data["kind"] == "opendrive"
    back = Track.load(path)
    assert isinstance(back, RoadTrack) and back.dumps() == tr.dumps()
    s = np.linspace(0, 200, 21)
    assert np.array_equal(back.pose(s, 1.0), tr.pose(s, 1.0))
    assert isinstance(load_track(DATA / "two_roads.xodr"), RoadTrack)


def test_track_json_version_1_still_loads(tmp_path) -> None:
    tr = load_track("track7")
    data = tr.to_json()
    data["version"] = 1
    del data["kind"]
    (tmp_path / "track.json").write_text(json.dumps(data))
    old = Track.load(tmp_path)
    assert old.dumps() == tr.dumps()  # written back as version 2


def test_explicit_route_errors() -> None:
    od = parse_xodr(DATA / "two_roads.xodr")
    assert parse_route(od, "A,B")[0][1].road == "B"
    with pytest.raises(BadInput, match="unknown road id 'Z'"):
        parse_route(od, "A,Z")
    with pytest.raises(BadInput, match="road A does not connect to road C"):
        parse_route(od, "A,C")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    import os

    env = {**os.environ, **env}
    return subprocess.run([sys.executable, "-m", "bulletdrive", *args], capture_output=True, text=True, env=env,
                          cwd=cwd)


@pytest.mark.parametrize("case,args,msg", [
    ("truncated", ["truncated.xodr"], "malformed XML"),
    ("negative length", ["negative_length.xodr"], "non-positive length"),
    ("unknown road", ["two_roads.xodr", "--route", "A,Q"], "unknown road id 'Q'"),
    ("gap", ["two_roads.xodr", "--route", "A,C"], "does not connect"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, case: str, args: list[str], msg: str) -> None:
    out = tmp_path / "out"
    res = _cli("track", "import", str(DATA / args[0]), *args[1:], "--out", str(out), "--no-meshes", cwd=tmp_path)
    assert res.returncode == 2, (case, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("WARNING")]
    assert len(lines) == 1 and msg in lines[0], res.stderr
    assert not out.exists() and not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_import_command_writes_a_loadable_folder(tmp_path) -> None:
    out = tmp_path / "road"
    res = _cli("track", "import", str(DATA / "two_roads.xodr"), "--route", "A,B", "--out", str(out), "--json",
               cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["route"] == ["A+", "B+"] and summary["ignored"] == ["<signals>"]
    assert (out / "track.json").is_file() and (out / "meshes" / "line_1_yellow.obj").is_file()
    assert isinstance(load_track(out), RoadTrack)


def test_botts_dots_road_mark_is_a_row_of_dots(tmp_path) -> None:
    from bulletdrive.track.geometry import BOTTS_DOT_M, BOTTS_SPACING_M

    text = (DATA / "two_roads.xodr").read_text()
    assert text.count('type="broken" color="yellow"') >= 1
    f = tmp_path / "dots.xodr"
    f.write_text(text.replace('type="broken" color="yellow"', 'type="botts dots" color="standard"'))
    tr = road_from_xodr(f)
    pieces = tr.mark_pieces(1)
    assert {pc.type for pc in pieces} == {"botts dots"} and {pc.colour for pc in pieces} == {"white"}
    assert all(pc.width_m == BOTTS_DOT_M and pc.s1 - pc.s0 == pytest.approx(BOTTS_DOT_M) for pc in pieces[:-1])
    starts = np.array([pc.s0 for pc in pieces])
    gaps = np.diff(starts)   # every 1.22 m (the pattern restarts where road B begins)
    assert np.median(gaps) == pytest.approx(BOTTS_SPACING_M) and gaps.max() <= BOTTS_SPACING_M + 1e-9
    assert len(pieces) >= 0.95 * tr.length_m / BOTTS_SPACING_M and tr.is_dashed(1)
