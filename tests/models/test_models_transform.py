"""Input transform: crop rows, resize, normalisation, and the mapping back to camera resolution."""
from __future__ import annotations

import numpy as np
import pytest

from bulletdrive.errors import BadInput
from bulletdrive.models.transform import InputTransform, parse_hw


def test_crop_rows_and_shapes():
    tr = InputTransform(crop_top=0.4, crop_bottom=1.0, height=128, width=256)
    assert tr.crop_rows(480) == (192, 480)
    rgb = np.zeros((480, 640, 3), np.uint8)
    x = tr.preprocess(rgb)
    assert x.shape == (3, 128, 256) and x.dtype == np.float32
    assert np.allclose(x, -0.5 / 0.25)  # black -> (0 - mean) / std


def test_postprocess_places_probabilities_in_the_crop():
    tr = InputTransform(crop_top=0.5, height=16, width=32)
    small = np.ones((16, 32), np.float32)
    small[:, 16:] = 0.0
    out = tr.postprocess(small, (60, 80))
    assert out.shape == (60, 80) and out.dtype == np.float32
    assert np.all(out[:30] == 0.0)  # above the crop
    assert np.all(out[30:, :39] == 1.0) and np.all(out[30:, 41:] == 0.0)  # left half / right half
    assert np.all((out >= 0) & (out <= 1))


def test_target_keeps_lines_at_least_half_a_network_pixel_wide():
    tr = InputTransform(crop_top=0.0, height=16, width=32)
    mask = np.zeros((64, 128), np.uint8)
    mask[:, 40:48] = 1  # 8 camera px = 2 network px wide
    mask[:, 100:101] = 1  # 1 camera px = 1/4 network px: dropped
    t = tr.target(mask)
    assert t.shape == (16, 32)
    assert set(np.unique(t)) == {0.0, 1.0}
    assert np.all(t[:, 10:12] == 1) and t[:, 25].sum() == 0 and t.sum() == 2 * 16


def test_round_trip_of_a_mask_is_close():
    tr = InputTransform(crop_top=0.25, height=32, width=64)
    mask = np.zeros((96, 128), np.uint8)
    mask[40:, 30:42] = 1
    back = tr.postprocess(tr.target(mask), mask.shape) >= 0.5
    assert (back != mask.astype(bool)).sum() <= 2 * (96 - 40)  # at most one column either side


def test_bad_transforms():
    with pytest.raises(BadInput, match="multiples of 16"):
        InputTransform(height=100, width=256)
    with pytest.raises(BadInput, match="crop_top < crop_bottom"):
        InputTransform(crop_top=0.8, crop_bottom=0.5)
    with pytest.raises(BadInput, match="unknown keys"):
        InputTransform.from_dict({"height": 16, "nope": 1})
    assert parse_hw("64x128") == (64, 128)
    with pytest.raises(BadInput, match="HxW"):
        parse_hw("64by128")
    with pytest.raises(BadInput, match="image: expected"):
        InputTransform().preprocess(np.zeros((10, 10), np.uint8))
