"""Image-level light and camera effects of the realistic scene, applied to a render with its depth buffer:
sky gradient and a horizon backdrop (on background pixels only), ground shadows (a world-fixed shadow field
plus one under each car), haze by distance, exposure, white balance, vignetting, defocus, motion blur,
sensor noise, an optional car hood (label pixels under it are cleared) and a JPEG round trip.

Shadows and haze need the 3-D point of every pixel: it comes from the depth buffer and the one camera model
(``Camera.K`` and the mount), so nothing here depends on the segmentation pass (a drive renders without it).
All random draws come from the generators passed in."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from bulletdrive.sim.camera import Camera


@dataclass(frozen=True)
class UnitLook:
    """Per-unit draws of the light section (constant over a unit's frames)."""

    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    backdrop: tuple[tuple[float, float, float], ...]
    """Silhouette harmonics (amplitude [rad], frequency [1/rad], phase [rad]); empty: none."""
    backdrop_color: tuple[float, float, float]
    shadows: bool
    shadow_strength: float
    shadow_seed: int
    exposure: float
    white_balance: tuple[float, float, float]
    haze: float
    hood_rows: float
    """Hood height as a share of the image height (0: no hood)."""
    hood_color: tuple[float, float, float]


@dataclass(frozen=True)
class FrameFx:
    """Per-frame camera effects (zeros: off)."""

    noise_std: float = 0.0
    motion_blur_px: float = 0.0
    defocus_px: float = 0.0
    vignetting: float = 0.0
    jpeg_quality: int = 0
    seed: int = 0


Q = 4
"""Sky, shadows and haze are computed on every Q-th pixel and interpolated (all are smooth)."""


def pixel_points(depth: np.ndarray, camera: Camera, T_world_camera: np.ndarray, u: np.ndarray,
                 v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 3) [m] and camera distances (...) [m] of the pixels (u, v) given the OpenGL depth
    ``depth`` (same shape as u, v) in [0, 1]."""
    n, f = camera.near_m, camera.far_m
    z = np.float32(f * n) / (np.float32(f) - np.float32(f - n) * depth.astype(np.float32))
    x = (u.astype(np.float32) - np.float32(camera.cx)) / np.float32(camera.fx)
    y = (v.astype(np.float32) - np.float32(camera.cy)) / np.float32(camera.fy)
    R = T_world_camera[:3, :3].astype(np.float32)
    t = T_world_camera[:3, 3].astype(np.float32)
    pw = np.stack([x * z, y * z, z], -1) @ R.T + t
    return pw, z * np.sqrt(1.0 + x * x + y * y)


def _sky_image(u: np.ndarray, v: np.ndarray, camera: Camera, R_wc: np.ndarray, look: UnitLook,
               step_px: float = 1.0) -> np.ndarray:
    """Sky gradient and horizon backdrop at pixels (u, v) (2-D grids, ``step_px`` apart) -> (..., 3)
    float32; the backdrop's outline is blended over one grid step (no stair steps once interpolated)."""
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.shape)], -1) @ R_wc.T
    elev = np.arctan2(rays[..., 2], np.hypot(rays[..., 0], rays[..., 1]))
    t = np.clip(elev / 0.6, 0.0, 1.0)[..., None] ** 0.7
    col = np.asarray(look.sky_horizon) * (1 - t) + np.asarray(look.sky_top) * t
    if look.backdrop:
        az = np.arctan2(rays[..., 1], rays[..., 0])
        sil = np.zeros_like(az)
        for a, k, ph in look.backdrop:
            sil += a * (1.0 + np.sin(k * az + ph))
        t_hill = np.clip((sil - elev) * camera.fy / step_px + 0.5, 0.0, 1.0)[..., None]
        shade = 0.85 + 0.3 * np.clip((sil - elev) / 0.05, 0, 1)[..., None]
        col = col * (1.0 - t_hill) + np.asarray(look.backdrop_color) * shade * t_hill
    return col.astype(np.float32)


def _shadow_field(xy: np.ndarray, seed: int) -> np.ndarray:
    """World-fixed soft shadow patches in [0, 1] (trees/structures beside and over the road)."""
    rng = np.random.default_rng(seed)
    k = 64
    g = rng.random((k, k))
    cell = 7.0  # [m]
    gx, gy = xy[..., 0] / cell, xy[..., 1] / cell
    i0, j0 = np.floor(gx).astype(int), np.floor(gy).astype(int)
    fx, fy = gx - i0, gy - j0
    i0, j0 = i0 % k, j0 % k
    i1, j1 = (i0 + 1) % k, (j0 + 1) % k
    val = (g[i0, j0] * (1 - fx) * (1 - fy) + g[i1, j0] * fx * (1 - fy) + g[i0, j1] * (1 - fx) * fy
           + g[i1, j1] * fx * fy)
    return np.clip((val - 0.68) * 6.0, 0.0, 1.0)


def apply_look(rgb: np.ndarray, depth: np.ndarray, seg: np.ndarray | None, camera: Camera,
               T_world_vehicle: np.ndarray, look: UnitLook, fx: FrameFx,
               cars: list[tuple[float, float, float, float, float]] = (),
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """The image with the unit's look and the frame's effects, and ``seg`` with the hood's pixels set to -1.

    ``cars``: (x, y, yaw, length, width) [m, rad] of the cars whose shadows fall on the ground."""
    rng = np.random.default_rng(fx.seed)
    h, w = depth.shape
    T_wc = T_world_vehicle @ camera.T_vehicle_camera
    size = (w, h)
    # Everything smooth is computed on every Q-th pixel, then interpolated: a gain G (shadows, haze
    # transmission, vignetting), a haze share A and the sky; full-resolution work is a few passes.
    vq, uq = np.mgrid[Q // 2:h:Q, Q // 2:w:Q]
    G, A = _gain_and_haze(depth, camera, T_wc, T_world_vehicle, look, cars, uq, vq)
    V = None
    if fx.vignetting > 0:
        r2 = ((uq - 0.5 * w) / (0.5 * w)) ** 2 + ((vq - 0.5 * h) / (0.5 * h)) ** 2
        V = (1.0 - fx.vignetting * 0.5 * r2).astype(np.float32)
        G *= V
        A *= V
    ch = (look.exposure * np.asarray(look.white_balance)).astype(np.float32)  # exposure, white balance
    img = cv2.multiply(rgb.astype(np.float32),
                       cv2.resize(np.ascontiguousarray(G[..., None] * ch), size, interpolation=cv2.INTER_LINEAR))
    if look.haze > 0:
        add = np.ascontiguousarray(A[..., None] * (np.asarray(look.sky_horizon, np.float32) * ch))
        img = cv2.add(img, cv2.resize(add, size, interpolation=cv2.INTER_LINEAR))
    bg = depth >= 1.0 - 1e-7
    if bg.any():
        sky = _sky_image(uq.astype(float), vq.astype(float), camera, T_wc[:3, :3], look, Q) * ch
        if V is not None:
            sky *= V[..., None]
        np.copyto(img, cv2.resize(sky, size, interpolation=cv2.INTER_LINEAR), where=bg[..., None])
    seg_out = _add_hood(img, seg, look) if look.hood_rows > 0 else seg
    return _lens_and_sensor(img, fx, rng), seg_out


def _gain_and_haze(depth: np.ndarray, camera: Camera, T_wc: np.ndarray, T_world_vehicle: np.ndarray,
                   look: UnitLook, cars: Sequence[tuple[float, float, float, float, float]], uq: np.ndarray,
                   vq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """On the coarse pixels (``uq``, ``vq``): the gain G of the ground's shadows (the look's field and the
    ``cars``' shadows) and haze transmission, and the haze share A (float32)."""
    dq = depth[Q // 2::Q, Q // 2::Q]
    fgq = dq < 1.0 - 1e-7
    G = np.ones(dq.shape, np.float32)
    A = np.zeros(dq.shape, np.float32)
    if not (look.shadows or look.haze > 0):
        return G, A
    pw, dist = pixel_points(dq, camera, T_wc, uq, vq)
    if look.shadows:
        ground = fgq & (pw[..., 2] < T_world_vehicle[2, 3] + 0.12)
        gxy = pw[ground][:, :2]
        shade = _shadow_field(gxy, look.shadow_seed).astype(np.float32)
        cam_xy = T_wc[:2, 3]
        for (x, y, yaw, length, width) in cars:
            if math.hypot(x - cam_xy[0], y - cam_xy[1]) > 80.0:
                continue
            dx, dy = gxy[:, 0] - x, gxy[:, 1] - y
            c, s = math.cos(yaw), math.sin(yaw)
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            shade[(np.abs(lx) < 0.5 * length + 0.2) & (np.abs(ly) < 0.5 * width + 0.15)] = 1.0
        G[ground] = 1.0 - look.shadow_strength * shade
    if look.haze > 0:
        A = (1.0 - np.exp(dist * np.float32(math.log(max(1e-3, 1.0 - look.haze)) / 150.0))).astype(np.float32)
        A[~fgq] = 0.0
        G *= 1.0 - A
    return G, A


def _add_hood(img: np.ndarray, seg: np.ndarray | None, look: UnitLook) -> np.ndarray | None:
    """Paint the bonnet (``hood_rows`` of the height at the centre, curved, reflecting the rows above it) into
    the float image ``img`` in place; returns a copy of ``seg`` with its pixels -1 (None without ``seg``)."""
    h, w = img.shape[:2]
    xx = np.linspace(-1.0, 1.0, w)
    top = h * (1.0 - look.hood_rows * (1.0 - 0.35 * xx ** 2))
    r0 = int(max(0, math.floor(top.min())))
    rows = np.arange(r0, h)[:, None]
    hood = rows >= top[None, :]
    shine = np.clip(1.0 - (rows - top[None, :]) / (0.5 * look.hood_rows * h + 1), 0.0, 1.0)
    hc = np.asarray(look.hood_color, np.float32)
    above = img[max(0, r0 - 12):max(1, r0)].mean(0, keepdims=True)  # what the bonnet reflects
    hood_img = hc[None, None, :] * (0.7 + 0.5 * shine[..., None]) + 0.25 * above
    img[r0:] = np.where(hood[..., None], hood_img, img[r0:])
    if seg is None:
        return None
    seg_out = seg.copy()
    seg_out[r0:][hood] = -1
    return seg_out


def _lens_and_sensor(img: np.ndarray, fx: FrameFx, rng: np.random.Generator) -> np.ndarray:
    """Defocus and motion blur, sensor noise (an offset into the noise bank drawn from ``rng``), saturating
    quantisation to uint8 and JPEG compression of the float image ``img``."""
    h, w = img.shape[:2]
    scale = h / 480.0
    if fx.defocus_px > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), fx.defocus_px * scale)
    k = int(round(fx.motion_blur_px * scale))
    if k >= 2:
        img = cv2.blur(img, (1, k))
    if fx.noise_std > 0:
        bank = _noise_bank(h, w)
        oy, ox = int(rng.integers(0, _PAD)), int(rng.integers(0, _PAD))
        img = cv2.scaleAdd(bank[oy:oy + h, ox:ox + w], float(fx.noise_std), img)
    out = cv2.convertScaleAbs(cv2.max(img, 0.0))  # saturating float -> uint8 (rounds)
    if fx.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(fx.jpeg_quality)])
        if ok:
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return out


_PAD = 64
_BANKS: dict[tuple[int, int], np.ndarray] = {}


def _noise_bank(h: int, w: int) -> np.ndarray:
    """Fixed (seeded) unit-variance sensor noise, a little larger than the image: each frame takes a window
    at a random offset (per-pixel colour noise plus a shared luminance part)."""
    key = (h, w)
    if key not in _BANKS:
        r = np.random.default_rng(12345)
        lum = r.standard_normal((h + _PAD, w + _PAD, 1), dtype=np.float32) * np.float32(0.6)
        _BANKS[key] = np.ascontiguousarray(lum + r.standard_normal((h + _PAD, w + _PAD, 3), dtype=np.float32)
                                           * np.float32(0.8))
    return _BANKS[key]
