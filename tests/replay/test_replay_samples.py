"""The sample logs shipped in replay/ (replay/SAMPLES.md) open and replay from a fresh clone: the comma2k19
ROS 2 MCAP and the Udacity H.264 CompressedVideo MCAP with its calibrated CameraInfo."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from bulletdrive.cli import main
from bulletdrive.replay.replay import run_replay
from bulletdrive.replay.sources import open_log
from bulletdrive.resources import resource_dir

SAMPLES = resource_dir("replay")


def test_samples_are_listed_with_licences() -> None:
    text = (SAMPLES / "SAMPLES.md").read_text()
    for name in ("comma2k19_rav4_seg40.mcap", "udacity_p4_seg0_3s.mcap"):
        assert (SAMPLES / name).is_file() and name in text
        assert (SAMPLES / name).stat().st_size < 2_000_000
    assert text.count("MIT") >= 3


def test_udacity_sample_replays_from_its_compressed_video(fake_perception, tmp_path) -> None:
    log = open_log(SAMPLES / "udacity_p4_seg0_3s.mcap")
    topics = {c.topic: c for c in log.channels.values()}
    assert topics["/camera/front/video"].schema_name == "foxglove_msgs/msg/CompressedVideo"
    assert topics["/camera/front/video"].count == 75
    m = run_replay(SAMPLES / "udacity_p4_seg0_3s.mcap", out=tmp_path / "u", perception_factory=fake_perception,
                   controller=None, progress=False)
    assert m["frames"] == 75 and m["complete"] and m["frames_skipped"] == 0
    assert m["camera_source"] == "log metadata bulletdrive.camera"
    assert (tmp_path / "u" / "overlay.mp4").is_file() and (tmp_path / "u" / "report.html").is_file()


def test_sample_name_works_from_any_folder(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # no replay/ folder here: the shipped sample is found by name
    assert main(["replay", "--info", "replay/comma2k19_rav4_seg40.mcap", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["messages"] == 19184 and os.path.samefile(info["log"], SAMPLES / "comma2k19_rav4_seg40.mcap")
    info_ci = {t["topic"]: t for t in json.loads(_info(SAMPLES / "udacity_p4_seg0_3s.mcap", capsys))["topics"]}
    assert info_ci["/camera/front/camera_info"]["count"] == 1


def _info(path, capsys) -> str:
    assert main(["replay", "--info", str(path), "--json"]) == 0
    return capsys.readouterr().out


def test_udacity_camera_info_carries_the_calibration() -> None:
    from bulletdrive.replay.reader import make_decoder

    log = open_log(SAMPLES / "udacity_p4_seg0_3s.mcap")
    ch = log.topics["/camera/front/camera_info"]
    _, _, data = next(log.messages([ch.topic]))
    ci = make_decoder(ch)(data)
    assert ci["header"]["frame_id"] == "camera_front_optical" and (ci["width"], ci["height"]) == (1280, 720)
    assert ci["d"][0] == pytest.approx(-0.2467, abs=1e-3)
    np.testing.assert_allclose(np.asarray(ci["k"]).reshape(3, 3)[0, 0], 1156.46, atol=0.01)


def test_frames_outside_the_edit_list_are_not_frames_of_the_video(real_data, fake_perception, tmp_path) -> None:
    """segC_aviad.mp4's sample table lists 135 frames, its edit list shows 125 (FFmpeg demuxes the other 10 with
    the discard flag and decodes none of them): the log has 125 frames and replays whole, not as a corrupt log."""
    from bulletdrive.cameras import load_camera

    path = real_data / "udacity_p4" / "segC_aviad.mp4"
    assert open_log(path).topics["/video/image"].count == 125
    m = run_replay(path, out=tmp_path / "c", perception_factory=fake_perception, controller=None,
                   camera=load_camera("udacity"), annotate=False, progress=False)
    assert m["frames"] == 125 and m["complete"] and m["frames_skipped"] == 0


def test_real_udacity_video_opens_as_a_log(real_data, capsys) -> None:
    """The real dashcam piece (../shared/data/real/udacity_p4) is a log of 200 frames at 25 fps; --info says so."""
    path = real_data / "udacity_p4" / "seg0_0-8s_hortovanyi.mp4"
    log = open_log(path, speed_mps=25.0)
    img = log.topics["/video/image"]
    assert (img.count, log.width, log.height, log.codec) == (200, 1280, 720, "h264")
    assert (img.end_ns - img.start_ns) * 1e-9 == pytest.approx(199 / 25, abs=1e-6)
    assert log.topics["/video/odometry"].count == 200
    info = json.loads(_info(path, capsys))
    assert info["profile"] == "video" and info["messages"] == 200
