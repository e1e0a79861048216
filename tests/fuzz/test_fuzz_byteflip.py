"""A seeded random-byte-flip run over a recorded log: each mutated copy replays (in-process, with a cheap
stand-in perception) to one of three honest ends: complete (every frame processed or counted as skipped),
exit-1-style WorkFailed with ``complete: false`` and only ``*.partial`` data files, or a one-line BadInput
with nothing written. Never a traceback, never an output that claims to be whole when it is not."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay

from tests.replay.conftest import FakePerception

from .corpus import CAM, flip_bytes, road

FLIPS = 25
"""Mutated copies per run (the full 1,000 are in scripts/fuzz_bench.py)."""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with McapRecorder(path, CAM, chunk_size=4096) as rec:
        rec.write_camera_info(0.0)
        for i in range(8):
            rec.write_image(0.1 * i, road(i))
            rec.write_vehicle(0.1 * i, 15.0, 0.01)
    return path.read_bytes()


def check_outcome(run, out) -> str:
    """Run ``run()`` (a replay into ``out``) and check its end is honest; returns "complete", "failed" or
    "rejected"."""
    try:
        m = run()
    except WorkFailed as e:
        assert "\n" not in str(e)
        m = json.loads((out / "metrics.json").read_text())
        assert m["complete"] is False and m["error"]
        assert not (out / "frames.csv").exists() and not (out / "annotated.mcap").exists()
        assert (out / "frames.csv.partial").is_file()
        return "failed"
    except BadInput as e:
        assert "\n" not in str(e)
        assert not out.exists() or not any(p.name != "metrics.json" for p in out.iterdir())
        if (out / "metrics.json").exists():
            assert json.loads((out / "metrics.json").read_text())["complete"] is False
        return "rejected"
    assert m["complete"] is True and (out / "frames.csv").is_file() and (out / "annotated.mcap").is_file()
    assert not list(out.glob("*.partial"))
    return "complete"


def test_seeded_byte_flips_over_a_recorded_log(recorded, tmp_path) -> None:
    rng = np.random.default_rng(20261216)
    ends: dict[str, int] = {}
    for k in range(FLIPS):
        bad = tmp_path / f"m{k}.mcap"
        bad.write_bytes(flip_bytes(recorded, rng, int(rng.integers(1, 12))))
        out = tmp_path / f"o{k}"
        end = check_outcome(lambda: run_replay(bad, out=out, controller=None, progress=False,
                                               perception_factory=FakePerception), out)
        ends[end] = ends.get(end, 0) + 1
    assert sum(ends.values()) == FLIPS
    assert len(ends) >= 2, ends  # the flips reach both the payloads and the structure of the log
