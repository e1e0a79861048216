"""The real comma2k19 ROS 2 log (../shared/data/real) replays to completion: camera topic found by the
profile, its PNG frame decoded (identical to the segment's preview.png) and processed, CAN speed and
steering reported, and "no ground truth" stated rather than an error."""

from __future__ import annotations

import json

import cv2
import numpy as np

from bulletdrive.cli import main
from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.replay import run_replay

from .conftest import ThresholdSegmenter

LOG = "mcap/comma2k19_rav4_seg40_ros2.mcap"


def test_comma2k19_replays_to_completion(real_data, tmp_path) -> None:
    seen = []

    class Spy(Perception):
        def process(self, rgb, t=float("nan"), gt_mask=None, odometry=None):
            seen.append(rgb)
            return super().process(rgb, t, odometry=odometry)

    m = run_replay(
        real_data / LOG,
        out=tmp_path,
        progress=False,
        perception_factory=lambda cam: Spy(cam, ThresholdSegmenter(cam)),
    )
    assert m["complete"] and m["frames"] == 1 and m["profile"] == "comma2k19"
    assert m["camera_topic"] == "/camera/road/compressed" and m["camera_source"] == "profile comma2k19"
    preview = cv2.cvtColor(cv2.imread(str(real_data / "comma2k19_seg40" / "preview.png")), cv2.COLOR_BGR2RGB)
    assert len(seen) == 1 and seen[0].shape == (874, 1164, 3)
    # decoded bit-identical; the profile blacks out the RAV4's hood (rows >= 618) before perception
    np.testing.assert_array_equal(seen[0][:618], preview[:618])
    assert seen[0][618:].max() == 0
    assert m["ground_truth"] is False and m["mae_offset_m"] is None and m["mae_curvature_1pm"] is None
    assert "no ground truth" in m["ground_truth_note"]
    assert m["speed"]["topic"] == "/vehicle/speed_mps" and m["speed"]["count"] == 4974
    assert 5.0 < m["speed"]["mean"] < 25.0
    assert m["steering"]["topic"] == "/vehicle/steering_angle_deg" and m["steering"]["count"] == 4974
    # steering-wheel degrees -> road-wheel radians: |angle| stays well under 1 degree of road wheel here
    assert abs(m["steering"]["max"]) < 0.02
    rows = (tmp_path / "frames.csv").read_text().splitlines()
    assert len(rows) == 2
    assert json.loads((tmp_path / "metrics.json").read_text())["mae_offset_m"] is None


def test_comma2k19_cli_with_a_model_file(real_data, tmp_path, capsys, tiny_checkpoint) -> None:
    code = main(
        ["replay", str(real_data / LOG), "--model", str(tiny_checkpoint), "--out", str(tmp_path), "--quiet"]
    )
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "no ground truth in this log" in cap.err
    assert (
        "speed: /vehicle/speed_mps (4974 samples" in cap.err
        and "steering: /vehicle/steering_angle_deg" in cap.err
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["frames"] == 1 and m["model"] == str(tiny_checkpoint) and m["cnn_ms_median"] > 0
    code = main(
        [
            "replay",
            str(real_data / LOG),
            "--model",
            str(tiny_checkpoint),
            "--out",
            str(tmp_path / "j"),
            "--quiet",
            "--json",
            "--no-annotate",
            "--controller",
            "none",
        ]
    )
    cap = capsys.readouterr()
    js = json.loads(cap.out)
    assert code == 0 and js["frames"] == 1 and js["mae_offset_m"] is None and js["ground_truth"] is False
    assert js == json.loads((tmp_path / "j" / "metrics.json").read_text())
    assert not (tmp_path / "j" / "annotated.mcap").exists()


def test_comma2k19_info(real_data, capsys) -> None:
    assert main(["replay", "--info", str(real_data / LOG)]) == 0
    out = capsys.readouterr().out
    assert "/camera/road/compressed" in out and "sensor_msgs/msg/CompressedImage" in out
    assert "19184 messages" in out and "(60.030 s)" in out
