"""CULane lane format: a list file (``list.txt``: one image path per line, relative to the folder, as CULane's
``list/test.txt``; extra columns are ignored) and per image ``NAME.lines.txt`` (one lane per line: ``x y``
pairs [px], from the bottom row up). Masks are rasterised from the lane points like TuSimple's (5 px at
720 rows by default); line ids are assigned the same way (lanes crossing the bottom row left of the image
centre are the left lines, nearest first: 1, 3, ...; the others 2, 4, ...)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bulletdrive.data.dataset import LaneDataset, read_image
from bulletdrive.data.tusimple import default_thickness, label_offset_m, lane_ids_points
from bulletdrive.errors import BadInput

LIST_FILES = ("list.txt", "test.txt", "list/test.txt")


def find_list_file(path: Path) -> Path | None:
    """The CULane list file at ``path`` (the file itself, or list.txt / test.txt in the folder)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".txt" and not path.name.endswith(".lines.txt"):
        return path
    if path.is_dir():
        for name in LIST_FILES:
            if (path / name).is_file():
                return path / name
    return None


def read_lines_file(path: Path) -> list[np.ndarray]:
    """Lanes of one ``.lines.txt``: (N, 2) float arrays of (x, y), sorted top to bottom."""
    try:
        text = path.read_text()
    except OSError as e:
        raise BadInput(f"{path}: cannot read ({e.strerror})") from None
    lanes = []
    for n, line in enumerate(text.splitlines(), 1):
        vals = line.split()
        if not vals:
            continue
        try:
            v = np.array([float(x) for x in vals], float)
        except ValueError:
            raise BadInput(f"{path}:{n}: expected numbers (x y pairs)") from None
        if len(v) % 2 or not np.isfinite(v).all():
            raise BadInput(f"{path}:{n}: expected finite x y pairs, got {len(v)} values")
        pts = v.reshape(-1, 2)
        lanes.append(pts[np.argsort(pts[:, 1], kind="stable")])
    return lanes


class CULaneDataset(LaneDataset):
    """A CULane folder: ``image(i)``, rasterised ``mask``/``lanes`` and ``lane_points`` from ``.lines.txt``."""

    kind = "culane"

    def __init__(self, path: str | Path, line_thickness_px: int | None = None) -> None:
        lst = find_list_file(Path(path))
        if lst is None:
            raise BadInput(f"{path}: no CULane list file ({', '.join(LIST_FILES)})")
        self.root = lst.parent if lst.parent.name != "list" else lst.parent.parent
        self.camera = None
        self._label_camera = None
        self.line_thickness_px = line_thickness_px
        self.frames = []
        for n, line in enumerate(lst.read_text().splitlines(), 1):
            if not line.strip():
                continue
            rel = line.split()[0].lstrip("/")
            img = self.root / rel
            lab = img.with_suffix(".lines.txt")
            if not lab.is_file():
                raise BadInput(f"{lst}:{n}: {rel}: no label file {lab.name}")
            self.frames.append({"id": len(self.frames), "raw_file": rel, "label_file": str(lab.relative_to(self.root))})
        self._shapes: dict[int, tuple[int, int]] = {}
        self._points: dict[int, list[np.ndarray]] = {}

    def image(self, i: int) -> np.ndarray:
        img = read_image(self.root / self.frames[i]["raw_file"])
        self._shapes[i] = img.shape[:2]
        return img

    def image_size(self, i: int) -> tuple[int, int]:
        if i not in self._shapes:
            self.image(i)
        h, w = self._shapes[i]
        return w, h

    def lane_points(self, i: int) -> tuple[list[np.ndarray], list[int]]:
        if i not in self._points:
            self._points[i] = read_lines_file(self.root / self.frames[i]["label_file"])
        pts = self._points[i]
        w, h = self.image_size(i)
        return pts, lane_ids_points([[tuple(p) for p in lane] for lane in pts], w, h)

    def lanes(self, i: int) -> np.ndarray:
        pts, ids = self.lane_points(i)
        w, h = self.image_size(i)
        t = self.line_thickness_px or default_thickness(h)
        img = np.zeros((h, w), np.uint8)
        for lane, k in zip(pts, ids):
            if len(lane) and k > 0:
                cv2.polylines(img, [np.round(lane).astype(np.int32).reshape(-1, 1, 2)], False, int(min(k, 255)), t)
        return img

    def mask(self, i: int) -> np.ndarray:
        lanes = self.lanes(i)
        return ((lanes == 1) | (lanes == 2)).astype(np.uint8)

    def set_camera(self, camera: Any) -> None:
        """As :meth:`TuSimpleDataset.set_camera`."""
        self.camera = camera
        self._label_camera = camera

    def ground_truth(self, i: int) -> dict[str, Any]:
        offset = math.nan
        if self._label_camera is not None:
            pts, ids = self.lane_points(i)
            offset = label_offset_m(pts, ids, self._label_camera)
        return {"id": i, "raw_file": self.frames[i]["raw_file"], "offset_m": offset, "heading_rad": math.nan,
                "curvature_1pm": math.nan}
