"""CDR (XCDR1 little endian) and ros2msg schema handling, checked byte by byte and against a real ROS 2
log."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from mcap.reader import make_reader

from bulletdrive.replay import ros2_schemas as rs
from bulletdrive.replay.cdr import CdrError, parse_schema


def test_float64_wire_bytes() -> None:
    data = rs.codec(rs.FLOAT64).encode({"data": 1.5})
    assert data == b"\x00\x01\x00\x00" + struct.pack("<d", 1.5)
    assert rs.codec(rs.FLOAT64).decode(data) == {"data": 1.5}


def test_header_alignment_bytes() -> None:
    # LaneGroundTruth: stamp (int32, uint32), frame_id "ab" (uint32 len 3 + 'ab\0'), pad to 8,
    # then s_m float64.
    msg = {
        "header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": "ab"},
        "s_m": 2.5,
        "lane": 3,
        "offset_m": -0.25,
        "heading_rad": 0.125,
        "curvature_1pm": 0.01,
        "lane_width_m": 3.5,
    }
    data = rs.codec(rs.LANE_GROUND_TRUTH).encode(msg)
    body = data[4:]
    assert body[:15] == struct.pack("<iiI", 7, 9, 3) + b"ab\x00"
    assert body[15] == 0  # padding to the 8-byte boundary at offset 16
    assert struct.unpack_from("<d", body, 16)[0] == 2.5
    assert struct.unpack_from("<i", body, 24)[0] == 3
    assert struct.unpack_from("<d", body, 32)[0] == -0.25  # int32 at 24, pad 28..31, float64 at 32
    assert len(body) == 32 + 4 * 8
    assert rs.codec(rs.LANE_GROUND_TRUTH).decode(data) == msg


@pytest.mark.parametrize(
    "name", [rs.COMPRESSED_IMAGE, rs.IMAGE, rs.CAMERA_INFO, rs.ODOMETRY, rs.PATH_ESTIMATE]
)
def test_round_trip(name: str) -> None:
    codec = rs.codec(name)
    rng = np.random.default_rng(1)

    def fill(type_name: str) -> dict:
        out = {}
        for f in codec.defs[type_name]:
            if f.type == "string":
                val = "frame_é"
            elif f.type in ("float64", "float32"):
                val = float(rng.normal())
                if f.array is not None:
                    n = f.array if f.array >= 0 else 5
                    val = rng.normal(size=n).astype(np.float32 if f.type == "float32" else np.float64)
            elif f.type in ("uint8", "byte", "char") and f.array is not None:
                val = bytes(rng.integers(0, 255, 17, dtype=np.uint8))
            elif f.type == "bool":
                val = True
            elif f.type in ("int32", "uint32", "uint8", "int8"):
                val = int(rng.integers(0, 100))
                if f.array is not None:
                    n = f.array if f.array >= 0 else 5
                    val = rng.integers(0, 100, n).astype(np.int32 if f.type == "int32" else np.uint32)
            else:
                val = fill(f.type)
            out[f.name] = val
        return out

    msg = fill(codec.root)
    back = codec.decode(codec.encode(msg))

    def same(a, b) -> None:
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                same(a[k], b[k])
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif isinstance(a, float):
            assert a == b or (math.isnan(a) and math.isnan(b))
        else:
            assert a == b

    same(msg, back)


def test_schema_text_has_dependencies_for_foxglove() -> None:
    text = rs.schema_text(rs.ODOMETRY)
    for dep in (
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/PoseWithCovariance",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/TwistWithCovariance",
        "MSG: geometry_msgs/Twist",
        "MSG: geometry_msgs/Vector3",
    ):
        assert text.count(dep + "\n") == 1, dep
    assert "=" * 80 + "\nMSG: std_msgs/Header" in text


def test_parser_skips_constants_defaults_comments_and_bounds() -> None:
    text = (
        '# a comment\nuint8 MODE_A=1\nstring NAME = "x"\nfloat64 x 0.5  # default\n'
        "int32[<=4] bounded\nstring<=8 short\nfloat32[3] fixed\nPoint p\n"
        "================================================================================\n"
        "MSG: pkg/Point\nfloat64 x\nfloat64 y\n"
    )
    codec = parse_schema("pkg/msg/Thing", text)
    assert [f.name for f in codec.defs["pkg/Thing"]] == ["x", "bounded", "short", "fixed", "p"]
    msg = {
        "x": 0.5,
        "bounded": np.array([1, 2], np.int32),
        "short": "hi",
        "fixed": np.ones(3, np.float32),
        "p": {"x": 1.0, "y": 2.0},
    }
    back = codec.decode(codec.encode(msg))
    np.testing.assert_array_equal(back["bounded"], [1, 2])
    assert back["p"] == {"x": 1.0, "y": 2.0} and back["short"] == "hi"


def test_truncated_payload_and_missing_definition() -> None:
    data = rs.codec(rs.COMPRESSED_IMAGE).encode(
        {"header": rs.header(1.0, "c"), "format": "png", "data": b"\x01" * 100}
    )
    with pytest.raises(CdrError, match="truncated"):
        rs.codec(rs.COMPRESSED_IMAGE).decode(data[:60])
    with pytest.raises(CdrError, match="lacks the definition"):
        parse_schema("pkg/msg/A", "pkg/B b\n")


def test_real_ros2_log_decodes_and_reencodes_byte_identical(real_data) -> None:
    """Every message of the real comma2k19 ROS 2 log (written by mcap-ros2-support) decodes with our codec
    and encodes back to the very same bytes."""
    path = real_data / "mcap" / "comma2k19_rav4_seg40_ros2.mcap"
    codecs = {}
    n = 0
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            codec = codecs.setdefault(schema.id, parse_schema(schema.name, schema.data.decode()))
            decoded = codec.decode(msg.data)
            assert codec.encode(decoded) == msg.data, ch.topic
            n += 1
    assert n == 19184
