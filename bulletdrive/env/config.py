"""Configuration of the ``bulletdrive/LaneKeeping-v0`` environment: one frozen dataclass, checked field by
field when it is made (standard library only at import time)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from bulletdrive.errors import BadInput

OBSERVATIONS = ("exact", "estimate", "camera")
"""Observation modes: the exact lane state, the CNN-PP estimate, the camera image (each with the vehicle
state)."""
ACTIONS = ("steer", "steer_accel")
"""Action modes: road-wheel steering [rad]; or steering [rad] and longitudinal acceleration [m/s^2]."""
RENDERERS = ("auto", "egl", "tiny")
SPACE_FIELDS = ("observation", "action", "width", "height")
"""Fields that shape the observation or action space: fixed for the life of an environment."""


class EnvConfigError(BadInput, ValueError):
    """A bad :class:`LaneKeepingConfig` field: one line naming the field (``field`` holds its name)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"LaneKeepingConfig.{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class LaneKeepingConfig:
    """Everything an episode of ``bulletdrive/LaneKeeping-v0`` needs (SI units). Invalid values raise
    :class:`EnvConfigError` naming the field as soon as the config is made."""

    observation: str = "exact"
    """What the agent sees besides the vehicle state: "exact" (lane offset, heading error, curvature from the
    track geometry), "estimate" (the perception's estimate) or "camera" (the ego image, uint8 H x W x 3)."""
    action: str = "steer"
    """"steer": the road-wheel angle [rad], speed by the controller preset's longitudinal controller;
    "steer_accel": steering [rad] and acceleration [m/s^2]."""
    perception: str = "exact"
    """Perception behind the "estimate" observation and the longitudinal controller's path: "exact" (the exact
    lane path, no rendering), "oracle" (CNN-PP on ground-truth masks), "dsunet", "unet" or a checkpoint."""
    runtime: str = "fast"
    """Segmenter runtime of a CNN perception (as ``drive --runtime``)."""
    perception_config: str | None = None
    """Perception TOML file (None: the perception defaults)."""
    track: str = "track7"
    """Track preset or track.json path."""
    agents: int = 6
    """Agent cars."""
    lane: int | None = None
    """Host lane (0 = rightmost; None: the middle lane); departures are counted from it."""
    start_s_m: float = 0.0
    """Start arc length along the centerline [m]."""
    start_speed_mps: float = 15.0
    """Start speed [m/s]."""
    controller: str = "mpc"
    """Controller preset (name or TOML path): its control rate and longitudinal controller are used."""
    camera_hz: float = 10.0
    """Camera and perception rate [Hz]."""
    step_s: float | None = None
    """Simulated time per environment step [s], a whole number of 0.01 s physics steps; None: one camera
    period (0.1 s at 10 Hz)."""
    perception_latency_s: float = 0.05
    """Image capture to the estimate reaching the longitudinal controller [s]."""
    width: int = 640
    """Camera image width [px]."""
    height: int = 480
    """Camera image height [px]."""
    renderer: str = "auto"
    """Rendering back end: auto, egl or tiny."""
    blank_camera: tuple[tuple[float, float], ...] = ()
    """Simulated time intervals [t0, t1) with a black camera image [s]."""
    distance_m: float | None = None
    """Episode length along the centerline before truncation [m]; None: one lap."""
    max_steps: int | None = None
    """Steps before truncation (None: no limit)."""
    max_standstill_s: float = 20.0
    """Truncate after standing still this long [s]."""
    steer_rate_weight: float = 0.1
    """Reward weight of the squared steering-command rate, relative to the actuator's rate limit [-]."""
    jerk_weight: float = 0.05
    """Reward weight of the squared longitudinal jerk of the command, relative to 2 m/s^3 [-]."""
    departure_penalty: float = 10.0
    """Reward of a step that ends the episode by a lane departure or a collision, negated [-]."""

    def __post_init__(self) -> None:
        _check_types(self)
        for name, choices in (("observation", OBSERVATIONS), ("action", ACTIONS), ("renderer", RENDERERS)):
            if getattr(self, name) not in choices:
                got = getattr(self, name)
                raise EnvConfigError(name, f"expected one of {', '.join(choices)}, got {got!r}")
        for name in ("perception", "runtime", "track", "controller"):
            if not getattr(self, name):
                raise EnvConfigError(name, "expected a non-empty string")
        if self.observation == "estimate" and self.perception == "exact":
            raise EnvConfigError("perception", 'the "estimate" observation needs a perception model (oracle, '
                                 'dsunet, unet or a checkpoint), got "exact"')
        _check_ranges(self)

    def replace(self, **changes: Any) -> LaneKeepingConfig:
        """A copy with ``changes`` (checked like a new config; an unknown name is an error naming it)."""
        return from_mapping(changes, base=self)


def _check_types(cfg: LaneKeepingConfig) -> None:
    for f in dataclasses.fields(cfg):
        value, kind = getattr(cfg, f.name), str(f.type)
        optional = kind.endswith("| None")
        if value is None:
            if not optional:
                raise EnvConfigError(f.name, "must not be None")
            continue
        base = kind.removesuffix(" | None")
        if base == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif base == "float":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        elif base == "str":
            ok = isinstance(value, str)
        else:  # blank_camera
            ok = _is_intervals(value)
        if not ok:
            what = "[t0, t1] pairs with t0 <= t1" if base.startswith("tuple") else f"a finite {base}"
            raise EnvConfigError(f.name, f"expected {what}, got {value!r}")


def _is_intervals(value: Any) -> bool:
    if not isinstance(value, (tuple, list)):
        return False
    for iv in value:
        if not (isinstance(iv, (tuple, list)) and len(iv) == 2):
            return False
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in iv):
            return False
        if iv[0] > iv[1]:
            return False
    return True


def _check_ranges(cfg: LaneKeepingConfig) -> None:
    positive = ("camera_hz", "width", "height", "max_standstill_s", "step_s", "distance_m", "max_steps")
    for name in positive:
        value = getattr(cfg, name)
        if value is not None and not value > 0:
            raise EnvConfigError(name, f"expected a positive number, got {value!r}")
    non_negative = ("agents", "lane", "start_speed_mps", "perception_latency_s", "steer_rate_weight",
                    "jerk_weight", "departure_penalty")
    for name in non_negative:
        value = getattr(cfg, name)
        if value is not None and value < 0:
            raise EnvConfigError(name, f"expected >= 0, got {value!r}")
    if cfg.width < 16 or cfg.height < 16:
        raise EnvConfigError("width" if cfg.width < 16 else "height", "expected at least 16 px")
    if cfg.step_s is not None:
        from bulletdrive.sim.world import WorldConfig

        dt = WorldConfig().dt_s
        ticks = round(cfg.step_s / dt)
        if ticks < 1 or abs(ticks * dt - cfg.step_s) > 1e-9:
            raise EnvConfigError("step_s", f"expected a whole number of {dt:g} s physics steps, "
                                           f"got {cfg.step_s!r}")
    object.__setattr__(cfg, "blank_camera", tuple((float(a), float(b)) for a, b in cfg.blank_camera))


def from_mapping(values: Any, base: LaneKeepingConfig | None = None) -> LaneKeepingConfig:
    """A config from ``values``: a :class:`LaneKeepingConfig` or a mapping of field names to values, on top
    of ``base`` (default: the defaults). Unknown names raise :class:`EnvConfigError` naming them."""
    base = LaneKeepingConfig() if base is None else base
    if isinstance(values, LaneKeepingConfig):
        return values
    if values is None:
        return base
    if not isinstance(values, dict):
        raise EnvConfigError("config", f"expected a LaneKeepingConfig or a dict, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(LaneKeepingConfig)}
    for name in values:
        if name not in names:
            raise EnvConfigError(str(name), f"unknown field (valid: {', '.join(sorted(names))})")
    return dataclasses.replace(base, **values)
