"""The dataset reader: camera model, per-frame cameras, images/masks/lanes, the PyTorch view, the contact
sheet, and clear errors for broken folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bulletdrive.data.contact import OVERLAY_RGB, contact_sheet, overlay
from bulletdrive.data.dataset import TorchLaneDataset, encode_image, open_dataset, read_image
from bulletdrive.errors import BadInput
from bulletdrive.sim.camera import Camera


def test_reader(small_dataset: Path) -> None:
    data = open_dataset(small_dataset)
    assert data.kind == "bulletdrive" and len(data) == 8
    assert data.camera == Camera().scaled(160, 120)
    for i in range(len(data)):
        img, mask, lanes = data.image(i), data.mask(i), data.lanes(i)
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8
        assert mask.shape == lanes.shape == (120, 160) and set(np.unique(mask)) <= {0, 1}
        cam = data.camera_for(i)
        assert cam.K.tolist() == data.camera.K.tolist() and cam.mount != data.camera.mount
        assert abs(cam.mount.pitch_rad - data.camera.mount.pitch_rad) < 0.02
        gt = data.ground_truth(i)
        assert gt["id"] == i and "T_world_vehicle" in gt
        T = np.array(gt["T_world_vehicle"])
        assert T.shape == (4, 4) and abs(T[0, 3] - gt["pose"]["x"]) < 1e-6
    assert sum(int(data.mask(i).any()) for i in range(len(data))) >= 6  # most frames see ego paint


def test_torch_view(small_dataset: Path) -> None:
    import torch

    ds = TorchLaneDataset(small_dataset, indices=[1, 3])
    assert len(ds) == 2
    img, mask = ds[1]
    assert img.shape == (3, 120, 160) and img.dtype == torch.float32 and 0.0 <= img.min() and img.max() <= 1.0
    assert mask.shape == (1, 120, 160) and set(mask.unique().tolist()) <= {0.0, 1.0}
    raw = open_dataset(small_dataset)
    assert torch.equal(mask[0], torch.from_numpy(raw.mask(3)).float())
    flipped = TorchLaneDataset(raw, transform=lambda r, m: (r[:, ::-1], m[:, ::-1]))
    assert torch.equal(flipped[0][1], torch.from_numpy(raw.mask(0)[:, ::-1].copy()).float().unsqueeze(0))


def test_contact_sheet(small_dataset: Path) -> None:
    data = open_dataset(small_dataset)
    sheet = contact_sheet(data, n=4, cols=2, thumb_width=160)
    assert sheet.shape == (240, 320, 3)
    on_disk = read_image(small_dataset / "contact_sheet.png")
    assert on_disk.shape[1] == 4 * 320
    lanes = np.zeros((2, 2), np.uint8)
    lanes[0, 0], lanes[0, 1] = 1, 2
    out = overlay(np.zeros((2, 2, 3), np.uint8), lanes, lanes > 0, alpha=1.0)
    assert tuple(out[0, 0]) == OVERLAY_RGB[1] and tuple(out[0, 1]) == OVERLAY_RGB[2] and out[1].max() == 0


def test_png_encoding_is_lossless_and_stable() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
    a, b = encode_image(img), encode_image(img)
    assert a == b
    import cv2

    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(a, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, img)
    ids = rng.integers(0, 9, (30, 40), dtype=np.uint8)  # a label image (line ids)
    assert np.array_equal(cv2.imdecode(np.frombuffer(encode_image(ids), np.uint8), cv2.IMREAD_UNCHANGED), ids)


def test_broken_folders_are_clear_errors(small_dataset: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(small_dataset, broken)
    lines = (broken / "frames.jsonl").read_text().splitlines()
    (broken / "frames.jsonl").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(BadInput, match="7 frames, dataset.json says 8"):
        open_dataset(broken)
    (broken / "frames.jsonl").write_text("\n".join(lines[:-1] + ["{oops"]) + "\n")
    with pytest.raises(BadInput, match="frames.jsonl:8: not valid JSON"):
        open_dataset(broken)
    meta = json.loads((broken / "dataset.json").read_text())
    meta["version"] = 99
    (broken / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(BadInput, match="newer than supported"):
        open_dataset(broken)
    (broken / "images" / "000000.png").unlink()
    with pytest.raises(BadInput, match="000000.png"):
        read_image(broken / "images" / "000000.png")
