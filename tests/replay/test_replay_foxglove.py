"""Foxglove-ready recordings: a ``drive --record`` log and a replay's ``annotated.mcap`` decode completely with
the reference decoders (mcap_ros2), schema names are exact, the TF tree connects every frame id used, the
lane lines / ego lines / image annotations are right, and the shipped layouts name only recorded topics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from bulletdrive.replay.layout import foxglove_layout, layout_topics, shipped_layouts
from bulletdrive.replay.record import McapRecorder, Topics, image_annotations
from bulletdrive.resources import resource_dir
from bulletdrive.sim.camera import Camera, CameraMount
from bulletdrive.types import PathEstimate, VehicleState

DRIVE_SCHEMAS = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/camera/front/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/front/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/front/annotations": "foxglove_msgs/msg/ImageAnnotations",
    "/vehicle/odometry": "nav_msgs/msg/Odometry",
    "/vehicle/speed_mps": "std_msgs/msg/Float64",
    "/vehicle/steering_rad": "std_msgs/msg/Float64",
    "/ground_truth/lane": "bulletdrive_msgs/msg/LaneGroundTruth",
    "/ground_truth/lane_lines": "foxglove_msgs/msg/SceneUpdate",
    "/perception/estimate": "bulletdrive_msgs/msg/PathEstimate",
    "/perception/lines": "foxglove_msgs/msg/SceneUpdate",
}


def decode_all(path: Path) -> dict[str, list]:
    """topic -> [(schema name, log time, decoded message)] with mcap_ros2's decoder; every message."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        total = sum(reader.get_summary().statistics.channel_message_counts.values())
        for schema, ch, msg, dec in reader.iter_decoded_messages(log_time_order=True):
            assert schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
            out.setdefault(ch.topic, []).append((schema.name, msg.log_time, dec))
    assert sum(len(v) for v in out.values()) == total
    return out


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def tf_edges(msgs) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, 4x4 child -> parent) from /tf_static and the first /tf."""
    edges = {}
    for topic in ("/tf_static", "/tf"):
        for _, _, m in msgs.get(topic, [])[:1]:
            for tr in m.transforms:
                T = np.eye(4)
                T[:3, :3] = _quat_matrix(tr.transform.rotation)
                v = tr.transform.translation
                T[:3, 3] = (v.x, v.y, v.z)
                edges[tr.child_frame_id] = (tr.header.frame_id, T)
    return edges


def used_frames(msgs) -> set[str]:
    frames = set()
    for items in msgs.values():
        for _, _, m in items:
            if hasattr(m, "header"):
                frames.add(m.header.frame_id)
            if hasattr(m, "child_frame_id"):
                frames.add(m.child_frame_id)
            if hasattr(m, "frame_id"):
                frames.add(m.frame_id)
            for e in getattr(m, "entities", []):
                frames.add(e.frame_id)
            for tr in getattr(m, "transforms", []):
                frames.update((tr.header.frame_id, tr.child_frame_id))
    return frames


def assert_tree_connects(msgs, root: str = "world") -> None:
    edges = tf_edges(msgs)
    for frame in used_frames(msgs):
        f, seen = frame, set()
        while f != root:
            assert f in edges and f not in seen, f"frame {frame!r} is not connected to {root!r}: {edges.keys()}"
            seen.add(f)
            f = edges[f][0]


@pytest.fixture(scope="module")
def drive_log(tmp_path_factory):
    from bulletdrive.drive.runner import run_drive

    d = tmp_path_factory.mktemp("drive")
    m = run_drive(model="oracle", agents=0, distance_m=20.0, record=d / "run.mcap", video=d / "run.mp4",
                  progress=False)
    return d, m


def test_drive_record_decodes_completely_with_exact_schemas(drive_log) -> None:
    d, m = drive_log
    msgs = decode_all(d / "run.mcap")
    assert {t: items[0][0] for t, items in msgs.items()} == DRIVE_SCHEMAS
    frames = m["frames"]
    for topic in ("/camera/front/image/compressed", "/camera/front/annotations", "/perception/lines",
                  "/perception/estimate", "/ground_truth/lane"):
        assert len(msgs[topic]) == frames, topic
    assert len(msgs["/tf"]) == len(msgs["/vehicle/odometry"]) and len(msgs["/tf_static"]) == 1
    assert len(msgs["/ground_truth/lane_lines"]) == 1
    assert_tree_connects(msgs)
    # images and CameraInfo are in the optical frame
    assert {m.header.frame_id for _, _, m in msgs["/camera/front/image/compressed"]} == {"camera_front_optical"}
    assert msgs["/camera/front/camera_info"][0][2].header.frame_id == "camera_front_optical"
    # /tf follows the odometry pose
    _, _, odo = msgs["/vehicle/odometry"][-1]
    _, _, tf = msgs["/tf"][-1]
    assert tf.transforms[0].transform.translation.x == odo.pose.pose.position.x
    assert (tf.transforms[0].header.frame_id, tf.transforms[0].child_frame_id) == ("world", "base_link")


def test_drive_lane_lines_scene(drive_log) -> None:
    from bulletdrive.track import load_track

    d, _ = drive_log
    track = load_track("track7")
    (_, t_ns, scene), = decode_all(d / "run.mcap")["/ground_truth/lane_lines"]
    ents = {e.id: e for e in scene.entities}
    assert sorted(ents) == [f"lane_line_{j}" for j in range(track.n_lanes + 1)]
    for j in range(track.n_lanes + 1):
        e = ents[f"lane_line_{j}"]
        (line,) = e.lines
        assert e.frame_id == "world" and not e.frame_locked
        if track.is_dashed(j):
            assert line.type == 2 and len(line.points) % 2 == 0  # LINE_LIST: dash segments in pairs
        else:
            assert line.type == 0  # LINE_STRIP
        p = np.array([[q.x, q.y, q.z] for q in line.points])
        ref = track.pose(np.array([0.0]), track.line_d(j))[0, :3]
        np.testing.assert_allclose(p[0], ref, atol=1e-6)


def test_tf_static_is_the_camera_mount(tmp_path) -> None:
    cam = Camera(width=64, height=48, mount=CameraMount(x_m=1.1, y_m=0.2, z_m=1.4, pitch_rad=0.1,
                                                          yaw_rad=0.05, roll_rad=-0.02))
    with McapRecorder(tmp_path / "a.mcap", cam) as rec:
        rec.write_odometry(0.0, VehicleState(x=3.0, y=4.0, yaw=0.5))
    msgs = decode_all(tmp_path / "a.mcap")
    edges = tf_edges(msgs)
    P1, T1 = edges["camera_front"]
    P2, T2 = edges["camera_front_optical"]
    assert (P1, P2) == ("base_link", "camera_front")
    np.testing.assert_allclose(T1 @ T2, cam.T_vehicle_camera, atol=1e-12)
    assert_tree_connects(msgs)


def test_image_annotations_use_the_pixel_corner_origin() -> None:
    cam = Camera(width=320, height=240)
    est = PathEstimate.from_ground_truth(0.2, 0.01, 0.002, x_range_m=(5.0, 30.0))
    ann = image_annotations(est, cam, 1.0)
    assert [p["type"] for p in ann["points"]] == [3, 3, 3]  # LINE_STRIP for left, right, centre
    uv, _ = cam.project_vehicle(np.array([[*est.left_line[0], 0.0]]))
    first = ann["points"][0]["points"][0]
    assert (first["x"], first["y"]) == pytest.approx((uv[0, 0] + 0.5, uv[0, 1] + 0.5))
    (label,) = ann["labels"]
    assert "Δ +0.200 m" in label["text"] and "κ +2.000 1/km" in label["text"] and "valid" in label["text"]
    bad = image_annotations(PathEstimate(reason="no lines"), cam, 1.0)
    assert bad["points"] == [] and "invalid (no lines)" in bad["labels"][0]["text"]


def test_replay_annotated_log_decodes_and_connects(tmp_path, make_road, gt_sequence, fake_perception) -> None:
    from bulletdrive.replay.replay import ANNOTATED_TOPICS, run_replay

    cam = Camera(width=160, height=120)
    gts = gt_sequence(4)
    with McapRecorder(tmp_path / "in.mcap", cam, image_format="png") as rec:
        rec.write_camera_info(0.0)
        for i, g in enumerate(gts):
            t = 0.1 * i
            rec.write_image(t, make_road(cam, g.offset_m, g.heading_rad, g.curvature_1pm, seed=i))
            rec.write_odometry(t, VehicleState(x=2.0 * i, vx=20.0))
            rec.write_ground_truth(t, g)
    run_replay(tmp_path / "in.mcap", out=tmp_path / "out", perception_factory=fake_perception,
               controller=None, progress=False)
    msgs = decode_all(tmp_path / "out" / "annotated.mcap")
    assert msgs["/replay/overlay/compressed"][0][0] == "sensor_msgs/msg/CompressedImage"
    assert msgs["/replay/annotations"][0][0] == "foxglove_msgs/msg/ImageAnnotations"
    assert msgs["/replay/lines"][0][0] == "foxglove_msgs/msg/SceneUpdate"
    assert len(msgs["/tf"]) == 4 and len(msgs["/replay/annotations"]) == 4
    assert_tree_connects(msgs)
    layout = shipped_layouts()["replay.json"]
    missing = layout_topics(layout) - set(msgs) - {ANNOTATED_TOPICS.lane_lines}
    assert not missing, missing  # a replay has no track, so no lane-line scene


def test_shipped_layouts_are_current_and_name_only_recorded_topics(drive_log) -> None:
    d, _ = drive_log
    folder = resource_dir("replay") / "foxglove"
    for name, layout in shipped_layouts().items():
        assert json.loads((folder / name).read_text()) == layout, f"regenerate: python -m bulletdrive.replay.layout"
    layout = json.loads((folder / "drive.json").read_text())
    with open(d / "run.mcap", "rb") as f:
        recorded = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert layout_topics(layout) <= recorded, layout_topics(layout) - recorded
    assert {"Image", "3D", "Plot"} == {k.split("!")[0] for k in layout["configById"]}
    video = foxglove_layout(Topics(), video=True)
    assert video["configById"]["Image!bd-camera"]["imageMode"]["imageTopic"] == "/camera/front/video"


def test_drive_video_is_h264(drive_log) -> None:
    from bulletdrive.video import probe

    d, m = drive_log
    info = probe(d / "run.mp4")
    assert (info["codec"], info["pix_fmt"]) == ("h264", "yuv420p")
    assert info["frames"] == m["frames"] and info["width"] % 2 == 0 and info["height"] % 2 == 0
    assert not math.isnan(info["duration_s"]) and info["duration_s"] > 0
