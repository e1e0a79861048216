"""Shipped track presets (``assets/tracks/NAME/track.json``) and loading a track by name or path."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from bulletdrive.errors import BadInput
from bulletdrive.resources import list_named, resource_dir

if TYPE_CHECKING:  # geometry pulls in numpy/scipy: imported where a track is loaded
    from bulletdrive.track.geometry import Track


def list_presets() -> list[str]:
    """Names of the shipped track presets (folders of assets/tracks holding a track.json), sorted."""
    return [n for n in list_named("tracks", "") if (resource_dir("tracks") / n / "track.json").is_file()]


def preset_path(name: str) -> Path:
    """track.json of preset ``name``; unknown names raise BadInput listing the known ones."""
    path = resource_dir("tracks") / name / "track.json"
    if not path.is_file():
        known = ", ".join(list_presets()) or "none installed"
        raise BadInput(f"track {name!r}: no such preset or file (known presets: {known})")
    return path


def load_track(name_or_path: str | Path) -> Track:
    """A track from a preset name (``track7``), a folder holding track.json, or a track.json path."""
    from bulletdrive.track.geometry import Track

    p = Path(name_or_path)
    if p.suffix == ".json" or p.exists() or len(p.parts) > 1:
        if p.is_dir():
            p = p / "track.json"
        if not p.is_file():
            raise BadInput(f"{p}: no such track file")
        return Track.load(p)
    return Track.load(preset_path(str(name_or_path)))
