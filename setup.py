"""Copies the top-level data folders (track presets, controller presets, replay profiles, shipped
weights) into the wheel as ``bulletdrive/_data/...`` so that an installed package finds them.
In a checkout, :mod:`bulletdrive.resources` reads them in place."""
from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

DATA_DIRS = {"tracks": "assets/tracks", "models": "assets/models", "controllers": "controllers",
             "replay": "replay"}


class BuildPyWithData(build_py):
    def run(self) -> None:
        super().run()
        root = Path(__file__).resolve().parent
        dest_root = Path(self.build_lib) / "bulletdrive" / "_data"
        for name, rel in DATA_DIRS.items():
            src = root / rel
            if not src.is_dir():
                continue
            dest = dest_root / name
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPyWithData})
