"""Profiles and calibration sources: shipped profiles load strictly, a profile maps ground truth and vehicle
signals from arbitrary topics, CameraInfo gives the intrinsics, flags override the mount."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.writer import Writer

from bulletdrive.errors import BadInput
from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.images import encode_rgb
from bulletdrive.replay.profile import load_profile, match_profile, shipped_profiles
from bulletdrive.replay.record import camera_info_msg
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera


def test_shipped_profiles_load_and_match() -> None:
    names = {p.name for p in shipped_profiles()}
    assert {"bulletdrive", "comma2k19"} <= names
    comma = load_profile("comma2k19")
    assert comma.camera.width == 1164 and comma.camera.fx == 910.0
    assert comma.steering.scale == pytest.approx(math.radians(1) / 16.88)
    assert (
        match_profile({"/camera/road/compressed", "/vehicle/steering_angle_deg", "/imu"}).name == "comma2k19"
    )
    assert match_profile({"/camera/front/image/compressed", "/ground_truth/lane"}).name == "bulletdrive"
    assert match_profile({"/x"}) is None


def test_bad_profiles(tmp_path) -> None:
    with pytest.raises(BadInput, match="neither a file nor a shipped profile.*bulletdrive.*comma2k19"):
        load_profile("nosuch")
    p = tmp_path / "p.toml"
    p.write_text('camera_topic = "/c"\nspeeed = 1\n')
    with pytest.raises(BadInput, match="unknown key 'speeed'"):
        load_profile(str(p))


def _custom_log(path, cam: Camera, frames, offsets, with_info: bool) -> None:
    """A non-bulletdrive log: CompressedImage, optional CameraInfo, ground truth as plain Float64 topics
    in centimetres, speed in km/h."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        img = w.register_channel(
            "/cam",
            "cdr",
            w.register_schema(rs.COMPRESSED_IMAGE, "ros2msg", rs.schema_text(rs.COMPRESSED_IMAGE).encode()),
        )
        f64 = w.register_schema(rs.FLOAT64, "ros2msg", rs.schema_text(rs.FLOAT64).encode())
        off = w.register_channel("/truth/offset_cm", "cdr", f64)
        kph = w.register_channel("/car/kph", "cdr", f64)
        info = (
            w.register_channel(
                "/cam/info",
                "cdr",
                w.register_schema(rs.CAMERA_INFO, "ros2msg", rs.schema_text(rs.CAMERA_INFO).encode()),
            )
            if with_info
            else None
        )
        for i, (rgb, o) in enumerate(zip(frames, offsets)):
            ns = i * 100_000_000
            if info is not None and i == 0:
                w.add_message(info, ns, rs.encode(rs.CAMERA_INFO, camera_info_msg(cam, 0.0, "c")), ns)
            w.add_message(
                img,
                ns,
                rs.encode(rs.COMPRESSED_IMAGE, 
                    {"header": rs.header(i * 0.1, "c"), "format": "png", "data": encode_rgb(rgb, "png")}
                ),
                ns,
            )
            w.add_message(
                off, ns + 2_000_000, rs.encode(rs.FLOAT64, {"data": 100.0 * o}), ns + 2_000_000
            )
            w.add_message(kph, ns + 1_000_000, rs.encode(rs.FLOAT64, {"data": 72.0}), ns + 1_000_000)
        w.finish()


def test_profile_maps_ground_truth_and_speed(tmp_path, make_road, recording_perception) -> None:
    cam = Camera(width=200, height=150, fov_y_deg=50.0)
    offsets = [0.0, 0.1, -0.2, 0.05]
    frames = [make_road(cam, o, 0.0, 0.0, seed=i) for i, o in enumerate(offsets)]
    log = tmp_path / "c.mcap"
    _custom_log(log, cam, frames, offsets, with_info=True)
    prof = tmp_path / "custom.toml"
    prof.write_text(
        'name = "custom"\ncamera_topic = "/cam"\ngt_tolerance_s = 0.01\n'
        '[gt_offset]\ntopic = "/truth/offset_cm"\nscale = 0.01\n'
        '[speed]\ntopic = "/car/kph"\nscale = 0.2777777777777778\n'
    )
    m = run_replay(
        log, profile=str(prof), controller=None, progress=False, perception_factory=recording_perception
    )
    assert m["profile"] == "custom" and m["ground_truth"] is True
    assert m["ground_truth_source"] == "profile custom: /truth/offset_cm"
    per = recording_perception.made[0]  # FakePerception: Δ from the brightness-weighted column
    fake = [
        (
            per.camera.cx
            - (g := rgb[rgb.shape[0] // 2 :].astype(float).mean(axis=2)).dot(np.arange(g.shape[1])).sum()
            / g.sum()
        )
        / per.camera.width
        for rgb in per.seen
    ]
    assert m["mae_offset_m"] == pytest.approx(np.mean(np.abs(np.array(fake) - offsets)), abs=1e-9)
    assert m["mae_curvature_1pm"] is None  # the profile maps no curvature truth
    assert m["speed"]["mean"] == pytest.approx(20.0) and m["steering"] is None
    # calibration from CameraInfo (this log has no bulletdrive metadata and the profile no [camera])
    assert m["camera_source"].startswith("CameraInfo /cam/info")
    np.testing.assert_allclose(per.camera.K, cam.K)


def test_mount_flags_override(tmp_path, make_road, recording_perception) -> None:
    cam = Camera(width=200, height=150)
    log = tmp_path / "c.mcap"
    _custom_log(log, cam, [make_road(cam, 0.0, 0.0, 0.0)], [0.0], with_info=False)
    m = run_replay(
        log,
        controller=None,
        progress=False,
        perception_factory=recording_perception,
        camera_height_m=1.6,
        camera_pitch_deg=2.0,
    )
    used = recording_perception.made[0].camera
    assert used.mount.z_m == 1.6 and used.mount.pitch_rad == pytest.approx(math.radians(2.0))
    assert m["camera_source"].endswith("+ mount flags") and m["ground_truth"] is False


def test_profile_perception_overrides_reach_make_perception(
    tmp_path, make_road, write_log, tiny_checkpoint
) -> None:
    """A profile's [perception] table configures the pipeline run_replay builds with make_perception."""
    cam = Camera(width=160, height=120)
    log = tmp_path / "c.mcap"
    write_log(log, [make_road(cam, 0.0, 0.0, 0.0)], "ros2-png", topic="/cam")
    prof = tmp_path / "p.toml"
    prof.write_text(
        'name = "p"\ncamera_topic = "/cam"\nmask_below_px = 100\n[perception]\nroi_rows = [0.5, 0.55]\n'
    )
    m = run_replay(log, model=str(tiny_checkpoint), profile=str(prof), controller=None, progress=False)
    assert m["frames"] == 1
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[perception]\nroi_rowz = [0.5, 0.55]\n')
    with pytest.raises(BadInput, match=r"profile b \[perception\]: unknown key 'roi_rowz'"):
        run_replay(log, model=str(tiny_checkpoint), profile=str(bad), controller=None, progress=False)


def test_unmapped_vehicle_topics_are_named(real_data, tmp_path, recording_perception) -> None:
    from bulletdrive.replay.commands import format_metrics

    prof = tmp_path / "bare.toml"
    prof.write_text('name = "bare"\ncamera_topic = "/camera/road/compressed"\n')
    m = run_replay(
        real_data / "mcap" / "comma2k19_rav4_seg40_ros2.mcap",
        profile=str(prof),
        controller=None,
        progress=False,
        perception_factory=recording_perception,
    )
    assert m["speed"] is None and m["steering"] is None
    assert m["vehicle_topic_candidates"] == {
        "speed": ["/vehicle/speed_mps", "/velocity/ecef"],
        "steering": ["/vehicle/steering_angle_deg"],
    }
    assert "steering: no topic (unmapped candidates: /vehicle/steering_angle_deg" in format_metrics(m)
