"""Contact sheet: a grid of sample frames with their lane labels overlaid (ego-left green, ego-right red,
other lines blue), so a user sees at a glance what was collected."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bulletdrive.data.dataset import LaneDataset, encode_image, open_dataset
from bulletdrive.io import atomic_write_bytes

#: Overlay colours (RGB) per line id; ids above 2 share the last colour.
OVERLAY_RGB = {1: (0, 255, 0), 2: (255, 0, 0), 3: (40, 120, 255)}


def overlay(rgb: np.ndarray, lanes: np.ndarray | None, mask: np.ndarray, alpha: float = 0.75) -> np.ndarray:
    """``rgb`` with the label pixels blended in their overlay colour."""
    out = rgb.astype(np.float32).copy()
    ids = lanes if lanes is not None else mask.astype(np.uint8)
    for i in np.unique(ids):
        if i == 0:
            continue
        col = np.array(OVERLAY_RGB.get(int(i), OVERLAY_RGB[3]), dtype=np.float32)
        sel = ids == i
        out[sel] = (1 - alpha) * out[sel] + alpha * col
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def contact_sheet(data: LaneDataset, n: int = 16, cols: int = 4, thumb_width: int = 320) -> np.ndarray:
    """RGB grid of ``n`` frames spread evenly over ``data`` with labels overlaid, each captioned
    with its id, track, Δ and κ."""
    n = max(1, min(n, len(data)))
    idx = np.unique(np.linspace(0, len(data) - 1, n).round().astype(int))
    tiles = []
    for i in idx:
        rgb = data.image(int(i))
        tile = overlay(rgb, data.lanes(int(i)), data.mask(int(i)))
        h = int(round(tile.shape[0] * thumb_width / tile.shape[1]))
        tile = cv2.resize(tile, (thumb_width, h), interpolation=cv2.INTER_AREA)
        gt = data.ground_truth(int(i))
        text = f"#{gt.get('id', i)} {gt.get('track', '')}"
        if gt.get("offset_m") is not None and gt.get("curvature_1pm") is not None:
            try:
                text += f" d={float(gt['offset_m']):+.2f}m k={float(gt['curvature_1pm']):+.4f}"
            except (TypeError, ValueError):
                pass
        cv2.putText(tile, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    th = max(t.shape[0] for t in tiles)
    rows = (len(tiles) + cols - 1) // cols
    sheet = np.zeros((rows * th, min(cols, len(tiles)) * thumb_width, 3), dtype=np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * th : r * th + t.shape[0], c * thumb_width : (c + 1) * thumb_width] = t
    return sheet


def write_contact_sheet(dataset_dir: str | Path, out_png: str | Path, n: int = 16) -> Path:
    """Write the contact sheet PNG of the dataset at ``dataset_dir`` (atomically, fixed PNG parameters)."""
    sheet = contact_sheet(open_dataset(dataset_dir), n=n)
    atomic_write_bytes(out_png, encode_image(sheet, ".png"))
    return Path(out_png)
