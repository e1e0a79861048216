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
    # NaN / inf (e.g. the precision of a validation without a positive pixel) become null: read_metadata
    # accepts standard JSON only
    from bulletdrive.io import dumps_json

    data = save(tensors, metadata={_META_KEY: json.dumps(json.loads(dumps_json(meta)), sort_keys=True)})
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
    from bulletdrive.io import loads_json

    meta = loads_json(raw, f"{path}: checkpoint metadata")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or "architecture" not in meta:
        raise BadInput(f"{path}: metadata is not a {FORMAT} checkpoint")
    check_metadata(meta, path)
    return meta


MAX_INPUT_SIDE_PX = 2048
"""Largest network input height or width a checkpoint may declare [px]."""


def check_metadata(meta: dict[str, Any], path: str | Path) -> None:
    """BadInput naming the key unless the metadata fields a checkpoint is loaded by have the right type,
    shape and range (``format_version``, ``architecture``, ``kwargs``, ``output``, ``transform``,
    ``logit_offset``)."""
    import math

    def bad(key: str, what: str) -> BadInput:
        return BadInput(f"{path}: checkpoint metadata {key}: {what}")

    ver = meta.get("format_version", 0)
    if isinstance(ver, bool) or not isinstance(ver, int) or ver < 0:
        raise bad("format_version", f"expected a non-negative integer, got {ver!r:.40}")
    if ver > FORMAT_VERSION:
        raise BadInput(f"{path}: checkpoint format {ver} is newer than this bulletdrive reads ({FORMAT_VERSION})")
    arch = meta["architecture"]
    if not isinstance(arch, str):
        raise bad("architecture", f"expected a model name, got {arch!r:.40}")
    info = model_info(arch)
    if not isinstance(meta.get("kwargs", {}), dict):
        raise bad("kwargs", f"expected an object of keyword arguments, got {meta.get('kwargs')!r:.40}")
    big = [k for k, v in meta.get("kwargs", {}).items() if isinstance(v, (int, float)) and abs(v) > 4096]
    if big:
        raise bad("kwargs", f"{big[0]} = {meta['kwargs'][big[0]]!r} is beyond any architecture's range (<= 4096)")
    out = meta.get("output", info.output)
    if out not in ("sigmoid", "softmax"):
        raise bad("output", f"expected 'sigmoid' or 'softmax', got {out!r:.40}")
    meta["output"] = out  # absent: the architecture's own
    lo = meta.get("logit_offset", 0.0)
    if isinstance(lo, bool) or not isinstance(lo, (int, float)) or not math.isfinite(lo):
        raise bad("logit_offset", f"expected a finite number, got {lo!r:.40}")
    tr = meta.get("transform")
    if not isinstance(tr, dict):
        raise bad("transform", f"expected an object (the input transform), got {tr!r:.40}")
    try:
        t = InputTransform.from_dict(tr)
    except (TypeError, ValueError) as e:
        raise bad("transform", " ".join(str(e).split())) from None
    except BadInput as e:
        raise bad("transform", str(e).replace("--input: ", "").replace("input transform: ", "")) from None
    if max(t.height, t.width) > MAX_INPUT_SIDE_PX:
        raise bad("transform", f"input {t.height}x{t.width} exceeds {MAX_INPUT_SIDE_PX} px per side")
    if len(t.mean) != 3 or len(t.std) != 3:
        raise bad("transform", f"mean and std need 3 values (RGB), got {len(t.mean)} and {len(t.std)}")
    if not all(math.isfinite(v) for v in (*t.mean, *t.std)) or min(t.std) <= 0:
        raise bad("transform", f"mean and std must be finite and std positive, got mean {t.mean} std {t.std}")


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
    try:
        model = create_model(arch, **meta.get("kwargs", {}))
    except (TypeError, ValueError) as e:
        raise BadInput(f"{path}: checkpoint metadata kwargs do not fit {arch!r} ({_one_line(e)})") from None
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    nonfinite = sorted(k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all()))
    if nonfinite:
        raise BadInput(f"{path}: {len(nonfinite)} weight tensors hold NaN or inf, e.g. {nonfinite[0]}")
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
