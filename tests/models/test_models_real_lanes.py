"""eval-seg on real labelled frames: the documented pixel figure reproduces (clip 0313's labelled frame, the
shipped DSUNet r9 in float16: F1 0.190 with the 5 px rule; the plain-sim weights before it: 0.141), the lane
metrics and paint-width pixel metrics are reported, the contact sheet is written, and CULane folders are
scored with the CULane metric."""
from __future__ import annotations

import math

import cv2
import pytest

from bulletdrive.errors import BadInput
from bulletdrive.models.evaluation import run_eval_seg


@pytest.mark.slow
def test_tusimple_clip_lane_metrics_and_sheet(real_data, tmp_path) -> None:
    sheet = tmp_path / "sheet.png"
    res = run_eval_seg("dsunet", real_data / "tusimple_clip_0313", camera="tusimple", contact_sheet=sheet,
                       progress=False)
    assert res["frames"] == 1 and abs(res["f1"] - 0.1896) < 0.0015  # the 5 px rule at 720 rows
    lanes = res["lanes"]
    t = lanes["tusimple"]
    assert t["frames"] == 1 and 0.0 <= t["accuracy"] <= 1.0 and t["fp"] in (0.0, 0.5, 1.0)
    assert lanes["culane"]["tp"] + lanes["culane"]["fn"] == 2  # the labelled ego pair
    pw = lanes["paint_width"]
    assert pw["rule"].startswith("0.15 m") and pw["frames"] == 1
    assert pw["tp"] + pw["fn"] > res["tp"] + res["fn"]  # projected paint is wider than 5 px near the car
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape[1] >= 480


def test_culane_folder(real_data) -> None:
    res = run_eval_seg("dsunet", real_data / "culane_night", max_frames=2, progress=False)
    assert res["frames"] == 2 and res["resolution"] == [1640, 590]
    lanes = res["lanes"]
    assert lanes["tusimple"]["frames"] == 0 and math.isnan(lanes["tusimple"]["accuracy"])
    c = lanes["culane"]
    assert c["tp"] + c["fn"] == 4 and c["width_px"] == 30
    assert lanes["paint_width"]["rule"].startswith("0.15/3.7")


def test_bad_contact_sheet_and_camera(real_data, tmp_path) -> None:
    with pytest.raises(BadInput, match="contact-sheet"):
        run_eval_seg("dsunet", real_data / "culane_night", contact_sheet=tmp_path / "x.jpg", progress=False)
    with pytest.raises(BadInput, match="cannot describe"):
        run_eval_seg("dsunet", real_data / "culane_night", camera="tusimple", max_frames=1, progress=False)


def test_our_tusimple_export_is_scored_like_tusimple(tmp_path) -> None:
    """A ``--format tusimple`` export's label file goes through the same TuSimple / CULane scoring as the real
    folders (its folder opens as the native dataset, scored on pixels only); a JSON that is no TuSimple label
    file is refused with one line."""
    from bulletdrive.data.collect import run_collect

    out = tmp_path / "ts"
    run_collect(out=out, tracks="train-7", frames=3, camera="tusimple", resolution=(320, 180), agents=0,
                format="tusimple", frames_per_unit=3, seed=3, progress=False)
    res = run_eval_seg("dsunet", out / "label_data.json", camera="tusimple", progress=False)
    t = res["lanes"]["tusimple"]
    assert res["frames"] == 3 and t["frames"] == 3 and 0.0 <= t["accuracy"] <= 1.0
    assert "lanes" not in run_eval_seg("dsunet", out, progress=False)
    bad = tmp_path / "other.json"
    bad.write_text('{"a": 1}\n')
    with pytest.raises(BadInput, match="lanes"):
        run_eval_seg("dsunet", bad, progress=False)
