"""Faster CPU inference runtimes for :class:`~bulletdrive.models.segmenter.Segmenter` (add-ons; the
segmenter looks them up in :data:`RUNTIMES` by name, e.g. ``load_segmenter("dsunet", runtime="fast")``).

- ``openvino``: the ONNX graph of :func:`~bulletdrive.models.export.onnx_bytes` compiled by OpenVINO for the
  CPU in float32 (batch norm folded, conv + activation fusion, blocked memory layouts).
- ``openvino-bf16``: the same with OpenVINO's bfloat16 inference precision; on CPUs with AMX or AVX512-BF16
  (Sapphire Rapids and later) the convolutions run on the bf16 units. Weights stay float32 in the file;
  activations are rounded to bf16 (7-bit mantissa) between layers. On CPUs without bf16 support OpenVINO
  runs float32. See docs/benchmarks.md for the F1 cost on ``track7``.
- ``openvino-int8``: a post-training int8 model (per-channel int8 weights, uint8 activations calibrated on
  camera frames; :mod:`bulletdrive.models.quantize`) compiled by OpenVINO; needs a ``*.int8.onnx`` file made
  from exactly these weights in ``assets/models`` (or ``$BULLETDRIVE_INT8_DIR``), else BadInput.
- ``onnxruntime-nospin``: ONNX Runtime as the base ``onnxruntime`` runtime (all graph optimisations), but
  with intra-op thread spinning off, so that idle inference threads do not steal a core from rendering and
  physics in the closed loop on a 2-core machine.
- ``fast``: the first of these that is available: ``openvino-int8`` where OpenVINO is installed and an int8
  file matches the weights, else ``openvino-bf16`` where the CPU has bf16 units (AMX or AVX512-BF16:
  :func:`bf16_supported`), else ``openvino`` (float32: emulated bf16 is 4x slower, docs/benchmarks.md), else
  ``onnxruntime-nospin``. The int8 model runs its float layers in bf16 only on such CPUs too.

Every session takes the normalised input (N, 3, h, w) float32 and returns the probability (N, h, w) float32,
like the ONNX Runtime session the segmenter already uses (``session.run(["prob"], {"input": x})``).
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from torch import nn

from bulletdrive.errors import BadInput
from bulletdrive.models.export import onnx_bytes

SessionFactory = Callable[..., object]
"""``factory(model, output, (h, w), threads, logit_offset=0.0) -> session``: ``logit_offset`` is the
checkpoint's class-prior correction subtracted from the lane logit inside the graph (0: raw output)."""


_LAST_EXPORT: list = []  # [(weakref to the module, key, onnx bytes)]: the last export


def _onnx(model: nn.Module, output: str, hw: tuple[int, int], logit_offset: float) -> bytes:
    """ONNX bytes of ``model``; the last export is reused while the same (live) module object with unchanged
    parameters and buffers (tensor version counters) is asked for again (several runtimes of one model in
    ``bench``)."""
    import weakref

    key = (tuple(int(t._version) for t in (*model.parameters(), *model.buffers())), output, tuple(hw),
           float(logit_offset))
    if _LAST_EXPORT and _LAST_EXPORT[0][0]() is model and _LAST_EXPORT[0][1] == key:
        return _LAST_EXPORT[0][2]
    # the keyword only where it matters, so this also works with an export module without it
    kw = {"logit_offset": float(logit_offset)} if logit_offset else {}
    data = onnx_bytes(model, output, hw, **kw)
    _LAST_EXPORT[:] = [(weakref.ref(model), key, data)]
    return data


def bf16_supported() -> bool:
    """True if the CPU has bf16 units (:func:`bulletdrive.models.training.cpu_has_bf16`, the rule of
    ``train --precision auto``); elsewhere OpenVINO emulates a bf16 hint, slower than float32."""
    from bulletdrive.models.training import cpu_has_bf16

    return cpu_has_bf16()


def _native_precision() -> str:
    return "bf16" if bf16_supported() else "f32"


def openvino_available() -> bool:
    """True if the ``openvino`` package can be imported."""
    try:
        import openvino  # noqa: F401
    except ImportError:
        return False
    return True


class OpenVinoSession:
    """An OpenVINO CPU model of a segmentation network, compiled per batch size (static shapes are faster
    than a dynamic batch dimension), with an ORT-like ``run`` method.

    Args:
        onnx: serialized ONNX model (input ``input`` (N, 3, h, w), output ``prob`` (N, h, w)).
        hw: network input height and width [px].
        precision: OpenVINO ``INFERENCE_PRECISION_HINT``: ``"f32"`` or ``"bf16"``.
        threads: ``INFERENCE_NUM_THREADS`` (intra-op threads).
    """

    def __init__(self, onnx: bytes, hw: tuple[int, int], precision: str, threads: int) -> None:
        try:
            import openvino as ov
        except ImportError:
            raise BadInput("--runtime openvino: the openvino package is not installed "
                           "(pip install openvino)") from None
        self.hw, self.precision, self.threads = (int(hw[0]), int(hw[1])), precision, int(threads)
        self._core = ov.Core()
        fd, path = tempfile.mkstemp(suffix=".onnx")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(onnx)
            self._model = self._core.read_model(path)
        finally:
            os.unlink(path)
        self._requests: dict[int, object] = {}

    def _request(self, batch: int) -> object:
        req = self._requests.get(batch)
        if req is None:
            model = self._model.clone()
            model.reshape({model.input(0).get_any_name(): [batch, 3, *self.hw]})
            compiled = self._core.compile_model(model, "CPU", {
                "INFERENCE_NUM_THREADS": self.threads,
                "INFERENCE_PRECISION_HINT": self.precision,
                "PERFORMANCE_HINT": "LATENCY",
                "NUM_STREAMS": 1,
            })
            req = self._requests[batch] = compiled.create_infer_request()
        return req

    def run(self, names: list[str] | None, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        """``[prob]`` for ``feeds["input"]`` (N, 3, h, w) float32 (``names`` is ignored: one output)."""
        x = np.ascontiguousarray(feeds["input"], dtype=np.float32)
        req = self._request(int(x.shape[0]))
        req.infer({0: x})
        return [np.array(req.get_output_tensor(0).data, dtype=np.float32, copy=True)]


def _ort_nospin(model: nn.Module, output: str, hw: tuple[int, int], threads: int,
                logit_offset: float = 0.0) -> object:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(_onnx(model, output, hw, logit_offset), opts,
                                providers=["CPUExecutionProvider"])


def _openvino(precision: str) -> SessionFactory:
    def factory(model: nn.Module, output: str, hw: tuple[int, int], threads: int,
                logit_offset: float = 0.0) -> object:
        return OpenVinoSession(_onnx(model, output, hw, logit_offset), hw, precision, threads)

    return factory


def int8_folders() -> list[Path]:
    """Where ``openvino-int8`` looks for ``*.int8.onnx`` files: ``$BULLETDRIVE_INT8_DIR``, then the shipped
    models folder."""
    from bulletdrive.resources import resource_dir

    extra = os.environ.get("BULLETDRIVE_INT8_DIR")
    return ([Path(extra)] if extra else []) + [resource_dir("models")]


def _openvino_int8(model: nn.Module, output: str, hw: tuple[int, int], threads: int,
                   logit_offset: float = 0.0) -> object:
    from bulletdrive.models.quantize import find_int8_model

    path = find_int8_model(model, hw, int8_folders(), logit_offset)
    if path is None:
        raise BadInput(f"--runtime openvino-int8: no int8 model made from these weights at {hw[0]}x{hw[1]} in "
                       f"{', '.join(map(str, int8_folders()))}; make one with scripts/quantize_int8.py")
    try:
        return OpenVinoSession(path.read_bytes(), hw, _native_precision(), threads)
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - OpenVINO's errors for a corrupt graph are of its own types
        raise BadInput(f"--runtime openvino-int8: {path} cannot be compiled (corrupt?): "
                       f"{type(e).__name__}: {' '.join(str(e).split())[:150]}") from None


_WARNED: set[str] = set()


def warn_once(message: str) -> None:
    """Log ``message`` as one warning line, once per process (a refused file is not reported per frame)."""
    if message not in _WARNED:
        _WARNED.add(message)
        import logging

        logging.getLogger(__name__).warning(message)


def _fast(model: nn.Module, output: str, hw: tuple[int, int], threads: int,
          logit_offset: float = 0.0) -> object:
    """The ``fast`` runtime (see the module docstring); an int8 file that cannot be compiled is refused with
    one warning and the next runtime (``openvino-bf16`` or ``openvino``) is used."""
    name = fast_backend(model, hw, logit_offset)
    try:
        return RUNTIMES[name](model, output, hw, threads, logit_offset=logit_offset)
    except BadInput as e:
        if name != "openvino-int8":
            raise
        fallback = fast_backend()
        warn_once(f"runtime fast: {' '.join(str(e).split())}; using {fallback} instead")
        return RUNTIMES[fallback](model, output, hw, threads, logit_offset=logit_offset)


def fast_backend(model: nn.Module | None = None, hw: tuple[int, int] | None = None,
                 logit_offset: float = 0.0) -> str:
    """The runtime that ``fast`` resolves to on this installation and CPU (for ``model`` at input ``hw``: int8
    only where a matching int8 file exists)."""
    if not openvino_available():
        return "onnxruntime-nospin"
    if model is not None and hw is not None:
        from bulletdrive.models.quantize import find_int8_model

        if find_int8_model(model, hw, int8_folders(), logit_offset) is not None:
            return "openvino-int8"
    return "openvino-bf16" if bf16_supported() else "openvino"


RUNTIMES: dict[str, SessionFactory] = {
    "openvino": _openvino("f32"),
    "openvino-bf16": _openvino("bf16"),
    "openvino-int8": _openvino_int8,
    "onnxruntime-nospin": _ort_nospin,
    "fast": _fast,
}
"""Add-on runtime name -> session factory ``(model, output, (h, w), threads)``."""
