"""Checkpoints: safetensors weights with the JSON metadata in the safetensors header.

Nothing pickled is ever executed: weights are read with :mod:`safetensors`, the metadata with
:func:`json.loads`. Metadata keys (all JSON):

- ``format`` ("bulletdrive-segmenter"), ``format_version`` (1)
- ``architecture`` (registry name), ``kwargs`` (its keyword arguments), ``output`` ("sigmoid"/"softmax")
- ``transform`` (:class:`~bulletdrive.models.transform.InputTransform` as a dict)
- ``dtype`` of the stored floating-point tensors ("float32" or "float16"; loaded as float32)
- ``training`` (data folders, frames, epochs, steps, batch, lr schedule, wall time, ...), ``metrics``
  (validation figures), ``versions`` (bulletdrive, torch, safetensors, python)

Training state for ``--resume`` (optimizer, epoch, ...) lives apart, in ``<ckpt>.state.pt`` written with
:func:`torch.save` and read with ``weights_only=True``."""
from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_bytes
from bulletdrive.models.registry import create_model, model_info
from bulletdrive.models.transform import InputTransform

FORMAT = "bulletdrive-segmenter"
FORMAT_VERSION = 1
_META_KEY = "bulletdrive"


def versions() -> dict[str, str]:
    import safetensors

    from bulletdrive import __version__

    return {"bulletdrive": __version__, "torch": torch.__version__, "safetensors": safetensors.__version__,
            "python": platform.python_version()}


def save_checkpoint(path: str | Path, model: nn.Module, meta: dict[str, Any], half: bool = False) -> Path:
    """Write ``model``'s state dict and ``meta`` (must hold ``architecture``; ``transform`` may be an
    InputTransform or a dict) atomically to ``path``. ``half`` stores floating-point tensors as float16."""
    from safetensors.torch import save

    meta = dict(meta)
    if "architecture" not in meta:
        raise ValueError("checkpoint metadata needs 'architecture'")
    tr = meta.get("transform", InputTransform())
    meta["transform"] = tr.to_dict() if isinstance(tr, InputTransform) else dict(tr)
    meta.setdefault("kwargs", {})
    meta["output"] = model_info(meta["architecture"]).output
    meta["format"], meta["format_version"] = FORMAT, FORMAT_VERSION
    meta["dtype"] = "float16" if half else "float32"
    meta.setdefault("versions", versions())
    tensors = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        if half and v.is_floating_point():
            v = v.half()
        tensors[k] = v.contiguous()
    data = save(tensors, metadata={_META_KEY: json.dumps(meta, sort_keys=True)})
    atomic_write_bytes(path, data)
    return Path(path)


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata dict of a checkpoint (header only, weights not read); BadInput if not a checkpoint."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: checkpoint not found")
    try:
        with safe_open(str(path), framework="pt") as f:
            raw = (f.metadata() or {}).get(_META_KEY)
    except Exception as e:  # safetensors raises its own error types for bad headers
        raise BadInput(f"{path}: not a readable safetensors checkpoint ({_one_line(e)})") from None
    if raw is None:
        raise BadInput(f"{path}: safetensors file without bulletdrive metadata (not a bulletdrive checkpoint)")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as e:
        raise BadInput(f"{path}: corrupt checkpoint metadata ({e.msg})") from None
    if meta.get("format") != FORMAT or "architecture" not in meta:
        raise BadInput(f"{path}: metadata is not a {FORMAT} checkpoint")
    if int(meta.get("format_version", 0)) > FORMAT_VERSION:
        raise BadInput(f"{path}: checkpoint format {meta['format_version']} is newer than this bulletdrive "
                       f"reads ({FORMAT_VERSION})")
    return meta


def load_checkpoint(path: str | Path, architecture: str | None = None,
                    device: str | torch.device = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """(model in eval mode, float32, on ``device``; metadata). ``architecture``, if given, must match the
    checkpoint's. Corrupt/truncated files and weights that do not fit the architecture raise BadInput."""
    from safetensors.torch import load_file

    path = Path(path)
    meta = read_metadata(path)
    arch = meta["architecture"]
    if architecture is not None and architecture != arch:
        raise BadInput(f"{path}: checkpoint is a {arch!r} model, expected {architecture!r}")
    try:
        state = load_file(str(path), device="cpu")
    except Exception as e:
        raise BadInput(f"{path}: corrupt or truncated checkpoint ({_one_line(e)})") from None
    model = create_model(arch, **meta.get("kwargs", {}))
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    bad_shape = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or bad_shape:
        detail = (f"{len(missing)} missing, {len(unexpected)} unexpected, {len(bad_shape)} wrongly shaped "
                  f"tensors, e.g. {(missing + unexpected + bad_shape)[0]}")
        raise BadInput(f"{path}: weights do not match architecture {arch!r} ({detail})")
    model.load_state_dict(state)
    model.to(device).eval()
    return model, meta


def _one_line(e: Exception) -> str:
    s = " ".join(str(e).split())
    return s[:200] or type(e).__name__
