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
