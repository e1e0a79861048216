"""Reading lane datasets for training and evaluation: bulletdrive datasets and TuSimple folders through
:func:`bulletdrive.data.open_dataset`, checked, and cached at network resolution for training."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np
from tqdm import tqdm

from bulletdrive.errors import BadInput
from bulletdrive.models.transform import InputTransform


class LaneFrames(Protocol):
    """What the models need from a dataset (the LaneDataset contract of docs/architecture.md)."""

    def __len__(self) -> int: ...
    def image(self, i: int) -> np.ndarray: ...
    def mask(self, i: int) -> np.ndarray: ...


def open_lane_data(path: str | Path) -> LaneFrames:
    """Open a bulletdrive dataset or TuSimple folder, or a TuSimple label file (``label_data.json`` of our
    ``--format tusimple`` export: scored as TuSimple, whereas its folder opens as the native dataset); BadInput
    if missing or empty."""
    try:
        from bulletdrive.data import open_dataset
    except ImportError:  # the reader lives in bulletdrive.data.dataset; the package may not re-export it
        from bulletdrive.data.dataset import open_dataset

    p = Path(path)
    if not p.exists():
        raise BadInput(f"--data {p}: folder not found")
    if not p.is_dir() and p.suffix.lower() != ".json":
        raise BadInput(f"--data {p}: expected a dataset folder or a TuSimple label file (.json), got a file")
    ds = open_dataset(p)
    if len(ds) == 0:
        raise BadInput(f"--data {p}: dataset has no frames")
    return ds


def checked_frame(ds: LaneFrames, i: int, where: str = "") -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, mask (H, W) uint8 0/1) of frame ``i``; BadInput if they do not match."""
    rgb = ds.image(i)
    mask = ds.mask(i)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise BadInput(f"{where}frame {i}: image of shape {rgb.shape}, expected (H, W, 3)")
    if mask.shape != rgb.shape[:2]:
        raise BadInput(f"{where}frame {i}: mask of shape {mask.shape} does not match the image "
                       f"{rgb.shape[:2]}")
    return rgb, (mask > 0).astype(np.uint8)


@dataclass
class SmallFrames:
    """Frames at network resolution: images (n, h, w, 3) uint8 and 0/1 targets (n, h, w) uint8."""

    images: np.ndarray
    targets: np.ndarray

    def __len__(self) -> int:
        return len(self.images)


def cache_small(sources: Sequence[tuple[LaneFrames, Sequence[int], str]], transform: InputTransform,
                progress: bool = True) -> SmallFrames:
    """Crop/resize every listed frame once (``sources``: (dataset, frame indices, name))."""
    n = sum(len(idx) for _, idx, _ in sources)
    h, w = transform.height, transform.width
    images = np.empty((n, h, w, 3), np.uint8)
    targets = np.empty((n, h, w), np.uint8)
    k = 0
    with tqdm(total=n, desc="loading frames", unit="frame", disable=not progress, leave=False) as bar:
        for ds, idx, name in sources:
            for i in idx:
                rgb, mask = checked_frame(ds, int(i), f"{name}: ")
                images[k] = transform.crop_resize(rgb)
                targets[k] = transform.target(mask)
                k += 1
                bar.update()
    return SmallFrames(images, targets)


def split_blocks(n: int, val_fraction: float, block: int = 20) -> tuple[list[int], list[int]]:
    """(train, val) frame indices: every round(1/val_fraction)-th block of consecutive frames is
    validation, so that neighbouring (nearly identical) frames do not straddle the split. Blocks are
    ``block`` frames long, shorter for small datasets (at least one validation block when n >= 10)."""
    every = max(2, int(round(1.0 / val_fraction))) if val_fraction > 0 else 0
    if not every or n < every:
        return list(range(n)), []
    b = max(1, min(block, n // every))
    val = [i for i in range(n) if (i // b) % every == every - 1]
    vs = set(val)
    return [i for i in range(n) if i not in vs], val
