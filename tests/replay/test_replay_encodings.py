"""Every supported camera encoding: a small log is written, its camera topic found by schema, every frame
decoded (exactly for lossless encodings) and processed in log-time order."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera

from .conftest import ENCODINGS


@pytest.mark.parametrize("kind", ENCODINGS)
def test_replay_each_encoding(tmp_path, kind, make_road, write_log, recording_perception) -> None:
    cam = Camera(width=160, height=120)
    frames = [make_road(cam, 0.1 * i, 0.0, 0.0, seed=i) for i in range(3)]
    log = tmp_path / f"{kind}.mcap"
    # written out of order: replay must sort by log time
    write_log(log, frames, kind, times_s=[0.2, 0.0, 0.1])
    m = run_replay(
        log, out=tmp_path / "out", controller=None, perception_factory=recording_perception, progress=False
    )
    assert m["frames"] == 3 and m["complete"] and m["camera_topic"] == "/cam/image"
    assert m["ground_truth"] is False and m["mae_offset_m"] is None
    p = recording_perception.made[0]
    assert p.times == pytest.approx([0.0, 0.1, 0.2])
    expect = [frames[1], frames[2], frames[0]]
    for got, want in zip(p.seen, expect):
        assert got.shape == (120, 160, 3) and got.dtype == np.uint8
        if kind == "ros2-mono8":
            want = np.repeat(cv2.cvtColor(want, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)
        if kind == "ros2-jpeg":
            assert np.abs(got.astype(int) - want).mean() < 3.0
        else:
            np.testing.assert_array_equal(got, want)
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert saved["frames"] == 3 and saved["mae_offset_m"] is None
    rows = (tmp_path / "out" / "frames.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("index,log_time_ns,t_s")


def test_camera_topic_choice_and_default_camera(tmp_path, make_road, write_log, recording_perception) -> None:
    cam = Camera(width=160, height=120)
    log = tmp_path / "a.mcap"
    write_log(log, [make_road(cam, 0.0, 0.0, 0.0)], "ros2-png", topic="/front")
    m = run_replay(
        log, camera_topic="/front", controller=None, perception_factory=recording_perception, progress=False
    )
    assert m["camera_topic"] == "/front" and m["camera_source"].startswith("default camera")
    used = recording_perception.made[0].camera
    assert (used.width, used.height) == (160, 120)
    assert used.cx == pytest.approx(79.5) and used.cy == pytest.approx(59.5)


def test_unindexed_log_is_read_as_a_stream(tmp_path, make_road, recording_perception) -> None:
    """A valid MCAP without chunks, index or statistics (as a simple streaming writer makes it)."""
    from mcap.writer import IndexType, Writer

    from bulletdrive.replay import ros2_schemas as rs
    from bulletdrive.replay.images import encode_rgb
    from bulletdrive.replay.reader import McapLog

    cam = Camera(width=96, height=64)
    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(
            f, use_chunking=False, index_types=IndexType.NONE, use_statistics=False, use_summary_offsets=False
        )
        w.start(profile="ros2", library="test")
        cid = w.register_channel(
            "/cam",
            "cdr",
            w.register_schema(rs.COMPRESSED_IMAGE, "ros2msg", rs.schema_text(rs.COMPRESSED_IMAGE).encode()),
        )
        for i in (2, 0, 1):  # out of order on purpose
            rgb = make_road(cam, 0.0, 0.0, 0.0, seed=i)
            data = rs.encode(rs.COMPRESSED_IMAGE, 
                {"header": rs.header(0.1 * i, "c"), "format": "png", "data": encode_rgb(rgb, "png")}
            )
            w.add_message(cid, log_time=i * 100_000_000, data=data, publish_time=0)
        w.finish()
    log = McapLog(path)
    assert not log.indexed and log.fault is None and log.topics["/cam"].count == 3
    m = run_replay(path, controller=None, progress=False, perception_factory=recording_perception)
    assert m["frames"] == 3 and m["complete"]
    assert recording_perception.made[0].times == pytest.approx([0.0, 0.1, 0.2])
