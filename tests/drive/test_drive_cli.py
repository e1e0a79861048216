"""``bulletdrive drive`` on the command line: bad input exits 2 with one line before any work; --json."""
from __future__ import annotations

import json

import pytest

from bulletdrive.cli import main


@pytest.mark.parametrize("argv,needle", [
    (["--agents", "-1"], "--agents"),
    (["--controller", "nope"], "--controller"),
    (["--model", "/no/such/checkpoint.safetensors"], "checkpoint"),
    (["--laps", "0"], "--laps"),
    (["--distance", "-5"], "--distance"),
    (["--camera-hz", "0", "--model", "oracle"], "--camera-hz"),
    (["--record", "run.txt", "--model", "oracle"], ".mcap"),
    (["--track", "no-such-track", "--model", "oracle"], "track"),
])
def test_drive_cli_bad_input_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["drive", "--quiet", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and needle in err[0]
    assert list(tmp_path.iterdir()) == []


def test_drive_cli_json(capsys, tmp_path):
    rc = main(["drive", "--model", "oracle", "--agents", "0", "--distance", "40", "--json", "--quiet",
               "--report", str(tmp_path / "r")])
    out = capsys.readouterr().out
    m = json.loads(out)
    assert rc == 0 and m["completed"] is True and m["model"] == "oracle" and m["track"] == "track7"
    assert m["distance_m"] >= 40 and (tmp_path / "r" / "metrics.json").is_file()
