"""Oracle and shipped-DSUNet CNN-PP on a short real `collect` recording of track7 with agents (rendered by
PyBullet, labelled by the simulator): oracle sMAE Δ <= 3 cm, sMAE κ <= 0.002 1/m, Avail >= 99%; DSUNet sMAE Δ
<= 8 cm, sMAE κ <= 0.004 1/m, Avail(Δ) >= 95% (design §9 acceptance, small version; the full-size figures are
in docs/results.md). The 6 s stretch is the hard case: almost all of it on a R = 61 m
curve, with a lane change."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from bulletdrive.perception.evaluate import run_eval


@pytest.fixture(scope="module")
def track7_recording(tmp_path_factory) -> Path:
    from bulletdrive.data.collect import run_collect

    out = tmp_path_factory.mktemp("track7")
    return run_collect(("track7",), frames=60, out=out, seed=15, renderer="tiny", agents=6, progress=False,
                       frames_per_unit=60, frame_interval_s=0.1, split="test", contact_sheet=False)


@pytest.mark.slow
def test_oracle_on_track7(track7_recording: Path, tmp_path: Path) -> None:
    frames = [json.loads(line) for line in (track7_recording / "frames.jsonl").read_text().splitlines()]
    assert sum(abs(f["curvature_1pm"]) > 0.01 for f in frames) >= 50
    assert len({f["lane"] for f in frames}) == 2  # one lane change
    m = run_eval("oracle", track7_recording, out=tmp_path / "ev", progress=False, print_table=False)
    assert m["frames"] == 60 and m["track"] == "track7"
    assert m["mae_offset_m"] <= 0.03
    assert m["mae_curvature_1pm"] <= 0.002
    assert m["avail_offset_pct"] >= 99.0 and m["avail_curvature_pct"] >= 99.0
    assert m["mae_offset_roi_m"] == m["mae_offset_roi_m"] or m["avail_offset_roi_pct"] == 0.0


@pytest.mark.slow
def test_shipped_dsunet_on_track7(track7_recording: Path, tmp_path: Path) -> None:
    """The shipped DSUNet through the same pipeline on the same stretch: the issue's DSUNet-PP targets (sMAE Δ
    <= 8 cm, sMAE κ <= 0.004 1/m, Avail(Δ) >= 95 %; the full-size figures are in docs/results.md)."""
    m = run_eval("dsunet", track7_recording, out=tmp_path / "ev", progress=False, print_table=False)
    assert m["frames"] == 60
    assert m["mae_offset_m"] <= 0.08
    assert m["mae_curvature_1pm"] <= 0.004
    assert m["avail_offset_pct"] >= 95.0
