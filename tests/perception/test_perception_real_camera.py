"""``eval --camera`` on real labelled frames: the labelled ego pair gives Δ in metres through the camera preset;
the oracle (masks from the same labels) recovers it, so the geometry is consistent end to end."""
from __future__ import annotations

import math

import pytest

from bulletdrive.errors import BadInput
from bulletdrive.perception.evaluate import run_eval


def test_oracle_offset_error_on_the_labelled_clip_frame(real_data, tmp_path) -> None:
    m = run_eval("oracle", real_data / "tusimple_clip_0313", out=tmp_path / "ev", camera="tusimple",
                 progress=False, print_table=False)
    assert m["frames"] == 1 and m["ground_truth"] is True and m["camera"]["spec"] == "tusimple"
    assert math.isfinite(m["mae_offset_m"]) and m["mae_offset_m"] < 0.05  # measured 0.001 m


def test_camera_of_another_aspect_is_refused(real_data, tmp_path) -> None:
    with pytest.raises(BadInput, match="cannot describe"):
        run_eval("oracle", real_data / "culane_night", out=tmp_path / "ev", camera="tusimple", progress=False,
                 print_table=False)
