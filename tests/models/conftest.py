"""Tiny on-disk lane datasets in the bulletdrive format (design §7) for the model tests."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.sim.camera import Camera


def synthetic_frame(rng: np.random.Generator, h: int = 96, w: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A road seen from a camera: sky above row 0.4h, grey road, two white ego-lane lines meeting at a
    vanishing point, plus texture noise. Returns (rgb (h, w, 3) uint8, mask (h, w) uint8 0/1)."""
    hz = int(0.4 * h)
    img = np.empty((h, w, 3), np.float32)
    img[:hz] = (120, 160, 210)
    img[hz:] = rng.uniform(70, 100)
    mask = np.zeros((h, w), np.uint8)
    vx = w / 2 + rng.uniform(-0.1, 0.1) * w
    for side in (-1, 1):
        xb = w / 2 + side * rng.uniform(0.3, 0.45) * w
        pts = np.array([[vx, hz], [xb, h - 1]], np.int32)
        cv2.line(mask, tuple(pts[0]), tuple(pts[1]), 1, thickness=max(2, w // 40))
    mask[: hz + 2] = 0
    img[mask > 0] = rng.uniform(200, 245)
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), mask


def write_dataset(root: Path, n: int, seed: int = 0, h: int = 96, w: int = 128) -> Path:
    """Write ``n`` synthetic frames as a bulletdrive dataset (dataset.json, frames.jsonl, images/, masks/)."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "masks").mkdir(exist_ok=True)
    cam = Camera(width=w, height=h)
    records = []
    for i in range(n):
        rgb, mask = synthetic_frame(rng, h, w)
        cv2.imwrite(str(root / "images" / f"{i:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(root / "masks" / f"{i:06d}.png"), mask * 255)
        records.append({"id": i, "track": "synthetic", "split": "train",
                        "files": {"image": f"images/{i:06d}.png", "mask": f"masks/{i:06d}.png"}})
    meta = {"format": "bulletdrive-lanes", "version": 1, "camera": cam.to_dict(), "renderer": "synthetic",
            "frames": n}
    (root / "dataset.json").write_text(json.dumps(meta))
    (root / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return root


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """48 synthetic frames of 96x128 (shared by the tests; do not modify)."""
    return write_dataset(tmp_path_factory.mktemp("tiny") / "data", 48, seed=0)


@pytest.fixture(scope="session")
def tiny_val_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("tinyval") / "data", 12, seed=1)
