"""Bad logs exit 2 with one line naming what the log does contain; frames before a fault are kept as
``*.partial`` files beside a metrics.json that says ``complete: false`` (exit 1)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.writer import Writer

from bulletdrive.cli import main
from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera


def _run(argv, capsys) -> tuple[int, str, str]:
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line(err: str) -> str:
    # what a terminal shows: a progress bar redraws with \r and clears itself (leave=False)
    lines = [ln.split("\r")[-1] for ln in err.split("\n")]
    lines = [ln for ln in lines if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _vehicle_only_log(path) -> None:
    with McapRecorder(path, Camera()) as rec:
        for i in range(3):
            rec.write_vehicle(0.1 * i, 12.0, 0.0)


def test_empty_file(tmp_path, capsys) -> None:
    (tmp_path / "e.mcap").write_bytes(b"")
    code, _, err = _run(["replay", str(tmp_path / "e.mcap"), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "empty file (0 bytes)" in _one_line(err)
    assert not (tmp_path / "o").exists()


def test_random_bytes(tmp_path, capsys) -> None:
    (tmp_path / "r.mcap").write_bytes(np.random.default_rng(0).bytes(5000))
    for argv in (["replay", str(tmp_path / "r.mcap")], ["replay", "--info", str(tmp_path / "r.mcap")]):
        code, _, err = _run(argv, capsys)
        assert code == 2 and "not an MCAP log" in _one_line(err)


def test_missing_file(tmp_path, capsys) -> None:
    code, _, err = _run(["replay", str(tmp_path / "nope.mcap")], capsys)
    assert code == 2 and "no such file" in _one_line(err)


def test_no_image_topic_names_contents(tmp_path, capsys) -> None:
    _vehicle_only_log(tmp_path / "v.mcap")
    code, _, err = _run(["replay", str(tmp_path / "v.mcap"), "--out", str(tmp_path / "o")], capsys)
    line = _one_line(err)
    assert code == 2 and "no camera image topic" in line
    assert "/vehicle/speed_mps [std_msgs/msg/Float64/cdr, 3]" in line and "/vehicle/steering_rad" in line
    assert not (tmp_path / "o").exists()


def test_camera_topic_that_does_not_exist(tmp_path, capsys, make_road, write_log) -> None:
    write_log(
        tmp_path / "c.mcap", [make_road(Camera(width=64, height=48), 0, 0, 0)], "ros2-png", topic="/cam"
    )
    code, _, err = _run(["replay", str(tmp_path / "c.mcap"), "--camera-topic", "/front"], capsys)
    line = _one_line(err)
    assert (
        code == 2
        and "--camera-topic /front: no such topic" in line
        and "/cam [sensor_msgs/msg/CompressedImage" in line
    )
    code, _, err = _run(["replay", str(tmp_path / "c.mcap"), "--camera-topic", "/other/value"], capsys)
    assert code == 2 and "is not an image" in _one_line(err)


def _raw_log(path, encoding: str, message_encoding: str = "cdr") -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(rs.IMAGE, "ros2msg", rs.schema_text(rs.IMAGE).encode())
        cid = w.register_channel("/cam/raw", message_encoding, sid)
        data = rs.encode(rs.IMAGE, 
            {
                "header": rs.header(0.0, "c"),
                "height": 4,
                "width": 4,
                "encoding": encoding,
                "step": 6,
                "data": b"\x00" * 24,
            }
        )
        w.add_message(cid, log_time=0, data=data, publish_time=0)
        w.finish()


def test_unsupported_pixel_encoding(tmp_path, capsys) -> None:
    _raw_log(tmp_path / "u.mcap", "nv21")
    code, _, err = _run(["replay", str(tmp_path / "u.mcap"), "--out", str(tmp_path / "o")], capsys)
    line = _one_line(err)
    assert (
        code == 2
        and "unsupported raw image encoding 'nv21'" in line
        and "/cam/raw [sensor_msgs/msg/Image" in line
    )
    assert not (tmp_path / "o").exists()


def test_unsupported_message_encoding(tmp_path, capsys) -> None:
    _raw_log(tmp_path / "m.mcap", "rgb8", message_encoding="cbor")
    code, _, err = _run(["replay", str(tmp_path / "m.mcap")], capsys)
    assert code == 2 and "unsupported message encoding 'cbor'" in _one_line(err)


def test_log_cut_at_half_keeps_frames_before_the_fault(
    tmp_path, capsys, make_road, recording_perception
) -> None:
    cam = Camera(width=160, height=120)
    full = tmp_path / "full.mcap"
    with McapRecorder(full, cam, chunk_size=16 * 1024) as rec:
        for i in range(12):
            rec.write_image(0.1 * i, make_road(cam, 0.0, 0.0, 0.0, seed=i))
            rec.write_vehicle(0.1 * i, 20.0, 0.0)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])

    code, out, err = _run(["replay", "--info", str(cut), "--json"], capsys)
    info = json.loads(out)
    assert code == 0 and info["fault"] and not info["indexed"]
    n_readable = {t["topic"]: t["count"] for t in info["topics"]}["/camera/front/image/compressed"]
    assert 0 < n_readable < 12

    o = tmp_path / "o"
    with pytest.raises(WorkFailed) as exc:
        run_replay(cut, out=o, controller=None, progress=False, perception_factory=recording_perception)
    line = str(exc.value)
    assert "\n" not in line and "truncated or corrupt" in line
    assert f"the {n_readable} frames before it were written to {o}" in line
    assert "/camera/front/image/compressed [sensor_msgs/msg/CompressedImage/cdr" in line
    assert len(recording_perception.made[0].seen) == n_readable
    m = json.loads((o / "metrics.json").read_text())
    assert m["complete"] is False and m["frames"] == n_readable and "truncated" in m["error"]
    assert len((o / "frames.csv.partial").read_text().splitlines()) == n_readable + 1
    assert not (o / "frames.csv").exists() and not (o / "annotated.mcap").exists()
    from bulletdrive.replay.reader import McapLog

    assert McapLog(o / "annotated.mcap.partial").topics["/replay/overlay/compressed"].count == n_readable


def test_log_cut_at_half_through_the_cli(tmp_path, capsys, make_road, tiny_checkpoint) -> None:
    cam = Camera(width=160, height=120)
    full = tmp_path / "full.mcap"
    with McapRecorder(full, cam, chunk_size=16 * 1024) as rec:
        for i in range(12):
            rec.write_image(0.1 * i, make_road(cam, 0.0, 0.0, 0.0, seed=i))
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    o = tmp_path / "o"
    code, _, err = _run(
        ["replay", str(cut), "--model", str(tiny_checkpoint), "--out", str(o), "--controller", "none"], capsys
    )
    line = _one_line(err)
    assert code == 1 and line.startswith("bulletdrive replay: failed: ") and "truncated or corrupt" in line
    m = json.loads((o / "metrics.json").read_text())
    assert m["complete"] is False and 0 < m["frames"] < 12 and f"the {m['frames']} frames before it" in line
    assert len((o / "frames.csv.partial").read_text().splitlines()) == m["frames"] + 1


def test_corrupt_frame_is_skipped_and_counted(tmp_path, make_road, recording_perception) -> None:
    cam = Camera(width=64, height=48)
    path = tmp_path / "c.mcap"
    with McapRecorder(path, cam) as rec:
        rec.write_image(0.0, make_road(cam, 0, 0, 0))
        rec.write(
            rec.topics.image,
            rs.COMPRESSED_IMAGE,
            0.1,
            {"header": rs.header(0.1, "c"), "format": "jpeg", "data": b"garbage"},
        )
        rec.write_image(0.2, make_road(cam, 0, 0, 0))
    m = run_replay(path, controller=None, perception_factory=recording_perception, progress=False)
    assert m["frames"] == 2 and m["frames_skipped"] == 1 and "corrupt jpeg" in m["skipped"][0]


@pytest.mark.parametrize("where", [0.2, 1 / 3, 0.5, 0.7])
def test_corrupted_bytes_inside_the_log(tmp_path, make_road, recording_perception, where) -> None:
    """Garbage in the data section never escapes as a traceback: frames that decode are processed, the
    damage is either skipped frames (counted) or a fault (BadInput naming the contents, outputs kept)."""
    cam = Camera(width=160, height=120)
    full = tmp_path / "full.mcap"
    with McapRecorder(full, cam, chunk_size=16 * 1024) as rec:
        for i in range(12):
            rec.write_image(0.1 * i, make_road(cam, 0.0, 0.0, 0.0, seed=i))
            rec.write_vehicle(0.1 * i, 20.0, 0.0)
    data = bytearray(full.read_bytes())
    pos = int(len(data) * where)
    data[pos : pos + 200] = bytes(b ^ 0x5A for b in data[pos : pos + 200])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "o"
    try:
        m = run_replay(bad, out=out, controller=None, progress=False, perception_factory=recording_perception)
    except (BadInput, WorkFailed) as e:
        msg = str(e)
        assert "corrupt" in msg and "log contains" in msg and "\n" not in msg
        if (out / "metrics.json").exists():
            m = json.loads((out / "metrics.json").read_text())
            assert m["complete"] is False and m["frames"] == len(recording_perception.made[0].seen)
    else:
        assert m["frames"] + m["frames_skipped"] == 12 and m["frames_skipped"] > 0


def test_oracle_is_refused_before_anything_is_written(tmp_path, capsys) -> None:
    _vehicle_only_log(tmp_path / "v.mcap")
    code, _, err = _run(
        ["replay", str(tmp_path / "v.mcap"), "--model", "oracle", "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and "--model oracle: a log has no ground-truth lane masks" in _one_line(err)
    assert not (tmp_path / "o").exists()
