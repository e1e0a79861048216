"""Training augmentation on network-resolution images: photometric jitter and horizontal mirroring
(profile ``basic``, the original recipe), plus for sim-to-real transfer (profile ``transfer``) a small random
affine warp of image and mask (camera pitch/roll/height/field-of-view changes), colour "style" mixing,
gamma, blur and JPEG artefacts.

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
    affine_p: float = 0.0
    """Probability of a random affine warp (image and mask together) ..."""
    rotate_deg: float = 3.0
    """... rotation range +- [deg] ..."""
    scale: float = 0.12
    """... zoom range 1 +- scale ..."""
    shift: tuple[float, float] = (0.08, 0.08)
    """... shift ranges +- (x, y) as fractions of the width/height."""
    style: float = 0.0
    """Colour style mixing: each output channel is a random mix 1 +- style of itself and +- style of the
    others (a camera's colour response)."""
    gamma: float = 0.0
    """Gamma range 1 +- gamma."""
    blur_p: float = 0.0
    """Probability of a Gaussian blur with sigma U(0.3, 1.2) px."""
    jpeg_p: float = 0.0
    """Probability of a JPEG round trip at quality U(30, 90)."""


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
    if not (cfg.affine_p or cfg.style or cfg.gamma or cfg.blur_p or cfg.jpeg_p):
        return np.clip(x, 0, 255).astype(np.uint8), t
    return _transfer_ops(x, t, rng, cfg)


def _transfer_ops(x: np.ndarray, t: np.ndarray, rng: np.random.Generator,
                  cfg: AugmentConfig) -> tuple[np.ndarray, np.ndarray]:
    """The ``transfer`` profile's extra operations on float images ``x`` (B, h, w, 3) and targets ``t``."""
    import cv2

    b, h, w = t.shape[:3]
    out = np.empty((b, h, w, 3), np.uint8)
    t = t.copy()
    for i in range(b):
        img = x[i]
        if cfg.style:
            m = np.eye(3, dtype=np.float32) + rng.uniform(-cfg.style, cfg.style, (3, 3)).astype(np.float32) * \
                np.where(np.eye(3, dtype=bool), 1.0, 0.5).astype(np.float32)
            m /= m.sum(axis=1, keepdims=True)
            img = img @ m.T
        if cfg.gamma:
            g = rng.uniform(1 - cfg.gamma, 1 + cfg.gamma)
            img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** g
        if rng.random() < cfg.affine_p:
            ang = rng.uniform(-cfg.rotate_deg, cfg.rotate_deg)
            sc = rng.uniform(1 - cfg.scale, 1 + cfg.scale)
            M = cv2.getRotationMatrix2D((w / 2, h / 2), ang, sc)
            M[0, 2] += rng.uniform(-cfg.shift[0], cfg.shift[0]) * w
            M[1, 2] += rng.uniform(-cfg.shift[1], cfg.shift[1]) * h
            img = cv2.warpAffine(np.ascontiguousarray(img, np.float32), M, (w, h), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_REFLECT)
            tt = cv2.warpAffine(np.ascontiguousarray(t[i], np.float32), M, (w, h), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            t[i] = (tt >= 0.5).astype(t.dtype)
        if rng.random() < cfg.blur_p:
            img = cv2.GaussianBlur(np.ascontiguousarray(img, np.float32), (0, 0), rng.uniform(0.3, 1.2))
        u8 = np.clip(img, 0, 255).astype(np.uint8)
        if rng.random() < cfg.jpeg_p:
            ok, buf = cv2.imencode(".jpg", u8, [cv2.IMWRITE_JPEG_QUALITY, int(rng.uniform(30, 90))])
            if ok:
                u8 = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).reshape(h, w, 3)
        out[i] = u8
    return out, t


AUGMENT_PROFILES: dict[str, AugmentConfig] = {
    "basic": AugmentConfig(),
    "transfer": AugmentConfig(brightness=0.4, offset=25.0, contrast=0.4, saturation=0.6, channel_gain=0.12,
                              noise_std=8.0, affine_p=0.7, style=0.15, gamma=0.35, blur_p=0.3, jpeg_p=0.3),
}
"""Augmentation profiles of ``bulletdrive train --augment``: ``basic`` (the original recipe) and
``transfer`` (for training that must carry over to real cameras)."""


def augment_profile(name: str) -> AugmentConfig:
    """The named profile; BadInput for an unknown name."""
    from bulletdrive.errors import BadInput

    if name not in AUGMENT_PROFILES:
        raise BadInput(f"--augment: expected one of {', '.join(AUGMENT_PROFILES)}, got {name!r}")
    return AUGMENT_PROFILES[name]
