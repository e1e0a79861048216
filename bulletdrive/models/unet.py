"""UNet (Ronneberger et al. 2015) with batch norm after every convolution (Bruls et al. 2018) and 'same'
padding, so the output has the input's size (H and W must be multiples of 16).

Topology (shared with DSUNet, :mod:`bulletdrive.models.dsunet`): four encoder levels of two 3x3 convs
(64, 128, 256, 512 channels) each followed by 2x2 max pooling, a 1024-channel bottom of two 3x3 convs, four
decoder levels of a 2x2 stride-2 transposed conv ("up-conv", halving the channels), concatenation with the
skip connection and two 3x3 convs, then a 1x1 output conv. Counting convolutions: 18 3x3 + 4 up-convs +
1 output = 23 layers, as in the paper. With Keras-style conv biases (the paper's framework) the
3-in/2-class network has 31,043,586 parameters (paper: 31.04 M)."""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn as nn

from bulletdrive.models.registry import register

CHANNELS = (64, 128, 256, 512, 1024)

Block = Callable[[int, int, int], nn.Module]
"""block(in_ch, out_ch, index) -> a 3x3 conv unit; ``index`` counts the 18 3x3 convs from 0 (input side)."""


def conv_bn_relu(in_ch: int, out_ch: int, index: int = 0) -> nn.Module:
    """Standard 3x3 conv (with bias), batch norm, ReLU."""
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, padding=1), nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True))


class UNetBody(nn.Module):
    """The UNet topology with a pluggable 3x3 conv unit and optional dropout after chosen levels.

    Args:
        in_channels: input image channels.
        out_channels: output logits channels.
        block: factory of the 3x3 conv units (see :data:`Block`).
        dropout_levels: names of the stages followed by dropout: ``"enc4"`` (the 512-channel encoder level,
            before pooling), ``"bottom"`` (1024), ``"dec1"`` (the first decoder level).
        dropout_p: dropout probability.
    """

    def __init__(self, in_channels: int, out_channels: int, block: Block = conv_bn_relu,
                 dropout_levels: tuple[str, ...] = (), dropout_p: float = 0.5) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        idx = iter(range(18))
        self.down = nn.ModuleList()
        prev = in_channels
        for c in CHANNELS:
            self.down.append(nn.Sequential(block(prev, c, next(idx)), block(c, c, next(idx))))
            prev = c
        self.pool = nn.MaxPool2d(2)
        self.upconv = nn.ModuleList()
        self.up = nn.ModuleList()
        for c in reversed(CHANNELS[:-1]):  # 512, 256, 128, 64
            self.upconv.append(nn.ConvTranspose2d(2 * c, c, 2, stride=2))
            self.up.append(nn.Sequential(block(2 * c, c, next(idx)), block(c, c, next(idx))))
        self.head = nn.Conv2d(CHANNELS[0], out_channels, 1)
        unknown = set(dropout_levels) - {"enc4", "bottom", "dec1"}
        if unknown:
            raise ValueError(f"unknown dropout levels {sorted(unknown)}")
        self.dropout_levels = tuple(dropout_levels)
        self.drop = nn.ModuleDict({k: nn.Dropout2d(dropout_p) for k in dropout_levels})

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, in_channels, H, W) normalised image, H and W multiples of 16 -> (B, out_channels, H, W)
        logits."""
        skips = []
        for i, stage in enumerate(self.down):
            x = stage(x)
            if i == 3 and "enc4" in self.drop:
                x = self.drop["enc4"](x)
            if i < 4:
                skips.append(x)
                x = self.pool(x)
        if "bottom" in self.drop:
            x = self.drop["bottom"](x)
        for j, (upc, stage) in enumerate(zip(self.upconv, self.up)):
            x = upc(x)
            x = stage(torch.cat([skips[3 - j], x], dim=1))
            if j == 0 and "dec1" in self.drop:
                x = self.drop["dec1"](x)
        return self.head(x)


@register("unet", output="softmax", paper={"conv_layers": 23, "params_m": 31.04, "macs_g": 62.51})
def unet(in_channels: int = 3, num_classes: int = 2) -> UNetBody:
    """Ronneberger UNet with batch norm: 3 in, 2 classes (softmax), 23 conv layers, 31.04 M parameters."""
    return UNetBody(in_channels, num_classes, conv_bn_relu)
