"""The bulletdrive lane dataset on disk (design §7, docs/formats.md) and its reader.

```
DIR/dataset.json      format version, camera model, renderer, tracks, seed, config, label legend, split
DIR/frames.jsonl      one JSON object per frame (ground truth, TuSimple lanes, randomisation, file names)
DIR/images/NNNNNN.png DIR/masks/NNNNNN.png DIR/lanes/NNNNNN.png
```

:func:`open_dataset` opens such a folder or a TuSimple folder (``label_data.json`` + clips) behind one
:class:`LaneDataset` interface; :class:`TorchLaneDataset` wraps either for PyTorch training.
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bulletdrive.errors import BadInput
from bulletdrive.sim.camera import Camera, CameraMount

FORMAT_NAME = "bulletdrive-lanes"
FORMAT_VERSION = 1
DATASET_JSON = "dataset.json"
FRAMES_JSONL = "frames.jsonl"

#: PNG parameters used for every image written (fixed, so the bytes are reproducible for one OpenCV build):
#: zlib level 1, the RLE strategy and, where the OpenCV build has the option, libpng's SUB filter on every row
#: instead of its adaptive choice. On rendered 640x480 frames (2026-12-17, AMX VM): RGB 5.7 ms / 150 kB
#: against 9.3 ms / 152 kB for the adaptive filter (level 1's default strategy: 10.1 ms / 163 kB); label
#: PNGs 0.5 ms against 1.7 ms. Lossless either way (tests/data/test_data_dataset.py round-trips).
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE] + (
    [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB] if hasattr(cv2, "IMWRITE_PNG_FILTER_SUB") else [])
JPEG_PARAMS = [cv2.IMWRITE_JPEG_QUALITY, 95]


def encode_image(img: np.ndarray, ext: str = ".png") -> bytes:
    """Encode an RGB (H, W, 3) or single-channel (H, W) uint8 image with fixed parameters."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(ext, img, PNG_PARAMS if ext == ".png" else JPEG_PARAMS)
    if not ok:
        raise RuntimeError(f"cv2.imencode({ext}) failed")
    return buf.tobytes()


def read_image(path: Path, color: bool = True) -> np.ndarray:
    """Read an image file: RGB (H, W, 3) uint8 when ``color``, else the single channel (H, W)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BadInput(f"{path}: missing or not a readable image")
    if color:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img if img.ndim == 2 else img[:, :, 0]


class LaneDataset:
    """Read access to lane frames. Subclasses fill ``frames`` and the file lookups.

    ``camera``: the nominal camera model (None when unknown, e.g. TuSimple); ``frames``: one dict per frame.
    """

    root: Path
    camera: Camera | None
    frames: list[dict[str, Any]]
    kind: str = ""

    def __len__(self) -> int:
        return len(self.frames)

    def image(self, i: int) -> np.ndarray:
        """RGB (H, W, 3) uint8 of frame ``i``."""
        raise NotImplementedError

    def mask(self, i: int) -> np.ndarray:
        """Binary ego-lane-line mask (H, W) uint8 0/1 of frame ``i``."""
        raise NotImplementedError

    def lanes(self, i: int) -> np.ndarray | None:
        """Per-pixel line ids (H, W) uint8 (1 ego-left, 2 ego-right, ...) or None when not available."""
        raise NotImplementedError

    def ground_truth(self, i: int) -> dict[str, Any]:
        """Per-frame ground truth (design §7 keys; NaN where unknown)."""
        raise NotImplementedError

    def camera_for(self, i: int) -> Camera | None:
        """The camera of frame ``i`` (with its per-frame mount jitter, where recorded)."""
        return self.camera


class NativeDataset(LaneDataset):
    """A folder written by ``bulletdrive collect``."""

    kind = "bulletdrive"

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        meta_path = self.root / DATASET_JSON
        try:
            self.meta: dict[str, Any] = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise BadInput(f"{meta_path}: not a readable dataset.json ({e})") from None
        if self.meta.get("format") != FORMAT_NAME:
            raise BadInput(f"{meta_path}: format: expected {FORMAT_NAME!r}, got {self.meta.get('format')!r}")
        if int(self.meta.get("version", 0)) > FORMAT_VERSION:
            raise BadInput(
                f"{meta_path}: version {self.meta.get('version')} is newer than supported ({FORMAT_VERSION})"
            )
        self.camera = Camera.from_dict(self.meta["camera"])
        self.frames = read_frames(self.root / FRAMES_JSONL)
        expected = int(self.meta.get("frames", len(self.frames)))
        if len(self.frames) != expected:
            raise BadInput(
                f"{self.root / FRAMES_JSONL}: {len(self.frames)} frames, dataset.json says {expected}"
            )

    @cached_property
    def renderer(self) -> str:
        return str(self.meta.get("renderer", ""))

    def _path(self, i: int, key: str) -> Path:
        return self.root / self.frames[i]["files"][key]

    def image(self, i: int) -> np.ndarray:
        return read_image(self._path(i, "image"))

    def mask(self, i: int) -> np.ndarray:
        return (read_image(self._path(i, "mask"), color=False) > 0).astype(np.uint8)

    def lanes(self, i: int) -> np.ndarray:
        return read_image(self._path(i, "lanes"), color=False)

    def ground_truth(self, i: int) -> dict[str, Any]:
        f = self.frames[i]
        return {k: f[k] for k in GT_KEYS if k in f}

    def camera_for(self, i: int) -> Camera:
        m = self.frames[i].get("camera_mount")
        return self.camera.with_mount(CameraMount(**m)) if m else self.camera


#: Ground-truth keys of a frame record (design §7).
GT_KEYS = (
    "id",
    "track",
    "split",
    "t",
    "s",
    "lane",
    "offset_m",
    "heading_rad",
    "curvature_1pm",
    "lane_width_m",
    "speed_mps",
    "steer_rad",
    "pose",
    "T_world_vehicle",
)


def read_frames(path: Path) -> list[dict[str, Any]]:
    """Frame records from a frames.jsonl (one JSON object per line)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise BadInput(f"{path}: cannot read ({e.strerror})") from None
    frames = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            frames.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise BadInput(f"{path}:{n}: not valid JSON ({e.msg})") from None
    return frames


def dumps_frame(record: dict[str, Any]) -> str:
    """One frames.jsonl line: compact, key-sorted JSON (stable bytes)."""
    return json.dumps(record, sort_keys=True, separators=(",", ":"), allow_nan=False)


def open_dataset(path: str | Path, line_thickness_px: int | None = None) -> LaneDataset:
    """Open a bulletdrive dataset folder (``dataset.json``) or a TuSimple folder / label file
    (``label_data.json``; masks rasterised with ``line_thickness_px``, default from the image height)."""
    path = Path(path)
    if path.is_dir() and (path / DATASET_JSON).is_file():
        meta = _peek(path / DATASET_JSON)
        if meta.get("format") == FORMAT_NAME:
            return NativeDataset(path)
    from bulletdrive.data.tusimple import TuSimpleDataset, find_label_files

    if find_label_files(path):
        return TuSimpleDataset(path, line_thickness_px=line_thickness_px)
    from bulletdrive.data.culane import CULaneDataset, find_list_file

    if path.exists() and find_list_file(path) is not None:
        return CULaneDataset(path, line_thickness_px=line_thickness_px)
    if not path.exists():
        raise BadInput(f"{path}: no such dataset folder")
    raise BadInput(
        f"{path}: expected a bulletdrive dataset (dataset.json), a TuSimple folder (label_data.json) or a "
        f"CULane folder (list.txt + .lines.txt)"
    )


def _peek(path: Path) -> dict[str, Any]:
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return d if isinstance(d, dict) else {}


class TorchLaneDataset:
    """PyTorch ``Dataset`` view of a :class:`LaneDataset`: item ``i`` is ``(image, mask)`` with image
    float32 (3, H, W) in [0, 1] and mask float32 (1, H, W) in {0, 1}. ``transform(rgb, mask) -> (rgb, mask)``
    (numpy, applied first) can crop/resize/augment; ``indices`` selects a subset."""

    def __init__(
        self, data: LaneDataset | str | Path, transform: Any = None, indices: list[int] | None = None
    ) -> None:
        self.data = data if isinstance(data, LaneDataset) else open_dataset(data)
        self.transform = transform
        self.indices = list(range(len(self.data))) if indices is None else list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> tuple[Any, Any]:
        import torch

        i = self.indices[k]
        rgb, mask = self.data.image(i), self.data.mask(i)
        if self.transform is not None:
            rgb, mask = self.transform(rgb, mask)
        img = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0)
        m = torch.from_numpy(np.ascontiguousarray(mask)).float().unsqueeze(0)
        return img, m
