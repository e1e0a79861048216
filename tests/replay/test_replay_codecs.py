"""ROS 2 CDR and schema texts through the reference libraries (mcap_ros2, rosbags): bulletdrive's own types
round-trip, the wire layout is plain CDR, the schema texts carry every dependency, and the real ROS 2 log
decodes completely and re-encodes byte for byte."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from mcap.reader import make_reader

from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.foxglove import ros2_decoder
from bulletdrive.replay.reader import ChannelInfo, make_decoder
from bulletdrive.errors import BadInput


def test_float64_wire_bytes() -> None:
    data = rs.encode(rs.FLOAT64, {"data": 1.5})
    assert data == b"\x00\x01\x00\x00" + struct.pack("<d", 1.5)
    assert ros2_decoder(rs.FLOAT64, rs.schema_text(rs.FLOAT64))(data) == {"data": 1.5}


def test_header_alignment_bytes() -> None:
    # LaneGroundTruth: stamp (int32, uint32), frame_id "ab" (uint32 len 3 + 'ab\0'), pad to 8, s_m float64.
    msg = {
        "header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": "ab"},
        "s_m": 2.5,
        "lane": 3,
        "offset_m": -0.25,
        "heading_rad": 0.125,
        "curvature_1pm": 0.01,
        "lane_width_m": 3.5,
    }
    data = rs.encode(rs.LANE_GROUND_TRUTH, msg)
    body = data[4:]
    assert body[:15] == struct.pack("<iiI", 7, 9, 3) + b"ab\x00"
    assert struct.unpack_from("<d", body, 16)[0] == 2.5
    assert struct.unpack_from("<i", body, 24)[0] == 3
    assert struct.unpack_from("<d", body, 32)[0] == -0.25
    assert len(body) == 32 + 4 * 8
    assert ros2_decoder(rs.LANE_GROUND_TRUTH, rs.schema_text(rs.LANE_GROUND_TRUTH))(data) == msg


@pytest.mark.parametrize("name", [rs.PATH_ESTIMATE, rs.CAMERA_INFO, rs.COMPRESSED_VIDEO])
def test_round_trip_and_rosbags_agrees(name: str) -> None:
    """mcap_ros2 encodes, rosbags (an independent CDR implementation) decodes the same values."""
    msgs = {
        rs.PATH_ESTIMATE: {"header": rs.header(1.25, "base_link"), "valid": True, "reason": "é",
                           "offset_m": 0.5, "coeffs": [1.0, 2.0, 3.0, 4.0], "roi_rows_px": [3, 9],
                           "curvature_1pm": math.nan},
        rs.CAMERA_INFO: {"header": rs.header(0.0, "c"), "width": 640, "height": 480,
                         "distortion_model": "plumb_bob", "d": [0.1, 0.2, 0.0, 0.0, 0.3], "k": list(range(9))},
        rs.COMPRESSED_VIDEO: {"timestamp": rs.stamp(2.0), "frame_id": "cam", "data": b"\x00\x00\x00\x01\x67",
                              "format": "h264"},
    }
    msg = msgs[name]
    data = rs.encode(name, msg)
    back = ros2_decoder(name, rs.schema_text(name))(data)
    other = rs.typestore().deserialize_cdr(data, name)
    for k, v in msg.items():
        if isinstance(v, list):
            np.testing.assert_array_equal(back[k], v)
            np.testing.assert_array_equal(np.asarray(getattr(other, k)), v)
        elif isinstance(v, float) and math.isnan(v):
            assert math.isnan(back[k]) and math.isnan(getattr(other, k))
        elif isinstance(v, bytes):
            assert back[k] == v == bytes(getattr(other, k))
        elif k not in ("header", "timestamp"):
            assert back[k] == v == getattr(other, k)
    assert rs.typestore().serialize_cdr(other, name) == data


def test_schema_text_has_dependencies_for_foxglove() -> None:
    text = rs.schema_text(rs.ODOMETRY)
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3"):
        assert text.count(f"MSG: {dep}\n") == 1, dep
    assert "=" * 80 + "\nMSG: std_msgs/Header" in text
    scene = rs.schema_text(rs.SCENE_UPDATE)
    for dep in ("SceneEntity", "SceneEntityDeletion", "LinePrimitive", "Color", "KeyValuePair", "ModelPrimitive"):
        assert f"MSG: foxglove_msgs/{dep}\n" in scene, dep
    assert "uint8 LINE_LIST=2" in scene


def test_bad_payload_and_bad_schema(make_road) -> None:
    """mcap_ros2 cuts a truncated uint8[] short without an error (measured: a 132-byte CompressedImage cut to
    60 bytes decodes with 28 data bytes); the image decoder then rejects the image, so replay skips the frame
    as corrupt. A payload cut inside the fixed part raises."""
    from bulletdrive.replay.images import ImageDecodeError, decode_compressed, encode_rgb
    from bulletdrive.sim.camera import Camera

    png = encode_rgb(make_road(Camera(width=64, height=48), 0.0, 0.0, 0.0), "png")
    data = rs.encode(rs.COMPRESSED_IMAGE, {"header": rs.header(1.0, "c"), "format": "png", "data": png})
    decode = ros2_decoder(rs.COMPRESSED_IMAGE, rs.schema_text(rs.COMPRESSED_IMAGE))
    cut = decode(data[: len(data) // 2])
    assert len(cut["data"]) < len(png)
    with pytest.raises(ImageDecodeError, match="corrupt"):
        decode_compressed(cut["data"], cut["format"])
    with pytest.raises(Exception):
        decode(data[:10])
    # a schema without the definition of a field's type fails when a message is decoded
    ch = ChannelInfo(1, "/x", "cdr", "pkg/msg/A", "ros2msg", b"pkg/B b\n")
    with pytest.raises(ValueError, match="definition not found"):
        make_decoder(ch)(rs.encode(rs.FLOAT64, {"data": 1.0}))
    with pytest.raises(BadInput, match="/y: unsupported message encoding 'ros1'"):
        make_decoder(ChannelInfo(2, "/y", "ros1", "pkg/msg/A", "ros1msg", b""))


@pytest.mark.slow
def test_real_ros2_log_decodes_and_reencodes_byte_identical(real_data) -> None:
    """Every message of the real comma2k19 ROS 2 log (written by mcap-ros2-support) decodes through the
    replay reader's decoder and encodes back to the very same bytes."""
    from mcap_ros2._dynamic import serialize_dynamic

    path = real_data / "mcap" / "comma2k19_rav4_seg40_ros2.mcap"
    decoders, encoders = {}, {}
    n = 0
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            if schema.id not in decoders:
                info = ChannelInfo(ch.id, ch.topic, "cdr", schema.name, schema.encoding, schema.data)
                decoders[schema.id] = make_decoder(info)
                encoders[schema.id] = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
            decoded = decoders[schema.id](msg.data)
            assert bytes(encoders[schema.id](rs.plain(decoded))) == msg.data, ch.topic
            n += 1
    assert n == 19184
