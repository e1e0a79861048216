"""Foxglove image schemas: ``foxglove.CompressedImage`` and ``foxglove.RawImage`` in protobuf and JSON.

Writing: :func:`protobuf_schema` gives the serialized ``FileDescriptorSet`` MCAP stores for schema encoding
``protobuf`` (built in code from the published .proto definitions, field numbers included) and
:func:`json_schema` the ``jsonschema`` text. Reading: :func:`protobuf_decoder` builds message classes from the
``FileDescriptorSet`` *in the log* (so logs from other writers decode by their own schema), and
:func:`decode_json` parses JSON messages (``bytes`` fields base64, as Foxglove writes them).
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from google.protobuf.json_format import MessageToDict

COMPRESSED_IMAGE = "foxglove.CompressedImage"
RAW_IMAGE = "foxglove.RawImage"

_F = descriptor_pb2.FieldDescriptorProto
# name -> [(field, number, type, type_name)] as in foxglove's CompressedImage.proto / RawImage.proto
_FIELDS: dict[str, list[tuple[str, int, int, str]]] = {
    "CompressedImage": [
        ("timestamp", 1, _F.TYPE_MESSAGE, ".google.protobuf.Timestamp"),
        ("frame_id", 4, _F.TYPE_STRING, ""),
        ("data", 2, _F.TYPE_BYTES, ""),
        ("format", 3, _F.TYPE_STRING, ""),
    ],
    "RawImage": [
        ("timestamp", 1, _F.TYPE_MESSAGE, ".google.protobuf.Timestamp"),
        ("frame_id", 7, _F.TYPE_STRING, ""),
        ("width", 2, _F.TYPE_FIXED32, ""),
        ("height", 3, _F.TYPE_FIXED32, ""),
        ("encoding", 4, _F.TYPE_STRING, ""),
        ("step", 5, _F.TYPE_FIXED32, ""),
        ("data", 6, _F.TYPE_BYTES, ""),
    ],
}


def _file_proto(short: str) -> descriptor_pb2.FileDescriptorProto:
    fp = descriptor_pb2.FileDescriptorProto(
        name=f"foxglove/{short}.proto",
        package="foxglove",
        syntax="proto3",
        dependency=["google/protobuf/timestamp.proto"],
    )
    msg = fp.message_type.add(name=short)
    for name, number, ftype, type_name in _FIELDS[short]:
        f = msg.field.add(name=name, number=number, type=ftype, label=_F.LABEL_OPTIONAL, json_name=name)
        if type_name:
            f.type_name = type_name
    return fp


@cache
def protobuf_schema(name: str) -> bytes:
    """Serialized FileDescriptorSet (with google/protobuf/timestamp.proto) for ``foxglove.<Name>``."""
    short = name.split(".")[-1]
    if short not in _FIELDS:
        raise KeyError(f"no protobuf schema for {name}")
    ts = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(ts)
    fds = descriptor_pb2.FileDescriptorSet(file=[ts, _file_proto(short)])
    return fds.SerializeToString()


def protobuf_decoder(name: str, schema_data: bytes) -> Callable[[bytes], dict[str, Any]]:
    """A function decoding protobuf payloads of message ``name`` described by the log's FileDescriptorSet
    into a dict with the proto field names (``bytes`` kept as bytes, ``timestamp`` as ``{sec, nsec}``)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    added: set[str] = set()
    while pending:  # add files after their dependencies
        progress = False
        for fp in list(pending):
            if all(d in added for d in fp.dependency):
                pool.Add(fp)
                added.add(fp.name)
                pending.remove(fp)
                progress = True
        if not progress:
            raise ValueError(
                f"FileDescriptorSet of {name} misses dependencies "
                f"{sorted({d for fp in pending for d in fp.dependency} - added)}"
            )
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    def decode(data: bytes) -> dict[str, Any]:
        m = cls.FromString(data)
        out: dict[str, Any] = {}
        for fd in m.DESCRIPTOR.fields:
            v = getattr(m, fd.name)
            if fd.message_type is not None and fd.message_type.full_name == "google.protobuf.Timestamp":
                v = {"sec": v.seconds, "nsec": v.nanos}
            elif fd.message_type is not None:
                v = MessageToDict(v, preserving_proto_field_name=True)
            out[fd.name] = v
        return out

    return decode


def encode_protobuf(name: str, msg: dict[str, Any]) -> bytes:
    """Serialize ``msg`` (fields as in :func:`protobuf_decoder`) as ``foxglove.<Name>``."""
    cls = _message_class(name)
    kw = dict(msg)
    ts = kw.pop("timestamp", {"sec": 0, "nsec": 0})
    m = cls(**kw)
    m.timestamp.seconds, m.timestamp.nanos = int(ts["sec"]), int(ts["nsec"])
    return m.SerializeToString()


@cache
def _message_class(name: str) -> type:
    pool = descriptor_pool.DescriptorPool()
    for fp in descriptor_pb2.FileDescriptorSet.FromString(protobuf_schema(name)).file:
        pool.Add(fp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


_TIME_JSON = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}


def json_schema(name: str) -> bytes:
    """``jsonschema`` text of ``foxglove.<Name>`` as Foxglove publishes it (bytes fields base64)."""
    short = name.split(".")[-1]
    props: dict[str, Any] = {"timestamp": _TIME_JSON, "frame_id": {"type": "string"}}
    if short == "CompressedImage":
        props.update(data={"type": "string", "contentEncoding": "base64"}, format={"type": "string"})
    elif short == "RawImage":
        props.update(
            width={"type": "integer", "minimum": 0},
            height={"type": "integer", "minimum": 0},
            encoding={"type": "string"},
            step={"type": "integer", "minimum": 0},
            data={"type": "string", "contentEncoding": "base64"},
        )
    else:
        raise KeyError(f"no JSON schema for {name}")
    return json.dumps({"title": name, "type": "object", "properties": props}).encode()


def encode_json(msg: dict[str, Any]) -> bytes:
    out = dict(msg)
    if isinstance(out.get("data"), (bytes, bytearray, memoryview)):
        out["data"] = base64.b64encode(bytes(out["data"])).decode("ascii")
    return json.dumps(out).encode()


def decode_json(data: bytes) -> dict[str, Any]:
    """A JSON Foxglove image message; ``data`` decoded from base64 to bytes."""
    msg = json.loads(data)
    if not isinstance(msg, dict):
        raise ValueError("JSON message is not an object")
    if isinstance(msg.get("data"), str):
        msg["data"] = base64.b64decode(msg["data"], validate=True)
    return msg
