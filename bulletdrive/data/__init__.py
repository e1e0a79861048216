"""Datasets: on-disk format, writer/reader, TuSimple import/export and collection workers.

``open_dataset(dir)`` opens a bulletdrive dataset or a TuSimple folder; ``run_collect(...)`` writes one
(``bulletdrive collect``). Formats: docs/formats.md."""

from __future__ import annotations

from bulletdrive.data.dataset import LaneDataset, NativeDataset, TorchLaneDataset, open_dataset

__all__ = ["LaneDataset", "NativeDataset", "TorchLaneDataset", "open_dataset", "run_collect"]


def run_collect(*args, **kwargs):  # noqa: ANN002, ANN003 - thin lazy alias, see collect.run_collect
    """Alias of :func:`bulletdrive.data.collect.run_collect` (imported lazily: it pulls in the simulator)."""
    from bulletdrive.data.collect import run_collect as _run

    return _run(*args, **kwargs)
