"""ROS 2 message (de)serialisation: the ``ros2msg`` schema language and its CDR wire format.

A compact, dependency-free codec for what ROS 2 writes into MCAP logs: plain CDR (XCDR1) as produced by
Fast DDS / rmw for ``message_encoding="cdr"``. A payload starts with a 4-byte encapsulation header
(``00 01 00 00`` little endian, ``00 00 00 00`` big endian); primitives are aligned to their size (at most 8)
relative to the end of that header; strings are a uint32 length including the NUL terminator, then the bytes;
sequences (``T[]``, ``T[<=N]``) are a uint32 count then the elements; fixed arrays (``T[N]``) have no count.

Schemas are ros2msg text as MCAP stores it: the top-level definition, then each dependency after a line of
``=`` and a ``MSG: pkg/Name`` line. :func:`parse_schema` turns that text into a :class:`MessageCodec` that
decodes a payload into a ``dict`` (nested messages as dicts; ``uint8[]``/``char[]`` as ``bytes``; other
primitive arrays as numpy arrays) and encodes a dict back (missing fields get zero values).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

# name -> (struct code, size); byte and char are uint8 on the wire.
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("B", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
_BYTES_TYPES = ("uint8", "byte", "char")
_SEPARATOR = re.compile(r"^=+\s*$")
_FIELD = re.compile(r"^([A-Za-z][\w/]*)(?:<=\d+)?(\[(?:<=)?(\d*)\])?\s+([A-Za-z]\w*)(.*)$")
CDR_LE = b"\x00\x01\x00\x00"
CDR_BE = b"\x00\x00\x00\x00"


class CdrError(ValueError):
    """A payload or schema that does not follow the CDR / ros2msg rules."""


@dataclass(frozen=True)
class Field:
    name: str
    type: str
    """Primitive name, ``string``/``wstring`` or a fully qualified message name ``pkg/Name``."""
    array: int | None
    """None: scalar; -1: sequence (variable length); N >= 0: fixed array of N."""


def _normalise(type_name: str, package: str) -> str:
    """``pkg/msg/Name`` and ``pkg/Name`` -> ``pkg/Name``; a bare ``Name`` refers to the current package."""
    if type_name in PRIMITIVES or type_name in ("string", "wstring"):
        return type_name
    if type_name == "Header":
        return "std_msgs/Header"
    parts = type_name.split("/")
    if len(parts) == 1:
        return f"{package}/{parts[0]}"
    return f"{parts[0]}/{parts[-1]}"


def _parse_fields(text: str, package: str) -> list[Field]:
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if not m:
            raise CdrError(f"cannot parse ros2msg line {raw.strip()!r}")
        type_name, arr, size, name, rest = m.groups()
        if rest.strip().startswith("=") or (name.isupper() and "=" in line):
            continue  # a constant, not on the wire
        array = None if arr is None else (int(size) if size and "<=" not in arr else -1)
        fields.append(Field(name, _normalise(type_name, package), array))
    return fields


def parse_schema(name: str, text: str) -> MessageCodec:
    """Codec for the message ``name`` (e.g. ``sensor_msgs/msg/CompressedImage``) from ros2msg ``text``."""
    package = name.split("/")[0]
    defs: dict[str, list[Field]] = {}
    blocks: list[tuple[str, list[str]]] = [(_normalise(name, package), [])]
    for line in text.splitlines():
        if _SEPARATOR.match(line):
            blocks.append(("", []))
        elif line.startswith("MSG:") and not blocks[-1][0]:
            blocks[-1] = (_normalise(line[4:].strip(), package), [])
        else:
            blocks[-1][1].append(line)
    for full, lines in blocks:
        if full:
            defs[full] = _parse_fields("\n".join(lines), full.split("/")[0])
    return MessageCodec(_normalise(name, package), defs)


class MessageCodec:
    """Decode/encode one ROS 2 message type (and its dependencies) in CDR."""

    def __init__(self, root: str, defs: dict[str, list[Field]]) -> None:
        self.root = root
        self.defs = defs
        self._check(root, set())

    def _check(self, name: str, seen: set[str]) -> None:
        if name not in self.defs:
            raise CdrError(f"schema lacks the definition of {name}")
        seen.add(name)
        for f in self.defs[name]:
            if f.type not in PRIMITIVES and f.type not in ("string", "wstring") and f.type not in seen:
                self._check(f.type, seen)

    # ------------------------------------------------------------------ decode
    def decode(self, data: bytes | memoryview) -> dict[str, Any]:
        buf = memoryview(data)
        if len(buf) < 4:
            raise CdrError(f"CDR payload of {len(buf)} bytes is shorter than its 4-byte header")
        if bytes(buf[:2]) not in (b"\x00\x01", b"\x00\x00"):
            raise CdrError(f"CDR encapsulation {bytes(buf[:2]).hex()} is not plain CDR (0001/0000)")
        reader = _Reader(buf[4:], "<" if buf[1] == 1 else ">")
        try:
            return reader.message(self.defs, self.root)
        except (struct.error, IndexError, UnicodeDecodeError) as e:
            raise CdrError(f"truncated or malformed {self.root} payload ({e})") from None

    # ------------------------------------------------------------------ encode
    def encode(self, msg: dict[str, Any]) -> bytes:
        w = _Writer()
        w.message(self.defs, self.root, msg)
        return CDR_LE + bytes(w.buf)


class _Reader:
    def __init__(self, buf: memoryview, order: str) -> None:
        self.buf, self.pos, self.order = buf, 0, order

    def _align(self, n: int) -> None:
        self.pos += (-self.pos) % n

    def prim(self, t: str) -> Any:
        code, size = PRIMITIVES[t]
        self._align(size)
        (v,) = struct.unpack_from(self.order + code, self.buf, self.pos)
        self.pos += size
        return v

    def string(self) -> str:
        n = self.prim("uint32")
        if n == 0:
            return ""
        if self.pos + n > len(self.buf):
            raise IndexError("string runs past the end")
        s = bytes(self.buf[self.pos : self.pos + n - 1]).decode("utf-8")
        self.pos += n
        return s

    def message(self, defs: dict[str, list[Field]], name: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in defs[name]:
            if f.array is None:
                out[f.name] = self.value(defs, f.type)
                continue
            n = self.prim("uint32") if f.array < 0 else f.array
            if f.type in PRIMITIVES:
                code, size = PRIMITIVES[f.type]
                if n:
                    self._align(size)
                end = self.pos + n * size
                if end > len(self.buf):
                    raise IndexError(f"{f.name}: array runs past the end")
                if f.type in _BYTES_TYPES:
                    out[f.name] = bytes(self.buf[self.pos : end])
                else:
                    dt = np.dtype("?" if code == "?" else self.order + code)
                    out[f.name] = np.frombuffer(self.buf, dtype=dt, count=n, offset=self.pos).copy()
                self.pos = end
            else:
                out[f.name] = [self.value(defs, f.type) for _ in range(n)]
        return out

    def value(self, defs: dict[str, list[Field]], t: str) -> Any:
        if t in PRIMITIVES:
            return self.prim(t)
        if t == "string":
            return self.string()
        if t == "wstring":
            raise CdrError("wstring fields are not supported")
        return self.message(defs, t)


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray()

    def _align(self, n: int) -> None:
        self.buf.extend(b"\x00" * ((-len(self.buf)) % n))

    def prim(self, t: str, v: Any) -> None:
        code, size = PRIMITIVES[t]
        self._align(size)
        self.buf.extend(struct.pack("<" + code, v))

    def string(self, s: str) -> None:
        b = s.encode("utf-8") + b"\x00"
        self.prim("uint32", len(b))
        self.buf.extend(b)

    def message(self, defs: dict[str, list[Field]], name: str, msg: dict[str, Any]) -> None:
        for f in defs[name]:
            v = msg.get(f.name)
            if f.array is None:
                self.value(defs, f.type, v)
                continue
            if v is None:
                v = [] if f.array < 0 else [0] * f.array
            n = len(v)
            if f.array >= 0 and n != f.array:
                raise CdrError(f"{name}.{f.name}: expected {f.array} values, got {n}")
            if f.array < 0:
                self.prim("uint32", n)
            if f.type in PRIMITIVES:
                code, size = PRIMITIVES[f.type]
                if n:
                    self._align(size)
                if f.type in _BYTES_TYPES and isinstance(v, (bytes, bytearray, memoryview)):
                    self.buf.extend(v)
                else:
                    dt = np.dtype("?" if code == "?" else "<" + code)
                    self.buf.extend(np.asarray(v, dtype=dt).tobytes())
            else:
                for item in v:
                    self.value(defs, f.type, item)

    def value(self, defs: dict[str, list[Field]], t: str, v: Any) -> None:
        if t in PRIMITIVES:
            code = PRIMITIVES[t][0]
            self.prim(t, (0.0 if code in "fd" else (False if code == "?" else 0)) if v is None else v)
        elif t == "string":
            self.string(v or "")
        elif t == "wstring":
            raise CdrError("wstring fields are not supported")
        else:
            self.message(defs, t, v or {})
