"""Tracks: centerline geometry with lanes, the procedural generator, presets, meshing and track.json I/O.

Public API (imported lazily on first use, so ``import bulletdrive.track`` loads no numpy/scipy/trimesh)."""
from __future__ import annotations

from bulletdrive.lazy import lazy_getattr

_API = {
    "generate_track": "generator", "Track": "geometry", "list_presets": "presets", "load_track": "presets",
    "TrackSpec": "spec", "TrackMeshes": "mesh", "mesh_cache_dir": "mesh", "mesh_files": "mesh",
    "track_meshes": "mesh", "write_meshes": "mesh",
}
__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
