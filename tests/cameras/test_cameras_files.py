"""Camera files: presets, the bulletdrive TOML/JSON format, OpenCV calibrations and ROS CameraInfo, strict
validation (bad field -> one line naming it, exit 2)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bulletdrive.cameras import (camera_from_camera_info, camera_from_mapping, list_presets, load_camera,
                                 write_camera_file)
from bulletdrive.errors import BadInput
from bulletdrive.sim.camera import Camera, CameraMount

REPO = Path(__file__).resolve().parents[2]

GOOD = """name = "test"
width = 1280
height = 720
fx = 1150.0
fy = 1148.0
cx = 640.0
cy = 360.0
distortion_model = "plumb_bob"
distortion = [-0.24, -0.03, 0.0, 0.0, 0.01]

[mount]
x_m = 1.0
z_m = 1.5
pitch_deg = 2.0
"""


def test_default_preset_is_the_default_camera() -> None:
    assert "default" in list_presets()
    assert load_camera("default") == Camera()
    assert load_camera("default", 320, 240) == Camera().scaled(320, 240)


def test_every_preset_loads_and_renders() -> None:
    for name in list_presets():
        cam = load_camera(name)
        assert cam.width > 0 and math.isfinite(cam.horizon_v())
        cam.render_camera()


def test_toml_file_round_trip(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text(GOOD)
    cam = load_camera(tmp_path / "c.toml")
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (1150.0, 1148.0, 640.0, 360.0)
    assert cam.dist == (-0.24, -0.03, 0.0, 0.0, 0.01)
    assert cam.mount == CameraMount(x_m=1.0, z_m=1.5, pitch_rad=math.radians(2.0))
    for ext in ("toml", "json"):
        write_camera_file(tmp_path / f"again.{ext}", cam, name="again")
        assert load_camera(tmp_path / f"again.{ext}") == cam


BAD = [
    ("fx = 1150.0", "fx = -3.0", "fx"),
    ("fx = 1150.0", "fx = nan", "fx"),
    ("fy = 1148.0", "fy = 0", "fy"),
    ("width = 1280", "width = 0", "width"),
    ("width = 1280", "width = 100000", "width"),
    ("height = 720", "height = 7.5", "height"),
    ("z_m = 1.5", "z_m = -1.0", "mount.z_m"),
    ("pitch_deg = 2.0", "pitch_deg = 95.0", "mount.pitch_deg"),
    ("pitch_deg = 2.0", "pitch_deg = 2.0\nheight_m = 3", "mount.height_m"),
    ("distortion = [-0.24, -0.03, 0.0, 0.0, 0.01]", "distortion = [-0.24, inf, 0.0, 0.0, 0.01]", "distortion[1]"),
    ("distortion = [-0.24, -0.03, 0.0, 0.0, 0.01]", "distortion = [-0.24, -0.03, 0.0]", "distortion"),
    ("distortion_model = \"plumb_bob\"", "distortion_model = \"equidistant\"", "distortion_model"),
    ("distortion = [-0.24, -0.03, 0.0, 0.0, 0.01]", "distortion = [-1.5, 0.0, 0.0, 0.0, 0.0]", "distortion"),
    ("name = \"test\"", "name = \"test\"\nfocal = 3", "focal"),
    ("cx = 640.0", "cx = 90000.0", "cx"),
]


@pytest.mark.parametrize("old,new,field", BAD, ids=[b[1].split("\n")[-1] for b in BAD])
def test_bad_camera_file_names_the_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    p = tmp_path / "bad.toml"
    assert old in GOOD
    p.write_text(GOOD.replace(old, new))
    with pytest.raises(BadInput) as e:
        load_camera(p)
    msg = str(e.value)
    assert "\n" not in msg and f"{field}" in msg and str(p) in msg


def test_bad_camera_file_exits_2_with_one_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("fx = 1150.0", "fx = -3.0"))
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "bulletdrive", "camera", "show", str(p)], capture_output=True,
                       text=True, env=env, cwd=REPO, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "fx" in r.stderr
    r = subprocess.run([sys.executable, "-m", "bulletdrive", "camera", "show", "nosuchpreset"], capture_output=True,
                       text=True, env=env, cwd=REPO, timeout=120)
    assert r.returncode == 2 and "default" in r.stderr


def test_opencv_calibration_json_and_ros_yaml(tmp_path: Path) -> None:
    K = [[1156.5, 0.0, 671.3], [0.0, 1151.3, 389.2], [0.0, 0.0, 1.0]]
    d = [-0.2467, -0.0254, -0.00067, 0.000134, 0.0107]
    (tmp_path / "cv.json").write_text(json.dumps({"camera_matrix": K, "dist_coeffs": [d], "image_width": 1280,
                                                   "image_height": 720}))
    cam = load_camera(tmp_path / "cv.json")
    assert np.allclose(cam.K, K) and cam.dist == tuple(d) and (cam.width, cam.height) == (1280, 720)
    ros = ("image_width: 1280\nimage_height: 720\ncamera_name: front\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
           f"  data: {[x for r in K for x in r]}\ndistortion_model: plumb_bob\ndistortion_coefficients:\n"
           f"  rows: 1\n  cols: 5\n  data: {d}\n")
    (tmp_path / "ros.yaml").write_text(ros)
    assert load_camera(tmp_path / "ros.yaml") == cam
    (tmp_path / "fish.yaml").write_text(ros.replace("plumb_bob", "equidistant"))
    with pytest.raises(BadInput, match="equidistant.*not supported"):
        load_camera(tmp_path / "fish.yaml")


def test_camera_info_message() -> None:
    K = [900.0, 0.0, 582.0, 0.0, 905.0, 437.0, 0.0, 0.0, 1.0]
    msg = {"width": 1164, "height": 874, "k": K, "d": [0.1, -0.05, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0],
           "distortion_model": "rational_polynomial"}
    cam = camera_from_camera_info(msg)
    assert cam.fx == 900.0 and cam.fy == 905.0 and len(cam.dist) == 8
    assert camera_from_mapping(msg) == cam
    zero = camera_from_camera_info({**msg, "d": [0.0] * 5, "distortion_model": "plumb_bob"})
    assert zero.dist == ()
    with pytest.raises(BadInput, match="distortion_model"):
        camera_from_camera_info({**msg, "distortion_model": "fisheye"})
    with pytest.raises(BadInput, match="rational_polynomial needs 8"):
        camera_from_camera_info({**msg, "d": [0.1] * 6})


def test_dataset_json_camera_form() -> None:
    cam = Camera(dist=(-0.1, 0.01, 0.0, 0.0, 0.0)).scaled(320, 240)
    assert camera_from_mapping({"camera": cam.to_dict()}) == cam
