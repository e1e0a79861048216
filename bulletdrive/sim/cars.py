"""Procedural car bodies for PyBullet: a painted body (lower box + tapered cabin) and a dark part (glasshouse
band and four wheels) as a fixed child link, plus a box collision shape.

Geometry is in the vehicle frame (ISO 8855: x forward, y left, z up, origin at the CG on the ground). Visual
shapes are created once per colour and per physics client by :class:`CarFactory` and shared by every car of
that colour. Meshes have flat-shaded faces (each face has its own vertices and normal). They are written as
OBJ files (a small cache keyed by the car dimensions) because PyBullet's EGL renderer cannot draw meshes given
as in-memory vertices; the colour is the shape's ``rgbaColor`` (no material, no texture).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from bulletdrive.io import atomic_write_text
from bulletdrive.track.mesh import cache_root
from bulletdrive.types import VehicleParams

CAR_MESH_VERSION = 1

Color = tuple[float, float, float, float]

CAR_COLORS: tuple[Color, ...] = (
    (0.80, 0.10, 0.10, 1.0),  # red
    (0.10, 0.25, 0.75, 1.0),  # blue
    (0.92, 0.92, 0.90, 1.0),  # white
    (0.95, 0.75, 0.10, 1.0),  # yellow
    (0.15, 0.55, 0.20, 1.0),  # green
    (0.55, 0.55, 0.58, 1.0),  # silver
    (0.45, 0.20, 0.55, 1.0),  # purple
    (0.90, 0.45, 0.10, 1.0),  # orange
)
"""Agent paint colours (RGBA in [0, 1]); agents cycle through these in spawn order."""

HOST_COLOR: Color = (0.2, 0.2, 0.22, 1.0)
DARK: Color = (0.06, 0.06, 0.07, 1.0)
GROUND_CLEARANCE_M = 0.18
"""Height of the body's underside above the ground [m]."""

# Faces of a hexahedron given as 8 corners ordered (x-, y-, z-), (x+, y-, z-), (x+, y+, z-), (x-, y+, z-),
# then the same four at the top; each face lists its corners counter-clockwise seen from outside.
_HEX_FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))


@dataclass
class Mesh:
    """Triangle mesh with per-face vertices (flat shading)."""

    vertices: list[list[float]]
    normals: list[list[float]]
    indices: list[int]

    @classmethod
    def empty(cls) -> Mesh:
        return cls([], [], [])

    def add_hexahedron(self, corners: np.ndarray) -> None:
        """Append a convex hexahedron from its 8 corners (order as in ``_HEX_FACES``)."""
        for face in _HEX_FACES:
            q = corners[list(face)]
            n = np.cross(q[1] - q[0], q[2] - q[0])
            norm = np.linalg.norm(n)
            if norm < 1e-12:
                continue
            n = n / norm
            base = len(self.vertices)
            self.vertices.extend(q.tolist())
            self.normals.extend([n.tolist()] * 4)
            self.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3])

    def add_box(self, center: tuple[float, float, float], half: tuple[float, float, float]) -> None:
        cx, cy, cz = center
        hx, hy, hz = half
        self.add_hexahedron(
            _prism(cx - hx, cx + hx, cx - hx, cx + hx, cy - hy, cy + hy, cy - hy, cy + hy, cz - hz, cz + hz)
        )

    def to_obj(self, name: str) -> str:
        """Wavefront OBJ text (positions and normals, no material), 5 decimals."""
        out = [f"# bulletdrive car mesh {name}", f"o {name}"]
        out += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in self.vertices]
        out += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in self.normals]
        idx = self.indices
        for i in range(0, len(idx), 3):
            a, b, c = idx[i] + 1, idx[i + 1] + 1, idx[i + 2] + 1
            out.append(f"f {a}//{a} {b}//{b} {c}//{c}")
        return "\n".join(out) + "\n"


def _prism(
    x0b: float,
    x1b: float,
    x0t: float,
    x1t: float,
    y0b: float,
    y1b: float,
    y0t: float,
    y1t: float,
    z0: float,
    z1: float,
) -> np.ndarray:
    """8 corners of a tapered box: bottom x in [x0b, x1b], y in [y0b, y1b] at z0; top likewise at z1."""
    return np.array(
        [
            [x0b, y0b, z0],
            [x1b, y0b, z0],
            [x1b, y1b, z0],
            [x0b, y1b, z0],
            [x0t, y0t, z1],
            [x1t, y0t, z1],
            [x1t, y1t, z1],
            [x0t, y1t, z1],
        ],
        dtype=float,
    )


def car_mesh_files(params: VehicleParams, root: Path | None = None) -> tuple[Path, Path]:
    """(painted, dark) OBJ files of a car of these dimensions, written once into the cache
    (``<cache_root>/cars/<hash>/``; atomic writes, so concurrent processes are safe)."""
    dims = (params.length_m, params.width_m, params.height_m, params.lf_m, params.lr_m)
    key = hashlib.sha256(f"car-v{CAR_MESH_VERSION} {dims!r}".encode()).hexdigest()[:16]
    folder = (cache_root() if root is None else root) / "cars" / key
    paint_path, dark_path = folder / "paint.obj", folder / "dark.obj"
    if not (paint_path.is_file() and dark_path.is_file()):
        folder.mkdir(parents=True, exist_ok=True)
        paint, dark = car_meshes(params)
        atomic_write_text(paint_path, paint.to_obj("paint"))
        atomic_write_text(dark_path, dark.to_obj("dark"))
    return paint_path, dark_path


def body_center_x(params: VehicleParams) -> float:
    """x of the body's geometric centre in the vehicle frame (half way between the axles) [m]."""
    return 0.5 * (params.lf_m - params.lr_m)


def car_meshes(params: VehicleParams) -> tuple[Mesh, Mesh]:
    """(painted, dark) meshes of a car of the given dimensions."""
    L, W, H = params.length_m, params.width_m, params.height_m
    xc = body_center_x(params)
    z_belt = GROUND_CLEARANCE_M + 0.45 * (H - GROUND_CLEARANCE_M)
    paint = Mesh.empty()
    # Lower body with slightly chamfered nose and tail.
    paint.add_hexahedron(
        _prism(
            xc - 0.5 * L + 0.05,
            xc + 0.5 * L - 0.05,
            xc - 0.5 * L,
            xc + 0.5 * L,
            -0.5 * W + 0.03,
            0.5 * W - 0.03,
            -0.5 * W,
            0.5 * W,
            GROUND_CLEARANCE_M,
            z_belt,
        )
    )
    # Cabin: tapered towards the roof, set back from the nose.
    cab = (xc - 0.36 * L, xc + 0.16 * L, xc - 0.28 * L, xc + 0.02 * L)
    paint.add_hexahedron(
        _prism(cab[0], cab[1], cab[2], cab[3], -0.46 * W, 0.46 * W, -0.40 * W, 0.40 * W, z_belt, H)
    )
    dark = Mesh.empty()
    # Glasshouse band slightly proud of the cabin so the roof keeps the paint colour.
    z_top = H - 0.12 * (H - z_belt)
    f = (z_top - z_belt) / (H - z_belt)
    e = 0.01
    dark.add_hexahedron(
        _prism(
            cab[0] - e,
            cab[1] + e,
            cab[0] + f * (cab[2] - cab[0]) - e,
            cab[1] + f * (cab[3] - cab[1]) + e,
            -0.46 * W - e,
            0.46 * W + e,
            -(0.46 - 0.06 * f) * W - e,
            (0.46 - 0.06 * f) * W + e,
            z_belt + 0.04,
            z_top,
        )
    )
    r = 0.32  # wheel radius [m]
    for x in (params.lf_m, -params.lr_m):
        for y in (-0.5 * W + 0.12, 0.5 * W - 0.12):
            dark.add_box((x, y, r), (r, 0.12 + e, r))
    return paint, dark


class CarFactory:
    """Creates car bodies in one PyBullet client, caching the visual shapes per colour and dimensions."""

    def __init__(self, client: int) -> None:
        self.client = client
        self._visuals: dict[tuple, int] = {}
        self._dark: dict[tuple, int] = {}
        self._invisible: int | None = None

    def _mesh_shape(self, obj: Path, color: Color) -> int:
        return p.createVisualShape(
            p.GEOM_MESH, fileName=str(obj), rgbaColor=list(color), physicsClientId=self.client
        )

    def _shapes(self, params: VehicleParams, color: Color) -> tuple[int, int]:
        dims = (params.length_m, params.width_m, params.height_m, params.lf_m, params.lr_m)
        key = dims + tuple(color)
        if key not in self._visuals:
            paint, dark = car_mesh_files(params)
            self._visuals[key] = self._mesh_shape(paint, color)
            if dims not in self._dark:
                self._dark[dims] = self._mesh_shape(dark, DARK)
        return self._visuals[key], self._dark[dims]

    def _invisible_shape(self) -> int:
        # A body without any visual shape is drawn from its collision shape by both renderers, so an
        # "invisible" car gets a 1 mm transparent sphere 1 m under the road instead.
        if self._invisible is None:
            self._invisible = p.createVisualShape(
                p.GEOM_SPHERE,
                radius=1e-3,
                rgbaColor=[0, 0, 0, 0],
                visualFramePosition=[0, 0, -1.0],
                physicsClientId=self.client,
            )
        return self._invisible

    def create(
        self,
        params: VehicleParams,
        color: Color,
        visible: bool = True,
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    ) -> int:
        """Create one static (mass 0, kinematically placed) car body; returns its PyBullet body id."""
        hz = 0.5 * (params.height_m - GROUND_CLEARANCE_M)
        col = p.createCollisionShape(
            p.GEOM_BOX,
            halfExtents=[0.5 * params.length_m, 0.5 * params.width_m, hz],
            collisionFramePosition=[body_center_x(params), 0.0, GROUND_CLEARANCE_M + hz],
            physicsClientId=self.client,
        )
        if not visible:
            return p.createMultiBody(
                0.0,
                col,
                self._invisible_shape(),
                list(position),
                list(orientation),
                physicsClientId=self.client,
            )
        vis, dark = self._shapes(params, color)
        return p.createMultiBody(
            0.0,
            col,
            vis,
            list(position),
            list(orientation),
            linkMasses=[0.0],
            linkCollisionShapeIndices=[-1],
            linkVisualShapeIndices=[dark],
            linkPositions=[[0.0, 0.0, 0.0]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0],
            linkJointTypes=[p.JOINT_FIXED],
            linkJointAxis=[[0.0, 0.0, 1.0]],
            physicsClientId=self.client,
        )
