"""A corrupt ``*.int8.onnx`` never breaks the default runtime: ``fast`` refuses it with one warning line and
uses the next runtime (openvino-bf16, or float32 openvino on a CPU without bf16 units); asked for explicitly (``openvino-int8``) it is one BadInput line."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from bulletdrive.errors import BadInput

pytest.importorskip("openvino")


@pytest.fixture
def tiny():
    import torch

    from bulletdrive.models.registry import create_model

    torch.manual_seed(0)
    meta = {"architecture": "dsunet", "output": "sigmoid",
            "transform": {"crop_top": 0.4, "crop_bottom": 1.0, "height": 32, "width": 64,
                          "mean": [0.5] * 3, "std": [0.25] * 3}}
    return create_model("dsunet").eval(), meta


def _corrupt_match(monkeypatch, tmp_path, data: bytes):
    """Make the int8 search "find" a file with ``data`` (as if the shipped file matched and was then damaged)."""
    from bulletdrive.models import fast, quantize

    bad = tmp_path / "dsunet.int8.onnx"
    bad.write_bytes(data)
    monkeypatch.setattr(quantize, "find_int8_model", lambda *a, **k: bad)
    fast._WARNED.clear()
    return bad


@pytest.mark.parametrize("bf16, runtime, precision", [(True, "openvino-bf16", "bf16"), (False, "openvino", "f32")])
def test_uncompilable_int8_falls_back_with_one_warning(tiny, tmp_path, monkeypatch, caplog, bf16, runtime,
                                                       precision) -> None:
    from bulletdrive.models import fast
    from bulletdrive.models.segmenter import Segmenter

    monkeypatch.setattr(fast, "bf16_supported", lambda: bf16)  # a CPU with / without bf16 units
    _corrupt_match(monkeypatch, tmp_path, b"\x08\x07" + bytes(range(256)) * 4)
    with caplog.at_level(logging.WARNING):
        seg = Segmenter(*tiny, runtime="fast")
        prob = seg.predict(np.zeros((72, 96, 3), np.uint8))
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and f"using {runtime} instead" in warnings[0] and "\n" not in warnings[0]
    assert seg._session.precision == precision and prob.shape == (72, 96)


def test_explicit_int8_runtime_with_a_corrupt_file_is_bad_input(tiny, tmp_path, monkeypatch) -> None:
    from bulletdrive.models.segmenter import Segmenter

    bad = _corrupt_match(monkeypatch, tmp_path, b"garbage")
    with pytest.raises(BadInput) as e:
        Segmenter(*tiny, runtime="openvino-int8")
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


def test_unreadable_int8_files_are_skipped_in_the_search(tiny, tmp_path, caplog) -> None:
    from bulletdrive.models import fast
    from bulletdrive.models.quantize import find_int8_model

    (tmp_path / "a.int8.onnx").write_bytes(b"\x00garbage")
    fast._WARNED.clear()
    with caplog.at_level(logging.WARNING):
        assert find_int8_model(tiny[0], (32, 64), [tmp_path]) is None
        assert find_int8_model(tiny[0], (32, 64), [tmp_path]) is None
    assert len([r for r in caplog.records if "refused" in r.getMessage()]) == 1
