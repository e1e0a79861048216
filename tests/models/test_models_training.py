"""Training: a few steps lower the eq.-1 loss; checkpoints, curve, resume; bad input exits 2."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.cli import main
from bulletdrive.errors import BadInput
from bulletdrive.models.checkpoint import read_metadata
from bulletdrive.models.training import run_train

from .conftest import write_dataset

# One intra-op thread: the suite runs on 2 xdist workers on 2 cores, and on these tiny 16x32 steps two threads
# spent most of their time waiting for each other (12 steps: 51 s with 1 thread, 146 s with 2, at load ~9).
FAST = dict(input_hw=(16, 32), batch=4, lr=1e-3, progress=False, precision="fp32", threads=1)


@pytest.fixture(scope="module")
def trained(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "d.safetensors"
    res = run_train(model="dsunet", data=tiny_dataset, out=out, epochs=5, max_steps=12, augment=False,
                    max_val_frames=4, **FAST)
    return out, res


def test_few_steps_lower_the_loss(trained):
    out, res = trained
    loss = res["history"]["loss"]
    assert res["steps"] == 12 and len(loss) == 12
    assert np.mean(loss[-3:]) < 0.8 * np.mean(loss[:3])


def test_outputs_written(trained):
    out, res = trained
    stem = out.parent / "d"
    for suffix in (".safetensors", ".last.safetensors", ".state.pt", ".curve.png", ".metrics.json"):
        assert Path(f"{stem}{suffix}").is_file(), suffix
    png = cv2.imread(f"{stem}.curve.png")
    assert png is not None and png.shape[0] > 100
    meta = read_metadata(out)
    assert meta["architecture"] == "dsunet"
    assert meta["transform"]["height"] == 16 and meta["transform"]["width"] == 32
    assert meta["training"]["lr"] == 1e-3
    pf = meta["train_positive_fraction"]
    assert 0.01 < pf < 0.2 and meta["logit_offset"] == pytest.approx(np.log((1 - pf) / pf))
    last = read_metadata(out.parent / "d.last.safetensors")
    assert last["training"]["steps"] == 12
    assert meta["training"]["steps"] == meta["metrics"]["best_val"]["step"]  # best = best validation F1
    assert meta["training"]["data"]["val_frames"] == 4  # held-out block of the 48 frames
    val = res["history"]["val"]
    assert val and set(val[-1]) >= {"f1", "precision", "recall", "accuracy", "step"}
    assert meta["metrics"]["best_val"]["f1"] == pytest.approx(max(v["f1"] for v in val))
    summary = json.loads(Path(f"{stem}.metrics.json").read_text())
    assert summary["steps"] == 12


def test_resume_continues(trained, tmp_path):
    out, _ = trained
    import shutil

    for f in out.parent.glob("d.*"):
        shutil.copy(f, tmp_path / f.name)
    from bulletdrive.models import training

    ds = Path(read_metadata(out)["training"]["data"]["train"][0])
    res = training.run_train(model="dsunet", data=ds, out=tmp_path / "d.safetensors", epochs=5, max_steps=16,
                             resume=True, augment=False, max_val_frames=4, **FAST)
    assert res["steps"] == 16
    assert len(res["history"]["loss"]) == 16  # the first 12 steps' history is carried over
    with pytest.raises(BadInput, match="training state is for model 'dsunet', not 'unet'"):
        training.run_train(model="unet", data=ds, out=tmp_path / "d.safetensors", max_steps=17, resume=True,
                           **FAST)


def test_cli_train_and_eval(tiny_dataset, tiny_val_dataset, tmp_path, capsys):
    out = tmp_path / "m.safetensors"
    rc = main(["train", "--model", "dsunet", "--data", str(tiny_dataset), "--val", str(tiny_val_dataset),
               "--input", "16x32", "--max-steps", "3", "--batch", "2", "--precision", "fp32", "--out", str(out),
               "--threads", "1", "--quiet", "--json"])  # 1 thread: as FAST
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 3 and summary["val_frames"] == 12
    rc = main(["eval-seg", "--model", str(out), "--data", str(tiny_val_dataset), "--out", str(tmp_path / "ev"),
               "--json", "--quiet"])
    assert rc == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    assert {"model", "frames", "accuracy", "precision", "recall", "f1"} <= set(res)
    assert res["frames"] == 12 and res["resolution"] == [128, 96]
    assert json.loads((tmp_path / "ev" / "metrics.json").read_text())["f1"] == res["f1"]
    assert "Accuracy" in captured.err and "dsunet (paper)" in captured.err
    assert res["logit_offset"] == pytest.approx(read_metadata(out)["logit_offset"]) and res["logit_offset"] > 1
    assert main(["eval-seg", "--model", str(out), "--data", str(tiny_val_dataset), "--raw", "--json",
                 "--quiet"]) == 0
    raw = json.loads(capsys.readouterr().out)
    assert raw["logit_offset"] == 0.0 and raw["recall"] >= res["recall"]
    rc = main(["export", "--model", str(out), "--out", str(tmp_path / "m.onnx")])
    assert rc == 0 and (tmp_path / "m.onnx").stat().st_size > 1e6
    # --init from another architecture's checkpoint
    assert main(["train", "--model", "unet", "--data", str(tiny_dataset), "--init", str(out), "--input", "16x32",
                 "--max-steps", "1", "--out", str(tmp_path / "u.safetensors"), "--quiet"]) == 2
    assert "is a 'dsunet' model, expected 'unet'" in capsys.readouterr().err
    assert not (tmp_path / "u.safetensors").exists()


def _mismatched(root: Path) -> Path:
    write_dataset(root, 4, seed=3)
    cv2.imwrite(str(root / "masks" / "000002.png"), np.zeros((50, 60), np.uint8))
    return root


@pytest.mark.parametrize("case", ["missing", "empty", "mismatch", "file"])
def test_bad_data_exits_2(case, tmp_path, capsys):
    data = {"missing": tmp_path / "nope", "empty": tmp_path / "empty", "file": tmp_path / "f.txt",
            "mismatch": tmp_path / "mm"}[case]
    if case == "empty":
        data.mkdir()
    elif case == "file":
        data.write_text("x")
    elif case == "mismatch":
        _mismatched(data)
    out = tmp_path / "o.safetensors"
    rc = main(["train", "--model", "dsunet", "--data", str(data), "--input", "16x32", "--max-steps", "1",
               "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert str(data.name) in err
    if case == "mismatch":
        assert "frame 2: mask of shape (50, 60) does not match the image (96, 128)" in err
    assert not out.exists()


def test_bad_arguments_exit_2(tiny_dataset, tmp_path, capsys):
    for argv in (["--model", "resnet"], ["--input", "100x100"], ["--max-steps", "0"]):
        rc = main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "x.safetensors"), "--quiet",
                   *argv])
        assert rc == 2, argv
    assert capsys.readouterr().err.count("\n") == 3
