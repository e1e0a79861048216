"""Training augmentation on network-resolution images: photometric jitter and horizontal mirroring.

The mirror flips image and mask together. For the binary ego-lane mask that is all the paper's
TuSimple-mirror needs (the mirrored ego-left line becomes the ego-right line, and both are label 1);
the default camera is mounted on the vehicle's centre line, so mirrored frames are plausible frames."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the random photometric changes (drawn per image, uniformly)."""

    brightness: float = 0.3
    """Gain range 1 ± brightness on all channels."""
    offset: float = 20.0
    """Additive range ± offset [grey levels 0-255]."""
    contrast: float = 0.3
    """Contrast around the image mean, 1 ± contrast."""
    saturation: float = 0.4
    """Blend with the grey image, 1 ± saturation."""
    channel_gain: float = 0.08
    """Per-channel colour cast, 1 ± channel_gain."""
    noise_std: float = 6.0
    """Maximum Gaussian noise standard deviation [grey levels]."""
    mirror_p: float = 0.5
    """Probability of a horizontal mirror."""


def augment_batch(images: np.ndarray, targets: np.ndarray, rng: np.random.Generator,
                  cfg: AugmentConfig = AugmentConfig()) -> tuple[np.ndarray, np.ndarray]:
    """images (B, h, w, 3) uint8, targets (B, h, w) -> augmented (B, h, w, 3) uint8 and targets (mirrored
    where the image was mirrored). Deterministic for a given ``rng`` state."""
    b = images.shape[0]
    x = images.astype(np.float32)
    t = targets.copy()
    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness, (b, 1, 1, 1))
    off = rng.uniform(-cfg.offset, cfg.offset, (b, 1, 1, 1))
    con = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast, (b, 1, 1, 1))
    sat = rng.uniform(1 - cfg.saturation, 1 + cfg.saturation, (b, 1, 1, 1))
    cast = rng.uniform(1 - cfg.channel_gain, 1 + cfg.channel_gain, (b, 1, 1, 3))
    noise = rng.uniform(0, cfg.noise_std, (b, 1, 1, 1))
    mirror = rng.random(b) < cfg.mirror_p
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = grey[..., None] + sat * (x - grey[..., None])
    mean = x.mean(axis=(1, 2, 3), keepdims=True)
    x = (x - mean) * con + mean
    x = x * gain * cast + off
    x += noise * rng.standard_normal(x.shape, dtype=np.float32)
    x[mirror] = x[mirror, :, ::-1]
    t[mirror] = t[mirror, :, ::-1]
    return np.clip(x, 0, 255).astype(np.uint8), t
