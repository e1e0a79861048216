"""track.json I/O, determinism, spec validation and preset lookup."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bulletdrive.errors import BadInput
from bulletdrive.track import Track, TrackSpec, generate_track, list_presets, load_track
from bulletdrive.track.geometry import FORMAT

SPEC = TrackSpec(seed=11, length_m=1800.0, lanes=2, lane_width_m=3.5, min_radius_m=50.0, name="t")


def test_same_spec_gives_byte_identical_track_json(tmp_path):
    a, b = generate_track(SPEC), generate_track(SPEC)
    pa, pb = a.save(tmp_path / "a"), b.save(tmp_path / "b" / "track.json")
    assert pa.read_bytes() == pb.read_bytes()
    other = generate_track(SPEC.replace(seed=12))
    assert other.dumps() != a.dumps()


def test_presets_are_reproducible_from_the_script():
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "make_track_presets.py"
    spec = importlib.util.spec_from_file_location("make_track_presets", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert sorted(mod.PRESETS) == list_presets()
    for name in ("track7", "train-2"):
        regenerated = generate_track(mod.PRESETS[name].replace(name=name))
        shipped = (mod.ROOT / name / "track.json").read_text()
        assert regenerated.dumps() == shipped


def test_round_trip_rebuilds_identical_geometry(tmp_path):
    a = generate_track(SPEC)
    b = Track.load(a.save(tmp_path))
    assert b.dumps() == a.dumps()
    s = np.linspace(0, a.length_m, 777)
    assert np.array_equal(a.pose(s, 1.3), b.pose(s, 1.3))
    assert b.name == "t" and b.spec == SPEC
    data = a.to_json()
    assert data["format"] == FORMAT and data["spec"]["seed"] == 11
    assert Track.from_json(json.loads(json.dumps(data))).dumps() == a.dumps()


def _write(tmp_path, data):
    p = tmp_path / "track.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("path,field", [(("spec", "lanes"), "spec.lanes"), (("profile", "kappa_1pm"),
                                        "profile.kappa_1pm"), (("start", "x_m"), "start.x_m"),
                                        (("length_m",), "length_m"), (("format",), "format")])
def test_missing_field_names_file_and_field(tmp_path, path, field):
    data = generate_track(SPEC).to_json()
    obj = data
    for k in path[:-1]:
        obj = obj[k]
    del obj[path[-1]]
    p = _write(tmp_path, data)
    with pytest.raises(BadInput) as e:
        Track.load(p)
    msg = str(e.value)
    assert str(p) in msg and field in msg and "\n" not in msg


def test_corrupt_and_hand_edited_files(tmp_path):
    p = tmp_path / "track.json"
    p.write_text('{"format": "bulletdrive.track", "vers')
    with pytest.raises(BadInput, match="not valid JSON"):
        Track.load(p)
    data = generate_track(SPEC).to_json()
    data["profile"]["kappa_1pm"][3] += 0.001  # breaks the closure
    with pytest.raises(BadInput, match="does not close"):
        Track.load(_write(tmp_path, data))
    data = generate_track(SPEC).to_json()
    data["spec"]["lanes"] = 0
    with pytest.raises(BadInput, match="lanes"):
        Track.load(_write(tmp_path, data))
    data = generate_track(SPEC).to_json()
    data["spec"]["bogus"] = 1
    with pytest.raises(BadInput, match="bogus"):
        Track.load(_write(tmp_path, data))
    data = generate_track(SPEC).to_json()
    data["profile"]["s_m"] = data["profile"]["s_m"][::-1]
    with pytest.raises(BadInput, match="s_m"):
        Track.load(_write(tmp_path, data))
    with pytest.raises(BadInput, match="no such"):
        Track.load(tmp_path / "nope.json")


@pytest.mark.parametrize("kw,field", [
    (dict(lanes=0), "lanes"), (dict(lanes=6), "lanes"), (dict(lane_width_m=-1.0), "lane_width_m"),
    (dict(length_m=-5.0), "length_m"), (dict(min_radius_m=0.0), "min_radius_m"),
    (dict(length_m=300.0, min_radius_m=60.0), "min_radius_m"),  # 2 pi 60 = 377 m > 300 m
    (dict(min_radius_m=5.0), "min_radius_m"), (dict(line_width_m=2.0), "line_width_m"),
    (dict(seed=-1), "seed"), (dict(curviness=1.5), "curviness"), (dict(length_m=float("nan")), "length_m"),
])
def test_spec_validation(kw, field):
    with pytest.raises(BadInput, match=field):
        TrackSpec(**kw)


def test_generator_reports_unsatisfiable_spec():
    # feasible by the 2 pi R bound but with no room for transitions and straights
    with pytest.raises(BadInput, match="no valid track"):
        generate_track(TrackSpec(seed=0, length_m=400.0, lanes=1, lane_width_m=3.5, min_radius_m=60.0,
                                 max_radius_m=60.0, curviness=0.9))


def test_load_track_by_name_folder_and_file(tmp_path):
    assert {"track7", "highway"} <= set(list_presets())
    assert {f"train-{i}" for i in range(1, 7)} <= set(list_presets())
    t7 = load_track("track7")
    assert t7.name == "track7"
    p = t7.save(tmp_path / "copy")
    assert load_track(tmp_path / "copy").dumps() == t7.dumps()
    assert load_track(str(p)).dumps() == t7.dumps()
    with pytest.raises(BadInput) as e:
        load_track("track8")
    assert "track8" in str(e.value) and "track7" in str(e.value) and "train-1" in str(e.value)
    with pytest.raises(BadInput, match="no such"):
        load_track(tmp_path / "missing" / "track.json")
