"""Scene profiles: the ranges a scene is drawn from, as frozen dataclasses read strictly from TOML
(:mod:`bulletdrive.config`). Two presets: ``plain`` (the original scene: track textures, grass, grey sky; the
per-unit/per-frame domain randomisation of :mod:`bulletdrive.data.randomize`) and ``realistic`` (every
section on). A profile file holds any subset of the sections below; missing keys keep the plain defaults
(so a file that only says ``[road] enabled = true`` is the plain scene plus the realistic road)."""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from bulletdrive.config import from_dict, load_toml, to_dict
from bulletdrive.data.randomize import DomainRandomization
from bulletdrive.errors import BadInput

Range = tuple[float, float]


def _check_range(name: str, r: Range, lo: float | None = None, hi: float | None = None) -> None:
    if not r[0] <= r[1]:
        raise ValueError(f"{name}: expected [low, high] with low <= high, got {list(r)}")
    if lo is not None and r[0] < lo:
        raise ValueError(f"{name}: expected values >= {lo:g}, got {list(r)}")
    if hi is not None and r[1] > hi:
        raise ValueError(f"{name}: expected values <= {hi:g}, got {list(r)}")


def _check_p(name: str, v: float) -> None:
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name}: expected a probability in [0, 1], got {v!r}")


def _validate(obj: object) -> None:
    """Ranges (2-tuples of floats) must be ordered; fields ending in ``_p`` are probabilities."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if f.name.endswith("_p"):
            _check_p(f.name, v)
        elif isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, float) for x in v):
            _check_range(f.name, v, lo=0.0 if f.name not in ("roll_deg", "pitch_deg") else None)


@dataclass(frozen=True)
class CameraRanges:
    """Per-unit camera intrinsics and mount (drawn uniformly; a zero-width range draws nothing): one network
    for many cameras. Per-frame mount jitter stays in ``randomization``."""

    fov_y_deg: Range = (60.0, 60.0)
    """Vertical field of view [deg]."""
    height_m: Range = (1.3, 1.3)
    """Mount height above the ground [m]."""
    pitch_deg: Range = (5.0, 5.0)
    """Mount pitch, positive down [deg]."""
    roll_deg: Range = (0.0, 0.0)
    """Mount roll [deg]."""

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class RoadRanges:
    """Road surface (per scenery variant)."""

    enabled: bool = False
    concrete_p: float = 0.4
    """Probability of a concrete road (else asphalt)."""
    tone: Range = (0.75, 1.25)
    """Material brightness gain."""
    segment_sd: Range = (0.02, 0.12)
    """Relative brightness change between resurfaced segments / slabs."""
    cracks: Range = (0.0, 1.0)
    """Crack density."""
    patches: Range = (0.0, 1.0)
    """Repair patch density."""
    tar_seams_p: float = 0.5
    """Probability of dark sealed seams along the lane joints."""
    tyre: Range = (0.0, 0.25)
    """Wheel-track darkening."""
    shoulder_concrete_p: float = 0.25
    """Shoulder material: light concrete with this probability ..."""
    shoulder_asphalt_p: float = 0.25
    """... darker asphalt with this one, else the road's own material a little lighter."""
    tile_m: float = 40.0
    """Length of road one texture covers [m]."""

    def __post_init__(self) -> None:
        _validate(self)
        if not 4.0 <= self.tile_m <= 200.0:
            raise ValueError(f"tile_m: expected 4-200 m, got {self.tile_m}")


@dataclass(frozen=True)
class PaintRanges:
    """Lane paint (per scenery variant; widths and wear multipliers stay in ``randomization``)."""

    enabled: bool = False
    yellow_left_p: float = 0.35
    """Probability that the leftmost (median) edge line is yellow."""
    wear: Range = (0.0, 0.7)
    """Paint wear (0 fresh, 1 patchy down to the asphalt)."""
    dots_p: float = 0.35
    """Probability that the dashed lane separators are Botts' dots instead (raised 10 cm markers every
    1.22 m, as on many Californian highways; labelled like paint)."""
    min_contrast: float = 1.3
    """With the road drawn too: the white paint's mean luma at least this multiple of the travel lanes'
    under the unit's tones (its paint brightness raised, up to 1, then its road tone lowered), so labelled
    paint is paint a camera can see (white paint on pale concrete at low brightness was darker than the
    road); 0 turns the bound off."""

    def __post_init__(self) -> None:
        _validate(self)
        if self.min_contrast != 0 and not 1.0 <= self.min_contrast <= 3.0:
            raise ValueError(f"min_contrast: expected 0 or 1-3, got {self.min_contrast}")


@dataclass(frozen=True)
class RoadsideRanges:
    """Roadside distractors (per scenery variant and side)."""

    enabled: bool = False
    verge_m: Range = (1.0, 4.0)
    """Width of the gravel/dirt/grass strip beyond the road edge [m]."""
    barrier_p: float = 0.45
    """Concrete (jersey) barrier / median wall."""
    guardrail_p: float = 0.35
    """Steel guard rail on posts (when no barrier)."""
    curb_p: float = 0.2
    """Curb at the road edge."""
    poles_p: float = 0.6
    """Light poles."""
    signs_p: float = 0.5
    """Road signs on posts."""
    gantry_p: float = 0.3
    """Sign gantries over the road (one every ~250 m)."""
    trees: Range = (0.0, 1.0)
    """Tree density."""

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class LightRanges:
    """Image-level light (per unit, applied after the render): shadows, exposure, white balance, haze, sky."""

    enabled: bool = False
    shadows_p: float = 0.6
    """Probability of cast shadows (trees, barriers, gantries, cars) in a unit."""
    shadow_strength: Range = (0.3, 0.6)
    """Darkening in a shadow (1 - sunlit/shadowed)."""
    exposure: Range = (0.75, 1.3)
    """Exposure gain."""
    white_balance: float = 0.08
    """Per-channel gain 1 +- this."""
    haze: Range = (0.0, 0.5)
    """Haze: share of the sky colour at 150 m."""
    backdrop_p: float = 0.8
    """Hills / tree line silhouette on the horizon."""

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class TrafficRanges:
    """Traffic looks (per unit)."""

    enabled: bool = False
    random_colors_p: float = 0.8
    """Probability that each agent gets a random paint colour (else the palette)."""
    van_p: float = 0.15
    """Share of vans (5.2 x 2.0 x 2.3 m, +-10 %) ..."""
    truck_p: float = 0.15
    """... and of trucks (9-16 x 2.5 x 3.2-4.0 m) among the agents; the rest are cars (4.0-5.0 m long)."""

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class EffectRanges:
    """Camera effects (per frame, after the render; labels unchanged except under the hood)."""

    enabled: bool = False
    noise_std: Range = (0.0, 6.0)
    """Sensor noise standard deviation [grey levels]."""
    motion_blur_px: Range = (0.0, 4.0)
    """Vertical motion-blur length [px at 640x480]."""
    defocus_px: Range = (0.0, 1.2)
    """Gaussian defocus sigma [px at 640x480]."""
    vignetting: Range = (0.0, 0.35)
    """Corner darkening."""
    jpeg_p: float = 0.5
    """Probability of a JPEG round trip ..."""
    jpeg_quality: Range = (35.0, 90.0)
    """... at this quality."""
    hood_p: float = 0.25
    """Probability (per unit) of a car hood at the bottom of the image."""
    hood_rows: Range = (0.04, 0.12)
    """Hood height as a share of the image height."""

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class SceneProfile:
    """A scene: presets ``plain`` and ``realistic``, or a TOML file of these sections."""

    name: str = "plain"
    variants: int = 4
    """Scenery variants per track (textures + roadside layouts; built once, cached)."""
    randomization: DomainRandomization = field(default_factory=DomainRandomization)
    camera: CameraRanges = field(default_factory=CameraRanges)
    road: RoadRanges = field(default_factory=RoadRanges)
    paint: PaintRanges = field(default_factory=PaintRanges)
    roadside: RoadsideRanges = field(default_factory=RoadsideRanges)
    light: LightRanges = field(default_factory=LightRanges)
    traffic: TrafficRanges = field(default_factory=TrafficRanges)
    effects: EffectRanges = field(default_factory=EffectRanges)

    def __post_init__(self) -> None:
        if not 1 <= self.variants <= 64:
            raise ValueError(f"variants: expected 1-64, got {self.variants}")

    @property
    def builds_scenery(self) -> bool:
        """Whether the scene replaces the track's own road/ground/paint bodies."""
        return self.road.enabled or self.paint.enabled or self.roadside.enabled

    @property
    def is_plain(self) -> bool:
        """Nothing beyond the original scene and its domain randomisation."""
        return not (self.builds_scenery or self.light.enabled or self.traffic.enabled or self.effects.enabled
                    or self.camera != CameraRanges())

    def to_dict(self) -> dict:
        return to_dict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "scene") -> SceneProfile:
        return from_dict(cls, d, where)

    def scenery_digest(self) -> str:
        """Hash of what the cached scenery depends on (road, paint, roadside sections, variants)."""
        key = {"v": SCENERY_VERSION, "road": to_dict(self.road), "paint": to_dict(self.paint),
               "roadside": to_dict(self.roadside)}
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]

    def without_randomization(self) -> SceneProfile:
        """The same scene with the per-unit/per-frame domain randomisation off (``--no-randomize``)."""
        return dataclasses.replace(self, randomization=dataclasses.replace(self.randomization, enabled=False))


SCENERY_VERSION = 3  # bump when the scenery builder's output changes (invalidates caches)

PRESETS: dict[str, SceneProfile] = {
    "plain": SceneProfile(),
    "realistic": SceneProfile(
        name="realistic",
        camera=CameraRanges(fov_y_deg=(20.0, 62.0), height_m=(1.2, 1.8), pitch_deg=(-2.0, 7.0),
                            roll_deg=(-1.5, 1.5)),
        road=RoadRanges(enabled=True), paint=PaintRanges(enabled=True), roadside=RoadsideRanges(enabled=True),
        light=LightRanges(enabled=True), traffic=TrafficRanges(enabled=True), effects=EffectRanges(enabled=True),
    ),
}
SCENE_NAMES = tuple(PRESETS)


def load_scene(name_or_path: str | Path | SceneProfile | None) -> SceneProfile:
    """A preset name (``plain``, ``realistic``), a TOML profile path, or a profile (returned as is).

    A file may start from a preset with ``base = "realistic"``; its other keys override that preset's.
    Raises BadInput (one line) for an unknown name, a missing/invalid file or a bad value."""
    if name_or_path is None:
        return PRESETS["plain"]
    if isinstance(name_or_path, SceneProfile):
        return name_or_path
    text = str(name_or_path)
    if text in PRESETS:
        return PRESETS[text]
    if not text.endswith(".toml"):
        raise BadInput(f"--scene: expected {', '.join(SCENE_NAMES)} or a .toml profile, got {text!r}")
    data = load_toml(text)
    base = data.pop("base", "plain")
    if base not in PRESETS:
        raise BadInput(f"{text}: base: expected one of {', '.join(SCENE_NAMES)}, got {base!r}")
    merged = to_dict(PRESETS[base])
    for k, v in data.items():
        if isinstance(v, dict) and isinstance(merged.get(k), dict):
            merged[k] = {**merged[k], **v}
        else:
            merged[k] = v
    merged.setdefault("name", Path(text).stem)
    if "name" not in data:
        merged["name"] = Path(text).stem
    return from_dict(SceneProfile, merged, where=text)
