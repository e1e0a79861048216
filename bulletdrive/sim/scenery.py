"""Track scenery in a PyBullet client: the road, the ground and one body per lane line, from the track
package's mesh cache (OBJ + procedural PNG textures). Scenery bodies are visual only (cars are placed
kinematically and never rest on the road), so they cost nothing in contact queries."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pybullet as p

from bulletdrive.track.mesh import mesh_files

if TYPE_CHECKING:  # pragma: no cover
    from bulletdrive.track import Track

_TEXTURES = {"road": "asphalt.png", "ground": "ground.png"}
_PAINT = "paint.png"


def _visual_body(client: int, obj: Path, texture: Path | None, textures: dict[Path, int]) -> int:
    shape = p.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=[1.0, 1.0, 1.0],
                                rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=client)
    body = p.createMultiBody(0.0, -1, shape, [0.0, 0.0, 0.0], physicsClientId=client)
    if texture is not None and texture.is_file():
        if texture not in textures:
            textures[texture] = p.loadTexture(str(texture), physicsClientId=client)
        p.changeVisualShape(body, -1, textureUniqueId=textures[texture], physicsClientId=client)
    return body


def load_scenery(client: int, track: Track) -> tuple[dict[str, int], dict[int, int]]:
    """Create the scenery bodies of ``track`` in ``client``.

    Returns (bodies by name: "road", "ground", "line_<j>"; line_bodies: body id -> lane line index j)."""
    files = mesh_files(track)
    textures: dict[Path, int] = {}
    bodies: dict[str, int] = {}
    line_bodies: dict[int, int] = {}
    for name in ("ground", "road"):
        obj = files[name]
        bodies[name] = _visual_body(client, obj, obj.parent / _TEXTURES[name], textures)
    for j in range(track.n_lanes + 1):
        name = f"line_{j}"
        obj = files[name]
        body = _visual_body(client, obj, obj.parent / _PAINT, textures)
        bodies[name] = body
        line_bodies[body] = j
    return bodies, line_bodies
