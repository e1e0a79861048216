"""Tracks: centerline geometry with lanes, the procedural generator, presets, meshing and track.json I/O."""
from __future__ import annotations

from bulletdrive.track.generator import generate_track
from bulletdrive.track.geometry import Track
from bulletdrive.track.presets import list_presets, load_track
from bulletdrive.track.spec import TrackSpec

__all__ = ["Track", "TrackSpec", "generate_track", "list_presets", "load_track"]
