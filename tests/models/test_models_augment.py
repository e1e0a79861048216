"""Augmentation profiles: ``basic`` is the original recipe; ``transfer`` warps image and mask together and
stays deterministic for a generator state."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bulletdrive.errors import BadInput
from bulletdrive.models.augment import AUGMENT_PROFILES, AugmentConfig, augment_batch, augment_profile


def _batch():
    img = np.full((4, 32, 64, 3), 60, np.uint8)
    tgt = np.zeros((4, 32, 64), np.float32)
    img[:, :, 30:34] = 230
    tgt[:, :, 30:34] = 1
    return img, tgt


def test_basic_profile_is_the_original_default() -> None:
    assert augment_profile("basic") == AugmentConfig()
    with pytest.raises(BadInput, match="--augment"):
        augment_profile("heavy")


def test_transfer_warps_image_and_mask_together() -> None:
    img, tgt = _batch()
    cfg = dataclasses.replace(AUGMENT_PROFILES["transfer"], affine_p=1.0, brightness=0.0, offset=0.0,
                              contrast=0.0, saturation=0.0, channel_gain=0.0, noise_std=0.0, style=0.0,
                              gamma=0.0, blur_p=0.0, jpeg_p=0.0)
    a, ta = augment_batch(img, tgt, np.random.default_rng(1), cfg)
    b, tb = augment_batch(img, tgt, np.random.default_rng(1), cfg)
    assert np.array_equal(a, b) and np.array_equal(ta, tb)
    assert not np.array_equal(ta, tgt)  # really warped
    for i in range(4):
        on = ta[i] > 0.5
        assert on.any() and a[i][on].mean() > 180 and a[i][~on].mean() < 100  # mask still on the bright line


def test_transfer_profile_runs_every_operation() -> None:
    img, tgt = _batch()
    out, t = augment_batch(img, tgt, np.random.default_rng(3), AUGMENT_PROFILES["transfer"])
    assert out.shape == img.shape and out.dtype == np.uint8 and set(np.unique(t)) <= {0.0, 1.0}
