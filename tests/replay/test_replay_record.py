"""McapRecorder: every design §12 topic, readable by a generic MCAP reader with ROS 2 schemas; atomic file;
and a sim log made from a collected dataset."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from bulletdrive.cli import main
from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.foxglove import ros2_decoder
from bulletdrive.replay.from_dataset import record_dataset
from bulletdrive.replay.reader import McapLog
from bulletdrive.replay.record import McapRecorder
from bulletdrive.sim.camera import Camera, CameraMount
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleState

TOPICS = {
    "/camera/front/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/front/camera_info": "sensor_msgs/msg/CameraInfo",
    "/vehicle/odometry": "nav_msgs/msg/Odometry",
    "/vehicle/speed_mps": "std_msgs/msg/Float64",
    "/vehicle/steering_rad": "std_msgs/msg/Float64",
    "/ground_truth/lane": "bulletdrive_msgs/msg/LaneGroundTruth",
    "/perception/estimate": "bulletdrive_msgs/msg/PathEstimate",
    "/perception/lines": "foxglove_msgs/msg/SceneUpdate",
    "/camera/front/annotations": "foxglove_msgs/msg/ImageAnnotations",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}


def _decode_all(path):
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        for schema, ch, msg in reader.iter_messages(log_time_order=True):
            assert schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
            assert schema.name == TOPICS[ch.topic]
            decode = ros2_decoder(schema.name, schema.data.decode())  # from the log's own schema text
            out.setdefault(ch.topic, []).append((msg.log_time, decode(msg.data)))
    return out


def test_recorder_writes_every_topic(tmp_path) -> None:
    cam = Camera(width=320, height=240, mount=CameraMount(z_m=1.4, pitch_rad=0.1))
    path = tmp_path / "run.mcap"
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[:, 100:120] = 255
    rec = McapRecorder(path, cam, image_format="png")
    rec.write_camera_info(0.0)
    for i in range(3):
        t = 0.1 * i
        rec.write_image(t, rgb)
        rec.write_odometry(
            t, VehicleState(x=10.0 + i, y=-2.0, yaw=math.pi / 2, vx=15.0, vy=0.2, yaw_rate=0.05)
        )
        rec.write_vehicle(t, 15.0, -0.02)
        rec.write_ground_truth(
            t,
            LaneGroundTruth(
                s_m=5.0 * i, lane=1, offset_m=0.3, heading_rad=-0.01, curvature_1pm=0.004, lane_width_m=3.5
            ),
        )
        rec.write_estimate(t, PathEstimate.from_ground_truth(0.28, -0.012, 0.0041, t=t))
    assert not path.exists()  # written under a temporary name until close
    rec.close()
    assert path.exists() and not list(tmp_path.glob(".*tmp"))
    msgs = _decode_all(path)
    assert set(msgs) == set(TOPICS)
    assert [len(msgs[t]) for t in TOPICS] == [3, 1, 3, 3, 3, 3, 3, 3, 3, 3, 1]
    t_ns, img = msgs["/camera/front/image/compressed"][1]
    assert (
        t_ns == 100_000_000
        and img["format"] == "png"
        and img["header"]["stamp"] == {"sec": 0, "nanosec": 100_000_000}
    )
    from bulletdrive.replay.images import decode_compressed

    np.testing.assert_array_equal(decode_compressed(img["data"], "png"), rgb)
    info = msgs["/camera/front/camera_info"][0][1]
    assert (info["width"], info["height"]) == (320, 240)
    np.testing.assert_allclose(info["k"].reshape(3, 3), cam.K)
    np.testing.assert_allclose(info["p"].reshape(3, 4)[:, :3], cam.K)
    odo = msgs["/vehicle/odometry"][2][1]
    assert odo["pose"]["pose"]["position"]["x"] == 12.0
    q = odo["pose"]["pose"]["orientation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.pi / 2)
    assert odo["twist"]["twist"]["linear"]["y"] == 0.2 and odo["twist"]["twist"]["angular"]["z"] == 0.05
    assert msgs["/vehicle/steering_rad"][0][1]["data"] == -0.02
    gt = msgs["/ground_truth/lane"][2][1]
    assert (gt["lane"], gt["offset_m"], gt["curvature_1pm"], gt["lane_width_m"], gt["s_m"]) == (
        1,
        0.3,
        0.004,
        3.5,
        10.0,
    )
    est = msgs["/perception/estimate"][0][1]
    assert est["offset_m"] == 0.28 and est["valid"] and est["offset_source"] == "fit"
    assert est["center"][2] == pytest.approx(-0.28)
    # the exact camera model travels as metadata
    log = McapLog(path)
    from bulletdrive.replay.reader import camera_metadata

    assert Camera.from_dict(camera_metadata(log)) == cam


def test_recorder_abort_on_error_leaves_nothing(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError), McapRecorder(path, Camera()) as rec:
        rec.write_vehicle(0.0, 1.0, 0.0)
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_info_lists_topics_counts_and_times(tmp_path, capsys) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, Camera()) as rec:
        for i in range(4):
            rec.write_vehicle(1.0 + 0.5 * i, 10.0, 0.0)
    assert main(["replay", "--info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/vehicle/speed_mps"]["count"] == 4 and topics["/vehicle/speed_mps"]["schema"] == rs.FLOAT64
    assert topics["/vehicle/speed_mps"]["start_ns"] == 1_000_000_000
    assert topics["/vehicle/speed_mps"]["end_ns"] == 2_500_000_000
    assert info["duration_s"] == pytest.approx(1.5) and info["indexed"] and info["fault"] is None
    assert main(["replay", "--info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "/vehicle/steering_rad" in text and "std_msgs/msg/Float64" in text and "1.000..2.500" in text


class _TinyDataset:
    """The LaneDataset read interface (bulletdrive.data) over frames drawn in memory."""

    def __init__(self, camera, make_road, gts) -> None:
        self.camera = camera
        self.root = "memory"
        self._imgs = [
            make_road(camera, g.offset_m, g.heading_rad, g.curvature_1pm, seed=i) for i, g in enumerate(gts)
        ]
        self.frames = [
            {
                "id": i,
                "t": 0.1 * i,
                "s": g.s_m,
                "lane": g.lane,
                "offset_m": g.offset_m,
                "heading_rad": g.heading_rad,
                "curvature_1pm": g.curvature_1pm,
                "lane_width_m": g.lane_width_m,
                "speed_mps": 20.0,
                "steer_rad": 0.01,
                "pose": [2.0 * i, 0.0, 0.0, 0.0],
            }
            for i, g in enumerate(gts)
        ]

    def __len__(self) -> int:
        return len(self.frames)

    def image(self, i: int) -> np.ndarray:
        return self._imgs[i]


def test_record_dataset(tmp_path, make_road, gt_sequence) -> None:
    cam = Camera(width=320, height=240)
    ds = _TinyDataset(cam, make_road, gt_sequence(5))
    out = record_dataset(ds, tmp_path / "ds.mcap", progress=False)
    assert out["frames"] == 5
    msgs = _decode_all(tmp_path / "ds.mcap")
    assert (
        len(msgs["/camera/front/image/compressed"]) == 5
        and msgs["/camera/front/image/compressed"][0][1]["format"] == "jpeg"
    )
    assert [m["offset_m"] for _, m in msgs["/ground_truth/lane"]] == [f["offset_m"] for f in ds.frames]
    assert msgs["/vehicle/odometry"][4][1]["pose"]["pose"]["position"]["x"] == 8.0
    assert "/perception/estimate" not in msgs
