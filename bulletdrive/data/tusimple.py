"""TuSimple lane format: reading (``label_data.json`` + clip images; masks rasterised from the lane points)
and writing (``collect --format tusimple``), so bulletdrive data and real TuSimple labels load the same way.

A TuSimple label file holds one JSON object per line: ``lanes`` (per lane, x [px] at each ``h_samples`` row,
-2 where the lane has no point), ``h_samples`` (rows [px]) and ``raw_file`` (image path relative to the
folder). Lanes carry no ego/side information, so the reader assigns line ids the way bulletdrive does: the
lanes crossing the bottom image row left of the image centre are the left lines (nearest first: ids 1, 3,
5, ...), the others the right lines (2, 4, 6, ...); the binary mask holds ids 1 and 2.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bulletdrive.data.dataset import LaneDataset, read_image
from bulletdrive.errors import BadInput
from bulletdrive.io import read_json_or_none

LABEL_FILE = "label_data.json"
#: TuSimple's own masks (e.g. LaneNet's ``*_gt_binary.png``) use 5 px lines at 720 rows.
REFERENCE_THICKNESS_PX = 5
REFERENCE_HEIGHT_PX = 720


def default_thickness(height: int) -> int:
    """Line thickness [px] for rasterising lanes at image height ``height`` (5 px at 720 rows)."""
    return max(1, int(round(REFERENCE_THICKNESS_PX * height / REFERENCE_HEIGHT_PX)))


def find_label_files(path: Path) -> list[Path]:
    """TuSimple label files at ``path``: the file itself, or ``label_data*.json``-style files in the folder
    (``label_data.json`` alone when present; TuSimple's release has label_data_0313.json etc.)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".json":
        return [path]
    if not path.is_dir():
        return []
    if (path / LABEL_FILE).is_file():
        return [path / LABEL_FILE]
    return sorted(f for f in path.glob("label_data_*.json") if f.is_file())


def read_label_file(path: Path) -> list[dict[str, Any]]:
    """Records of one TuSimple label file, validated (lanes/h_samples/raw_file present and consistent)."""
    out = []
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise BadInput(f"{path}: cannot read ({e.strerror})") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            raise BadInput(f"{path}:{n}: not valid JSON ({e.msg})") from None
        for key in ("lanes", "h_samples", "raw_file"):
            if key not in rec:
                raise BadInput(f"{path}:{n}: missing key {key!r} (expected lanes, h_samples, raw_file)")
        if any(len(lane) != len(rec["h_samples"]) for lane in rec["lanes"]):
            raise BadInput(f"{path}:{n}: lanes: every lane needs one x per h_samples row")
        out.append(rec)
    return out


def _bottom_x(lane: list[int], h_samples: list[int], height: int) -> float:
    """x where a lane reaches the bottom image row (linear extrapolation of its two lowest points)."""
    return _bottom_x_points([(x, y) for x, y in zip(lane, h_samples) if x >= 0], height)


def _bottom_x_points(pts: list[tuple[float, float]], height: int) -> float:
    pts = sorted(pts, key=lambda p: p[1])
    if not pts:
        return math.nan
    if len(pts) == 1:
        return float(pts[0][0])
    (x1, y1), (x2, y2) = pts[-2], pts[-1]
    if y2 == y1:
        return float(x2)
    return x2 + (x2 - x1) * ((height - 1) - y2) / (y2 - y1)


def lane_ids(lanes: list[list[int]], h_samples: list[int], width: int, height: int) -> list[int]:
    """bulletdrive line ids (1 ego-left, 2 ego-right, 3 next left, ...) for TuSimple ``lanes``."""
    return lane_ids_points([[(x, y) for x, y in zip(lane, h_samples) if x >= 0] for lane in lanes], width, height)


def lane_ids_points(lanes: list[list[tuple[float, float]]], width: int, height: int) -> list[int]:
    """bulletdrive line ids for lanes given as (x, y) pixel point lists (any row order)."""
    centre = (width - 1) / 2
    xb = [_bottom_x_points(list(lane), height) for lane in lanes]
    left = sorted((i for i, x in enumerate(xb) if x < centre), key=lambda i: -xb[i])
    right = sorted((i for i, x in enumerate(xb) if x >= centre), key=lambda i: xb[i])
    ids = [0] * len(lanes)
    for rank, i in enumerate(left):
        ids[i] = 1 + 2 * rank
    for rank, i in enumerate(right):
        ids[i] = 2 + 2 * rank
    return ids


def rasterise_lanes(
    lanes: list[list[int]], h_samples: list[int], ids: list[int], width: int, height: int, thickness_px: int
) -> np.ndarray:
    """Per-pixel id image (H, W) uint8: each lane's points joined by ``thickness_px`` wide polylines."""
    img = np.zeros((height, width), dtype=np.uint8)
    for lane, i in zip(lanes, ids):
        pts = np.array([(x, y) for x, y in zip(lane, h_samples) if x >= 0], dtype=np.int32)
        if len(pts) and i > 0:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, int(min(i, 255)), int(thickness_px))
    return img


class TuSimpleDataset(LaneDataset):
    """A TuSimple folder (or label file). ``image(i)`` reads ``raw_file``; ``mask``/``lanes`` are rasterised
    from the lane points with ``line_thickness_px`` (default :func:`default_thickness` of the image
    height). Frames with bulletdrive ground truth (our own TuSimple export) expose it via ``ground_truth``."""

    kind = "tusimple"

    def __init__(self, path: str | Path, line_thickness_px: int | None = None) -> None:
        path = Path(path)
        files = find_label_files(path)
        if not files:
            raise BadInput(f"{path}: no TuSimple {LABEL_FILE} found")
        self.root = files[0].parent
        self.camera = None
        self.line_thickness_px = line_thickness_px
        self.frames = [rec for f in files for rec in read_label_file(f)]
        self._meta = _native_meta(self.root)
        if self._meta is not None:
            from bulletdrive.sim.camera import Camera

            self.camera = Camera.from_dict(self._meta["camera"])
        self._shapes: dict[int, tuple[int, int]] = {}

    def _shape(self, i: int) -> tuple[int, int]:
        if i not in self._shapes:
            if self.camera is not None:
                self._shapes[i] = (self.camera.height, self.camera.width)
            else:
                self._shapes[i] = self.image(i).shape[:2]
        return self._shapes[i]

    def image(self, i: int) -> np.ndarray:
        img = read_image(self.root / self.frames[i]["raw_file"])
        self._shapes[i] = img.shape[:2]
        return img

    def lanes(self, i: int) -> np.ndarray:
        f = self.frames[i]
        h, w = self._shape(i)
        ids = lane_ids(f["lanes"], f["h_samples"], w, h)
        t = self.line_thickness_px or default_thickness(h)
        return rasterise_lanes(f["lanes"], f["h_samples"], ids, w, h, t)

    def mask(self, i: int) -> np.ndarray:
        lanes = self.lanes(i)
        return ((lanes == 1) | (lanes == 2)).astype(np.uint8)

    def image_size(self, i: int) -> tuple[int, int]:
        """(width, height) [px] of frame ``i``."""
        h, w = self._shape(i)
        return w, h

    def lane_points(self, i: int) -> tuple[list[np.ndarray], list[int]]:
        """The labelled lanes of frame ``i`` as (N, 2) float pixel arrays (x, y; rows top to bottom) and their
        bulletdrive line ids (1 ego-left, 2 ego-right, ...)."""
        f = self.frames[i]
        w, h = self.image_size(i)
        pts = [np.array([(x, y) for x, y in zip(lane, f["h_samples"]) if x >= 0], float).reshape(-1, 2)
               for lane in f["lanes"]]
        return pts, lane_ids(f["lanes"], f["h_samples"], w, h)

    def set_camera(self, camera: Any) -> None:
        """Give the (unknown) camera of these frames, e.g. a preset: ``ground_truth`` then derives the ego-lane
        offset Δ [m] from the labelled ego pair on the flat ground (:func:`label_offset_m`)."""
        self.camera = camera
        self._label_camera = camera

    def ground_truth(self, i: int) -> dict[str, Any]:
        gt = self.frames[i].get("bulletdrive")
        if gt:
            return dict(gt)
        offset = math.nan
        cam = getattr(self, "_label_camera", None)
        if cam is not None:
            pts, ids = self.lane_points(i)
            offset = label_offset_m(pts, ids, cam)
        return {
            "id": i,
            "raw_file": self.frames[i]["raw_file"],
            "offset_m": offset,
            "heading_rad": math.nan,
            "curvature_1pm": math.nan,
        }


def label_offset_m(points: list[np.ndarray], ids: list[int], camera: Any, reach_m: float = 25.0) -> float:
    """Ego-lane offset Δ [m] (vehicle left of the lane centre positive, as ``LaneGroundTruth.offset_m``) from
    labelled lanes: the ego-left (id 1) and ego-right (id 2) points within ``reach_m`` ahead are projected to
    the flat ground through ``camera`` (undistorting), each line is fitted y = a + b·x and evaluated at the CG
    (x = 0); Δ = −(y_left + y_right)/2. NaN without both lines (>= 2 near points each)."""
    ys = []
    for want in (1, 2):
        k = [j for j, i in enumerate(ids) if i == want]
        if not k or len(points[k[0]]) == 0:
            return math.nan
        g = camera.pixel_to_ground(points[k[0]])
        ok = np.isfinite(g).all(axis=1) & (g[:, 0] > 0) & (g[:, 0] <= reach_m + camera.mount.x_m)
        if ok.sum() < 2:
            return math.nan
        b, a = np.polyfit(g[ok, 0], g[ok, 1], 1)
        ys.append(a)
    return float(-0.5 * (ys[0] + ys[1]))


def _native_meta(root: Path) -> dict[str, Any] | None:
    meta = read_json_or_none(root / "dataset.json")
    return meta if isinstance(meta, dict) and "camera" in meta else None


def tusimple_record(frame: dict[str, Any]) -> dict[str, Any]:
    """The TuSimple label line for a bulletdrive frame record (lanes, h_samples, raw_file), plus the
    frame's ground truth under ``bulletdrive`` (TuSimple readers ignore extra keys)."""
    from bulletdrive.data.dataset import GT_KEYS

    ts = frame["tusimple"]
    return {
        "lanes": ts["lanes"],
        "h_samples": ts["h_samples"],
        "raw_file": frame["files"]["image"],
        "bulletdrive": {k: frame[k] for k in GT_KEYS if k in frame},
    }


def label_data_text(frames: Iterable[dict[str, Any]]) -> str:
    """The whole ``label_data.json`` (one compact JSON object per line) for bulletdrive frame records."""
    return "".join(
        json.dumps(tusimple_record(f), sort_keys=True, separators=(",", ":")) + "\n" for f in frames
    )
