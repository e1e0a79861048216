"""``bulletdrive sweep``: a 2 tracks x 2 seeds x 2 controllers grid of short oracle drives gives the results
table, and an interrupted sweep resumes without redoing finished runs; bad specs are exit 2 with one line and
nothing written; a failed run is kept in the table and makes the exit code 1."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from bulletdrive.cli import main
from bulletdrive.sweep import runner as sweep_runner
from bulletdrive.sweep.runner import run_sweep
from bulletdrive.sweep.spec import load_spec

GRID = """\
name = "grid"

[drive]
tracks = ["train-1", "train-2"]
seeds = [0, 1]
models = ["oracle"]
controllers = ["pure_pursuit", "stanley"]
agents = [0]
distance_m = 12.0
"""


def _spec(tmp_path: Path, text: str = GRID) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


@pytest.mark.slow
def test_grid_table_and_resume_after_an_interrupt(tmp_path: Path, monkeypatch) -> None:
    spec, out = _spec(tmp_path), tmp_path / "out"
    calls: list[str] = []
    real = sweep_runner.execute_run

    def interrupted(run):
        if len(calls) == 3:
            raise KeyboardInterrupt  # as Ctrl-C in the middle of the fourth run
        calls.append(run["id"])
        return real(run)

    monkeypatch.setattr(sweep_runner, "execute_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out=out, progress=False)
    first = list(calls)
    assert sorted(p.stem for p in (out / "runs").glob("*.json")) == sorted(first)
    assert not (out / "results.csv").exists()

    calls.clear()
    monkeypatch.setattr(sweep_runner, "execute_run", lambda run: (calls.append(run["id"]), real(run))[1])
    table = run_sweep(spec, out=out, progress=False)
    ids = [r["id"] for r in load_spec(spec).runs()]
    assert len(ids) == 8 and len(calls) == 5 and not set(calls) & set(first)
    assert sorted(first + calls) == sorted(ids)

    assert table["runs"] == 8 and table["ok"] == 8 and table["failed"] == 0 and table["new_runs"] == 5
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["id"] for r in rows] == ids
    assert {r["status"] for r in rows} == {"ok"}
    assert all(float(r["distance_m"]) >= 12.0 and r["completed"] == "True" for r in rows)
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["cells"]) == 4  # 2 tracks x 2 controllers, the seeds inside each cell
    by_id = {r["run"]["id"]: r for r in saved["records"]}
    for cell in saved["cells"]:
        assert cell["runs"] == cell["ok"] == 2 and sorted(cell["seeds"]) == [0, 1]
        runs = [r for r in saved["records"] if all(r["run"][k] == v for k, v in cell["params"].items())]
        vals = [r["metrics"]["lateral_error_max_m"] for r in runs]
        s = cell["metrics"]["lateral_error_max_m"]
        assert math.isclose(s["mean"], sum(vals) / 2) and math.isclose(s["std"], abs(vals[0] - vals[1]) / 2 ** 0.5)
        assert cell["worst"]["value"] == max(vals)
        assert by_id[cell["worst"]["id"]]["metrics"]["lateral_error_max_m"] == max(vals)
    md = (out / "summary.md").read_text()
    lines = [ln for ln in md.splitlines() if ln.startswith("| train-")]
    assert len(lines) == 4 and all("±" in ln and "seed " in ln for ln in lines)

    calls.clear()  # a third run of the same command finds everything done
    run_sweep(spec, out=out, progress=False)
    assert calls == []


@pytest.mark.parametrize("text, message", [
    ('name = "x"\n[drive]\ntrakcs = ["track7"]\n', "unknown key 'trakcs'"),
    ('name = "x"\n[drive]\ntracks = "track7"\n', "expected a list"),
    ('name = "x"\n[drive]\nseeds = "5..2"\n', "range such as"),
    ('name = "x"\n[drive]\ndistance_m = -3.0\n', "distance_m: expected a positive"),
    ('name = "x"\n[drive]\ntracks = ["no-such-track"]\n', "no-such-track"),
    ('name = "x"\n[drive]\ncontrollers = ["nope"]\n', "nope"),
    ('name = "x"\n[drive]\nmodels = ["nope"]\n', "nope"),
    ('name = "x"\n[drive]\nworst_by = "speed"\n', "worst_by"),
    ('name = "x"\n', "nothing to run"),
    ('name = "x"\n[eval]\ndata = ["missing"]\n', "no such dataset folder"),
    ('name = "x"\n[drive\n', "not valid TOML"),
])
def test_bad_spec_exits_2_with_one_line_and_writes_nothing(text, message, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["sweep", str(_spec(tmp_path, text)), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_a_failed_run_is_kept_in_the_table_and_exits_1(tmp_path: Path, capsys) -> None:
    (tmp_path / "empty").mkdir()  # a folder, but no dataset: run_eval refuses it inside the run
    spec = _spec(tmp_path, 'name = "x"\n[eval]\ndata = ["empty"]\nmodels = ["oracle"]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 1
    saved = json.loads((out / "results.json").read_text())
    assert saved["failed"] == 1 and saved["records"][0]["status"] == "error"
    assert saved["records"][0]["error"].startswith("BadInput: ")
    assert "Failed runs:" in (out / "summary.md").read_text()


def test_shipped_specs_load(repo_root: Path) -> None:
    counts = {p.stem: len(load_spec(p).runs()) for p in sorted((repo_root / "sweeps").glob("*.toml"))}
    assert counts["table3"] == 3 + 6 and counts["robustness"] == 40 and counts["smoke"] == 8
    assert counts["robustness_realistic"] == 40
    assert {r["scene"] for r in load_spec(repo_root / "sweeps" / "robustness_realistic.toml").runs()} == {"realistic"}
    seeds = {r["seed"] for r in load_spec(repo_root / "sweeps" / "robustness.toml").runs()}
    assert seeds == set(range(20))


def test_scenes_are_a_grid_axis_and_plain_runs_keep_their_ids(tmp_path: Path) -> None:
    (tmp_path / "dusk.toml").write_text('base = "realistic"\n[light]\nexposure = [0.8, 0.9]\n')
    before = load_spec(_spec(tmp_path)).runs()
    runs = load_spec(_spec(tmp_path, GRID + 'scenes = ["plain", "realistic", "dusk.toml"]\n')).runs()
    assert len(runs) == 3 * len(before)
    plain = [r for r in runs if "scene" not in r]
    assert plain == before  # same parameters, same ids: finished plain runs are reused
    assert {r["scene"] for r in runs if "scene" in r} == {"realistic", str(tmp_path / "dusk.toml")}
    assert all("-realistic-" in r["id"] or "-dusk-" in r["id"] for r in runs if "scene" in r)


def test_bad_scene_exits_2_before_any_run(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    spec = _spec(tmp_path, GRID + 'scenes = ["foggy"]\n')
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "error: drive.scenes:" in err and "foggy" in err and len(err.splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_a_realistic_scene_run_drives_on_that_scene(tmp_path: Path, monkeypatch) -> None:
    seen = {}
    import bulletdrive.drive.runner as drive_runner

    real = drive_runner.run_drive
    monkeypatch.setattr(drive_runner, "run_drive", lambda **kw: (seen.update(kw), real(**kw))[1])
    spec = _spec(tmp_path, GRID.replace('["train-1", "train-2"]', '["train-1"]').replace("[0, 1]", "[0]")
                 .replace('["pure_pursuit", "stanley"]', '["stanley"]') + 'scenes = ["realistic"]\n')
    (run,) = load_spec(spec).runs()
    rec = sweep_runner.execute_run(run)
    assert rec["status"] == "ok", rec["error"]
    assert seen["scene"] == "realistic" and rec["metrics"]["completed"] is True
    assert rec["metrics"]["distance_m"] >= 12.0


@pytest.mark.slow
def test_ray_backend_runs_each_run_as_a_task(ray_local, tmp_path: Path) -> None:
    spec = _spec(tmp_path, GRID.replace('tracks = ["train-1", "train-2"]', 'tracks = ["train-2"]')
                 .replace('controllers = ["pure_pursuit", "stanley"]', 'controllers = ["stanley"]'))
    table = run_sweep(spec, out=tmp_path / "out", backend="ray", progress=False)
    assert table["backend"] == "ray" and table["runs"] == table["ok"] == 2
    assert {r["run"]["seed"] for r in table["records"]} == {0, 1}
    assert all(r["metrics"]["completed"] and r["metrics"]["track"] == "train-2" for r in table["records"])
    assert len(table["cells"]) == 1 and table["cells"][0]["runs"] == 2
