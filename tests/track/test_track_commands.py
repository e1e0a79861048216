"""The ``bulletdrive track`` commands through bulletdrive.cli.main: outputs, determinism and bad input."""
from __future__ import annotations

import json

import pytest
from PIL import Image

from bulletdrive.cli import main
from bulletdrive.track import list_presets, load_track
from bulletdrive.track.presets import preset_path


def _bad(capsys, argv, *needles):
    """Run a command that must fail with exit 2 and one stderr line containing ``needles``."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    for n in needles:
        assert n in err, err
    return err


def _only(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir())


@pytest.mark.parametrize("argv,needles", [
    (["--seed", "1", "--length", "2000", "--lanes", "0"], ["lanes", "1 to 5"]),
    (["--seed", "1", "--length", "2000", "--lanes", "6"], ["lanes"]),
    (["--seed", "1", "--length", "300", "--lanes", "2", "--min-radius", "60"], ["min_radius_m", "2*pi*R"]),
    (["--seed", "1", "--length", "2000", "--lanes", "2", "--lane-width", "-3"], ["lane_width_m"]),
    (["--preset", "track8"], ["track8", "known presets", "track7", "train-1"]),
    (["--preset", "track7", "--lanes", "3"], ["--preset"]),
    (["--seed", "4"], ["--length"]),
])
def test_generate_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, needles):
    out = tmp_path / "out"
    _bad(capsys, ["track", "generate", *argv, "--out", str(out)], *needles)
    assert _only(tmp_path) == []  # no output folder and no temporary leftovers


def test_generate_writes_track_and_meshes_deterministically(tmp_path, capsys):
    argv = ["track", "generate", "--seed", "5", "--length", "1500", "--lanes", "2", "--min-radius", "50",
            "--json"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["lanes"] == 2 and abs(res["length_m"] - 1500) < 1e-6 and res["closure_error_m"] < 1e-3
    assert main(argv + ["--out", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert files_a == files_b
    names = {str(p) for p in files_a}
    assert {"track.json", "meshes/road.obj", "meshes/ground.obj", "meshes/line_0.obj", "meshes/line_2.obj",
            "meshes/asphalt.png"} <= names
    for rel in files_a:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    track = load_track(tmp_path / "a")
    assert track.n_lanes == 2 and track.spec.seed == 5
    assert _only(tmp_path) == ["a", "b"]


def test_generate_preset_copies_the_shipped_track(tmp_path, capsys):
    assert main(["track", "generate", "--preset", "track7", "--no-meshes", "--quiet", "--out", str(tmp_path / "t7")]) == 0
    assert (tmp_path / "t7" / "track.json").read_bytes() == preset_path("track7").read_bytes()
    assert _only(tmp_path / "t7") == ["track.json"]


def test_list_shows_every_preset(capsys):
    assert main(["track", "list"]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert "min radius" in lines[0] and len(lines) == 1 + len(list_presets())
    row = next(line for line in lines if line.startswith("track7 "))
    assert "3919.0" in row and " 3 " in row and "60.0" in row
    assert main(["track", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list_presets()
    assert {"name", "length_m", "lanes", "lane_width_m", "min_radius_m"} <= set(rows[0])


def test_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "map.png"
    assert main(["track", "show", "train-2", "--out", str(out), "--dpi", "60", "--quiet"]) == 0
    img = Image.open(out)
    assert img.format == "PNG" and img.size[0] >= 600 and img.size[1] >= 300
    px = img.convert("RGB").getcolors(1 << 20)
    assert len(px) > 50  # a real drawing, not a blank canvas
    assert _only(tmp_path) == ["map.png"]


def test_show_bad_input(tmp_path, capsys):
    _bad(capsys, ["track", "show", "nowhere", "--out", str(tmp_path / "m.png")], "nowhere", "known presets")
    _bad(capsys, ["track", "show", "track7", "--out", str(tmp_path / "m.jpg")], ".png")
    # a hand-edited track.json with a missing field
    data = json.loads(preset_path("track7").read_text())
    del data["spec"]["lane_width_m"]
    bad = tmp_path / "edited" / "track.json"
    bad.parent.mkdir()
    bad.write_text(json.dumps(data))
    _bad(capsys, ["track", "show", str(bad), "--out", str(tmp_path / "m.png")], str(bad), "spec.lane_width_m")
    # a corrupt one
    bad.write_text(preset_path("track7").read_text()[:500])
    _bad(capsys, ["track", "show", str(bad.parent), "--out", str(tmp_path / "m.png")], str(bad), "JSON")
    assert _only(tmp_path) == ["edited"]
