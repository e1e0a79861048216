"""Lane-segmentation networks (UNet, DSUNet): registry, loss, training, metrics, checkpoints, ONNX.

Public API (imported lazily, so ``import bulletdrive.models`` does not load torch):
``create_model``, ``list_models``, ``register``, ``save_checkpoint``, ``load_checkpoint``,
``resolve_checkpoint``, ``load_segmenter``, ``Segmenter``, ``InputTransform``, ``run_train``,
``run_eval_seg``, ``run_export``, ``run_models``."""
from __future__ import annotations

import importlib
from typing import Any

_API = {
    "create_model": "registry", "list_models": "registry", "register": "registry", "model_info": "registry",
    "save_checkpoint": "checkpoint", "load_checkpoint": "checkpoint", "read_metadata": "checkpoint",
    "resolve_checkpoint": "segmenter", "load_segmenter": "segmenter", "Segmenter": "segmenter",
    "RUNTIMES": "segmenter", "InputTransform": "transform", "run_train": "training", "TrainConfig": "training",
    "run_eval_seg": "evaluation", "run_export": "commands", "run_models": "commands",
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(f"bulletdrive.models.{_API[name]}"), name)
    raise AttributeError(f"module 'bulletdrive.models' has no attribute {name!r}")
