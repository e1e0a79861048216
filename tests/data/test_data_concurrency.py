"""Collections that share a machine: an exclusive lock on ``--out`` (two collections racing on one folder:
exactly one proceeds, the other exits 2 with one line and writes nothing), workers that die with their
parent (``kill -9`` of the parent leaves no process behind within 5 s), and a config that cannot loop
forever (``frames_per_unit = 0`` refused by the library itself)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from bulletdrive.cli import main
from bulletdrive.concurrency import locked_output
from bulletdrive.data.collect import CollectConfig, plan_units, run_collect
from bulletdrive.errors import BadInput

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
TINY = ["--tracks", "train-2", "--frames", "2", "--resolution", "64x48", "--agents", "0", "--frames-per-unit",
        "1", "--renderer", "tiny", "--quiet"]


@pytest.mark.parametrize("field, value", [("frames_per_unit", 0), ("frames_per_unit", -5), ("frames", 0),
                                          ("width", 0), ("frame_interval_s", 0.0),
                                          ("frame_interval_s", float("nan")), ("agents", -1)])
def test_config_refuses_values_that_make_no_dataset(field: str, value: object) -> None:
    with pytest.raises(BadInput, match=field):
        CollectConfig(**{"tracks": ("train-1",), "frames": 10, field: value})


@pytest.mark.timeout(30)
def test_library_call_with_zero_frames_per_unit_fails_at_once(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="--frames-per-unit"):
        run_collect(tracks="train-1", frames=4, out=tmp_path / "ds", frames_per_unit=0, progress=False)
    assert not (tmp_path / "ds").exists()
    assert [u.n_frames for u in plan_units(CollectConfig(tracks=("a",), frames=3, frames_per_unit=2))] == [2, 1]


def test_a_locked_out_folder_is_refused_and_left_alone(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ds"
    with locked_output(out, "collection"):
        (out / "marker").write_text("the other run's")
        rc = main(["collect", *TINY, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "another collection is writing to this folder" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["marker"]


def test_the_lock_goes_with_the_run(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    with locked_output(out, "sweep"):
        with pytest.raises(BadInput, match="another sweep"):
            with locked_output(out, "sweep"):
                pass
    with locked_output(out, "sweep"):  # released at the end of the block
        pass
    with pytest.raises(BadInput, match="exists and is not a folder"):
        (tmp_path / "file").write_text("x")
        with locked_output(tmp_path / "file", "sweep"):
            pass
    fresh = tmp_path / "fresh"
    with pytest.raises(BadInput):
        with locked_output(fresh, "sweep"):
            raise BadInput("refused after the folder was made")
    assert not fresh.exists()  # made here, still empty: removed again


@pytest.mark.slow
def test_two_collections_racing_on_one_folder(tmp_path: Path) -> None:
    for trial in range(3):
        out = tmp_path / f"race{trial}"
        procs = [subprocess.Popen([sys.executable, "-m", "bulletdrive", "collect", *TINY, "--seed", str(seed),
                                   "--out", str(out)], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for seed in (1, 2)]
        res = [(p.wait(timeout=240), p.stderr.read().decode()) for p in procs]
        codes = sorted(rc for rc, _ in res)
        assert codes == [0, 2], res
        winner = [seed for seed, (rc, _) in zip((1, 2), res) if rc == 0][0]
        loser_err = [ln for ln in [err for rc, err in res if rc == 2][0].strip().splitlines()
                     if not ln.startswith("pybullet build time")]  # PyBullet's own banner at import
        assert len(loser_err) == 1 and loser_err[0].startswith("bulletdrive collect: error: --out"), loser_err
        assert ("another collection is writing" in loser_err[0]) or ("holds a different dataset" in loser_err[0])
        # what is there is the winner's dataset, whole: nothing of the loser's seed
        assert json.loads((out / "dataset.json").read_text())["seed"] == winner
        assert json.loads((out / ".collect" / "identity.json").read_text())["config"]["seed"] == winner
        assert len((out / "frames.jsonl").read_text().splitlines()) == 2
        assert not list(out.rglob("*.tmp"))


@pytest.mark.slow
def test_kill_9_of_the_parent_leaves_no_worker_behind(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "bulletdrive", "collect", "--tracks", "train-1,train-2", "--frames", "40",
           "--resolution", "64x48", "--agents", "0", "--frames-per-unit", "1", "--renderer", "tiny",
           "--workers", "2", "--quiet", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    units = out / ".collect" / "units"
    deadline = time.time() + 180
    while time.time() < deadline and not (units.is_dir() and any(units.iterdir())):
        time.sleep(0.05)
    assert proc.poll() is None, "the collection ended before it could be killed"
    family = parent.children(recursive=True)
    assert len([p for p in family if "spawn_main" in " ".join(p.cmdline())]) >= 2, family
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    t0 = time.time()
    alive = family
    while time.time() - t0 < 5.0:
        alive = [p for p in family if _alive(p)]
        if not alive:
            break
        time.sleep(0.05)
    assert not alive, f"still running {time.time() - t0:.1f} s after kill -9: {alive}"


def _alive(p: psutil.Process) -> bool:
    try:
        return p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False
