"""Seeded domain randomisation for collection: per work unit (asphalt tone, paint width and wear) and per
frame (light direction/colour/intensities, camera mount jitter). Every draw comes from a Generator seeded
from the run seed, and what was drawn is recorded in each frame record.

These ranges are the ``[randomization]`` section of a scene profile (:mod:`bulletdrive.scene`;
``SceneProfile.randomization``); ``--no-randomize`` turns that section off. The scene draws them through
:class:`bulletdrive.scene.session.SceneUnit`, which keeps the plain scene's streams exactly as here."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from bulletdrive.sim.camera import Camera
from bulletdrive.sim.render import Lighting


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges of the randomisation (uniform draws unless stated). ``enabled=False`` draws nothing: the track's
    own colours and paint width, the default light and the nominal camera (e.g. for evaluation data)."""

    enabled: bool = True
    """Randomise at all."""
    asphalt_tone: tuple[float, float] = (0.65, 1.15)
    """Multiplier on the road and ground colour (per unit)."""
    paint_widths_m: tuple[float, ...] = (0.12, 0.15, 0.2)
    """Paint line widths to choose from (per unit; a few fixed values so track meshes stay cached) [m]."""
    paint_brightness: tuple[float, float] = (0.6, 1.0)
    """Paint wear: multiplier on the paint colour (per unit)."""
    paint_yellow: tuple[float, float] = (0.0, 0.15)
    """Paint wear: how much the blue channel is reduced (yellowed paint) (per unit)."""
    light_elevation_deg: tuple[float, float] = (25.0, 85.0)
    """Sun elevation above the horizon [deg] (azimuth uniform over the circle)."""
    light_tint: float = 0.12
    """Each light colour channel is 1 - U(0, tint)."""
    ambient: tuple[float, float] = (0.45, 0.75)
    diffuse: tuple[float, float] = (0.2, 0.45)
    specular: tuple[float, float] = (0.0, 0.1)
    mount_jitter_m: float = 0.03
    """Camera mount position jitter (x, y, z), uniform +- [m] (per frame)."""
    mount_jitter_rad: float = math.radians(0.8)
    """Camera pitch/yaw jitter, uniform +- [rad] (roll: half of it) (per frame)."""

    def draw_unit(self, rng: np.random.Generator, track: Any) -> UnitRandomization:
        if not self.enabled:
            return UnitRandomization(1.0, float(track.spec.line_width_m), 1.0, 0.0)
        width = float(self.paint_widths_m[int(rng.integers(len(self.paint_widths_m)))])
        return UnitRandomization(
            asphalt_tone=float(rng.uniform(*self.asphalt_tone)),
            paint_width_m=width,
            paint_brightness=float(rng.uniform(*self.paint_brightness)),
            paint_yellow=float(rng.uniform(*self.paint_yellow)),
        )

    def draw_frame(self, rng: np.random.Generator, camera: Camera) -> FrameRandomization:
        if not self.enabled:
            return FrameRandomization(lighting=Lighting(), camera=camera)
        az = rng.uniform(0.0, 2 * math.pi)
        el = math.radians(rng.uniform(*self.light_elevation_deg))
        direction = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        color = tuple(float(1.0 - rng.uniform(0.0, self.light_tint)) for _ in range(3))
        light = Lighting(
            direction=tuple(round(float(v), 9) for v in direction),
            color=color,
            ambient=float(rng.uniform(*self.ambient)),
            diffuse=float(rng.uniform(*self.diffuse)),
            specular=float(rng.uniform(*self.specular)),
        )
        j, a = self.mount_jitter_m, self.mount_jitter_rad
        m = camera.mount
        d = rng.uniform(-1.0, 1.0, size=6)
        mount = dataclasses.replace(
            m,
            x_m=m.x_m + j * d[0],
            y_m=m.y_m + j * d[1],
            z_m=m.z_m + j * d[2],
            pitch_rad=m.pitch_rad + a * d[3],
            yaw_rad=m.yaw_rad + a * d[4],
            roll_rad=m.roll_rad + 0.5 * a * d[5],
        )
        return FrameRandomization(lighting=light, camera=camera.with_mount(mount))


@dataclass(frozen=True)
class UnitRandomization:
    """What one unit drew: applied to its World's bodies once."""

    asphalt_tone: float
    paint_width_m: float
    paint_brightness: float
    paint_yellow: float

    def track_for(self, track: Any) -> Any:
        """The track with this unit's paint width (same geometry; its meshes are cached per width)."""
        if abs(track.spec.line_width_m - self.paint_width_m) < 1e-12:
            return track
        data = track.to_json()
        data["spec"] = {**data["spec"], "line_width_m": self.paint_width_m}
        return type(track).from_json(data)

    def with_contrast(self, road_luma: float, paint_luma: float, ratio: float) -> UnitRandomization:
        """This draw with the paint at least ``ratio`` times as bright as the road (``paint_luma`` x paint
        brightness >= ``ratio`` x ``road_luma`` x tone): the paint brightness raised, up to 1, then the
        tone lowered; unchanged where the draw already meets it."""
        need = ratio * road_luma * self.asphalt_tone
        if ratio <= 0 or paint_luma * self.paint_brightness >= need:
            return self
        b = min(1.0, need / paint_luma)
        return dataclasses.replace(self, paint_brightness=b,
                                   asphalt_tone=min(self.asphalt_tone, paint_luma * b / (ratio * road_luma)))

    def apply(self, world: Any) -> None:
        """Tone the road/ground bodies and wear the paint bodies of ``world`` (multiplies their colours)."""
        c = world.client
        line_bodies = set(int(b) for b in world.line_bodies)
        vehicle_bodies = {int(v.body_id) for v in world.vehicles}
        b, y, t = self.paint_brightness, self.paint_yellow, self.asphalt_tone
        for i in range(p.getNumBodies(physicsClientId=c)):
            body = p.getBodyUniqueId(i, physicsClientId=c)
            if body in vehicle_bodies:
                continue
            gain = (b, b, b * (1.0 - y)) if body in line_bodies else (t, t, t)
            for shape in p.getVisualShapeData(body, physicsClientId=c):
                link, rgba = shape[1], shape[7]
                new = [min(1.0, rgba[k] * gain[k]) for k in range(3)] + [rgba[3]]
                p.changeVisualShape(body, link, rgbaColor=new, physicsClientId=c)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class FrameRandomization:
    """What one frame drew."""

    lighting: Lighting
    camera: Camera

    def to_dict(self) -> dict[str, Any]:
        return {"lighting": self.lighting.to_dict()}
