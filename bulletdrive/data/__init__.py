"""Datasets: on-disk format, writer/reader, TuSimple import/export and collection workers.

``open_dataset(dir)`` opens a bulletdrive dataset or a TuSimple folder; ``run_collect(...)`` writes one
(``bulletdrive collect``). Formats: docs/formats.md. Public API imported lazily on first use (no cv2 on
``import bulletdrive.data``)."""

from __future__ import annotations

from bulletdrive.lazy import lazy_getattr

_API = {
    "LaneDataset": "dataset", "NativeDataset": "dataset", "TorchLaneDataset": "dataset", "open_dataset": "dataset",
    "run_collect": "collect",
}
__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
