"""Lane-segmentation networks (UNet, DSUNet): registry, loss, training, metrics, checkpoints, ONNX.

Public API (imported lazily, so ``import bulletdrive.models`` does not load torch):
``create_model``, ``list_models``, ``register``, ``save_checkpoint``, ``load_checkpoint``,
``resolve_checkpoint``, ``load_segmenter``, ``Segmenter``, ``InputTransform``, ``run_train``,
``run_eval_seg``, ``run_export``, ``run_models``."""
from __future__ import annotations

from bulletdrive.lazy import lazy_getattr

_API = {
    "create_model": "registry", "list_models": "registry", "register": "registry", "model_info": "registry",
    "save_checkpoint": "checkpoint", "load_checkpoint": "checkpoint", "read_metadata": "checkpoint",
    "resolve_checkpoint": "segmenter", "load_segmenter": "segmenter", "Segmenter": "segmenter",
    "RUNTIMES": "segmenter", "InputTransform": "transform", "run_train": "training", "TrainConfig": "training",
    "run_eval_seg": "evaluation", "run_export": "commands", "run_models": "commands",
}
__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
