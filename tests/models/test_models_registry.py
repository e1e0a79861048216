"""Registry, architectures (shapes, conv-layer and parameter counts), MAC counting, PyTorch vs ONNX Runtime."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn as nn

from bulletdrive.errors import BadInput
from bulletdrive.models.complexity import count_conv_layers, count_macs, count_params
from bulletdrive.models.registry import create_model, list_models, model_info, register
from bulletdrive.models.segmenter import Segmenter
from bulletdrive.models.transform import InputTransform

PAPER = {"unet": (23, 31.04e6, 2), "dsunet": (40, 6.01e6, 1)}


def test_registry_lists_both_models():
    assert {"unet", "dsunet"} <= set(list_models())


def test_unknown_model_lists_known_ones():
    with pytest.raises(BadInput, match=r"unknown model 'resnet'.*dsunet, unet"):
        create_model("resnet")


def test_register_rejects_duplicates_and_bad_names():
    with pytest.raises(ValueError, match="already registered"):
        register("unet", output="softmax")(lambda: nn.Identity())
    with pytest.raises(ValueError, match="lower case"):
        register("UNet", output="softmax")


def _randomise_bn(model: nn.Module, seed: int = 0) -> nn.Module:
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.copy_(torch.rand(m.num_features, generator=g) - 0.5)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(m.num_features, generator=g) - 0.5)
    return model.eval()


@pytest.mark.parametrize("name", sorted(PAPER))
def test_architecture_matches_paper(name):
    layers, params, out_ch = PAPER[name]
    model = create_model(name).eval()
    assert count_conv_layers(model) == layers
    assert abs(count_params(model) - params) / params < 0.01
    assert round(count_params(model) / 1e6, 2) == round(params / 1e6, 2)
    with torch.no_grad():
        y = model(torch.zeros(2, 3, 32, 48))
    assert y.shape == (2, out_ch, 32, 48)
    assert model_info(name).output == ("softmax" if out_ch == 2 else "sigmoid")


def test_dsunet_structure():
    """First 3x3 conv standard, 17 depthwise 3x3 + 17 pointwise 1x1, 3 dropouts, BN after every conv."""
    model = create_model("dsunet")
    convs = [m for m in model.modules() if isinstance(m, nn.Conv2d)]
    dw = [m for m in convs if m.groups > 1]
    assert len(dw) == 17 and all(m.kernel_size == (3, 3) and m.groups == m.in_channels for m in dw)
    pw = [m for m in convs if m.kernel_size == (1, 1) and m.out_channels > 1]
    assert len(pw) == 17
    std3 = [m for m in convs if m.kernel_size == (3, 3) and m.groups == 1]
    assert len(std3) == 1 and std3[0].in_channels == 3
    assert sum(isinstance(m, nn.Dropout2d) for m in model.modules()) == 3
    assert sum(isinstance(m, nn.BatchNorm2d) for m in model.modules()) == 1 + 17 * 2
    unet = create_model("unet")
    assert sum(isinstance(m, nn.BatchNorm2d) for m in unet.modules()) == 18
    assert sum(isinstance(m, nn.ConvTranspose2d) for m in unet.modules()) == 4


def test_mac_counter_by_hand():
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.MaxPool2d(2), nn.Conv2d(8, 8, 3, padding=1, groups=8),
                        nn.ConvTranspose2d(8, 4, 2, stride=2))
    # conv 10x10x8 outputs * 3*9; depthwise 5x5x8 * 1*9; transposed: 5x5x8 inputs * 4 outputs * 4 taps
    assert count_macs(net, (10, 10)) == 10 * 10 * 8 * 27 + 5 * 5 * 8 * 9 + 5 * 5 * 8 * 4 * 4


def test_mac_ratio_and_scaling():
    u, d = create_model("unet"), create_model("dsunet")
    mu, md = count_macs(u, (32, 64)), count_macs(d, (32, 64))
    assert 6.0 < mu / md < 6.6  # paper: 6.54x
    assert count_macs(d, (64, 128)) == 4 * md  # fully convolutional: MACs scale with the pixel count


@pytest.mark.parametrize("name", sorted(PAPER))
def test_torch_and_onnxruntime_agree(name):
    model = _randomise_bn(create_model(name), seed=1)
    meta = {"architecture": name, "output": model_info(name).output,
            "transform": InputTransform(height=32, width=64).to_dict()}
    rgb = np.random.default_rng(0).integers(0, 256, (60, 100, 3), dtype=np.uint8)
    p_torch = Segmenter(model, meta, "torch").predict(rgb)
    p_ort = Segmenter(model, meta, "onnxruntime").predict(rgb)
    p_fused = Segmenter(model, meta, "torch-fused").predict(rgb)
    assert p_torch.shape == (60, 100) and p_torch.dtype == np.float32
    assert np.abs(p_torch - p_ort).max() < 1e-4
    assert np.abs(p_torch - p_fused).max() < 1e-4
    assert p_torch.std() > 1e-3  # a non-trivial output, so the agreement means something
    # with the class-prior logit offset (the shipped checkpoints store one) the runtimes still agree
    meta = {**meta, "logit_offset": 2.5}
    q_torch = Segmenter(model, meta, "torch").predict(rgb)
    q_ort = Segmenter(model, meta, "onnxruntime").predict(rgb)
    assert np.abs(q_torch - q_ort).max() < 1e-4
    assert np.all(q_torch[p_torch > 0] < p_torch[p_torch > 0])  # the offset lowers every probability


def test_models_command_table_and_json(capsys):
    from bulletdrive.cli import main

    assert main(["models", "--input", "32x64"]) == 0
    out = capsys.readouterr().out
    assert "MACs@32x64" in out and "31.04" in out and "6.01" in out and "62.51" in out and "9.56" in out
    assert "params 5.16x (paper 5.16x)" in out
    assert main(["models", "--input", "32x64", "--json"]) == 0
    import json

    rows = {r["model"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["unet"]["conv_layers"] == 23 and rows["dsunet"]["conv_layers"] == 40
    assert rows["unet"]["params"] == 31_043_586 and rows["dsunet"]["params"] == 6_013_121
    # MACs scale with the pixel count: 128x256 has 16x the pixels of 32x64
    assert rows["unet"]["macs_g"] * 16 == pytest.approx(24.0858, abs=1e-3)
    assert main(["models", "--input", "30x64"]) == 2
