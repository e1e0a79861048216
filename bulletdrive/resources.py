"""Where shipped data lives: track presets, controller presets, replay profiles, shipped weights.

In a checkout the top-level folders (``assets/tracks``, ``assets/models``, ``controllers``, ``replay``) are
read in place; an installed wheel carries copies under ``bulletdrive/_data/`` (see setup.py)."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

Kind = Literal["tracks", "models", "controllers", "replay"]
_CHECKOUT = {"tracks": "assets/tracks", "models": "assets/models", "controllers": "controllers",
             "replay": "replay"}


def resource_dir(kind: Kind) -> Path:
    """Folder holding the shipped data of ``kind`` (checkout first, then the installed copy)."""
    pkg = Path(__file__).resolve().parent
    checkout = pkg.parent / _CHECKOUT[kind]
    if checkout.is_dir() and (pkg.parent / "pyproject.toml").is_file():
        return checkout
    return pkg / "_data" / kind


def resolve_named(kind: Kind, name_or_path: str, suffix: str) -> Path | None:
    """A preset by name (``mpc`` -> ``controllers/mpc.toml``) or an existing path; None if neither exists."""
    p = Path(name_or_path)
    if p.exists():
        return p
    cand = resource_dir(kind) / f"{name_or_path}{suffix}"
    return cand if cand.exists() else None


def list_named(kind: Kind, suffix: str) -> list[str]:
    """Names of the shipped presets of ``kind`` with files (or folders, for suffix '') ending in ``suffix``."""
    d = resource_dir(kind)
    if not d.is_dir():
        return []
    if suffix == "":
        return sorted(p.name for p in d.iterdir() if p.is_dir() and not p.name.startswith((".", "_")))
    return sorted(p.name[: -len(suffix)] for p in d.glob(f"*{suffix}"))
