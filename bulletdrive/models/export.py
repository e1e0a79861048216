"""ONNX export of a segmentation network and batch-norm folding for faster inference.

The exported graph takes the normalised network input ``input`` (N, 3, height, width) float32 and returns
``prob`` (N, height, width), the lane probability (sigmoid or softmax[1] applied inside the graph), so ONNX
Runtime and PyTorch paths share the same pre/post-processing code."""
from __future__ import annotations

import copy
import io
import json
import warnings
from pathlib import Path

import torch
import torch.nn as nn

from bulletdrive.io import atomic_write_bytes
from bulletdrive.models.losses import lane_probability

OPSET = 17


class ProbabilityHead(nn.Module):
    """Wraps a network so that it outputs the lane probability (N, H, W) instead of logits."""

    def __init__(self, net: nn.Module, output: str, logit_offset: float = 0.0) -> None:
        super().__init__()
        self.net, self.output, self.logit_offset = net, output, float(logit_offset)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return lane_probability(self.output, self.net(x), self.logit_offset)


def fuse_batchnorm(model: nn.Module) -> nn.Module:
    """A copy of ``model`` (eval mode) with every Conv2d immediately followed by a BatchNorm2d inside an
    ``nn.Sequential`` folded into one Conv2d (the BN replaced by Identity). Outputs equal to float rounding."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    model = copy.deepcopy(model).eval()
    for seq in [m for m in model.modules() if isinstance(m, nn.Sequential)]:
        names = list(seq._modules)
        for a, b in zip(names, names[1:]):
            conv, bn = seq._modules[a], seq._modules[b]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                seq._modules[a] = fuse_conv_bn_eval(conv, bn)
                seq._modules[b] = nn.Identity()
    return model


def onnx_bytes(model: nn.Module, output: str, input_hw: tuple[int, int], meta: dict | None = None,
               logit_offset: float = 0.0) -> bytes:
    """Serialized ONNX model (opset 17, dynamic batch) of ``model`` with the probability head; ``meta`` is
    stored as the model's ``bulletdrive`` metadata property (JSON)."""
    import onnx

    head = ProbabilityHead(copy.deepcopy(model).float().cpu().eval(), output, logit_offset).eval()
    dummy = torch.zeros(1, 3, *input_hw)
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notices
        torch.onnx.export(head, (dummy,), buf, input_names=["input"], output_names=["prob"],
                          dynamic_axes={"input": {0: "batch"}, "prob": {0: "batch"}}, opset_version=OPSET,
                          dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    if meta is not None:
        entry = proto.metadata_props.add()
        entry.key, entry.value = "bulletdrive", json.dumps(meta, sort_keys=True)
    return proto.SerializeToString()


def export_onnx(model: nn.Module, output: str, input_hw: tuple[int, int], path: str | Path,
                meta: dict | None = None, logit_offset: float = 0.0) -> Path:
    """Write the ONNX model of :func:`onnx_bytes` atomically to ``path``."""
    atomic_write_bytes(path, onnx_bytes(model, output, input_hw, meta, logit_offset))
    return Path(path)
