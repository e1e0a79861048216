"""The :class:`LateralController` interface, controller presets (``controllers/<name>.toml``) and the factory.

Every lateral controller is driven the same way: ``reset()``, then ``update(state, path, dt)`` once per
control period, which returns the commanded road-wheel angle [rad] and a log record (a flat dict of what the
controller saw and did, openpilot-style). The base class owns what all controllers share: the
:class:`~bulletdrive.control.path_hold.PathTracker` (latency compensation by odometry and the hold of the last
path during perception dropouts), the relaxation of the steering when the path is lost, and the final
angle/rate limits, so a controller can never command beyond the actuator's bounds or return NaN.

A preset is a TOML file::

    type = "mpc"            # mpc | pure_pursuit | stanley
    rate_hz = 50.0          # control rate [Hz]
    [lateral]               # the controller's own config dataclass (MPCConfig, ...), strict
    [path]                  # PathHoldConfig
    [longitudinal]          # LongitudinalConfig
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from bulletdrive.config import from_dict, load_toml
from bulletdrive.control.longitudinal import LongitudinalConfig, LongitudinalController
from bulletdrive.control.path_hold import LocalPath, PathHoldConfig, PathTracker
from bulletdrive.errors import BadInput
from bulletdrive.resources import list_named, resolve_named
from bulletdrive.sim.vehicle import understeer_gradient
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState

_REGISTRY: dict[str, tuple[type, type]] = {}


def register_controller(name: str, config_cls: type) -> Callable[[type], type]:
    """Class decorator: make a :class:`LateralController` subclass available to presets as ``type = name``."""
    def deco(cls: type) -> type:
        _REGISTRY[name] = (cls, config_cls)
        cls.kind = name
        cls.config_type = config_cls
        return cls
    return deco


def controller_types() -> list[str]:
    """Names accepted as ``type`` in a controller preset."""
    _load_builtin()
    return sorted(_REGISTRY)


def _load_builtin() -> None:
    # Importing the modules runs their @register_controller decorators.
    from bulletdrive.control import mpc, pure_pursuit, stanley  # noqa: F401


class LateralController(ABC):
    """Base of every lateral controller: path tracking/holding, lost-path relaxation and actuator bounds."""

    kind: str = ""

    def __init__(self, params: VehicleParams, hold: PathHoldConfig = PathHoldConfig()) -> None:
        self.params = params
        self.hold = hold
        self.tracker = PathTracker(hold)
        self._steer_max = params.steer_max_rad
        self._rate_max = params.steer_rate_max_radps
        self.reset()

    def reset(self) -> None:
        """Forget all history (paths, odometry, previous commands); call before a new run."""
        self.tracker.reset()
        self.last_steer = 0.0
        self.lost_steps = 0
        self._reset()

    def _reset(self) -> None:
        """Controller-specific reset (override)."""

    def set_limits(self, steer_max_rad: float, steer_rate_max_radps: float) -> None:
        """Tighten the angle [rad] and rate [rad/s] bounds of the command (never beyond the vehicle's)."""
        self._steer_max = min(steer_max_rad, self.params.steer_max_rad)
        self._rate_max = min(steer_rate_max_radps, self.params.steer_rate_max_radps)

    def update(self, state: VehicleState, path: PathEstimate | None,
               dt: float) -> tuple[float, dict[str, Any]]:
        """One control step: the commanded road-wheel angle [rad] and the log record.

        state: the vehicle's current state (its ``t`` is the current time [s]); path: the latest perception
        output (the same object may be passed on several steps; ``None`` or an invalid one means no new
        path); dt: the control period [s]."""
        local = self.tracker.update(state, path)
        if local.status in ("lost", "none"):
            self.lost_steps += 1
            tau = max(self.hold.lost_steer_tau_s, 1e-6)
            steer = self.last_steer * math.exp(-dt / tau)
            rec: dict[str, Any] = {}
        else:
            steer, rec = self._control(state, local, dt)
            if not math.isfinite(steer):
                steer, rec["nonfinite"] = self.last_steer, True
        lo = max(-self._steer_max, self.last_steer - self._rate_max * dt)
        hi = min(self._steer_max, self.last_steer + self._rate_max * dt)
        steer = float(min(max(steer, lo), hi))
        self.last_steer = steer
        rec.update(steer_cmd=steer, path_status=local.status, path_age_s=local.age_s, e_y=local.e_y,
                   e_psi=local.e_psi, kappa=local.kappa0)
        return steer, rec

    @abstractmethod
    def _control(self, state: VehicleState, path: LocalPath, dt: float) -> tuple[float, dict[str, Any]]:
        """The controller's law on a usable path (status ``fresh`` or ``held``): steering [rad] and record."""


class GeometricController(LateralController):
    """Base of the geometric laws on the tracked path (pure pursuit, Stanley): their config (``config_type``,
    the class registered with :func:`register_controller`; its defaults when ``config`` is None) and the
    understeer feedforward K_us v² κ."""

    config_type: type = type(None)

    def __init__(self, params: VehicleParams, config: Any = None,
                 hold: PathHoldConfig = PathHoldConfig()) -> None:
        self.config = config if config is not None else self.config_type()
        super().__init__(params, hold)
        self._kus = understeer_gradient(params)

    def understeer_steer(self, v: float, kappa: float) -> float:
        """The understeer part K_us v² κ of the steady-state steering [rad] at speed ``v`` [m/s] on
        curvature ``kappa`` [1/m]."""
        return self._kus * v * v * kappa

    def rear_slip(self, state: VehicleState, v: float) -> float:
        """The angle [rad] between the body axis and the rear axle's velocity (v_y − l_r r, ``v``) [m/s]."""
        return math.atan2(state.vy - self.params.lr_m * state.yaw_rate, v)


@dataclass(frozen=True)
class ControllerPreset:
    """A parsed controller preset: the lateral controller's type and config, plus shared sections."""

    type: str
    rate_hz: float
    lateral: Any
    path: PathHoldConfig = field(default_factory=PathHoldConfig)
    longitudinal: LongitudinalConfig = field(default_factory=LongitudinalConfig)
    source: str = ""


_PRESET_KEYS = {"type", "rate_hz", "lateral", "path", "longitudinal"}


def load_preset(name_or_path: str) -> ControllerPreset:
    """A preset by name (``controllers/<name>.toml``) or path; unknown names, keys or types are
    :class:`BadInput`."""
    p = resolve_named("controllers", str(name_or_path), ".toml")
    if p is None:
        known = ", ".join(list_named("controllers", ".toml")) or "none"
        raise BadInput(f"--controller: {name_or_path!r} is neither a preset ({known}) nor an existing file")
    if p.is_dir():
        raise BadInput(f"{p}: expected a controller TOML file, got a folder")
    data = load_toml(p)
    unknown = sorted(set(data) - _PRESET_KEYS)
    if unknown:
        raise BadInput(f"{p}: unknown key {unknown[0]!r} (valid keys: {', '.join(sorted(_PRESET_KEYS))})")
    kind = data.get("type")
    _load_builtin()
    if not isinstance(kind, str) or kind not in _REGISTRY:
        raise BadInput(f"{p}: type: expected one of {', '.join(sorted(_REGISTRY))}, got {kind!r}")
    rate = data.get("rate_hz", 50.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 1.0 <= rate <= 1000.0:
        raise BadInput(f"{p}: rate_hz: expected a number in [1, 1000], got {rate!r}")
    cfg_cls = _REGISTRY[kind][1]
    return ControllerPreset(
        type=kind, rate_hz=float(rate),
        lateral=from_dict(cfg_cls, data.get("lateral", {}), f"{p}:lateral"),
        path=from_dict(PathHoldConfig, data.get("path", {}), f"{p}:path"),
        longitudinal=from_dict(LongitudinalConfig, data.get("longitudinal", {}), f"{p}:longitudinal"),
        source=str(Path(p)))


def make_controller(name_or_path: str | ControllerPreset, params: VehicleParams) -> LateralController:
    """The lateral controller of a preset (name such as ``mpc`` or a TOML path), set up and ready."""
    preset = name_or_path if isinstance(name_or_path, ControllerPreset) else load_preset(name_or_path)
    cls = _REGISTRY[preset.type][0]
    return cls(params, preset.lateral, preset.path)


def make_longitudinal(name_or_path: str | ControllerPreset, params: VehicleParams) -> LongitudinalController:
    """The longitudinal controller configured by a preset's ``[longitudinal]`` and ``[path]`` sections."""
    preset = name_or_path if isinstance(name_or_path, ControllerPreset) else load_preset(name_or_path)
    return LongitudinalController(params, preset.longitudinal, preset.path)
