"""The add-on inference runtimes of bulletdrive.models.fast behind Segmenter/load_segmenter: same outputs as
PyTorch (float32 to rounding, bf16 within its precision), any batch size, clear errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bulletdrive.errors import BadInput
from bulletdrive.models import fast
from bulletdrive.models.checkpoint import save_checkpoint
from bulletdrive.models.registry import create_model, model_info
from bulletdrive.models.segmenter import RUNTIMES, Segmenter, all_runtimes, load_segmenter
from bulletdrive.models.transform import InputTransform

TRANSFORM = InputTransform(height=32, width=64)


def _trained_like(name: str) -> torch.nn.Module:
    """A model whose batch-norm statistics are not the identity, so BN folding is actually exercised."""
    torch.manual_seed(1)
    m = create_model(name)
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.1, 0.1)
    return m.eval()


def _meta(name: str) -> dict:
    return {"architecture": name, "output": model_info(name).output, "transform": TRANSFORM.to_dict()}


def test_addon_runtimes_are_listed_after_the_builtin_ones():
    assert all_runtimes()[:len(RUNTIMES)] == RUNTIMES
    assert {"openvino", "openvino-bf16", "onnxruntime-nospin", "fast"} <= set(all_runtimes())
    assert fast.fast_backend() in all_runtimes()


@pytest.mark.parametrize("name", ["dsunet", "unet"])
@pytest.mark.parametrize("runtime, atol", [("onnxruntime-nospin", 1e-4), ("openvino", 1e-4),
                                           ("openvino-bf16", 0.05), ("fast", 0.05)])
def test_runtime_matches_torch(name, runtime, atol):
    if runtime.startswith("openvino") and not fast.openvino_available():
        pytest.skip("openvino not installed")
    model = _trained_like(name)
    x = np.random.default_rng(0).standard_normal((3, 3, 32, 64)).astype(np.float32)
    ref = Segmenter(model, _meta(name), "torch", threads=1).predict_small(x)
    seg = Segmenter(model, _meta(name), runtime, threads=1)
    got = seg.predict_small(x)
    assert got.shape == (3, 32, 64) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, atol=atol)
    # batch 1 after batch 3 (a second compiled shape) gives the first image's map
    np.testing.assert_allclose(seg.predict_small(x[:1])[0], got[0], atol=1e-5)
    # thresholded masks agree except where the probability sits within the runtime's error of 0.5
    near = np.abs(ref - 0.5) < atol
    assert np.array_equal((got > 0.5)[~near], (ref > 0.5)[~near])


def test_load_segmenter_with_a_fast_runtime_predicts_at_camera_resolution(tmp_path):
    ck = save_checkpoint(tmp_path / "d.safetensors", _trained_like("dsunet"),
                         {"architecture": "dsunet", "transform": TRANSFORM})
    seg = load_segmenter(ck, runtime="fast", threads=1)
    rgb = np.random.default_rng(2).integers(0, 256, (96, 128, 3), dtype=np.uint8)
    prob = seg.predict(rgb)
    ref = load_segmenter(ck, runtime="torch", threads=1).predict(rgb)
    assert prob.shape == (96, 128)
    r0, _ = TRANSFORM.crop_rows(96)
    assert np.all(prob[:r0] == 0.0)
    np.testing.assert_allclose(prob, ref, atol=0.05)


def test_unknown_runtime_lists_all_runtimes():
    with pytest.raises(BadInput, match="openvino-bf16"):
        Segmenter(create_model("dsunet"), _meta("dsunet"), "tensorrt")


def _int8_file(tmp_path, model, hw=(32, 64)):
    from bulletdrive.models.quantize import quantize_int8, write_int8_model

    rng = np.random.default_rng(3)
    calib = [rng.standard_normal((1, 3, *hw)).astype(np.float32) for _ in range(4)]
    return write_int8_model(tmp_path / "m.int8.onnx", quantize_int8(model, "sigmoid", hw, calib, {"t": 1}))


@pytest.mark.skipif(not fast.openvino_available(), reason="openvino not installed")
def test_int8_runtime_uses_only_a_file_made_from_the_same_weights(tmp_path, monkeypatch):
    from bulletdrive.models.quantize import find_int8_model, read_int8_meta, weights_sha256

    model = _trained_like("dsunet")
    path = _int8_file(tmp_path, model)
    meta = read_int8_meta(path)
    assert meta["weights_sha256"] == weights_sha256(model) and meta["input_hw"] == [32, 64]
    assert meta["calibration_frames"] == 4 and meta["t"] == 1
    assert find_int8_model(model, (32, 64), [tmp_path]) == path
    assert find_int8_model(model, (64, 128), [tmp_path]) is None  # another input size
    other = _trained_like("dsunet")
    with torch.no_grad():
        next(other.parameters()).add_(1e-3)
    assert find_int8_model(other, (32, 64), [tmp_path]) is None  # other weights

    monkeypatch.setenv("BULLETDRIVE_INT8_DIR", str(tmp_path))
    assert fast.fast_backend(model, (32, 64)) == "openvino-int8"
    # without a matching int8 file: bf16 only where the CPU has bf16 units, else float32 OpenVINO
    monkeypatch.setattr(fast, "bf16_supported", lambda: True)
    assert fast.fast_backend(other, (32, 64)) == "openvino-bf16"
    monkeypatch.setattr(fast, "bf16_supported", lambda: False)
    assert fast.fast_backend(other, (32, 64)) == "openvino"
    assert fast._native_precision() == "f32"
    x = np.random.default_rng(4).standard_normal((2, 3, 32, 64)).astype(np.float32)
    ref = Segmenter(model, _meta("dsunet"), "torch", threads=1).predict_small(x)
    got = Segmenter(model, _meta("dsunet"), "openvino-int8", threads=1).predict_small(x)
    assert got.shape == ref.shape
    assert np.abs(got - ref).mean() < 0.05  # int8 error, averaged over the map
    with pytest.raises(BadInput, match="quantize_int8"):
        Segmenter(other, _meta("dsunet"), "openvino-int8", threads=1)


def test_export_reuse_follows_the_weights():
    model = _trained_like("dsunet")
    a = fast._onnx(model, "sigmoid", (32, 64), 0.0)
    assert fast._onnx(model, "sigmoid", (32, 64), 0.0) is a  # same module, same weights: reused
    assert fast._onnx(model, "sigmoid", (64, 128), 0.0) is not a  # other input size
    b = fast._onnx(model, "sigmoid", (32, 64), 0.0)
    with torch.no_grad():
        next(model.parameters()).add_(0.5)
    assert fast._onnx(model, "sigmoid", (32, 64), 0.0) != b  # weights changed in place: exported again
    c = fast._onnx(model, "sigmoid", (32, 64), 0.0)
    other = _trained_like("dsunet")  # another module object: never served the first one's export
    assert fast._onnx(other, "sigmoid", (32, 64), 0.0) is not c
