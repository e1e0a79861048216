"""Post-training int8 quantization of a segmentation network for the ``openvino-int8`` runtime
(:mod:`bulletdrive.models.fast`).

ONNX Runtime's static quantizer writes a QDQ ONNX model (per-channel int8 weights, uint8 activations with
ranges calibrated on real camera frames); OpenVINO compiles the QDQ pattern into int8 convolutions (AMX /
VNNI). The file records the SHA-256 of the float32 weights it was made from, so a runtime only uses it for
exactly those weights (a retrained checkpoint needs a new file):

    python scripts/quantize_int8.py --model dsunet --calib DATA[,DATA...] --out assets/models/dsunet.int8.onnx
"""
from __future__ import annotations

import hashlib
import json
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from torch import nn

from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_bytes
from bulletdrive.models.export import onnx_bytes

META_KEY = "bulletdrive_int8"


def weights_sha256(model: nn.Module) -> str:
    """SHA-256 over the model's state dict (names, shapes and float32 values, sorted by name)."""
    h = hashlib.sha256()
    for name, t in sorted(model.state_dict().items()):
        t = t.detach().cpu()
        if t.is_floating_point():
            t = t.float()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.contiguous().numpy().tobytes())
    return h.hexdigest()


def quantize_int8(model: nn.Module, output: str, input_hw: tuple[int, int], calib: Iterable[np.ndarray],
                  info: dict | None = None, logit_offset: float = 0.0) -> bytes:
    """Serialized QDQ int8 ONNX model of ``model`` (with the probability head). ``calib`` yields normalised
    network inputs (1, 3, h, w) float32 for the activation ranges; ``info`` is stored in the metadata beside
    ``weights_sha256``, ``input_hw`` and ``logit_offset`` (the class-prior correction built into the graph)."""
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    batches = [np.ascontiguousarray(x, dtype=np.float32) for x in calib]
    if not batches:
        raise BadInput("--calib: no calibration frames")

    class _Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(batches)

        def get_next(self) -> dict | None:
            x = next(self._it, None)
            return None if x is None else {"input": x}

    with tempfile.TemporaryDirectory() as d:
        f32, pre, q = Path(d) / "f32.onnx", Path(d) / "pre.onnx", Path(d) / "int8.onnx"
        kw = {"logit_offset": float(logit_offset)} if logit_offset else {}
        f32.write_bytes(onnx_bytes(model, output, input_hw, **kw))
        quant_pre_process(str(f32), str(pre))
        quantize_static(str(pre), str(q), _Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
        proto = onnx.load(str(q))
    meta = dict(info or {}, weights_sha256=weights_sha256(model), input_hw=list(input_hw),
                logit_offset=float(logit_offset),
                calibration_frames=len(batches))
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True)
    return proto.SerializeToString()


def read_int8_meta(path: str | Path) -> dict:
    """The metadata of a file written by :func:`quantize_int8` ({} if it has none)."""
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    for p in proto.metadata_props:
        if p.key == META_KEY:
            return json.loads(p.value)
    return {}


def find_int8_model(model: nn.Module, input_hw: tuple[int, int], folders: Sequence[Path],
                    logit_offset: float = 0.0) -> Path | None:
    """The ``*.int8.onnx`` file in ``folders`` made from exactly ``model``'s weights at ``input_hw`` with
    ``logit_offset``."""
    files = [f for d in folders if Path(d).is_dir() for f in sorted(Path(d).glob("*.int8.onnx"))]
    if not files:
        return None
    digest = weights_sha256(model)
    for f in files:
        try:
            meta = read_int8_meta(f)
            if not isinstance(meta, dict):
                raise ValueError("its metadata is not a JSON object")
        except Exception as e:  # noqa: BLE001 - a corrupt file is refused (one warning), the search goes on
            from bulletdrive.models.fast import warn_once

            warn_once(f"int8 model {f} refused: unreadable ({type(e).__name__}: {' '.join(str(e).split())[:120]})")
            continue
        if (meta.get("weights_sha256") == digest and list(meta.get("input_hw", [])) == list(input_hw)
                and abs(float(meta.get("logit_offset", 0.0)) - float(logit_offset)) < 1e-9):
            return f
    return None


def write_int8_model(path: str | Path, data: bytes) -> Path:
    atomic_write_bytes(path, data)
    return Path(path)
