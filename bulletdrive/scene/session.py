"""One scene in use: what a work unit (or a drive) draws from a :class:`SceneProfile` and how it dresses a
World and finishes each render.

Seeding: :meth:`SceneUnit.draw` takes the unit's domain-randomisation SeedSequence and spawns from it, in
order, the per-unit randomisation stream, the per-frame one (both exactly as before the scene existed, so the
plain scene's datasets keep their bytes) and one stream for everything the scene adds. Nothing depends on the
process or the worker count."""
from __future__ import annotations

import colorsys
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletdrive.data.randomize import FrameRandomization, UnitRandomization
from bulletdrive.scene.effects import FrameFx, UnitLook, apply_look
from bulletdrive.scene.profile import SceneProfile
from bulletdrive.sim.camera import Camera


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    """Uniform draw from a range; a zero-width range draws nothing (keeps streams of off-ranges stable)."""
    return float(r[0]) if r[0] == r[1] else float(rng.uniform(r[0], r[1]))


def _draw_camera(rng: np.random.Generator, prof: SceneProfile, nominal: Camera) -> Camera:
    c = prof.camera
    if c == type(c)():
        return nominal
    m = nominal.mount
    mount = dataclasses.replace(m, z_m=_u(rng, c.height_m), pitch_rad=math.radians(_u(rng, c.pitch_deg)),
                                roll_rad=math.radians(_u(rng, c.roll_deg)))
    fov = _u(rng, c.fov_y_deg)
    if c.fov_y_deg[0] == c.fov_y_deg[1] == 60.0:  # the default range: keep the base camera's intrinsics
        return nominal.with_mount(mount)
    f = 0.5 * nominal.height / math.tan(math.radians(fov) / 2)
    # the base camera's principal point, aspect and distortion stay; the focal length follows the drawn fov
    return dataclasses.replace(nominal, fov_y_deg=fov, fx=f * nominal.fx / nominal.fy, fy=f, mount=mount)


def _draw_look(rng: np.random.Generator, prof: SceneProfile, width: int) -> UnitLook | None:
    lr, fx = prof.light, prof.effects
    if not (lr.enabled or fx.enabled):
        return None
    top = np.array([70.0, 120.0, 200.0]) * rng.uniform(0.7, 1.15) + rng.uniform(-15, 15, 3)
    horizon = np.array([200.0, 210.0, 220.0]) * rng.uniform(0.8, 1.1) + rng.uniform(-10, 10, 3)
    if rng.random() < 0.25:  # overcast
        grey = float(rng.uniform(150, 225))
        top = horizon = np.array([grey, grey, grey + 5])
    backdrop: tuple = ()
    if lr.enabled and rng.random() < lr.backdrop_p:
        backdrop = tuple((float(rng.uniform(0.003, 0.02)), float(k), float(rng.uniform(0, 2 * math.pi)))
                         for k in rng.choice([1, 2, 3, 5, 8, 13, 21, 34], size=5, replace=False))
    hue = float(rng.uniform(0.15, 0.35))
    bd = np.array(colorsys.hsv_to_rgb(hue, rng.uniform(0.2, 0.5), rng.uniform(0.25, 0.55))) * 255
    hood = _u(rng, fx.hood_rows) if fx.enabled and rng.random() < fx.hood_p else 0.0
    wb = 1.0 + rng.uniform(-lr.white_balance, lr.white_balance, 3) if lr.enabled else np.ones(3)
    return UnitLook(
        sky_top=tuple(np.clip(top, 0, 255).tolist()), sky_horizon=tuple(np.clip(horizon, 0, 255).tolist()),
        backdrop=backdrop, backdrop_color=tuple(bd.tolist()),
        shadows=bool(lr.enabled and rng.random() < lr.shadows_p),
        shadow_strength=_u(rng, lr.shadow_strength), shadow_seed=int(rng.integers(2**31)),
        exposure=_u(rng, lr.exposure) if lr.enabled else 1.0, white_balance=tuple(float(x) for x in wb),
        haze=_u(rng, lr.haze) if lr.enabled else 0.0, hood_rows=hood,
        hood_color=tuple((rng.uniform(10, 120) * np.ones(3) + rng.uniform(-10, 10, 3)).tolist()),
    )


@dataclass
class SceneUnit:
    """The draws of one unit (or one drive) and the state of its per-frame streams."""

    profile: SceneProfile
    variant: int
    camera: Camera
    """The unit's camera (the nominal one unless the profile's camera section varies it)."""
    unit_dr: UnitRandomization
    look: UnitLook | None
    agent_colors: tuple[tuple[float, float, float, float], ...]
    frame_rng: np.random.Generator
    fx_rng: np.random.Generator
    agent_shapes: tuple[tuple[float, float, float], ...] = ()
    """Agent body (length, width, height) [m] in spawn order (vans, trucks); empty: the default car."""

    @classmethod
    def draw(cls, profile: SceneProfile, dr_ss: np.random.SeedSequence, track: Any, nominal: Camera,
             vary_camera: bool = True) -> SceneUnit:
        """Draw a unit from ``profile`` (``vary_camera=False``: keep ``nominal``, e.g. for a drive whose
        perception is calibrated to it)."""
        unit_ss, frame_ss = dr_ss.spawn(2)
        unit_dr = profile.randomization.draw_unit(np.random.default_rng(unit_ss), track)
        frame_rng = np.random.default_rng(frame_ss)
        if profile.is_plain:
            return cls(profile, 0, nominal, unit_dr, None, (), frame_rng, np.random.default_rng(0))
        scene_ss, fx_ss = dr_ss.spawn(2)
        rng = np.random.default_rng(scene_ss)
        variant = int(rng.integers(profile.variants))
        camera = _draw_camera(rng, profile, nominal) if vary_camera else nominal
        look = _draw_look(rng, profile, nominal.width)
        colors: tuple = ()
        if profile.traffic.enabled:
            colors = tuple(
                tuple(colorsys.hsv_to_rgb(float(rng.random()), float(rng.uniform(0, 0.9)),
                                          float(rng.uniform(0.15, 0.95)))) + (1.0,)
                if rng.random() < profile.traffic.random_colors_p else ()
                for _ in range(32))
        shapes: tuple = ()
        if profile.traffic.enabled:
            t = profile.traffic
            out = []
            for _ in range(16):
                x = rng.random()
                if x < t.truck_p:
                    out.append((float(rng.uniform(9.0, 16.0)), 2.5, float(rng.uniform(3.2, 4.0))))
                elif x < t.truck_p + t.van_p:
                    k = float(rng.uniform(0.9, 1.1))
                    out.append((5.2 * k, 2.0, 2.3 * k))
                else:
                    out.append((float(rng.uniform(4.0, 5.0)), float(rng.uniform(1.7, 1.9)),
                                float(rng.uniform(1.35, 1.6))))
            shapes = tuple(out)
        return cls(profile, variant, camera, unit_dr, look, colors, frame_rng, np.random.default_rng(fx_ss),
                   shapes)

    @classmethod
    def for_drive(cls, profile: SceneProfile, seed: int, track: Any, camera: Camera) -> SceneUnit:
        """The scene of a closed-loop drive: drawn from ``seed`` with the drive's own camera (perception is
        calibrated to it). The plain scene draws nothing (the drive's bytes and figures stay as before)."""
        if profile.is_plain:
            return cls(profile.without_randomization(), 0, camera,
                       profile.without_randomization().randomization.draw_unit(np.random.default_rng(0), track),
                       None, (), np.random.default_rng(0), np.random.default_rng(0))
        return cls.draw(profile, np.random.SeedSequence([int(seed), 9173]), track, camera, vary_camera=False)

    def drive_lighting(self) -> Any:
        """One light for a whole drive: the default light on the plain scene, else one domain-randomisation
        draw (the mount jitter of that draw is not used)."""
        from bulletdrive.sim.render import Lighting

        if self.look is None:
            return Lighting()
        return self.profile.randomization.draw_frame(self.frame_rng, self.camera).lighting

    def draw_fx(self) -> FrameFx:
        """The next frame's camera effects (none on the plain scene)."""
        return self._draw_fx()

    # ------------------------------------------------------------------ world
    def track_for(self, track: Any) -> Any:
        """The track with the unit's paint width."""
        return self.unit_dr.track_for(track)

    def world_config(self, base: Any) -> Any:
        """``base`` (a WorldConfig) with this unit's scenery loader when the profile builds scenery."""
        if self.agent_shapes:
            base = dataclasses.replace(base, agent_shapes=self.agent_shapes)
        if not self.profile.builds_scenery:
            return base
        from bulletdrive.scene.scenery import SceneryLoader

        return dataclasses.replace(base, scenery_loader=SceneryLoader(self.profile, self.variant))

    def dress(self, world: Any) -> None:
        """Apply the unit's colours to ``world``: road/paint tones (domain randomisation, first bounded by the
        profile's ``paint.min_contrast`` for the variant's textures; ``unit_dr`` then holds what was applied)
        and agent paint."""
        if self.profile.paint.min_contrast > 0 and self.profile.builds_scenery:
            from bulletdrive.scene.scenery import variant_contrast

            lumas = variant_contrast(world.track, self.profile, self.variant)
            if lumas is not None:
                self.unit_dr = self.unit_dr.with_contrast(*lumas, self.profile.paint.min_contrast)
        self.unit_dr.apply(world)
        if self.agent_colors:
            import pybullet as p

            for k, v in enumerate(world.agents):
                c = self.agent_colors[k % len(self.agent_colors)]
                if c:
                    p.changeVisualShape(v.body_id, -1, rgbaColor=list(c), physicsClientId=world.client)

    # ------------------------------------------------------------------ frames
    def draw_frame(self) -> tuple[FrameRandomization, FrameFx]:
        """Per-frame light/mount draws (domain randomisation around the unit camera) and camera effects."""
        fr = self.profile.randomization.draw_frame(self.frame_rng, self.camera)
        return fr, self._draw_fx()

    def _draw_fx(self) -> FrameFx:
        e = self.profile.effects
        if not e.enabled:
            return FrameFx()
        r = self.fx_rng
        return FrameFx(noise_std=_u(r, e.noise_std), motion_blur_px=_u(r, e.motion_blur_px),
                       defocus_px=_u(r, e.defocus_px), vignetting=_u(r, e.vignetting),
                       jpeg_quality=int(round(_u(r, e.jpeg_quality))) if r.random() < e.jpeg_p else 0,
                       seed=int(r.integers(2**31)))

    def needs_depth(self) -> bool:
        return self.look is not None

    def finish(self, res: Any, world: Any, host: Any, camera: Camera, T_world_vehicle: np.ndarray,
               fx: FrameFx) -> Any:
        """The render ``res`` (a RenderResult with depth) with the unit's look and ``fx`` applied; the
        segmentation's hood pixels become -1 so labels exclude them. Plain scenes return ``res`` unchanged."""
        if self.look is None:
            return res
        cars = []
        if self.look.shadows:
            X = world.state_array()
            for v in world.vehicles:
                if v is host:
                    continue
                cars.append((float(X[v.index, 0]), float(X[v.index, 1]), float(X[v.index, 2]),
                             float(v.params.length_m), float(v.params.width_m)))
        rgb, seg = apply_look(res.rgb, res.depth, res.seg, camera, T_world_vehicle, self.look, fx, cars)
        return dataclasses.replace(res, rgb=rgb, seg=seg)

    def to_dict(self) -> dict[str, Any]:
        """What the unit drew (recorded per frame)."""
        if self.profile.is_plain:
            return {}
        d: dict[str, Any] = {"scene": self.profile.name}
        d["variant"] = self.variant
        d["camera"] = {"fov_y_deg": self.camera.fov_y_deg, "K": self.camera.K.tolist()}
        if self.look is not None:
            d["look"] = {"shadows": self.look.shadows, "exposure": self.look.exposure, "haze": self.look.haze,
                         "hood_rows": self.look.hood_rows}
        return d
