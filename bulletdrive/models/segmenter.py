"""Inference: a trained checkpoint behind one ``Segmenter.predict(rgb) -> prob`` call, on several runtimes.

Runtimes (all take the same pre-/post-processing from the checkpoint's InputTransform):

- ``torch``: the PyTorch module as trained (float32, eval mode).
- ``torch-fused``: batch norm folded into the convolutions and channels-last memory format (faster on CPU).
- ``torch-bf16``: ``torch-fused`` under bfloat16 autocast (CPUs with AMX/AVX512-BF16, or CUDA); outputs
  differ from float32 by about 1e-2 in probability.
- ``onnxruntime``: the network exported to ONNX in memory and run by ONNX Runtime (CPU provider).

The PyTorch runtimes run on the device of the model's parameters (CUDA if the model is there).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from bulletdrive.errors import BadInput
from bulletdrive.models.checkpoint import load_checkpoint
from bulletdrive.models.export import ProbabilityHead, fuse_batchnorm, onnx_bytes
from bulletdrive.models.registry import list_models
from bulletdrive.models.transform import InputTransform, check_rgb
from bulletdrive.resources import resource_dir

Runtime = Literal["torch", "torch-fused", "torch-bf16", "onnxruntime"]
RUNTIMES: tuple[str, ...] = ("torch", "torch-fused", "torch-bf16", "onnxruntime")


def resolve_checkpoint(name_or_path: str | Path) -> Path:
    """A checkpoint path: an existing file as is, or a registry name (``dsunet``, ``unet``) mapped to the
    shipped ``assets/models/<name>.safetensors``. BadInput if neither exists."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    name = str(name_or_path)
    if name in list_models():
        cand = resource_dir("models") / f"{name}.safetensors"
        if cand.is_file():
            return cand
        raise BadInput(f"--model {name}: no shipped weights at {cand}; train them (scripts/train_shipped.py) "
                       f"or pass a checkpoint path")
    if p.suffix or os.sep in name:
        raise BadInput(f"--model {name}: checkpoint file not found")
    raise BadInput(f"--model {name}: neither a checkpoint file nor a model name ({', '.join(list_models())})")


class Segmenter:
    """Lane segmentation of camera images with a trained network.

    Args:
        model: the network (eval mode, float32); logits (N, C, h, w) from (N, 3, h, w).
        meta: checkpoint metadata (``architecture``, ``output``, ``transform``, ...).
        runtime: one of :data:`RUNTIMES`.
        threads: intra-op threads (default: torch's current setting).
        logit_offset: override of the checkpoint's ``logit_offset`` (the class-prior correction of the
            eq.-1 weighting, :func:`~bulletdrive.models.losses.prior_logit_offset`); 0 gives the raw
            sigmoid/softmax output.
    """

    def __init__(self, model: torch.nn.Module, meta: dict, runtime: Runtime = "torch",
                 threads: int | None = None, logit_offset: float | None = None) -> None:
        extra = _extra_runtime(runtime) if runtime not in RUNTIMES else None
        if runtime not in RUNTIMES and extra is None:
            raise BadInput(f"--runtime: expected one of {', '.join(all_runtimes())}, got {runtime!r}")
        self.meta = meta
        self.name: str = meta["architecture"]
        self.output: str = meta["output"]
        self.transform = InputTransform.from_dict(meta["transform"])
        self.runtime = runtime
        self.threads = threads or torch.get_num_threads()
        self.logit_offset = float(meta.get("logit_offset", 0.0) if logit_offset is None else logit_offset)
        hw = (self.transform.height, self.transform.width)
        self._session = None
        if extra is not None:  # an add-on runtime (bulletdrive.models.fast): an ORT-like session object
            self._session = extra(model, self.output, hw, self.threads, logit_offset=self.logit_offset)
            self._module = None
        elif runtime == "onnxruntime":
            import onnxruntime as ort

            opts = ort.SessionOptions()
            opts.intra_op_num_threads = self.threads
            opts.inter_op_num_threads = 1
            self._session = ort.InferenceSession(onnx_bytes(model, self.output, hw,
                                                            logit_offset=self.logit_offset), opts,
                                                 providers=["CPUExecutionProvider"])
            self._module = None
        else:
            fast = runtime in ("torch-fused", "torch-bf16")
            net = fuse_batchnorm(model) if fast else model.eval()
            self._module = ProbabilityHead(net, self.output, self.logit_offset).eval()
            self._device = next(model.parameters()).device
            self._bf16 = runtime == "torch-bf16"
            self._channels_last = fast
            if self._channels_last:
                self._module = self._module.to(memory_format=torch.channels_last)

    def predict_small(self, x: np.ndarray) -> np.ndarray:
        """Normalised network input (N, 3, h, w) float32 -> probability (N, h, w) float32."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if self._session is not None:
            return self._session.run(["prob"], {"input": x})[0]
        t = torch.from_numpy(x).to(self._device)
        if self._channels_last:
            t = t.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), torch.autocast(self._device.type, dtype=torch.bfloat16,
                                                    enabled=self._bf16):
            return self._module(t).float().cpu().numpy()

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        """Camera image (H, W, 3) uint8 RGB -> lane probability (H, W) float32 in [0, 1] at the image's own
        resolution (zeros outside the transform's crop rows)."""
        check_rgb(rgb)
        x = self.transform.preprocess(rgb)[None]
        return self.transform.postprocess(self.predict_small(x)[0], rgb.shape[:2])

    def predict_batch(self, rgbs: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`predict` for several images in one network call (images may differ in size)."""
        if not rgbs:
            return []
        for im in rgbs:
            check_rgb(im)
        x = np.stack([self.transform.preprocess(im) for im in rgbs])
        small = self.predict_small(x)
        return [self.transform.postprocess(p, im.shape[:2]) for p, im in zip(small, rgbs)]


def _extra_runtime(name: str):
    """Session factory ``(model, output, (h, w), threads) -> object with run(["prob"], {"input": x})`` of an
    add-on runtime from :mod:`bulletdrive.models.fast` (``openvino``, ``fast``, ...), or None if unknown."""
    try:
        from bulletdrive.models import fast
    except ImportError:
        return None
    return fast.RUNTIMES.get(name)


def all_runtimes() -> tuple[str, ...]:
    """:data:`RUNTIMES` plus the add-on runtimes of :mod:`bulletdrive.models.fast`."""
    try:
        from bulletdrive.models import fast
    except ImportError:
        return RUNTIMES
    return RUNTIMES + tuple(k for k in fast.RUNTIMES if k not in RUNTIMES)


def load_segmenter(name_or_path: str | Path, runtime: Runtime = "torch", threads: int | None = None,
                   logit_offset: float | None = None) -> Segmenter:
    """A Segmenter from a checkpoint path or a shipped model name (``dsunet``, ``unet``)."""
    model, meta = load_checkpoint(resolve_checkpoint(name_or_path))
    return Segmenter(model, meta, runtime=runtime, threads=threads, logit_offset=logit_offset)
