"""Track scenery in a PyBullet client: the road, the ground and one body per lane line, from the track
package's mesh cache (OBJ + procedural PNG textures). Scenery bodies are visual only (cars are placed
kinematically and never rest on the road), so they cost nothing in contact queries. Textures come from the
OBJ's .mtl (``map_Kd``), which both renderers load by themselves; explicit ``loadTexture`` +
``changeVisualShape`` calls are avoided because PyBullet's EGL renderer then paints every mesh with the last
texture loaded."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pybullet as p

from bulletdrive.track.mesh import mesh_files

if TYPE_CHECKING:  # pragma: no cover
    from bulletdrive.track import Track


def _visual_body(client: int, obj: Path) -> int:
    shape = p.createVisualShape(
        p.GEOM_MESH,
        fileName=str(obj),
        meshScale=[1.0, 1.0, 1.0],
        rgbaColor=[1.0, 1.0, 1.0, 1.0],
        physicsClientId=client,
    )
    return p.createMultiBody(0.0, -1, shape, [0.0, 0.0, 0.0], physicsClientId=client)


def load_scenery(client: int, track: Track) -> tuple[dict[str, int], dict[int, int]]:
    """Create the scenery bodies of ``track`` in ``client``.

    Returns (bodies by name: "road", "ground", "line_<j>" and "line_<j>_yellow"; line_bodies: body id -> lane
    line index j, white and yellow paint alike)."""
    from bulletdrive.track.mesh import line_of_mesh

    files = mesh_files(track)
    bodies: dict[str, int] = {}
    line_bodies: dict[int, int] = {}
    for name in ("ground", "road"):
        bodies[name] = _visual_body(client, files[name])
    for name in sorted((k for k in files if k.startswith("line_")), key=lambda k: (line_of_mesh(k), k)):
        body = _visual_body(client, files[name])
        bodies[name] = body
        line_bodies[body] = line_of_mesh(name)
    return bodies, line_bodies
