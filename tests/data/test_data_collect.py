"""``bulletdrive collect``: determinism (reruns, worker counts), exact ground truth in the records,
interruption + resume, and bad input (exit 2, one line, nothing overwritten)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from bulletdrive.cli import main
from bulletdrive.data import collect as collect_mod
from bulletdrive.data.collect import CollectConfig, plan_units
from bulletdrive.data.dataset import open_dataset
from tests.data.conftest import SMALL, collect_small


def small_argv(seed: int = SMALL["seed"]) -> list[str]:
    """The CLI arguments of the SMALL configuration (``seed`` replaced)."""
    w, h = SMALL["resolution"]
    return ["--tracks", SMALL["tracks"], "--frames", str(SMALL["frames"]), "--resolution", f"{w}x{h}",
            "--agents", str(SMALL["agents"]), "--frames-per-unit", str(SMALL["frames_per_unit"]),
            "--renderer", SMALL["renderer"], "--seed", str(seed)]


def _tree(root: Path) -> dict[str, bytes]:
    """Every dataset file (the run-log in .collect/last_run.json excluded) -> bytes."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "last_run.json"
    }


def test_dataset_layout_and_records(small_dataset: Path) -> None:
    meta = json.loads((small_dataset / "dataset.json").read_text())
    assert meta["format"] == "bulletdrive-lanes" and meta["frames"] == 8 and meta["renderer"] == "egl"
    assert meta["camera"]["width"] == 160 and meta["split"] == {"train": 8}
    lines = (small_dataset / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 8
    recs = [json.loads(x) for x in lines]
    assert [r["id"] for r in recs] == list(range(8))
    assert [r["track"] for r in recs] == ["train-1"] * 4 + ["train-2"] * 4
    for r in recs:
        for key in (
            "t",
            "s",
            "lane",
            "offset_m",
            "heading_rad",
            "curvature_1pm",
            "lane_width_m",
            "speed_mps",
            "steer_rad",
            "pose",
            "tusimple",
            "files",
            "randomization",
            "camera_mount",
        ):
            assert key in r, key
        for f in r["files"].values():
            assert (small_dataset / f).is_file()
        assert r["tusimple"]["h_samples"] == meta["h_samples"]
        assert all(len(lane) == len(meta["h_samples"]) for lane in r["tusimple"]["lanes"])
    assert (small_dataset / "contact_sheet.png").stat().st_size > 1000
    # Domain randomisation differs between units and frames and is recorded.
    assert len({r["randomization"]["asphalt_tone"] for r in recs}) == 4
    assert len({r["randomization"]["lighting"]["ambient"] for r in recs}) == 8
    assert len({r["camera_mount"]["pitch_rad"] for r in recs}) == 8


def test_ground_truth_equals_track_frenet(small_dataset: Path) -> None:
    from bulletdrive.track import load_track

    data = open_dataset(small_dataset)
    tracks = {n: load_track(n) for n in ("train-1", "train-2")}
    for i in range(len(data)):
        gt = data.ground_truth(i)
        tr = tracks[gt["track"]]
        s, d = tr.frenet(np.array([[gt["pose"]["x"], gt["pose"]["y"]]]))
        assert abs(gt["offset_m"] - (d[0] - tr.lane_center_d(gt["lane"]))) < 1e-3
        assert abs((gt["s"] - s[0] + tr.length_m / 2) % tr.length_m - tr.length_m / 2) < 1e-3
        assert gt["curvature_1pm"] == pytest.approx(
            float(tr.curvature_at(s[0], tr.lane_center_d(gt["lane"]))), abs=1e-9
        )
        assert gt["lane_width_m"] == tr.lane_width_m
        # The ego mask holds the ego lines only: ids 1/2 of the lanes image.
        lanes, mask = data.lanes(i), data.mask(i)
        assert np.array_equal(mask, ((lanes == 1) | (lanes == 2)).astype(np.uint8))


@pytest.mark.slow
def test_reruns_and_worker_counts_are_byte_identical(small_dataset: Path, tmp_path: Path) -> None:
    again = collect_small(tmp_path / "again")
    two = collect_small(tmp_path / "two", workers=2)
    ref = _tree(small_dataset)
    assert _tree(again) == ref
    assert _tree(two) == ref
    # Rerunning a finished collection changes nothing.
    collect_small(tmp_path / "again")
    assert _tree(tmp_path / "again") == ref


def test_units_are_fixed_by_the_config() -> None:
    cfg = CollectConfig(tracks=("a", "b", "c"), frames=10, frames_per_unit=3)
    units = plan_units(cfg)
    # 10 frames over 3 tracks: 4 + 3 + 3, cut into units of at most 3 consecutive ids.
    assert [(u.track, u.first_id, u.n_frames, u.chunk) for u in units] == [
        ("a", 0, 3, 0),
        ("a", 3, 1, 1),
        ("b", 4, 3, 0),
        ("c", 7, 3, 0),
    ]
    assert [u.index for u in units] == [0, 1, 2, 3]


Interrupt = namedtuple("Interrupt", "sig workers")


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [Interrupt(signal.SIGINT, 1), Interrupt(signal.SIGTERM, 2)],
    ids=["sigint-1-worker", "sigterm-2-workers"],
)
def test_interrupt_and_rerun_gives_exactly_n_frames(
    case: Interrupt, small_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "bulletdrive",
        "collect",
        *small_argv(),
        "--out",
        str(out),
        "--workers",
        str(case.workers),
        "--quiet",
    ]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    units = out / ".collect" / "units"
    deadline = time.time() + 120
    while time.time() < deadline and not (units.is_dir() and any(units.iterdir())):
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(case.sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    assert not (out / "frames.jsonl").exists()
    n_units_done = len(list(units.iterdir()))
    assert 1 <= n_units_done < 4  # stopped part-way: some units finished, not all
    rerun = subprocess.run(cmd, env=env, capture_output=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr.decode()
    recs = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert [r["id"] for r in recs] == list(range(SMALL["frames"]))
    assert not list(out.rglob("*.tmp"))
    data = open_dataset(out)
    for i in range(len(data)):
        assert data.image(i).shape == (120, 160, 3) and data.mask(i).shape == (120, 160)
    assert _tree(out) == _tree(small_dataset)


# ---------------------------------------------------------------------------------------------- bad input
def _cli(args: list[str], capsys) -> tuple[int, str]:
    code = main(["collect", *args])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err[-1] if err else ""


BASE = ["--frames", "4", "--resolution", "160x120", "--quiet", "--renderer", "tiny"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--tracks", "train-1,nowhere-9"], "nowhere-9"),
        (["--tracks", "train-1", "--resolution", "640x"], "--resolution"),
        (["--tracks", "train-1", "--resolution", "8x8"], "--resolution"),
        (["--tracks", "train-1", "--frames", "0"], "--frames"),
        (["--tracks", "train-1", "--workers", "0"], "--workers"),
        (["--tracks", "train-2", "--agents", "400"], "--agents 400"),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(args, message, tmp_path: Path, capsys) -> None:
    out = tmp_path / "ds"
    code, line = _cli([*BASE, "--out", str(out), *args], capsys)
    assert code == 2 and message in line and line.startswith("bulletdrive collect: error:")
    assert not out.exists()


def test_folder_with_a_different_dataset_is_refused(small_dataset: Path, capsys) -> None:
    before = _tree(small_dataset)
    code, line = _cli(
        [*small_argv(seed=8), "--quiet", "--out", str(small_dataset)],
        capsys,
    )
    assert code == 2 and "different dataset" in line
    assert _tree(small_dataset) == before


def test_unrelated_non_empty_folder_is_refused(tmp_path: Path, capsys) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    code, line = _cli([*BASE, "--tracks", "train-1", "--out", str(tmp_path)], capsys)
    assert code == 2 and "not empty" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_no_disk_space_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(collect_mod.shutil, "disk_usage", lambda _p: usage(10**9, 10**9 - 1000, 1000))
    out = tmp_path / "ds"
    code, line = _cli([*BASE, "--tracks", "train-1", "--out", str(out)], capsys)
    assert code == 2 and "disk space" in line
    assert not out.exists()


def test_estimate_scales_with_frames_and_resolution() -> None:
    a = collect_mod.estimate_bytes(CollectConfig(tracks=("x",), frames=100))
    b = collect_mod.estimate_bytes(CollectConfig(tracks=("x",), frames=200))
    c = collect_mod.estimate_bytes(CollectConfig(tracks=("x",), frames=100, width=320, height=240))
    assert b > 1.9 * (a - 1_000_000) and c < a / 3


def test_cli_json_summary_on_a_finished_dataset(small_dataset: Path, capsys) -> None:
    """Rerunning the same command on a finished dataset produces nothing new and reports it as JSON."""
    before = _tree(small_dataset)
    code = main(
        [
            "collect",
            *small_argv(),
            "--out",
            str(small_dataset),
            "--quiet",
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 8 and summary["produced"] == 0 and summary["renderer"] == "egl"
    assert _tree(small_dataset) == before

