"""Replay of any log: the same simulated run written as MCAP, ROS 1 bag and ROS 2 bags (sqlite3 and mcap
storage, written with rosbags) replays to the same estimates (Δ within 1 mm per frame); the run recorded as
H.264 CompressedVideo, and as a plain H.264 MP4 with its camera file and --speed-mps, within 1 cm per frame;
corrupt videos, bags with missing topics and truncated bags exit 2 with one line."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from bulletdrive.cli import main
from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.replay.sources.bag import write_bag
from bulletdrive.sim.camera import Camera
from bulletdrive.types import VehicleState
from bulletdrive.video import VideoSink, probe

from .conftest import ThresholdSegmenter, road_frame, sequence

N = 12


def _replay(log, out, **kw) -> tuple[dict, np.ndarray]:
    m = run_replay(log, out=out, controller=None, progress=False,
                   perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)), **kw)
    with open(out / "frames.csv") as f:
        off = np.array([float(r["offset_m"]) if r["offset_m"] not in ("", "nan") else math.nan
                        for r in csv.DictReader(f)])
    return m, off


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One simulated run (frames through the camera model, ground truth, 20 m/s odometry) written as JPEG
    MCAP, H.264 CompressedVideo MCAP, ROS 1 bag, ROS 2 bags and a plain H.264 MP4 + camera TOML."""
    d = tmp_path_factory.mktemp("sources")
    cam = Camera(width=320, height=240)
    gts = sequence(N)
    frames = [road_frame(cam, g.offset_m, g.heading_rad, g.curvature_1pm, seed=i) for i, g in enumerate(gts)]
    sizes = {}
    for fmt in ("jpeg", "h264"):
        with McapRecorder(d / f"run_{fmt}.mcap", cam, image_format=fmt) as rec:
            rec.write_camera_info(0.0)
            for i, (g, rgb) in enumerate(zip(gts, frames)):
                t = 0.1 * i
                rec.write_image(t, rgb)
                rec.write_ground_truth(t, g)
                rec.write_vehicle(t, 20.0, 0.0)
                rec.write_odometry(t, VehicleState(x=2.0 * i, vx=20.0, t=t))
            sizes[fmt] = rec.image_bytes
    write_bag(d / "run_jpeg.mcap", d / "run.bag", "ros1")
    write_bag(d / "run_jpeg.mcap", d / "run_ros2_sqlite", "ros2", "sqlite3")
    write_bag(d / "run_jpeg.mcap", d / "run_ros2_mcap", "ros2", "mcap")
    with VideoSink(d / "run.mp4", fps=10) as sink:
        for rgb in frames:
            sink.write(rgb)
    from bulletdrive.cameras import write_camera_file

    write_camera_file(d / "camera.toml", cam, name="sources-test")
    ref_m, ref = _replay(d / "run_jpeg.mcap", d / "out_mcap")
    assert np.isfinite(ref).sum() >= N - 2 and ref_m["complete"]  # the pipeline really measured something
    lf = ref_m["label_free"]  # a clean 3.6 m lane: the label-free figures say the replay is trustworthy
    assert lf["ego_lane_pct"] >= 90 and lf["lane_width_m_median"] == pytest.approx(3.6, abs=0.15)
    assert lf["lane_width_within_pct"] == 100.0 and lf["offset_jitter_m_p95"] < 0.1
    return d, cam, ref, sizes


@pytest.mark.parametrize("bag", ["run.bag", "run_ros2_sqlite", "run_ros2_mcap"])
def test_bags_replay_to_the_same_estimates(run, bag) -> None:
    d, _, ref, _ = run
    m, off = _replay(d / bag, d / f"out_{bag}")
    assert m["frames"] == N and m["complete"] and m["ground_truth"]
    assert m["profile"] == "bulletdrive" and m["odometry_frames"] == N - 1
    np.testing.assert_allclose(off, ref, atol=1e-3, equal_nan=True)


def test_compressed_video_recording_replays_within_1cm(run) -> None:
    d, _, ref, sizes = run
    m, off = _replay(d / "run_h264.mcap", d / "out_h264")
    assert m["camera_schema"] == "foxglove_msgs/msg/CompressedVideo" and m["frames"] == N
    np.testing.assert_allclose(off, ref, atol=0.01, equal_nan=True)
    assert sizes["h264"] < sizes["jpeg"], sizes  # inter-frame coding beats per-frame JPEG q95


def test_plain_mp4_with_camera_file_replays_within_1cm(run, capsys) -> None:
    d, cam, ref, _ = run
    info = probe(d / "run.mp4")
    assert (info["codec"], info["pix_fmt"], info["frames"]) == ("h264", "yuv420p", N)
    m, off = _replay(d / "run.mp4", d / "out_mp4", camera=_cli_camera(d / "camera.toml"), speed_mps=20.0)
    assert m["profile"] == "video" and m["frames"] == N and m["odometry_frames"] == N - 1
    np.testing.assert_allclose(off, ref, atol=0.01, equal_nan=True)
    # the CLI: the camera TOML and --speed-mps
    code = main(["replay", str(d / "run.mp4"), "--camera", str(d / "camera.toml"), "--speed-mps", "20",
                 "--model", "oracle", "--out", str(d / "cli")])
    assert code == 2 and "oracle" in capsys.readouterr().err  # (no CNN in tests: the oracle is refused)


def _cli_camera(path):
    from bulletdrive.replay.commands import _load_camera

    return _load_camera(str(path))  # what --camera FILE gives


def test_camera_toml_is_the_camera(run) -> None:
    d, cam, _, _ = run
    got = _cli_camera(d / "camera.toml")
    np.testing.assert_allclose(got.K, cam.K)
    assert got.mount == cam.mount


def _one_line(err: str) -> str:
    lines = [ln.split("\r")[-1] for ln in err.split("\n")]
    lines = [ln for ln in lines if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_bad_videos_and_bags_exit_2_with_one_line(run, tmp_path, capsys) -> None:
    d, _, _, _ = run
    cases = []
    (tmp_path / "noise.mp4").write_bytes(np.random.default_rng(0).bytes(20000))
    cases.append((tmp_path / "noise.mp4", "not a readable video"))
    data = (d / "run.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    cases.append((tmp_path / "cut.mp4", "video"))
    (tmp_path / "empty.mkv").write_bytes(b"")
    cases.append((tmp_path / "empty.mkv", "empty file"))
    bag = (d / "run.bag").read_bytes()
    (tmp_path / "cut.bag").write_bytes(bag[: len(bag) // 2])
    cases.append((tmp_path / "cut.bag", "cannot read the bag"))
    sq = tmp_path / "cut_sqlite"
    sq.mkdir()
    for f in (d / "run_ros2_sqlite").iterdir():
        b = f.read_bytes()
        (sq / f.name).write_bytes(b[: len(b) // 3] if f.suffix == ".db3" else b)
    cases.append((sq, "bag"))
    (tmp_path / "nometa").mkdir()
    cases.append((tmp_path / "nometa", "without metadata.yaml"))
    for path, words in cases:
        code = main(["replay", str(path), "--out", str(tmp_path / f"o_{path.name}"), "--quiet"])
        line = _one_line(capsys.readouterr().err)
        assert code == 2 and words in line and str(path) in line, (path, line)


def test_bag_without_camera_topic_exits_2_naming_its_topics(tmp_path, capsys) -> None:
    with McapRecorder(tmp_path / "v.mcap", Camera()) as rec:
        for i in range(3):
            rec.write_vehicle(0.1 * i, 12.0, 0.0)
    write_bag(tmp_path / "v.mcap", tmp_path / "v.bag", "ros1")
    code = main(["replay", str(tmp_path / "v.bag"), "--out", str(tmp_path / "o")])
    line = _one_line(capsys.readouterr().err)
    assert code == 2 and "no camera image topic" in line and "/vehicle/speed_mps [std_msgs/msg/Float64/ros1, 3]" in line
    assert not (tmp_path / "o").exists()
    assert main(["replay", "--info", str(tmp_path / "v.bag"), "--json"]) == 0
    assert '"/vehicle/steering_rad"' in capsys.readouterr().out
