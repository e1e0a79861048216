"""Small collection runs shared by the data tests (160x120, a few frames, 2 agents)."""

from __future__ import annotations

from pathlib import Path

import pytest

from bulletdrive.data.collect import run_collect

#: One small configuration used throughout (so runs can be compared byte for byte).
SMALL = dict(
    tracks="train-1,train-2",
    frames=8,
    resolution=(160, 120),
    agents=2,
    frames_per_unit=2,
    renderer="auto",
    seed=7,
    progress=False,
)


def collect_small(out: Path, **kw) -> Path:
    return run_collect(out=out, **{**SMALL, **kw})


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> Path:
    """A finished small dataset (workers=1)."""
    return collect_small(tmp_path_factory.mktemp("small") / "ds")
