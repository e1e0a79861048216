"""``bulletdrive adapt`` on tiny inputs: frames from folders, files and videos; BN re-estimation changes only
the statistics; self-training writes a loadable checkpoint recording what it did; bad input is BadInput."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from bulletdrive.errors import BadInput
from bulletdrive.models.adapt import iter_frames, recalibrate_batchnorm, run_adapt
from bulletdrive.models.checkpoint import load_checkpoint, save_checkpoint
from bulletdrive.models.registry import create_model
from bulletdrive.models.transform import InputTransform


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    net = create_model("dsunet").eval()
    meta = {"architecture": "dsunet", "output": "sigmoid", "logit_offset": 0.0,
            "transform": InputTransform(height=32, width=64).to_dict()}
    path = tmp_path_factory.mktemp("ck") / "tiny.safetensors"
    save_checkpoint(path, net, meta)
    return path


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    rng = np.random.default_rng(0)
    for i in (1, 2, 10):  # natural order: 1, 2, 10
        img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        img[30:, 20:24] = 250  # a bright "line"
        cv2.imwrite(str(d / f"{i}.png"), img)
    return d


def test_frames_from_folder_file_and_video(frames_dir, tmp_path) -> None:
    assert len(list(iter_frames([frames_dir]))) == 3
    assert len(list(iter_frames([frames_dir, frames_dir / "1.png"], max_frames=4))) == 4
    vid = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(5):
        w.write(np.full((48, 64, 3), 40 * k, np.uint8))
    w.release()
    got = list(iter_frames([vid], stride=2))
    assert len(got) == 3 and got[0].shape == (48, 64, 3)


def test_bn_recalibration_sets_the_statistics() -> None:
    torch.manual_seed(0)
    net = create_model("dsunet").eval()
    x = torch.randn(6, 3, 32, 64) * 3 + 2
    before = {k: v.clone() for k, v in net.state_dict().items()}
    assert recalibrate_batchnorm(net, x, batch=3) > 0
    after = net.state_dict()
    assert not any(m.training for m in net.modules())  # back in eval mode
    changed = [k for k in after if not torch.equal(before[k], after[k])]
    assert changed and all(k.endswith(("running_mean", "running_var", "num_batches_tracked")) for k in changed)


def test_adapt_writes_a_checkpoint(tiny_ckpt, frames_dir, tmp_path) -> None:
    out = tmp_path / "a.safetensors"
    res = run_adapt(str(tiny_ckpt), [frames_dir], out, method="bn+self", steps=2, batch=2, high=0.5,
                    low=0.4, progress=False)
    assert res["frames"] == 3 and res["method"] == "bn+self" and res["steps"] == 2
    assert 0.0 <= res["pseudo_ignored_share"] <= 1.0
    net, meta = load_checkpoint(out)
    assert meta["adaptation"]["frames"] == 3 and meta["architecture"] == "dsunet"
    net0, _ = load_checkpoint(tiny_ckpt)
    assert any(not torch.equal(a, b) for a, b in zip(net.state_dict().values(), net0.state_dict().values()))


@pytest.mark.parametrize("kw, words", [
    (dict(method="dance"), "--method"),
    (dict(out="x.pt"), "safetensors"),
    (dict(frames=["/no/such/dir"]), "no such file"),
    (dict(low=0.8, high=0.2), "--low/--high"),
])
def test_bad_input(tiny_ckpt, frames_dir, tmp_path, kw, words) -> None:
    args = dict(model=str(tiny_ckpt), frames=[frames_dir], out=tmp_path / "o.safetensors", steps=1,
                progress=False)
    args.update(kw)
    with pytest.raises(BadInput, match=words):
        run_adapt(**args)
