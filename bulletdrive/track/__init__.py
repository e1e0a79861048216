"""Tracks: centerline geometry with lanes, the procedural generator, presets, meshing and track.json I/O."""
from __future__ import annotations

from typing import Any

from bulletdrive.track.generator import generate_track
from bulletdrive.track.geometry import Track
from bulletdrive.track.presets import list_presets, load_track
from bulletdrive.track.spec import TrackSpec

__all__ = ["Track", "TrackSpec", "TrackMeshes", "generate_track", "list_presets", "load_track", "mesh_cache_dir",
           "mesh_files", "track_meshes", "write_meshes"]

_MESH_NAMES = {"TrackMeshes", "mesh_cache_dir", "mesh_files", "track_meshes", "write_meshes"}


def __getattr__(name: str) -> Any:
    # meshing pulls in trimesh and PIL; import it only when asked for
    if name in _MESH_NAMES:
        from bulletdrive.track import mesh

        return getattr(mesh, name)
    raise AttributeError(f"module 'bulletdrive.track' has no attribute {name!r}")
