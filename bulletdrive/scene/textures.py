"""Procedural textures of the realistic scene (numpy only, deterministic in the generator passed in).

The road texture covers the whole road width (u = 0 at the right road edge d = -edge, u = 1 at the left edge
d = +edge) and ``tile_m`` metres along the road (v), so lane positions are known in texture space: tyre
darkening sits in the wheel tracks of every lane, tar seams on lane joints, shoulders carry their own
material. Images are (rows, cols, 3) uint8 with row 0 at v = 0.
"""
from __future__ import annotations

import numpy as np

from bulletdrive.track.mesh import tileable_noise


def _lines_mask(rng: np.random.Generator, rows: int, cols: int, n: int, length_px: tuple[int, int],
                wiggle: float, vertical_bias: float) -> np.ndarray:
    """Thin random-walk cracks: ``n`` polylines, mostly along v when ``vertical_bias`` is near 1."""
    m = np.zeros((rows, cols), dtype=bool)
    for _ in range(n):
        r, c = rng.uniform(0, rows), rng.uniform(0, cols)
        ang = (np.pi / 2 if rng.random() < vertical_bias else rng.uniform(0, np.pi)) + rng.normal(0, 0.2)
        steps = int(rng.integers(*length_px))
        d = rng.normal(0, wiggle, steps).cumsum() + ang
        rr = (r + np.cumsum(np.sin(d))).astype(int) % rows
        cc = (c + np.cumsum(np.cos(d))).astype(int) % cols
        m[rr, cc] = True
    return m


def road_texture(rng: np.random.Generator, *, rows: int, cols: int, edge_m: float, tile_m: float,
                 lane_d: list[float], road_half_m: float, concrete: bool, tone: float, segment_sd: float,
                 cracks: float, patches: float, tar_seams: bool, tyre: float, shoulder: str) -> np.ndarray:
    """Road surface over [-edge_m, edge_m] x [0, tile_m) (see module docstring).

    ``lane_d``: lateral offsets of the lane lines [m]; ``road_half_m``: offset of the edge lines [m];
    ``tone``: overall brightness gain; ``segment_sd``: relative brightness change between slabs/resurfaced
    segments; ``cracks``/``patches``: densities in [0, 1]; ``tyre``: wheel-track darkening in [0, 1];
    ``shoulder``: "paved" (same material, lighter), "asphalt" (darker), "concrete" (light)."""
    v_m = (np.arange(rows) + 0.5) / rows * tile_m
    d_m = -edge_m + (np.arange(cols) + 0.5) / cols * 2 * edge_m
    n = tileable_noise(rng, max(rows, cols), (4, 16, 64), (0.5, 0.3, 0.2))[:rows, :cols]
    speck = rng.random((rows, cols))
    if concrete:
        base = np.array([168.0, 165.0, 158.0]) * tone
        grey = 1.0 + 0.10 * (n - 0.5) + 0.06 * (speck - 0.5)
        slab = 4.5 if rng.random() < 0.5 else 6.0  # transverse joints every slab [m]
        seg = np.floor(v_m / slab)
    else:
        base = np.array([78.0, 78.0, 80.0]) * tone
        grey = 1.0 + 0.22 * (n - 0.5) + 0.22 * (speck - 0.5) + 0.3 * (speck > 0.985)
        seg = np.floor(v_m / rng.uniform(8.0, 20.0))
    # per-segment brightness, constant across each lane (resurfacing is done lane by lane)
    lane_of = np.searchsorted(np.sort(np.asarray(lane_d)), d_m)
    seg_gain = 1.0 + segment_sd * rng.standard_normal((int(seg.max()) + 2, len(lane_d) + 2))
    grey = grey * seg_gain[seg.astype(int)[:, None], lane_of[None, :]]
    img = grey[..., None] * base
    if tyre > 0:  # wheel tracks: darker (asphalt, oil) or polished (concrete, also darker) bands
        dark = np.zeros(cols)
        centers = [0.5 * (a + b) for a, b in zip(lane_d[:-1], lane_d[1:])]
        for c in centers:
            for w in (-0.8, 0.8):
                dark += np.exp(-0.5 * ((d_m - c - w) / 0.3) ** 2)
        img *= (1.0 - tyre * np.clip(dark, 0, 1))[None, :, None]
    if concrete:  # transverse joints (dark lines) and longitudinal joints on the lane lines
        joint = np.diff(seg, prepend=seg[-1] - 1) != 0
        img[joint] *= 0.6
    if tar_seams:  # dark sealed joints on lane lines / between lanes, slightly wavy
        for d0 in list(lane_d) + [road_half_m, -road_half_m]:
            off = d0 + rng.uniform(-0.25, 0.25) + 0.04 * np.sin(v_m / rng.uniform(1.5, 4.0))
            w = rng.uniform(0.02, 0.07)
            near = np.abs(d_m[None, :] - off[:, None]) < w
            if rng.random() < 0.6:
                img[near] = img[near] * 0.35
    if cracks > 0:  # random-walk cracks, mostly along the road
        px_per_m = cols / (2 * edge_m)
        m = _lines_mask(rng, rows, cols, int(2 + 25 * cracks), (int(2 * px_per_m), int(10 * px_per_m)), 0.25, 0.7)
        img[m] *= rng.uniform(0.35, 0.65)
    if patches > 0:  # repaired rectangles of another tone
        for _ in range(int(rng.poisson(6 * patches)) + 1):
            r0 = int(rng.integers(0, rows))
            c0 = int(rng.integers(0, cols))
            hr = int(rng.uniform(0.5, 5.0) / tile_m * rows)
            hc = int(rng.uniform(0.4, 2.0) / (2 * edge_m) * cols)
            rr = np.arange(r0, r0 + hr) % rows
            cc = np.clip(np.arange(c0, c0 + hc), 0, cols - 1)
            img[np.ix_(rr, cc)] *= rng.uniform(0.6, 1.35)
    sh = np.abs(d_m) > road_half_m + 0.15  # shoulders (outside the edge lines)
    if shoulder == "asphalt":
        img[:, sh] = img[:, sh] * 0.8
    elif shoulder == "concrete":
        img[:, sh] = (170.0 * tone) * (1.0 + 0.08 * (n[:, sh, None] - 0.5))
    else:  # paved: the same material, a little lighter and less worn
        img[:, sh] = img[:, sh] * 1.12
    img *= 1.0 + 0.03 * rng.standard_normal(3)  # slight colour cast of the material
    return np.clip(img, 0, 255).astype(np.uint8)


def paint_texture(rng: np.random.Generator, *, yellow: bool, wear: float, size: int = 64,
                  under: tuple[float, float, float] = (90.0, 90.0, 92.0)) -> np.ndarray:
    """White or yellow paint worn by ``wear`` in [0, 1] (0: fresh; 1: half of it down to the road surface,
    whose mean colour ``under`` shows where the paint is gone)."""
    w = tileable_noise(rng, size, (4, 8, 32), (0.5, 0.3, 0.2))
    speck = rng.random((size, size))
    color = np.array([225.0, 185.0, 60.0]) if yellow else np.array([235.0, 235.0, 228.0])
    worn = np.clip((w - (1.0 - 0.6 * wear)) * 5.0, 0.0, 1.0)[..., None]
    img = color * (1 - worn) + np.asarray(under, dtype=float) * worn - 18 * speck[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def luma(img: np.ndarray) -> float:
    """Mean Rec. 601 luma of an RGB image or of an (n, 3) pixel array [0-255]."""
    return float(np.asarray(img, dtype=float).reshape(-1, 3).mean(axis=0) @ (0.299, 0.587, 0.114))


def verge_texture(rng: np.random.Generator, kind: str, size: int = 256) -> np.ndarray:
    """Roadside strip: "gravel" (grey-brown stones), "grass" (green/dry), "dirt"."""
    n = tileable_noise(rng, size, (4, 16, 64, 256), (0.35, 0.3, 0.2, 0.15))
    speck = rng.random((size, size, 1))
    if kind == "gravel":
        base = np.array([128.0, 120.0, 108.0]) * rng.uniform(0.8, 1.2)
        img = base * (0.8 + 0.4 * n[..., None]) + 40 * (speck - 0.5)
    elif kind == "dirt":
        base = np.array([135.0, 112.0, 80.0]) * rng.uniform(0.8, 1.15)
        img = base * (0.8 + 0.4 * n[..., None]) + 16 * (speck - 0.5)
    else:
        return ground_texture(rng, dry=float(rng.uniform(0, 1)), size=size)
    return np.clip(img, 0, 255).astype(np.uint8)


def ground_texture(rng: np.random.Generator, dry: float, size: int = 256) -> np.ndarray:
    """Grass from green (dry = 0) to straw (dry = 1), tileable."""
    n = tileable_noise(rng, size, (4, 16, 64, 256), (0.4, 0.3, 0.2, 0.1))
    mix = np.clip((n - 0.5) * 3 + dry, 0, 1)[..., None]
    green, straw = np.array([60.0, 100.0, 42.0]), np.array([170.0, 150.0, 100.0])
    img = green * (1 - mix) + straw * mix + 18 * (rng.random((size, size, 1)) - 0.5)
    return np.clip(img, 0, 255).astype(np.uint8)


def concrete_texture(rng: np.random.Generator, tone: float, size: int = 64) -> np.ndarray:
    """Barrier / wall concrete: light grey with stains."""
    n = tileable_noise(rng, size, (2, 8, 32), (0.5, 0.3, 0.2))
    img = np.array([185.0, 183.0, 176.0]) * tone * (0.85 + 0.3 * n[..., None]) + 10 * (rng.random((size, size, 1)) - 0.5)
    return np.clip(img, 0, 255).astype(np.uint8)


def flat_texture(color: tuple[float, float, float], size: int = 8) -> np.ndarray:
    """A uniform colour (RGB in [0, 255]) as a small texture."""
    return np.broadcast_to(np.clip(np.asarray(color), 0, 255).astype(np.uint8), (size, size, 3)).copy()
