"""DSUNet (Lee & Liu, Fig. 1): the UNet topology of :mod:`bulletdrive.models.unet` with 17 of its 18 3x3
convs replaced by a 3x3 depthwise conv + 1x1 pointwise conv pair (each followed by batch norm), the first
3x3 conv kept standard, and three dropout layers (after the 512-channel encoder level, the 1024-channel
bottom and the first decoder level). One output channel, lane probability = sigmoid(logit).

Conv layers: 1 standard 3x3 + 17 depthwise + 17 pointwise + 4 up-convs + 1 output = 40 (paper: 40).
Parameters with conv biases: 6,013,121 (paper: 6.01 M)."""
from __future__ import annotations

import torch.nn as nn

from bulletdrive.models.registry import register
from bulletdrive.models.unet import UNetBody, conv_bn_relu


def separable_bn_relu(in_ch: int, out_ch: int, index: int = 0) -> nn.Module:
    """3x3 depthwise conv, BN, ReLU, 1x1 pointwise conv, BN, ReLU."""
    return nn.Sequential(
        nn.Conv2d(in_ch, in_ch, 3, padding=1, groups=in_ch), nn.BatchNorm2d(in_ch), nn.ReLU(inplace=True),
        nn.Conv2d(in_ch, out_ch, 1), nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True),
    )


def dsunet_block(in_ch: int, out_ch: int, index: int) -> nn.Module:
    """The first 3x3 conv (index 0, on the RGB input) stays standard; the other 17 are separable."""
    return conv_bn_relu(in_ch, out_ch) if index == 0 else separable_bn_relu(in_ch, out_ch)


@register("dsunet", output="sigmoid", paper={"conv_layers": 40, "params_m": 6.01, "macs_g": 9.56})
def dsunet(in_channels: int = 3, dropout_p: float = 0.25) -> UNetBody:
    """DSUNet: 3 in, 1 output (sigmoid), 40 conv layers, 6.01 M parameters, 3 dropouts of ``dropout_p``."""
    return UNetBody(in_channels, 1, dsunet_block, dropout_levels=("enc4", "bottom", "dec1"),
                    dropout_p=dropout_p)
