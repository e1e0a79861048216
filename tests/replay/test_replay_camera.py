"""Replay builds its camera through the one camera model: a CameraInfo with distortion gives a distorted
camera, ``--camera`` takes presets and camera files, and an unsupported distortion model is one line."""

from __future__ import annotations

import numpy as np
import pytest

from bulletdrive.errors import BadInput
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera
from tests.replay.test_replay_profiles import _custom_log

PROFILE = ('name = "custom"\ncamera_topic = "/cam"\ngt_tolerance_s = 0.01\n'
           '[gt_offset]\ntopic = "/truth/offset_cm"\nscale = 0.01\n')


def test_camera_info_distortion_reaches_the_perception(tmp_path, make_road, recording_perception) -> None:
    cam = Camera(width=200, height=150, fov_y_deg=50.0, dist=(-0.2, 0.03, 0.001, 0.0, 0.0))
    frames = [make_road(cam, 0.0, 0.0, 0.0, seed=i) for i in range(2)]
    log = tmp_path / "c.mcap"
    _custom_log(log, cam, frames, [0.0, 0.0], with_info=True)
    (tmp_path / "p.toml").write_text(PROFILE)
    m = run_replay(log, profile=str(tmp_path / "p.toml"), controller=None, progress=False,
                   perception_factory=recording_perception)
    per = recording_perception.made[0]
    assert m["camera_source"].startswith("CameraInfo /cam/info")
    assert per.camera.dist == cam.dist
    np.testing.assert_allclose(per.camera.K, cam.K)


def test_camera_argument_preset(tmp_path, make_road, recording_perception) -> None:
    from bulletdrive.replay.commands import _load_camera

    cam = Camera(width=200, height=150)
    log = tmp_path / "c.mcap"
    _custom_log(log, cam, [make_road(cam, 0.0, 0.0, 0.0)], [0.0], with_info=False)
    (tmp_path / "p.toml").write_text(PROFILE)
    m = run_replay(log, profile=str(tmp_path / "p.toml"), controller=None, progress=False,
                   perception_factory=recording_perception, camera=_load_camera("udacity"))
    per = recording_perception.made[-1]
    assert m["camera_source"].startswith("argument") and per.camera.distorted
    assert (per.camera.width, per.camera.height) == (200, 150)
    with pytest.raises(BadInput, match="--camera nosuch"):
        _load_camera("nosuch")


def test_unsupported_distortion_model_is_one_line() -> None:
    from bulletdrive.cameras import camera_from_camera_info

    with pytest.raises(BadInput) as e:
        camera_from_camera_info({"width": 200, "height": 150, "k": [100, 0, 99.5, 0, 100, 74.5, 0, 0, 1],
                                 "d": [0.1, 0.0, 0.0, 0.0], "distortion_model": "equidistant"},
                                where="CameraInfo /cam/info: ")
    assert "\n" not in str(e.value) and "equidistant" in str(e.value) and "/cam/info" in str(e.value)
