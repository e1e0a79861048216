"""Reading MCAP logs defensively: what a log contains (topics, schemas, counts, time range) and its messages
in log-time order, decoded by schema (ROS 2 CDR, protobuf, JSON).

An intact, indexed log is read through its summary and index. A log without a summary, or one cut short or
corrupted, is read as a stream up to the fault: everything before the fault is still available, and the
fault is kept in :attr:`McapLog.fault` (raised as :class:`LogFault` once the good messages are consumed).
Problems that leave nothing usable (empty file, not an MCAP) raise :class:`~bulletdrive.errors.BadInput`.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader

from bulletdrive.errors import BadInput
from bulletdrive.replay import foxglove

MAGIC = b"\x89MCAP0\r\n"
MAX_LOG_TIME_NS = (2**31 - 1) * 1_000_000_000
"""Latest log time replay accepts [ns]: the largest ROS 2 header stamp (int32 seconds, year 2038)."""


def _check_time(ch: "ChannelInfo", t: int, path: Path) -> int:
    if not 0 <= t <= MAX_LOG_TIME_NS:
        raise BadInput(f"{path}: {ch.topic}: log time {t} ns is beyond the largest ROS 2 stamp "
                       f"({MAX_LOG_TIME_NS} ns, 2^31-1 s)")
    return t


class LogFault(Exception):
    """The log is corrupt or truncated from some point on; messages before it were delivered."""


@dataclass
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes = field(repr=False, default=b"")
    count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    decoder: Callable[[bytes], dict[str, Any]] | None = field(repr=False, default=None)
    """Set by sources that decode their own payloads (bags, video files); None: by encoding."""

    @property
    def label(self) -> str:
        return f"{self.topic} [{self.schema_name or '-'}/{self.message_encoding}, {self.count}]"


def _note_time(ch: ChannelInfo, t: int) -> None:
    ch.count += 1
    ch.start_ns = t if ch.start_ns is None else min(ch.start_ns, t)
    ch.end_ns = t if ch.end_ns is None else max(ch.end_ns, t)


class McapLog:
    """One MCAP file opened for replay. ``channels`` by id; ``metadata`` by name; ``fault`` describes where
    reading stopped on a damaged log (None when intact)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            what = "not a file (a folder?)" if self.path.exists() else "no such file"
            raise BadInput(f"{self.path}: {what}, expected an MCAP log")
        size = self.path.stat().st_size
        if size == 0:
            raise BadInput(f"{self.path}: empty file (0 bytes), expected an MCAP log")
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
        if head != MAGIC:
            raise BadInput(
                f"{self.path}: not an MCAP log (starts with bytes {head.hex()}, expected the MCAP "
                f"magic {MAGIC.hex()})"
            )
        self.size = size
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.fault: str | None = None
        self.indexed = False
        self.profile = ""
        self._buffer: list[tuple[int, int, bytes]] | None = None  # (log_time, channel id, data) when streamed
        if not self._read_summary():
            self._scan_stream()

    # ------------------------------------------------------------------ opening
    def _read_summary(self) -> bool:
        try:
            with open(self.path, "rb") as f:
                reader = SeekingReader(f, validate_crcs=True)
                self.profile = reader.get_header().profile
                summary = reader.get_summary()
                if summary is None or summary.statistics is None or not summary.chunk_indexes:
                    return False
                counts = summary.statistics.channel_message_counts
                for cid, ch in summary.channels.items():
                    sc = summary.schemas.get(ch.schema_id)
                    self.channels[cid] = ChannelInfo(
                        cid,
                        ch.topic,
                        ch.message_encoding,
                        sc.name if sc else "",
                        sc.encoding if sc else "",
                        sc.data if sc else b"",
                        counts.get(cid, 0),
                    )
                self._channel_times(f, summary.chunk_indexes)
                for mi in reader.iter_metadata():
                    self.metadata[mi.name] = dict(mi.metadata)
            self.indexed = True
            return True
        except Exception:  # noqa: BLE001
            # Any failure of the footer/summary path means: read the log as a stream instead.
            self.channels.clear()
            self.metadata.clear()
            return False

    def _channel_times(self, f: Any, chunk_indexes: list[Any]) -> None:
        """Exact first/last log time per channel from the chunks' message indexes (chunk bounds if absent)."""
        for ci in chunk_indexes:
            exact: set[int] = set()
            if ci.message_index_offsets and ci.message_index_length:
                f.seek(min(ci.message_index_offsets.values()))
                blob = f.read(ci.message_index_length)
                try:
                    for rec in StreamReader(io.BytesIO(blob), skip_magic=True).records:
                        if isinstance(rec, MessageIndex) and rec.records and rec.channel_id in self.channels:
                            c = self.channels[rec.channel_id]
                            times = [t for t, _ in rec.records]
                            c.start_ns = min(times) if c.start_ns is None else min(c.start_ns, min(times))
                            c.end_ns = max(times) if c.end_ns is None else max(c.end_ns, max(times))
                            exact.add(rec.channel_id)
                except Exception:  # noqa: BLE001 - the stream ends at the last index record (EndOfFile)
                    pass
            for cid in ci.message_index_offsets:
                c = self.channels.get(cid)
                if c is not None and cid not in exact:
                    c.start_ns = (
                        ci.message_start_time
                        if c.start_ns is None
                        else min(c.start_ns, ci.message_start_time)
                    )
                    c.end_ns = ci.message_end_time if c.end_ns is None else max(c.end_ns, ci.message_end_time)

    def _scan_stream(self) -> None:
        """Read every record up to the end or the first fault, buffering the messages in memory."""
        self._buffer = []
        schemas: dict[int, Schema] = {}
        try:
            with open(self.path, "rb") as f:
                for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        sc = schemas.get(rec.schema_id)
                        self.channels.setdefault(
                            rec.id,
                            ChannelInfo(
                                rec.id,
                                rec.topic,
                                rec.message_encoding,
                                sc.name if sc else "",
                                sc.encoding if sc else "",
                                sc.data if sc else b"",
                            ),
                        )
                    elif isinstance(rec, Message):
                        ch = self.channels.get(rec.channel_id)
                        if ch is None:
                            raise LogFault(f"message on unknown channel {rec.channel_id}")
                        _note_time(ch, rec.log_time)
                        self._buffer.append((rec.log_time, rec.channel_id, rec.data))
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif getattr(rec, "profile", None) is not None and not self.profile:
                        self.profile = rec.profile
        except Exception as e:  # noqa: BLE001 - any parse error is a fault at this point of the file
            n = len(self._buffer)
            self.fault = f"log is truncated or corrupt after {n} readable messages ({type(e).__name__}: {e})"
        self._buffer.sort(key=lambda m: (m[0], m[1]))

    # ------------------------------------------------------------------ contents
    @property
    def topics(self) -> dict[str, ChannelInfo]:
        return {c.topic: c for c in self.channels.values()}

    def contents(self) -> str:
        """One line naming what the log holds: ``topics: /a [type/enc, N], ...``."""
        if not self.channels:
            if self.fault:
                return f"the log holds no readable channel: it is truncated or corrupt before any ({self.fault})"
            return "the log holds no channels"
        return "log contains " + ", ".join(
            c.label for c in sorted(self.channels.values(), key=lambda c: c.topic)
        )

    def time_range_ns(self) -> tuple[int | None, int | None]:
        starts = [c.start_ns for c in self.channels.values() if c.start_ns is not None]
        ends = [c.end_ns for c in self.channels.values() if c.end_ns is not None]
        return (min(starts) if starts else None, max(ends) if ends else None)

    def info(self) -> dict[str, Any]:
        """Topics, schemas, counts and time range (what ``replay --info`` prints)."""
        t0, t1 = self.time_range_ns()
        return {
            "log": str(self.path),
            "bytes": self.size,
            "profile": self.profile,
            "indexed": self.indexed,
            "fault": self.fault,
            "start_ns": t0,
            "end_ns": t1,
            "duration_s": None if t0 is None else (t1 - t0) * 1e-9,
            "messages": sum(c.count for c in self.channels.values()),
            "topics": [
                {
                    "topic": c.topic,
                    "schema": c.schema_name,
                    "schema_encoding": c.schema_encoding,
                    "message_encoding": c.message_encoding,
                    "count": c.count,
                    "start_ns": c.start_ns,
                    "end_ns": c.end_ns,
                }
                for c in sorted(self.channels.values(), key=lambda c: c.topic)
            ],
            "metadata": sorted(self.metadata),
        }

    # ------------------------------------------------------------------ messages
    def messages(self, topics: Iterable[str]) -> Iterator[tuple[ChannelInfo, int, bytes]]:
        """(channel, log_time_ns, payload) of ``topics`` in log-time order. Raises :class:`LogFault` after
        the last good message of a damaged log."""
        wanted = {c.id for c in self.channels.values() if c.topic in set(topics)}
        if self._buffer is not None:
            for t, cid, data in self._buffer:
                if cid in wanted:
                    yield self.channels[cid], _check_time(self.channels[cid], t, self.path), data
            if self.fault:
                raise LogFault(self.fault)
            return
        n = 0
        try:
            with open(self.path, "rb") as f:
                reader = SeekingReader(f, validate_crcs=True)
                names = [self.channels[c].topic for c in wanted]
                for _, ch, msg in reader.iter_messages(topics=names, log_time_order=True):
                    n += 1
                    yield self.channels[ch.id], _check_time(self.channels[ch.id], msg.log_time, self.path), msg.data
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001 - any failure inside the data section is a fault of the log
            self.fault = f"log is corrupt after {n} messages of the selected topics ({type(e).__name__}: {e})"
            raise LogFault(self.fault) from None


# ---------------------------------------------------------------------- decoding by schema
ROS2_IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
FOXGLOVE_IMAGE_TYPES = (foxglove.COMPRESSED_IMAGE, foxglove.RAW_IMAGE)


def _norm_ros(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) in (2, 3) else name


def image_kind(ch: ChannelInfo) -> str | None:
    """ "compressed", "raw" or "video" when the channel carries camera images in a supported schema, else None."""
    name = _norm_ros(ch.schema_name) if "/" in ch.schema_name else ch.schema_name
    if name in ("sensor_msgs/msg/CompressedImage", foxglove.COMPRESSED_IMAGE):
        return "compressed"
    if name in ("sensor_msgs/msg/Image", foxglove.RAW_IMAGE):
        return "raw"
    if name in ("foxglove_msgs/msg/CompressedVideo", foxglove.COMPRESSED_VIDEO):
        return "video"
    return None


def make_decoder(ch: ChannelInfo) -> Callable[[bytes], dict[str, Any]]:
    """A payload -> dict decoder for the channel, chosen by its message encoding and schema.
    Raises :class:`BadInput` naming the channel when the encoding is not one bulletdrive reads."""
    enc = ch.message_encoding
    if ch.decoder is not None:
        return ch.decoder
    try:
        if enc == "cdr" and ch.schema_encoding == "ros2msg":
            return foxglove.ros2_decoder(ch.schema_name, ch.schema_data.decode("utf-8"))
        if enc == "protobuf" and ch.schema_encoding == "protobuf":
            return foxglove.protobuf_decoder(ch.schema_name, ch.schema_data)
        if enc == "json":
            return foxglove.decode_json
    except Exception as e:  # noqa: BLE001 - whatever the reference decoders raise on a bad schema
        msg = " ".join(str(e).split())[:200] or type(e).__name__
        raise BadInput(
            f"{ch.topic}: cannot read schema {ch.schema_name!r} ({ch.schema_encoding}): {msg}"
        ) from None
    raise BadInput(
        f"{ch.topic}: unsupported message encoding {enc!r} with schema encoding "
        f"{ch.schema_encoding!r} (supported: cdr/ros2msg, protobuf/protobuf, json)"
    )


def header_time_ns(msg: dict[str, Any]) -> int | None:
    """Stamp of a decoded ROS 2 header (``header.stamp``) or Foxglove ``timestamp`` in ns, if any."""
    st = (msg.get("header") or {}).get("stamp") if isinstance(msg.get("header"), dict) else None
    if isinstance(st, dict) and "sec" in st:
        return int(st["sec"]) * 1_000_000_000 + int(st.get("nanosec", 0))
    ts = msg.get("timestamp")
    if isinstance(ts, dict) and "sec" in ts:
        return int(ts["sec"]) * 1_000_000_000 + int(ts.get("nsec", 0))
    return None


def camera_metadata(log: McapLog) -> dict[str, Any] | None:
    """The exact camera model a bulletdrive recording stored (``bulletdrive.camera`` metadata), if any."""
    md = log.metadata.get("bulletdrive.camera")
    if not md or "camera" not in md:
        return None
    from bulletdrive.io import loads_json

    d = loads_json(md["camera"], f"{log.path}: log metadata bulletdrive.camera")
    if not isinstance(d, dict):
        raise BadInput(f"{log.path}: log metadata bulletdrive.camera: expected a JSON object, got "
                       f"{type(d).__name__}")
    return d
