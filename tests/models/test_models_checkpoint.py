"""Checkpoints: safetensors + JSON metadata round trip, float16, and clear errors for bad files."""
from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import torch

from bulletdrive.cli import main
from bulletdrive.errors import BadInput
from bulletdrive.models.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from bulletdrive.models.registry import create_model
from bulletdrive.models.segmenter import load_segmenter, resolve_checkpoint
from bulletdrive.models.transform import InputTransform


@pytest.fixture(scope="module")
def dsunet_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    model = create_model("dsunet").eval()
    path = tmp_path_factory.mktemp("ck") / "d.safetensors"
    tr = InputTransform(crop_top=0.5, height=32, width=64)
    save_checkpoint(path, model, {"architecture": "dsunet", "transform": tr, "metrics": {"f1": 0.5},
                                  "training": {"data": ["x"]}})
    return path, model


def test_round_trip_exact(dsunet_ckpt):
    path, model = dsunet_ckpt
    loaded, meta = load_checkpoint(path)
    assert meta["architecture"] == "dsunet" and meta["output"] == "sigmoid" and meta["dtype"] == "float32"
    assert meta["transform"]["crop_top"] == 0.5 and meta["metrics"]["f1"] == 0.5
    assert {"bulletdrive", "torch", "safetensors", "python"} <= set(meta["versions"])
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        assert torch.equal(a, b), k
    # the header is plain JSON: 8-byte little-endian length, then the header with our metadata
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    assert json.loads(header["__metadata__"]["bulletdrive"])["architecture"] == "dsunet"


def test_half_precision_is_smaller_and_close(tmp_path, dsunet_ckpt):
    path, model = dsunet_ckpt
    half = tmp_path / "h.safetensors"
    save_checkpoint(half, model, {"architecture": "dsunet", "transform": read_metadata(path)["transform"]},
                    half=True)
    assert half.stat().st_size < 0.55 * path.stat().st_size
    m16, meta = load_checkpoint(half)
    assert meta["dtype"] == "float16"
    assert next(m16.parameters()).dtype == torch.float32
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    a = load_segmenter(path).predict(rgb)
    b = load_segmenter(half).predict(rgb)
    assert np.abs(a - b).max() < 0.02


def test_truncated_and_garbage_files(tmp_path, dsunet_ckpt):
    path, _ = dsunet_ckpt
    raw = path.read_bytes()
    for name, data in [("trunc.safetensors", raw[: len(raw) // 2]), ("short.safetensors", raw[:5]),
                       ("garbage.safetensors", b"\x00" * 64), ("empty.safetensors", b"")]:
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(BadInput, match=name):
            load_checkpoint(p)


def test_architecture_mismatch(tmp_path, dsunet_ckpt):
    path, _ = dsunet_ckpt
    with pytest.raises(BadInput, match="is a 'dsunet' model, expected 'unet'"):
        load_checkpoint(path, architecture="unet")
    # dsunet weights labelled as a unet: the weights do not fit
    from safetensors.torch import load_file, save_file

    meta = read_metadata(path)
    meta["architecture"] = "unet"
    liar = tmp_path / "liar.safetensors"
    save_file(load_file(str(path)), str(liar), metadata={"bulletdrive": json.dumps(meta)})
    with pytest.raises(BadInput, match="weights do not match architecture 'unet'"):
        load_checkpoint(liar)


def test_foreign_safetensors_file(tmp_path):
    from safetensors.torch import save_file

    p = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(p))
    with pytest.raises(BadInput, match="without bulletdrive metadata"):
        read_metadata(p)


def test_resolve_names_and_paths(dsunet_ckpt, tmp_path):
    path, _ = dsunet_ckpt
    assert resolve_checkpoint(str(path)) == path
    with pytest.raises(BadInput, match="neither a checkpoint file nor a model name"):
        resolve_checkpoint("nonsense")
    with pytest.raises(BadInput, match="not found"):
        resolve_checkpoint(str(tmp_path / "missing.safetensors"))


def test_cli_truncated_checkpoint_exits_2(tmp_path, dsunet_ckpt, capsys, tiny_dataset):
    path, _ = dsunet_ckpt
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(path.read_bytes()[:1000])
    assert main(["eval-seg", "--model", str(bad), "--data", str(tiny_dataset), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.safetensors" in err
    assert main(["export", "--model", str(bad), "--out", str(tmp_path / "m.onnx")]) == 2
    assert not (tmp_path / "m.onnx").exists()
