"""Log sources behind the replay reader's interface (:class:`~bulletdrive.replay.reader.McapLog`: channels,
``messages(topics)``, metadata, fault): MCAP files, ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or
mcap storage) through ``rosbags`` (:mod:`.bag`), and plain video files through PyAV (:mod:`.video`).
:func:`open_log` picks the source from the path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput


def log_kind(path: str | Path) -> str:
    """``mcap``, ``ros1``, ``ros2`` (a rosbag2 folder or its .db3) or ``video``, from the path alone."""
    from bulletdrive.video import VIDEO_SUFFIXES

    p = Path(path)
    if p.is_dir():
        return "ros2"
    suffix = p.suffix.lower()
    if suffix == ".bag":
        return "ros1"
    if suffix == ".db3":
        return "ros2"
    if suffix in VIDEO_SUFFIXES:
        return "video"
    return "mcap"


def open_log(path: str | Path, speed_mps: float | None = None, camera: Any = None) -> Any:
    """The log at ``path`` opened for replay. ``speed_mps`` (video files only): a constant speed [m/s]
    standing in for odometry."""
    from bulletdrive.replay.reader import McapLog

    kind = log_kind(path)
    if speed_mps is not None and kind != "video":
        raise BadInput(f"--speed-mps: only for video files (the {kind} log {path} carries its own signals)")
    if kind in ("ros1", "ros2"):
        from bulletdrive.replay.sources.bag import BagLog

        return BagLog(path)
    if kind == "video":
        from bulletdrive.replay.sources.video import VideoLog

        return VideoLog(path, speed_mps=speed_mps)
    return McapLog(path)
