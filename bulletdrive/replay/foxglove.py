"""Decoding logged messages into plain dicts with the reference libraries: ROS 2 CDR through ``mcap_ros2``,
protobuf (Foxglove's ``foxglove.*`` schemas or any other) through ``mcap_protobuf`` with the
``FileDescriptorSet`` *in the log* (so logs from other writers decode by their own schema), and JSON.

The dicts use the message's field names; nested messages are dicts, ``uint8[]``/``bytes`` fields ``bytes``,
other primitive arrays numpy arrays, and protobuf ``google.protobuf.Timestamp`` fields ``{sec, nsec}``.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from typing import Any

import numpy as np

COMPRESSED_IMAGE = "foxglove.CompressedImage"
RAW_IMAGE = "foxglove.RawImage"
COMPRESSED_VIDEO = "foxglove.CompressedVideo"


def ros_to_dict(obj: Any) -> Any:
    """A decoded ROS message (``mcap_ros2`` dynamic class or ``rosbags`` dataclass) as nested dicts."""
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj)
    if isinstance(obj, np.ndarray):
        return obj.tobytes() if obj.dtype == np.uint8 else obj
    if isinstance(obj, list):
        if obj and all(isinstance(v, (int, float, bool)) and not isinstance(v, np.generic) for v in obj):
            return np.asarray(obj)
        return [ros_to_dict(v) for v in obj]
    slots = getattr(type(obj), "__slots__", None)
    fields = getattr(obj, "__dataclass_fields__", None)
    names = [n for n in (fields or slots or ()) if not n.startswith("_")]
    if names:
        return {n: ros_to_dict(getattr(obj, n)) for n in names}
    return obj


def ros2_decoder(schema_name: str, schema_text: str) -> Callable[[bytes], dict[str, Any]]:
    """CDR payload -> dict for the ros2msg ``schema_text`` of ``schema_name`` (``mcap_ros2``)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=schema_name, encoding="ros2msg", data=schema_text.encode())
    decode = DecoderFactory().decoder_for("cdr", schema)
    if decode is None:
        raise ValueError(f"mcap_ros2 has no decoder for {schema_name}")
    return lambda data: ros_to_dict(decode(bytes(data)))


def _proto_to_dict(m: Any) -> dict[str, Any]:
    from google.protobuf.json_format import MessageToDict

    out: dict[str, Any] = {}
    for fd in m.DESCRIPTOR.fields:
        v = getattr(m, fd.name)
        if fd.message_type is not None and fd.message_type.full_name == "google.protobuf.Timestamp":
            v = {"sec": v.seconds, "nsec": v.nanos}
        elif fd.message_type is not None:
            v = MessageToDict(v, preserving_proto_field_name=True) if fd.label != fd.LABEL_REPEATED else [
                MessageToDict(x, preserving_proto_field_name=True) for x in v
            ]
        out[fd.name] = v
    return out


def protobuf_decoder(name: str, schema_data: bytes) -> Callable[[bytes], dict[str, Any]]:
    """Protobuf payload -> dict for message ``name`` described by the log's FileDescriptorSet
    (``mcap_protobuf``)."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    schema = Schema(id=1, name=name, encoding="protobuf", data=bytes(schema_data))
    decode = DecoderFactory().decoder_for("protobuf", schema)
    if decode is None:
        raise ValueError(f"mcap_protobuf has no decoder for {name}")
    return lambda data: _proto_to_dict(decode(bytes(data)))


def decode_json(data: bytes) -> dict[str, Any]:
    """A JSON message; ``data`` decoded from base64 to bytes (as Foxglove writes ``bytes`` fields)."""
    msg = json.loads(data)
    if not isinstance(msg, dict):
        raise ValueError("JSON message is not an object")
    if isinstance(msg.get("data"), str):
        msg["data"] = base64.b64decode(msg["data"], validate=True)
    return msg
