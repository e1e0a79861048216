"""ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or mcap storage) as replay logs, read with
``rosbags`` (its AnyReader; types from the bag's own message definitions, else ROS 2 Humble plus
bulletdrive's and Foxglove's, :func:`bulletdrive.replay.ros2_schemas.typestore`). Messages decode to the same
dicts as MCAP messages (ROS 1 CameraInfo's ``D K R P`` become ``d k r p``). :func:`write_bag` writes an MCAP
of ROS 2 messages as a ROS 1 or ROS 2 bag (tests, and handing a bulletdrive run to ROS tools)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput
from bulletdrive.replay.foxglove import ros_to_dict
from bulletdrive.replay.reader import ChannelInfo, LogFault, McapLog

_ROS1_UPPER = {"D": "d", "K": "k", "R": "r", "P": "p"}


def _bag_path(path: Path) -> Path:
    """The path AnyReader takes: the .bag file, or the rosbag2 folder (also for a .db3 inside it)."""
    if path.suffix.lower() == ".db3":
        return path.parent
    return path


class BagLog(McapLog):
    """A ROS 1 or ROS 2 bag opened for replay; same interface as :class:`McapLog`."""

    def __init__(self, path: str | Path) -> None:  # noqa: D107 - McapLog.__init__ is not called on purpose
        from rosbags.highlevel import AnyReader

        from bulletdrive.replay import ros2_schemas as rs

        self.path = Path(path)
        bag = _bag_path(self.path)
        if not bag.exists():
            raise BadInput(f"{self.path}: no such file or folder, expected a ROS bag")
        if bag.is_dir() and not (bag / "metadata.yaml").is_file():
            raise BadInput(f"{self.path}: a folder without metadata.yaml is not a ROS 2 bag")
        if bag.is_file() and bag.stat().st_size == 0:
            raise BadInput(f"{self.path}: empty file (0 bytes), expected a ROS 1 bag")
        self.size = sum(f.stat().st_size for f in bag.iterdir()) if bag.is_dir() else bag.stat().st_size
        self.metadata: dict[str, dict[str, str]] = {}
        self.fault: str | None = None
        self.indexed = True
        self._buffer = None
        try:
            self._reader = AnyReader([bag], default_typestore=rs.typestore())
            self._reader.open()
        except Exception as e:  # noqa: BLE001 - rosbags raises several types for damaged bags
            raise BadInput(f"{self.path}: cannot read the bag, truncated or corrupt? ({type(e).__name__}: {e})") from None
        self.profile = "ros1" if bag.is_file() else "ros2"
        self.channels: dict[int, ChannelInfo] = {}
        self._conns: dict[int, list[Any]] = {}
        t0, t1 = self._reader.start_time, self._reader.end_time
        by_topic: dict[str, int] = {}
        for conn in self._reader.connections:
            if conn.topic in by_topic:  # a topic recorded by several publishers: one channel
                cid = by_topic[conn.topic]
                self.channels[cid].count += conn.msgcount
                self._conns[cid].append(conn)
                continue
            cid = len(self.channels) + 1
            by_topic[conn.topic] = cid
            enc = "ros1" if self.profile == "ros1" else "cdr"
            self.channels[cid] = ChannelInfo(
                cid, conn.topic, enc, conn.msgtype, "ros1msg" if enc == "ros1" else "ros2msg",
                (conn.msgdef.data if hasattr(conn.msgdef, "data") else str(conn.msgdef or "")).encode(),
                conn.msgcount, t0 if conn.msgcount else None, t1 if conn.msgcount else None,
                decoder=self._decoder(conn.msgtype),
            )
            self._conns[cid] = [conn]

    def _decoder(self, msgtype: str) -> Any:
        reader = self._reader

        def decode(raw: bytes) -> dict[str, Any]:
            msg = ros_to_dict(reader.deserialize(raw, msgtype))
            if msgtype.endswith("/CameraInfo"):
                for up, low in _ROS1_UPPER.items():
                    if up in msg and low not in msg:
                        msg[low] = msg.pop(up)
            return msg

        return decode

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[ChannelInfo, int, bytes]]:
        """(channel, log_time_ns, payload) of ``topics`` in time order; :class:`LogFault` after the last good
        message of a damaged bag."""
        wanted = set(topics)
        conns = {id(c): cid for cid, cs in self._conns.items() if self.channels[cid].topic in wanted for c in cs}
        if not conns:
            return
        n = 0
        try:
            selected = [c for cs in self._conns.values() for c in cs if id(c) in conns]
            for conn, t_ns, raw in self._reader.messages(connections=selected):
                n += 1
                yield self.channels[conns[id(conn)]], int(t_ns), bytes(raw)
        except Exception as e:  # noqa: BLE001 - any failure inside the data is a fault of the bag
            self.fault = f"bag is truncated or corrupt after {n} messages of the selected topics ({type(e).__name__}: {e})"
            raise LogFault(self.fault) from None


def write_bag(mcap: str | Path, out: str | Path, kind: str = "ros2", storage: str = "sqlite3") -> Path:
    """Write every ROS 2 (CDR) message of the MCAP ``mcap`` into a ROS 1 bag (``kind="ros1"``, ``out`` a
    .bag file) or a ROS 2 bag folder (``kind="ros2"``, ``storage`` sqlite3 or mcap), with ``rosbags``."""
    from mcap.reader import make_reader

    from bulletdrive.replay import ros2_schemas as rs

    ts = rs.typestore()
    out = Path(out)
    if out.exists():
        raise BadInput(f"{out}: exists; a bag is written to a new path")
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(out)
    elif kind == "ros2":
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = Writer2(out, version=9, storage_plugin=plugin)
    else:
        raise ValueError(f"kind must be ros1 or ros2, got {kind!r}")
    conns: dict[int, Any] = {}
    with open(mcap, "rb") as f, writer:
        for schema, ch, msg in make_reader(f).iter_messages(log_time_order=True):
            if ch.message_encoding != "cdr":
                continue
            if ch.id not in conns:
                conns[ch.id] = writer.add_connection(
                    ch.topic, schema.name, typestore=rs.typestore(ros1=True) if kind == "ros1" else ts
                )
            data = ts.cdr_to_ros1(msg.data, schema.name) if kind == "ros1" else msg.data
            writer.write(conns[ch.id], msg.log_time, data)
    return out
