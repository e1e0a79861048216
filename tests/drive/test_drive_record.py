"""``drive --record``: the run is logged through the replay subsystem's McapRecorder (design §12 topics)."""
from __future__ import annotations


from bulletdrive.drive.runner import run_drive



def test_drive_record_writes_mcap_topics(tmp_path):
    from mcap.reader import make_reader

    log = tmp_path / "run.mcap"
    m = run_drive(model="oracle", agents=0, distance_m=25.0, record=log, progress=False)
    assert m["completed"] and m["record"] == str(log)
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic: summary.statistics.channel_message_counts[cid]
                  for cid, ch in summary.channels.items()}
    frames = m["frames"]
    assert topics["/camera/front/image/compressed"] == frames
    assert topics["/ground_truth/lane"] == frames and topics["/perception/estimate"] == frames
    assert topics["/camera/front/camera_info"] >= 1
    assert topics["/vehicle/odometry"] >= 5 * frames - 5   # 50 Hz control vs 10 Hz camera


def test_drive_record_h264_carries_one_compressed_video_frame_per_camera_frame(tmp_path):
    from mcap.reader import make_reader

    log = tmp_path / "run.mcap"
    m = run_drive(model="oracle", agents=0, distance_m=15.0, record=log, record_format="h264", progress=False)
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert schemas["/camera/front/video"] == "foxglove_msgs/msg/CompressedVideo"
        assert "/camera/front/image/compressed" not in schemas
        n = sum(1 for _ in reader.iter_messages(topics=["/camera/front/video"]))
    assert n == m["frames"] > 0
    from bulletdrive.replay.replay import run_replay

    out = run_replay(log, model="dsunet", runtime="fast", out=tmp_path / "replay", progress=False, annotate=False)
    assert out["frames"] == m["frames"] and out["complete"]   # every H.264 frame decodes


def test_drive_video_has_one_fig2_frame_per_camera_frame(tmp_path):
    import cv2

    video = tmp_path / "out" / "drive.mp4"
    m = run_drive(model="oracle", agents=0, distance_m=15.0, video=video, progress=False)
    cap = cv2.VideoCapture(str(video))
    n, shape = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n, shape = n + 1, img.shape
    assert n == m["frames"] and shape == (480, 640, 3)   # the 2x2 panels of 640x480 at half size
    assert [p.name for p in video.parent.iterdir()] == ["drive.mp4"]  # no temp file left
