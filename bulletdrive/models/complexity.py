"""Model complexity: conv-layer count, parameter count and multiply-accumulate operations (MACs).

MACs are counted with forward hooks on every Conv2d / ConvTranspose2d / Linear: one MAC per weight use
(out_elements x in_channels/groups x kernel area; bias additions, batch norm, activations and pooling are
not counted, as in the usual MAC convention)."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

_CONV = (nn.Conv2d, nn.ConvTranspose2d)


@dataclass(frozen=True)
class Complexity:
    conv_layers: int
    params: int
    macs: int
    input_hw: tuple[int, int]


def count_conv_layers(model: nn.Module) -> int:
    """Number of convolution layers (Conv2d + ConvTranspose2d, depthwise and pointwise counted apart)."""
    return sum(isinstance(m, _CONV) for m in model.modules())


def count_params(model: nn.Module) -> int:
    """Trainable parameters (batch-norm running statistics are buffers, not counted)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_macs(model: nn.Module, input_hw: tuple[int, int], in_channels: int = 3) -> int:
    """MACs of one forward pass on a (1, in_channels, H, W) input."""
    total = 0

    def conv_hook(m: nn.Module, inp: tuple, out: torch.Tensor) -> None:
        nonlocal total
        k = m.kernel_size[0] * m.kernel_size[1]
        if isinstance(m, nn.ConvTranspose2d):
            # each input element is multiplied by in->out/groups kernels
            total += inp[0].numel() * (m.out_channels // m.groups) * k
        else:
            total += out.numel() * (m.in_channels // m.groups) * k

    def linear_hook(m: nn.Module, inp: tuple, out: torch.Tensor) -> None:
        nonlocal total
        total += out.numel() * m.in_features

    handles = []
    for m in model.modules():
        if isinstance(m, _CONV):
            handles.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            handles.append(m.register_forward_hook(linear_hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(torch.zeros(1, in_channels, *input_hw))
    finally:
        for h in handles:
            h.remove()
        model.train(was_training)
    return total


def complexity(model: nn.Module, input_hw: tuple[int, int], in_channels: int = 3) -> Complexity:
    return Complexity(count_conv_layers(model), count_params(model), count_macs(model, input_hw, in_channels),
                      tuple(input_hw))
