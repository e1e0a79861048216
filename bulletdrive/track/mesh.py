"""Meshing a :class:`~bulletdrive.track.geometry.Track` with trimesh: road surface, ground, one mesh per lane
line, and procedural textures (numpy noise, written as PNG). Nothing is downloaded.

The road is a strip of quads whose stations along s are spaced adaptively (<= 5 mm chord error at the road
edge, between 0.5 m and 4 m apart). Lane paint is thin quads 5 mm above the road: solid edge lines as one
strip, dashed separators only where painted (:meth:`Track.mark_pieces`: every stripe of every mark record,
double lines as two stripes). Each lane line is one mesh per paint colour (``line_<j>`` white,
``line_<j>_yellow``) so that the PyBullet bodies of a line identify it in the segmentation mask. On imported
roads everything follows s: the road strip is meshed per lane section (:meth:`Track.surface_sections`), the
paint follows :meth:`Track.line_d_at`.

:func:`write_meshes` writes OBJ + MTL + PNG files whose bytes depend only on the track (fixed digits, seeded
noise); :func:`mesh_cache_dir` keeps them under ``$BULLETDRIVE_CACHE/tracks/<sha>`` (default
``~/.cache/bulletdrive``), built on first use and shared safely between processes.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from bulletdrive.io import atomic_write_bytes, atomic_write_text
from bulletdrive.track.geometry import BOTTS_DOT_M, BOTTS_SPACING_M, Track

if TYPE_CHECKING:  # pragma: no cover
    import trimesh  # imported where a mesh is built: loading cached meshes (every World) does not need it

MESH_VERSION = 2  # bump when the mesher's output changes (invalidates caches)
PAINT_LIFT_M = 0.005  # lane paint above the road surface [m]
GROUND_DROP_M = 0.03  # ground plane below the lowest road point [m]
EDGE_CHORD_TOL_M = 0.005  # max chord error at the road edge [m]
MIN_STEP_M, MAX_STEP_M = 0.5, 2.0
ASPHALT_TILE_M = 4.0  # one asphalt texture repeat [m]
PAINT_TILE_M = 2.0
GROUND_TILE_M = 20.0
GROUND_CELL_M = 25.0  # ground grid cell size (keeps triangles modest for TinyRenderer clipping)
GROUND_MARGIN_M = 150.0
_DIGITS = 4  # OBJ coordinates to 0.1 mm


@dataclass
class TrackMeshes:
    """Meshes of one track; ``textures`` maps PNG file names to (H, W, 3) uint8 images."""

    road: trimesh.Trimesh
    ground: trimesh.Trimesh
    lines: dict[int, trimesh.Trimesh]
    """White paint of line j (every line that has white paint)."""
    textures: dict[str, np.ndarray] = field(default_factory=dict)
    yellow_lines: dict[int, trimesh.Trimesh] = field(default_factory=dict)
    """Yellow paint of line j (imported roads)."""

    def named_lines(self) -> dict[str, trimesh.Trimesh]:
        """Line meshes by file stem: "line_<j>" (white) and "line_<j>_yellow"."""
        out = {f"line_{j}": m for j, m in self.lines.items()}
        out.update({f"line_{j}_yellow": m for j, m in self.yellow_lines.items()})
        return out


# ------------------------------------------------------------------ procedural textures
def _tileable_noise(rng: np.random.Generator, size: int, scales: tuple[int, ...],
                    weights: tuple[float, ...]) -> np.ndarray:
    """Periodic (seamlessly tiling) value noise in [0, 1]-ish: random k x k grids upsampled with wrap."""
    from scipy import ndimage

    out = np.zeros((size, size))
    for k, w in zip(scales, weights):
        g = rng.random((k, k))
        out += w * ndimage.zoom(g, size / k, order=1, mode="grid-wrap", grid_mode=True)[:size, :size]
    return out / sum(weights)


def tileable_noise(rng: np.random.Generator, size: int, scales: tuple[int, ...],
                   weights: tuple[float, ...]) -> np.ndarray:
    """Public name of the periodic value noise (used by the realistic scene, :mod:`bulletdrive.scene`)."""
    return _tileable_noise(rng, size, scales, weights)


def asphalt_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Dark grey asphalt: low-frequency blotches + aggregate speckle, tileable."""
    base = _tileable_noise(rng, size, (4, 16, 64), (0.5, 0.3, 0.2))
    speckle = rng.random((size, size))
    grey = 72 + 30 * (base - 0.5) + 18 * (speckle - 0.5) + 25 * (speckle > 0.985)
    tint = np.stack([grey, grey * 0.99, grey * 1.02], axis=-1)
    return np.clip(tint, 0, 255).astype(np.uint8)


def paint_texture(rng: np.random.Generator, size: int = 64, colour: str = "white") -> np.ndarray:
    """Road paint (white, or yellow), worn in patches (greyer where worn), tileable."""
    wear = _tileable_noise(rng, size, (4, 8, 32), (0.5, 0.3, 0.2))
    speck = rng.random((size, size))
    v = 238 - 60 * np.clip((wear - 0.55) * 4, 0, 1) - 14 * speck
    if colour == "yellow":
        return np.clip(np.stack([v, v * 0.78, v * 0.18], axis=-1), 0, 255).astype(np.uint8)
    return np.clip(np.stack([v, v, v * 0.97], axis=-1), 0, 255).astype(np.uint8)


def ground_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Grass and dry earth, tileable."""
    n = _tileable_noise(rng, size, (4, 16, 64, 256), (0.4, 0.3, 0.2, 0.1))
    dry = np.clip((n - 0.5) * 3 + 0.3, 0, 1)[..., None]
    green, brown = np.array([62.0, 104.0, 44.0]), np.array([118.0, 104.0, 70.0])
    img = green * (1 - dry) + brown * dry + 14 * (rng.random((size, size, 1)) - 0.5)
    return np.clip(img, 0, 255).astype(np.uint8)


# ------------------------------------------------------------------ geometry
def stations(track: Track, s0: float = 0.0, s1: float | None = None) -> np.ndarray:
    """Arc lengths of the mesh stations in [s0, s1] [m]: adaptive on curvature, both ends included."""
    s1 = track.length_m if s1 is None else s1
    g = track.grid_s
    g = np.concatenate([[s0], g[(g > s0) & (g < s1)], [s1]])
    lo, hi = track.host_edges_d(g)
    edge = np.nanmax(np.abs(np.stack([np.asarray(lo, float), np.asarray(hi, float)])), axis=0) + track.spec.shoulder_m
    k = np.abs(np.asarray(track.curvature(g)))
    k_edge = k / np.maximum(1.0 - k * edge, 0.1)
    step = np.clip(np.sqrt(8.0 * EDGE_CHORD_TOL_M / np.maximum(k_edge, 1e-12)), MIN_STEP_M, MAX_STEP_M)
    n_cum = np.concatenate([[0.0], np.cumsum(0.5 * (1 / step[1:] + 1 / step[:-1]) * np.diff(g))])
    n = max(2, int(np.ceil(n_cum[-1])))
    s = np.interp(np.linspace(0.0, n_cum[-1], n + 1), n_cum, g)
    s[0], s[-1] = s0, s1
    return s


def _strip(track: Track, s: np.ndarray, d: np.ndarray, lift: float, v_tile: float, u_width: float,
           u0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (len(s)*K, 3), faces and UVs of a grid of quads over stations s and offsets d: (K,) constant
    or (len(s), K) per station [m]."""
    d = np.asarray(d, dtype=float)
    d2 = np.broadcast_to(d if d.ndim == 2 else d[None, :], (len(s), d.shape[-1]))
    ns, nd = d2.shape
    p = track.pose(np.broadcast_to(s[:, None], d2.shape), d2)
    verts = p[..., :3].reshape(-1, 3).copy()
    verts[:, 2] += lift
    uv = np.stack(np.broadcast_arrays((d2 - u0) / u_width, s[:, None] / v_tile), axis=-1).reshape(-1, 2)
    i, c = np.meshgrid(np.arange(ns - 1), np.arange(nd - 1), indexing="ij")
    a = (i * nd + c).ravel()
    b, cc, dd = a + nd, a + nd + 1, a + 1  # (i+1,c), (i+1,c+1), (i,c+1): counter-clockwise seen from above
    faces = np.concatenate([np.stack([a, b, cc], 1), np.stack([a, cc, dd], 1)])
    return verts, faces, uv


def _textured(verts: np.ndarray, faces: np.ndarray, uv: np.ndarray, name: str, image: np.ndarray) -> trimesh.Trimesh:
    import trimesh

    mat = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(image), name=name,
                                                 diffuse=[255, 255, 255, 255], ambient=[255, 255, 255, 255],
                                                 specular=[20, 20, 20, 255])
    return trimesh.Trimesh(verts, faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)


def _merge(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    verts, faces, uvs, off = [], [], [], 0
    for v, f, u in parts:
        verts.append(v), faces.append(f + off), uvs.append(u)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs)


def road_mesh(track: Track, tex: dict[str, np.ndarray]) -> trimesh.Trimesh:
    """The road surface: one strip of quads per lane section, columns at every line and edge."""
    v_tile = track.length_m / max(1, round(track.length_m / ASPHALT_TILE_M)) if track.closed else ASPHALT_TILE_M
    parts = []
    for a, b, cols in track.surface_sections():
        s = stations(track, a, b)
        parts.append(_strip(track, s, cols(s), 0.0, v_tile, ASPHALT_TILE_M, 0.0))
    return _textured(*_merge(parts), "asphalt", tex["asphalt.png"])


def line_meshes(track: Track, tex: dict[str, np.ndarray]) -> dict[str, dict[int, trimesh.Trimesh]]:
    """Paint of every lane line j by colour: {"white": {j: mesh}, "yellow": {j: mesh}}."""
    s_all = stations(track)
    out: dict[str, dict[int, trimesh.Trimesh]] = {"white": {}, "yellow": {}}
    for j in track.line_ids:
        by_colour: dict[str, list] = {}
        for pc in track.mark_pieces(j):
            a, b = pc.s0, pc.s1
            inner = s_all[(s_all > a + 0.05) & (s_all < b - 0.05)]
            sj = np.concatenate([[a], inner, [b]])
            dj = np.asarray(track.line_d_at(j, sj), dtype=float) + pc.offset_m
            if not np.all(np.isfinite(dj)):
                continue
            half = 0.5 * pc.width_m
            across = np.stack([dj - half, dj + half], axis=1)
            by_colour.setdefault(pc.colour, []).append(
                _strip(track, sj, across, PAINT_LIFT_M, PAINT_TILE_M, 2 * half, 0.0))
        for colour, parts in sorted(by_colour.items()):
            png = "paint.png" if colour == "white" else f"paint_{colour}.png"
            out[colour][j] = _textured(*_merge(parts), "paint", tex[png])
    return out


def botts_dot_centres(track: Track, j: int, phase: float = 0.0, max_gap_m: float = 15.0) -> np.ndarray:
    """Arc lengths [m] of Botts' dots replacing the dashes of line ``j``: every ``BOTTS_SPACING_M`` over each
    run of dashes (dashes closer than ``max_gap_m`` are one run), shifted by ``phase`` in [0, 1) spacings."""
    iv = sorted((p.s0, p.s1) for p in track.mark_pieces(j) if p.type != "solid")
    runs: list[list[float]] = []
    for a, b in iv:
        if runs and a - runs[-1][1] <= max_gap_m:
            runs[-1][1] = max(runs[-1][1], b)
        else:
            runs.append([a, b])
    half = 0.5 * BOTTS_DOT_M
    out = [np.arange(a + half + phase * BOTTS_SPACING_M, b - half, BOTTS_SPACING_M) for a, b in runs]
    return np.concatenate(out) if out else np.zeros(0)


def botts_dots_mesh(track: Track, j: int, centres: np.ndarray, image: np.ndarray) -> trimesh.Trimesh | None:
    """Square dots of side ``BOTTS_DOT_M`` centred on line ``j`` at arc lengths ``centres`` (one quad each)."""
    if len(centres) == 0:
        return None
    h = 0.5 * BOTTS_DOT_M
    d = np.asarray(track.line_d_at(j, centres), dtype=float)
    keep = np.isfinite(d)
    c, d = centres[keep], d[keep]
    ss = np.stack([c - h, c - h, c + h, c + h], axis=1)
    dd = np.stack([d - h, d + h, d - h, d + h], axis=1)
    p = track.pose(ss, dd)
    verts = p[..., :3].reshape(-1, 3).copy()
    verts[:, 2] += PAINT_LIFT_M
    uv = np.tile(np.array([[0.45, 0.45], [0.55, 0.45], [0.45, 0.55], [0.55, 0.55]]), (len(c), 1))  # one paint patch
    a = 4 * np.arange(len(c))[:, None]
    faces = np.concatenate([a + [0, 2, 3], a + [0, 3, 1]]).reshape(-1, 3)
    return _textured(verts, faces, uv, "paint", image)


def ground_mesh(track: Track, road: trimesh.Trimesh, tex: dict[str, np.ndarray]) -> trimesh.Trimesh:
    """A flat grass plane under the whole road, GROUND_DROP_M below its lowest point."""
    xy = track.centerline_xy
    lo = np.floor((xy.min(0) - GROUND_MARGIN_M) / GROUND_CELL_M) * GROUND_CELL_M
    hi = np.ceil((xy.max(0) + GROUND_MARGIN_M) / GROUND_CELL_M) * GROUND_CELL_M
    gx = np.arange(lo[0], hi[0] + 0.5 * GROUND_CELL_M, GROUND_CELL_M)
    gy = np.arange(lo[1], hi[1] + 0.5 * GROUND_CELL_M, GROUND_CELL_M)
    z_ground = float(np.min(road.vertices[:, 2])) - GROUND_DROP_M
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    gverts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z_ground)], 1)
    guv = gverts[:, :2] / GROUND_TILE_M
    i, c = np.meshgrid(np.arange(len(gx) - 1), np.arange(len(gy) - 1), indexing="ij")
    a = (i * len(gy) + c).ravel()
    gfaces = np.concatenate([np.stack([a, a + len(gy), a + len(gy) + 1], 1), np.stack([a, a + len(gy) + 1, a + 1], 1)])
    return _textured(gverts, gfaces, guv, "ground", tex["ground.png"])


def track_meshes(track: Track, rng_seed: int = 0) -> TrackMeshes:
    """Road, ground and lane-line meshes of ``track`` with their textures (deterministic in rng_seed).
    A line with no paint anywhere has no mesh."""
    rng = np.random.default_rng([track.spec.seed, rng_seed, MESH_VERSION])
    tex = {"asphalt.png": asphalt_texture(rng), "paint.png": paint_texture(rng), "ground.png": ground_texture(rng)}
    tex["paint_yellow.png"] = paint_texture(rng, colour="yellow")
    road = road_mesh(track, tex)
    lines = line_meshes(track, tex)
    ground = ground_mesh(track, road, tex)
    return TrackMeshes(road=road, ground=ground, lines=lines["white"], textures=tex, yellow_lines=lines["yellow"])


def line_of_mesh(name: str) -> int:
    """Line index j of a line mesh name ("line_3", "line_-1_yellow" -> 3, -1)."""
    return int(name.split("_")[1])


# ------------------------------------------------------------------ files
def _png_bytes(image: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


def _obj_text(mesh: trimesh.Trimesh, stem: str, texture: str) -> tuple[str, str]:
    from trimesh.exchange.obj import export_obj

    text, _ = export_obj(mesh, include_normals=True, include_texture=True, return_texture=True,
                         mtl_name=f"{stem}.mtl", digits=_DIGITS, header=f"bulletdrive track mesh {stem}")
    mtl = (f"# bulletdrive track material {stem}\nnewmtl {stem}\nKa 1.0 1.0 1.0\nKd 1.0 1.0 1.0\n"
           f"Ks 0.08 0.08 0.08\nNs 10.0\nd 1.0\nillum 2\nmap_Kd {texture}\n")
    text = text.replace(f"usemtl {mesh.visual.material.name}", f"usemtl {stem}")
    return text, mtl


def textured_strip(track: Track, s: np.ndarray, d: np.ndarray, lift: float, v_tile: float, u_width: float,
                   u0: float, name: str, image: np.ndarray) -> trimesh.Trimesh:
    """A textured grid of quads over stations ``s`` [m] and offsets ``d`` [m] ``lift`` [m] above the road
    surface; texture u = (d - u0) / u_width, v = s / v_tile (used by :mod:`bulletdrive.scene`)."""
    return _textured(*_strip(track, s, d, lift, v_tile, u_width, u0), name, image)


def write_textured_obj(mesh: trimesh.Trimesh, stem: str, texture: str, out_dir: str | Path) -> Path:
    """Write ``stem``.obj + .mtl (diffuse map ``texture``, a file name in ``out_dir``) with fixed digits."""
    out = Path(out_dir)
    obj, mtl = _obj_text(mesh, stem, texture)
    atomic_write_text(out / f"{stem}.mtl", mtl)
    atomic_write_text(out / f"{stem}.obj", obj)
    return out / f"{stem}.obj"


def write_meshes(track: Track, out_dir: str | Path) -> dict[str, Path]:
    """Write road.obj, ground.obj, line_<j>.obj (+ .mtl) and the PNG textures into ``out_dir``.

    Returns OBJ paths keyed "road", "ground", "line_<j>" (and "line_<j>_yellow"). The bytes depend only on the
    track."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meshes = track_meshes(track)
    for name, img in meshes.textures.items():
        atomic_write_bytes(out / name, _png_bytes(img))
    items = [("road", meshes.road, "asphalt.png"), ("ground", meshes.ground, "ground.png")]
    items += [(name, m, "paint_yellow.png" if name.endswith("_yellow") else "paint.png")
              for name, m in meshes.named_lines().items()]
    paths: dict[str, Path] = {}
    for stem, mesh, texture in items:
        obj, mtl = _obj_text(mesh, stem, texture)
        atomic_write_text(out / f"{stem}.mtl", mtl)
        atomic_write_text(out / f"{stem}.obj", obj)
        paths[stem] = out / f"{stem}.obj"
    manifest = {"track": track.name, "track_sha256": track_sha256(track), "mesh_version": MESH_VERSION,
                "files": {k: v.name for k, v in paths.items()},
                "lines": {name: line_of_mesh(name) for name in meshes.named_lines()},
                "triangles": {k: int(len(m.faces)) for k, m, _ in items}}
    atomic_write_text(out / "meshes.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return paths


def track_sha256(track: Track) -> str:
    """Hash of the track.json bytes and the mesher version (the mesh cache key)."""
    return hashlib.sha256(f"mesh-v{MESH_VERSION}\n".encode() + track.dumps().encode()).hexdigest()


def cache_root() -> Path:
    """$BULLETDRIVE_CACHE or ~/.cache/bulletdrive."""
    env = os.environ.get("BULLETDRIVE_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "bulletdrive"


def mesh_cache_dir(track: Track) -> Path:
    """Folder with the meshes of ``track`` (built on first use; safe when several processes race)."""
    return cached_build(cache_root() / "tracks" / track_sha256(track)[:20], "meshes.json",
                        lambda tmp: write_meshes(track, tmp))


def cached_build(final: Path, marker: str, build: Callable[[Path], object]) -> Path:
    """Folder ``final``, built by ``build(tmp_dir)`` on first use (complete when it holds ``marker``); safe
    when several processes race (each builds into a temporary folder, the first rename wins)."""
    if (final / marker).is_file():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=final.parent))
    try:
        build(tmp)
        try:
            os.rename(tmp, final)
        except OSError:  # another process finished first (or a stale partial folder is in the way)
            if not (final / marker).is_file():
                shutil.rmtree(final, ignore_errors=True)
                os.rename(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def mesh_files(track: Track) -> dict[str, Path]:
    """OBJ paths of the cached meshes: "road", "ground", "line_<j>[_yellow]" (builds them if needed)."""
    d = mesh_cache_dir(track)
    manifest = json.loads((d / "meshes.json").read_text())
    return {k: d / v for k, v in manifest["files"].items()}
