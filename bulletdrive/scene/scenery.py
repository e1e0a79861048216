"""Scenery of the realistic scene: per track and variant a cached folder of OBJ + MTL + PNG files (road with a
procedural surface, paint, verges, ground, concrete barriers, and one merged "props" mesh of guard rails,
curbs, poles, signs, gantries and trees on a palette texture), loaded as a handful of visual-only bodies.

Labels stay exact: the lane lines are still one body per line with the track's own paint geometry; every new
object is a body of its own that is not in ``World.line_bodies``, so it is never paint and hides the paint
behind it in the segmentation mask. Nothing is placed on the road: barriers and props stand beyond the road
edge, trees further out where the track's Frenet distance says they are off the road (``Track.frenet``)."""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet as p
from PIL import Image

from bulletdrive.io import atomic_write_bytes, atomic_write_text
from bulletdrive.scene import textures as tx
from bulletdrive.scene.profile import SceneProfile
from bulletdrive.track.mesh import (
    PAINT_LIFT_M,
    botts_dot_centres,
    botts_dots_mesh,
    cache_root,
    cached_build,
    mesh_cache_dir,
    stations,
    textured_strip,
    write_textured_obj,
)

if TYPE_CHECKING:  # pragma: no cover
    import trimesh  # imported where a variant is built: loading a cached one does not need it

    from bulletdrive.track import Track

MARKER = "scenery.json"
# Palette cells of the props texture (RGB 0-255): one cell per material.
PALETTE: dict[str, tuple[int, int, int]] = {
    "steel": (150, 152, 155), "post": (110, 110, 112), "curb": (175, 172, 165), "pole": (125, 127, 130),
    "sign_green": (20, 105, 60), "sign_blue": (25, 60, 140), "sign_white": (225, 225, 220),
    "trunk": (80, 62, 45), "leaf_a": (48, 78, 36), "leaf_b": (70, 92, 44), "leaf_c": (96, 100, 56),
    "gantry": (140, 140, 138),
}
_CELL = 8


def _palette_image() -> np.ndarray:
    img = np.zeros((_CELL, _CELL * len(PALETTE), 3), np.uint8)
    for i, c in enumerate(PALETTE.values()):
        img[:, i * _CELL:(i + 1) * _CELL] = c
    return img


def _palette_uv(name: str) -> tuple[float, float]:
    i = list(PALETTE).index(name)
    return ((i + 0.5) / len(PALETTE), 0.5)


class _Parts:
    """Accumulates unshared-vertex triangles (flat shading) with a palette uv per part."""

    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []
        self.n = 0

    def add(self, verts: np.ndarray, faces: np.ndarray, material: str) -> None:
        tri = verts[faces].reshape(-1, 3)  # unshare: 3 vertices per face
        self.v.append(tri)
        self.f.append(np.arange(len(tri)).reshape(-1, 3) + self.n)
        self.uv.append(np.tile(_palette_uv(material), (len(tri), 1)))
        self.n += len(tri)

    def box(self, center: np.ndarray, half: tuple[float, float, float], yaw: float, material: str) -> None:
        sx, sy, sz = half
        c = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)], float)
        R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        verts = c @ R.T + center
        # corners: index = 4*z + 2*y + x
        faces = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                          [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
        self.add(verts, faces, material)

    def cone(self, base: np.ndarray, radius: float, height: float, material: str, k: int = 6) -> None:
        a = np.linspace(0, 2 * math.pi, k, endpoint=False)
        ring = base + np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(k)], 1)
        verts = np.vstack([ring, base + [0, 0, height], base])
        faces = [[i, (i + 1) % k, k] for i in range(k)] + [[(i + 1) % k, i, k + 1] for i in range(k)]
        self.add(verts, np.array(faces), material)

    def mesh(self, image: np.ndarray, name: str) -> trimesh.Trimesh | None:
        if not self.v:
            return None
        import trimesh

        mat = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(image), name=name)
        return trimesh.Trimesh(np.vstack(self.v), np.vstack(self.f),
                               visual=trimesh.visual.TextureVisuals(uv=np.vstack(self.uv), material=mat),
                               process=False)


def _extrude(track: Track, s: np.ndarray, profile: np.ndarray, d0: float, side: float, name: str,
             image: np.ndarray, v_tile: float = 2.0) -> trimesh.Trimesh:
    """A cross-section ``profile`` (K, 2) of (lateral offset away from the road [m], height [m]) swept
    along stations ``s`` at lateral offset ``d0`` (``side`` +1 left, -1 right)."""
    ns, k = len(s), len(profile)
    d = d0 + side * profile[:, 0]
    pose = track.pose(s[:, None], d[None, :])
    verts = pose[..., :3].copy()
    verts[..., 2] += profile[None, :, 1]
    verts = verts.reshape(-1, 3)
    u = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(profile, axis=0).T))])
    uv = np.stack(np.broadcast_arrays(u[None, :] / max(u[-1], 1e-6), s[:, None] / v_tile), -1).reshape(-1, 2)
    i, c = np.meshgrid(np.arange(ns - 1), np.arange(k - 1), indexing="ij")
    a = (i * k + c).ravel()
    b, cc, dd = a + k, a + k + 1, a + 1
    faces = np.concatenate([np.stack([a, b, cc], 1), np.stack([a, cc, dd], 1)])
    if side < 0:
        faces = faces[:, ::-1]
    import trimesh

    mat = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(image), name=name)
    return trimesh.Trimesh(verts, faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)


JERSEY = np.array([[-0.3, 0.0], [-0.25, 0.08], [-0.1, 0.33], [-0.075, 0.81], [0.075, 0.81], [0.1, 0.33],
                   [0.25, 0.08], [0.3, 0.0]])
"""Jersey barrier cross-section (offset from its centre line [m], height [m])."""
WALL = np.array([[-0.15, 0.0], [-0.15, 1.1], [0.15, 1.1], [0.15, 0.0]])
CURB = np.array([[0.0, -0.02], [0.0, 0.14], [0.04, 0.16], [0.25, 0.16], [0.25, -0.02]])
RAIL = np.array([[0.0, 0.48], [0.04, 0.56], [0.0, 0.64], [0.04, 0.72], [0.0, 0.8], [0.03, 0.8], [0.07, 0.72],
                 [0.03, 0.64], [0.07, 0.56], [0.03, 0.48], [0.0, 0.48]])
"""Cross-sections: curb at the road edge, W-beam guard rail (both faces) [m]."""


@dataclass(frozen=True)
class SideLayout:
    """What one side of the road (right: -1, left: +1) holds in a variant."""

    verge: str
    verge_m: float
    barrier: str  # "", "jersey", "wall"
    guardrail: bool
    curb: bool
    poles: bool
    signs: bool


def _draw_side(rng: np.random.Generator, prof: SceneProfile, left: bool) -> SideLayout:
    r = prof.roadside
    kinds = ("gravel", "dirt", "grass")
    barrier = ""
    if r.enabled and rng.random() < r.barrier_p:
        barrier = "wall" if left and rng.random() < 0.4 else "jersey"
    return SideLayout(
        verge=kinds[int(rng.integers(3))], verge_m=float(rng.uniform(*r.verge_m)), barrier=barrier,
        guardrail=bool(r.enabled and not barrier and rng.random() < r.guardrail_p),
        curb=bool(r.enabled and rng.random() < r.curb_p),
        poles=bool(r.enabled and rng.random() < r.poles_p), signs=bool(r.enabled and rng.random() < r.signs_p),
    )


def build_variant(track: Track, prof: SceneProfile, variant: int, out: Path) -> None:
    """Write the scenery files of ``variant`` of ``track`` under ``prof`` into ``out`` (bytes depend only on
    the three). The parts draw from one generator in a fixed order: road, paint, side layouts, verges and
    ground, barriers, curbs and rails, props, Botts' dots."""
    rng = np.random.default_rng([int(track.spec.seed), int(variant), int(prof.scenery_digest(), 16) % 2**32])
    b = _Build(track, rng, out, stations(track), track.road_half_width_m + track.spec.shoulder_m)
    b.meta.update(variant=variant, track_geometry=_geometry_key(track)[:20])
    if prof.road.enabled:
        b.road(prof)
    if prof.paint.enabled:
        b.paint(prof)
    sides = {side: _draw_side(rng, prof, side > 0) for side in (-1, 1)}
    if prof.roadside.enabled:
        b.verges_and_ground(sides)
        conc = b.barriers(sides)
        b.curbs_and_rails(sides, conc)
        props = _props(track, rng, prof, sides, b.edge)
        pal = _palette_image()
        _png(out / "palette.png", pal)
        pm = props.mesh(pal, "props")
        if pm is not None:
            write_textured_obj(pm, "props", "palette.png", out)
            b.files["props"] = "props.obj"
        b.meta["sides"] = {str(k): v.__dict__ for k, v in sides.items()}
    if prof.paint.enabled:
        b.botts_dots(prof)
    b.meta["files"] = b.files
    atomic_write_text(out / MARKER, json.dumps(b.meta, indent=2, sort_keys=True) + "\n")


@dataclass
class _Build:
    """One variant being written: the track, its generator, the output folder, the stations ``s`` [m], the
    road-plus-shoulder half width ``edge`` [m], and the files and metadata written so far."""

    track: Track
    rng: np.random.Generator
    out: Path
    s: np.ndarray
    edge: float
    files: dict[str, str] = field(default_factory=dict)
    meta: dict[str, object] = field(default_factory=dict)

    def tile(self, length: float) -> float:
        """``length`` [m] rounded so a closed track holds a whole number of tiles."""
        L = self.track.length_m
        return L / max(1, round(L / length)) if self.track.closed else length

    def obj(self, mesh: trimesh.Trimesh, name: str, texture: str) -> None:
        write_textured_obj(mesh, name, texture, self.out)
        self.files[name] = f"{name}.obj"

    def road(self, prof: SceneProfile) -> None:
        """The road surface over the full width (u across [-edge, edge], v along ``tile_m``)."""
        track, rng, edge, rr = self.track, self.rng, self.edge, prof.road
        lane_d = [track.line_d(j) for j in range(track.n_lanes + 1)]
        shoulder = ("concrete" if (x := rng.random()) < rr.shoulder_concrete_p else
                    "asphalt" if x < rr.shoulder_concrete_p + rr.shoulder_asphalt_p else "paved")
        v_tile = self.tile(rr.tile_m)
        cols = 512
        rows = max(cols, int(round(v_tile / (2 * edge) * cols * 0.5)))
        img = tx.road_texture(rng, rows=rows, cols=cols, edge_m=edge, tile_m=v_tile, lane_d=lane_d,
                              road_half_m=track.road_half_width_m, concrete=bool(rng.random() < rr.concrete_p),
                              tone=float(rng.uniform(*rr.tone)), segment_sd=float(rng.uniform(*rr.segment_sd)),
                              cracks=float(rng.uniform(*rr.cracks)), patches=float(rng.uniform(*rr.patches)),
                              tar_seams=bool(rng.random() < rr.tar_seams_p), tyre=float(rng.uniform(*rr.tyre)),
                              shoulder=shoulder)
        # texture row 0 is v = 0; OBJ v runs bottom-up, so flip to keep rows = increasing s
        _png(self.out / "road.png", img[::-1])
        cols_d = np.array([-edge] + lane_d + [edge])
        self.obj(textured_strip(track, self.s, cols_d, 0.0, v_tile, 2 * edge, -edge, "road", img), "road",
                 "road.png")
        d_m = -edge + (np.arange(cols) + 0.5) / cols * 2 * edge
        lanes = img[:, np.abs(d_m) <= track.road_half_width_m].reshape(-1, 3)
        self.meta["road"] = {"shoulder": shoulder, "luma": round(tx.luma(lanes), 3),
                             "lane_rgb": [round(float(c), 3) for c in lanes.mean(axis=0)]}

    def paint(self, prof: SceneProfile) -> None:
        """New paint textures (the line meshes stay the track's own, or become Botts' dots: :meth:`botts_dots`)."""
        pp, rng = prof.paint, self.rng
        yellow = bool(rng.random() < pp.yellow_left_p)
        wear = float(rng.uniform(*pp.wear))
        # worn paint shows the variant's own road where it drew one (else the texture's default asphalt)
        under = {"under": tuple(self.meta["road"]["lane_rgb"])} if "road" in self.meta else {}
        white = tx.paint_texture(rng, yellow=False, wear=wear, **under)
        _png(self.out / "paint_white.png", white)
        _png(self.out / "paint_yellow.png", tx.paint_texture(rng, yellow=True, wear=wear, **under))
        self.meta["paint"] = {"yellow_left": yellow, "wear": wear, "luma": round(tx.luma(white), 3)}

    def botts_dots(self, prof: SceneProfile) -> None:
        """With probability ``dots_p``, Botts' dots instead of the dashes of every dashed line (drawn last, so
        the other parts' draws do not depend on it): meshes ``line_<j>_dots.obj`` that the loader uses as
        those lines' bodies."""
        dotted = bool(self.rng.random() < prof.paint.dots_p)
        phase = float(self.rng.random())
        lines: dict[str, str] = {}
        if dotted:
            image = np.asarray(Image.open(self.out / "paint_white.png").convert("RGB"))
            for j in range(self.track.n_lanes + 1):
                if not self.track.is_dashed(j):
                    continue
                mesh = botts_dots_mesh(self.track, j, botts_dot_centres(self.track, j, phase), image)
                if mesh is not None:
                    write_textured_obj(mesh, f"line_{j}_dots", "paint_white.png", self.out)
                    lines[str(j)] = f"line_{j}_dots.obj"
        self.meta["paint"] = {**dict(self.meta.get("paint") or {}), "dots": dotted, "dots_lines": lines}

    def verges_and_ground(self, sides: dict[int, SideLayout]) -> None:
        """A verge strip beyond each road edge and the track's ground mesh with a new texture."""
        out, edge, rng = self.out, self.edge, self.rng
        for side, lay in sides.items():
            name = f"verge_{'left' if side > 0 else 'right'}"
            img = tx.verge_texture(rng, lay.verge)
            _png(out / f"{name}.png", img)
            d = np.array([edge, edge + lay.verge_m]) if side > 0 else np.array([-edge - lay.verge_m, -edge])
            self.obj(textured_strip(self.track, self.s, d, -0.01, 4.0, 4.0, float(d[0]), name, img), name,
                     f"{name}.png")
        g = tx.ground_texture(rng, dry=float(rng.uniform(0.0, 1.0)))
        _png(out / "ground.png", g)
        src = mesh_cache_dir(self.track) / "ground.obj"
        atomic_write_text(out / "ground.obj", src.read_text())
        atomic_write_text(out / "ground.mtl", (mesh_cache_dir(self.track) / "ground.mtl").read_text())
        self.files["ground"] = "ground.obj"

    def barriers(self, sides: dict[int, SideLayout]) -> np.ndarray:
        """The concrete texture and the jersey barriers / walls of the sides that have one; returns the
        texture (curbs use it too)."""
        rng = self.rng
        conc = tx.concrete_texture(rng, tone=float(rng.uniform(0.8, 1.15)))
        _png(self.out / "concrete.png", conc)
        for side, lay in sides.items():
            if not lay.barrier:
                continue
            name = f"barrier_{'left' if side > 0 else 'right'}"
            prof_xs = JERSEY if lay.barrier == "jersey" else WALL
            d0 = side * (self.edge + 0.35 + float(rng.uniform(0.0, 0.8)))
            self.obj(_extrude(self.track, self.s, prof_xs, d0, side, name, conc), name, "concrete.png")
        return conc

    def curbs_and_rails(self, sides: dict[int, SideLayout], conc: np.ndarray) -> None:
        """The steel texture, curbs at the road edge and guard rails beyond it."""
        steel = np.clip(np.linspace(120, 200, 16)[None, :, None] * np.ones((16, 1, 3))
                        * self.rng.uniform(0.85, 1.1), 0, 255).astype(np.uint8)
        _png(self.out / "steel.png", steel)
        track, s, edge = self.track, self.s, self.edge
        for side, lay in sides.items():
            tag = "left" if side > 0 else "right"
            if lay.curb:
                self.obj(_extrude(track, s, CURB, side * edge, side, f"curb_{tag}", conc), f"curb_{tag}",
                         "concrete.png")
            if lay.guardrail:
                rail = _extrude(track, s, RAIL, side * (edge + 0.6), side, f"rail_{tag}", steel)
                self.obj(rail, f"rail_{tag}", "steel.png")


def _props(track: Track, rng: np.random.Generator, prof: SceneProfile, sides: dict[int, SideLayout],
           edge: float) -> _Parts:
    """Guard rails, curbs, poles, signs, gantries and trees as one flat-shaded palette mesh."""
    parts = _Parts()
    L = track.length_m
    r = prof.roadside

    def place(s_m: float, d_m: float) -> tuple[np.ndarray, float]:
        q = track.pose(s_m, d_m)
        return np.array(q[:3]), float(q[3])

    for side, lay in sides.items():
        if lay.guardrail:
            d_post = side * (edge + 0.72)
            for s0 in np.arange(0.0, L - 1.0, 4.0):
                c, yaw = place(s0, d_post)
                parts.box(c + [0, 0, 0.35], (0.06, 0.06, 0.35), yaw, "post")
        if lay.poles:
            spacing = float(rng.uniform(30.0, 70.0))
            d_pole = side * (edge + lay.verge_m * 0.5 + 0.8)
            for s0 in np.arange(float(rng.uniform(0, spacing)), L, spacing):
                c, yaw = place(s0, d_pole)
                parts.box(c + [0, 0, 4.5], (0.1, 0.1, 4.5), yaw, "pole")
                arm_c, _ = place(s0, d_pole - side * 1.2)
                parts.box(arm_c + [0, 0, 8.9], (0.08, 1.2, 0.06), yaw, "pole")
        if lay.signs:
            for s0 in np.sort(rng.uniform(0, L, size=max(1, int(L / 200)))):
                c, yaw = place(float(s0), side * (edge + lay.verge_m + 1.0))
                color = ("sign_green", "sign_blue", "sign_white")[int(rng.integers(3))]
                h = float(rng.uniform(1.5, 3.0))
                parts.box(c + [0, 0, 0.5 * h], (0.05, 0.05, 0.5 * h), yaw, "post")
                w, hh = float(rng.uniform(0.6, 2.0)), float(rng.uniform(0.5, 1.4))
                parts.box(c + [0, 0, h + hh * 0.5], (0.03, w * 0.5, hh * 0.5), yaw, color)
    if r.enabled and rng.random() < r.gantry_p:
        for s0 in np.arange(float(rng.uniform(20, 200)), L - 10, float(rng.uniform(200, 400))):
            dl = edge + sides[1].verge_m * 0.5 + 0.5
            dr = -(edge + sides[-1].verge_m * 0.5 + 0.5)
            for d in (dl, dr):
                c, yaw = place(float(s0), d)
                parts.box(c + [0, 0, 3.5], (0.2, 0.2, 3.5), yaw, "gantry")
            c, yaw = place(float(s0), 0.5 * (dl + dr))
            parts.box(c + [0, 0, 6.8], (0.25, 0.5 * (dl - dr), 0.25), yaw, "gantry")
            for _ in range(int(rng.integers(1, 4))):
                c, yaw = place(float(s0) - 0.3, float(rng.uniform(dr + 2, dl - 2)))
                parts.box(c + [0, 0, 6.2], (0.04, float(rng.uniform(1.0, 2.0)), 0.9), yaw, "sign_green")
    density = float(rng.uniform(*r.trees)) if r.enabled else 0.0
    n_trees = int(density * L / 8.0)
    if n_trees:
        s_t = rng.uniform(0, L, n_trees)
        side_t = np.where(rng.random(n_trees) < 0.5, -1.0, 1.0)
        d_t = side_t * (edge + np.array([sides[int(x)].verge_m for x in side_t]) + rng.uniform(3.0, 30.0, n_trees))
        q = track.pose(s_t, d_t)
        _, d_back = track.frenet(q[:, :2])
        ok = np.abs(d_back) > edge + 3.0  # off the road wherever the track loops back
        for k in np.flatnonzero(ok):
            base = q[k, :3].copy()
            h = float(rng.uniform(4.0, 12.0))
            parts.box(base + [0, 0, 0.2 * h], (0.15, 0.15, 0.2 * h), 0.0, "trunk")
            parts.cone(base + [0, 0, 0.25 * h], float(rng.uniform(0.2, 0.4)) * h, 0.8 * h,
                       ("leaf_a", "leaf_b", "leaf_c")[int(rng.integers(3))])
    return parts


def _png(path: Path, img: np.ndarray) -> None:
    import io

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(img)).save(buf, format="PNG", compress_level=6)
    atomic_write_bytes(path, buf.getvalue())


def _geometry_key(track: Track) -> str:
    """Hash of the track without its paint width (the scenery beside the paint does not depend on it)."""
    data = track.to_json()
    data["spec"] = {k: v for k, v in data["spec"].items() if k != "line_width_m"}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def variant_dir(track: Track, prof: SceneProfile, variant: int) -> Path:
    """Cached folder of ``variant`` (built on first use, shared safely between processes); one folder serves
    every paint width of the track (the line files inside are per width)."""
    key = hashlib.sha256(f"{_geometry_key(track)}:{prof.scenery_digest()}:{variant}".encode()).hexdigest()[:20]
    return cached_build(cache_root() / "scenes" / key, MARKER, lambda tmp: build_variant(track, prof, variant, tmp))


def variant_contrast(track: Track, prof: SceneProfile, variant: int) -> tuple[float, float] | None:
    """(travel-lane luma, white-paint luma) of the textures of ``variant`` (building it if needed), or None
    when the profile does not draw both road and paint."""
    if not (prof.road.enabled and prof.paint.enabled):
        return None
    meta = json.loads((variant_dir(track, prof, variant) / MARKER).read_text())
    return float(meta["road"]["luma"]), float(meta["paint"]["luma"])


def _line_files(track: Track, vdir: Path) -> dict[int, Path]:
    """Line OBJs of ``track`` (its paint width) pointing at the variant's paint textures: copies of the track
    cache's line meshes (same geometry) next to the variant's PNGs, or the variant's Botts' dots."""
    meta = json.loads((vdir / MARKER).read_text())
    yellow = bool(meta.get("paint", {}).get("yellow_left", False))
    dots = {int(j): vdir / f for j, f in meta.get("paint", {}).get("dots_lines", {}).items()}
    src = mesh_cache_dir(track)
    out: dict[int, Path] = {}
    w = f"{track.spec.line_width_m:.4f}"
    for j in range(track.n_lanes + 1):
        if j in dots:
            out[j] = dots[j]
            continue
        stem = f"line_{j}_w{w}"
        obj = vdir / f"{stem}.obj"
        if not obj.is_file():
            tex = "paint_yellow.png" if (yellow and j == track.n_lanes) else "paint_white.png"
            text = (src / f"line_{j}.obj").read_text().replace(f"line_{j}.mtl", f"{stem}.mtl")
            mtl = (src / f"line_{j}.mtl").read_text().replace("map_Kd paint.png", f"map_Kd {tex}")
            atomic_write_text(vdir / f"{stem}.mtl", mtl)
            atomic_write_text(obj, text)
        out[j] = obj
    return out


def _body(client: int, obj: Path) -> int:
    shape = p.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=[1.0, 1.0, 1.0],
                                rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=client)
    return p.createMultiBody(0.0, -1, shape, [0.0, 0.0, 0.0], physicsClientId=client)


@dataclass(frozen=True)
class SceneryLoader:
    """The World's scenery hook (``WorldConfig.scenery_loader``): loads variant ``variant`` of the profile's
    scenery instead of the track's plain road/ground/paint; parts a profile leaves off come from the track
    cache as before."""

    profile: SceneProfile
    variant: int

    def __call__(self, client: int, track: Track) -> tuple[dict[str, int], dict[int, int]]:
        vdir = variant_dir(track, self.profile, self.variant)
        files = json.loads((vdir / MARKER).read_text())["files"]
        plain = mesh_cache_dir(track)
        bodies: dict[str, int] = {}
        bodies["ground"] = _body(client, vdir / files["ground"] if "ground" in files else plain / "ground.obj")
        bodies["road"] = _body(client, vdir / files["road"] if "road" in files else plain / "road.obj")
        for name in sorted(files):
            if name not in ("road", "ground"):
                bodies[name] = _body(client, vdir / files[name])
        line_bodies: dict[int, int] = {}
        lines = _line_files(track, vdir) if self.profile.paint.enabled else {
            j: plain / f"line_{j}.obj" for j in range(track.n_lanes + 1)}
        for j, obj in lines.items():
            b = _body(client, obj)
            bodies[f"line_{j}"] = b
            line_bodies[b] = j
        return bodies, line_bodies


__all__ = ["SceneryLoader", "build_variant", "variant_contrast", "variant_dir", "PAINT_LIFT_M"]
