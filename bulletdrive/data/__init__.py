"""Datasets: on-disk format, writer/reader, TuSimple import/export and collection workers.

``open_dataset(dir)`` opens a bulletdrive dataset or a TuSimple folder; ``run_collect(...)`` writes one
(``bulletdrive collect``). Formats: docs/formats.md. Public API imported lazily on first use (no cv2 on
``import bulletdrive.data``)."""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "LaneDataset": "dataset", "NativeDataset": "dataset", "TorchLaneDataset": "dataset", "open_dataset": "dataset",
    "run_collect": "collect",
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(f"bulletdrive.data.{_API[name]}"), name)
    raise AttributeError(f"module 'bulletdrive.data' has no attribute {name!r}")
