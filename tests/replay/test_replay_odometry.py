"""The logged vehicle motion (nav_msgs/Odometry poses) reaches the perception's line memory in replay, as the
drive's own odometry does live: speed, yaw rate and the CG's sideslip between consecutive frames."""

from __future__ import annotations

import math

import pytest

from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera
from bulletdrive.types import VehicleState


def _circle_log(path, make_road, n=6, v=20.0, radius=50.0, slip=0.01, with_odometry=True) -> None:
    """Frames 0.1 s apart; the CG on a circle at ``v``, the body turned ``slip`` outwards of its velocity;
    odometry at 50 Hz (every 20 ms), as a drive writes it."""
    cam = Camera(width=160, height=120)
    with McapRecorder(path, cam, image_format="png") as rec:
        rec.write_camera_info(0.0)
        for k in range(5 * (n - 1) + 1):
            t = 0.02 * k
            th = v * t / radius
            if with_odometry:
                st = VehicleState(x=radius * math.sin(th), y=radius * (1 - math.cos(th)), yaw=th - slip, vx=v, t=t)
                rec.write_odometry(t, st)
            if k % 5 == 0:
                rec.write_image(t, make_road(cam, 0.0, 0.0, 0.0, seed=k))


def test_logged_poses_give_speed_yaw_rate_and_sideslip(tmp_path, make_road, recording_perception) -> None:
    log = tmp_path / "circle.mcap"
    v, radius, slip = 20.0, 50.0, 0.01
    _circle_log(log, make_road, v=v, radius=radius, slip=slip)
    m = run_replay(log, controller=None, perception_factory=recording_perception, progress=False)
    assert m["odometry_topic"] == "/vehicle/odometry" and m["odometry_frames"] == 5
    odo = recording_perception.made[0].odometry
    assert odo[0] is None  # nothing to compare the first frame with
    d = v * 0.1 / radius  # yaw change per frame
    chord_speed = 2 * radius * math.sin(d / 2) / 0.1
    for o in odo[1:]:
        assert o == pytest.approx((chord_speed, v / radius, slip), abs=1e-9)


def test_no_odometry_flag_and_logs_without_it(tmp_path, make_road, recording_perception) -> None:
    log = tmp_path / "circle.mcap"
    _circle_log(log, make_road)
    m = run_replay(log, controller=None, perception_factory=recording_perception, progress=False, odometry=False)
    assert m["odometry_frames"] == 0 and recording_perception.made[-1].odometry == [None] * 6
    bare = tmp_path / "bare.mcap"
    _circle_log(bare, make_road, with_odometry=False)
    m = run_replay(bare, controller=None, perception_factory=recording_perception, progress=False)
    assert m["odometry_topic"] is None and m["odometry_frames"] == 0
