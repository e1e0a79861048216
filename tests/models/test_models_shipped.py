"""The shipped weights (assets/models) reach the issue's F1 targets on fresh held-out track7 frames with
agents, scored at 640x480 against the exact labels. Slow: collects its own small test set."""
from __future__ import annotations

import pytest

from bulletdrive.models.evaluation import run_eval_seg
from bulletdrive.resources import resource_dir

TARGETS = {"dsunet": 0.90, "unet": 0.92}
SIZE_LIMIT = {"dsunet": 25e6, "unet": 64e6}


@pytest.fixture(scope="module")
def track7_frames(tmp_path_factory):
    from bulletdrive.data.collect import run_collect

    out = tmp_path_factory.mktemp("t7") / "track7"
    run_collect(["track7"], 40, out, seed=1234, agents=6, progress=False)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_shipped_model_reaches_target(name, track7_frames):
    path = resource_dir("models") / f"{name}.safetensors"
    if not path.is_file():
        pytest.skip(f"no shipped weights at {path} (scripts/train_shipped.py makes them)")
    assert path.stat().st_size <= SIZE_LIMIT[name]
    res = run_eval_seg(name, track7_frames, progress=False)
    assert res["frames"] == 40 and res["resolution"] == [640, 480]
    assert res["f1"] >= TARGETS[name], res
