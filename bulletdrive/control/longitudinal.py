"""Longitudinal control: a speed target, a curvature speed limit from the perceived path, IDM-style gap
keeping to the lead vehicle in the lane, and slowing down when perception is lost.

The free-road target is v0 = min(target speed, curve limit). The curve limit looks along the perceived path:
at a point s ahead with curvature κ(s) the speed must be at most sqrt(a_lat,max / |κ(s)|), and the car can
reach that by braking at ``curve_decel_mps2``, so v_lim = min_s sqrt(a_lat,max/|κ(s)| + 2 b s). Gap keeping is
the Intelligent Driver Model's interaction term (Treiber et al. 2000): desired gap
s* = s0 + v T + v Δv / (2 sqrt(a b)), deceleration a (s*/s)². When the path is held (perception dropout) the
car brakes at ``lost_decel_mps2`` down to ``held_min_speed_mps``; once it is lost the car stops.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletdrive.control.path_hold import PathHoldConfig, PathTracker
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState


@dataclass(frozen=True)
class LongitudinalConfig:
    """Speed and gap keeping settings (SI units; 70 km/h = 19.444 m/s)."""

    target_speed_mps: float = 70.0 / 3.6
    """Free-road speed target [m/s] (the paper's host maximum, 70 km/h)."""
    lat_accel_max_mps2: float = 3.0
    """Lateral acceleration allowed in curves [m/s^2]."""
    curve_decel_mps2: float = 2.0
    """Deceleration assumed to reach the speed limit of a curve seen ahead [m/s^2]."""
    accel_mps2: float = 1.5
    """IDM maximum acceleration a [m/s^2]."""
    comfort_decel_mps2: float = 2.0
    """IDM comfortable deceleration b [m/s^2]."""
    speed_gain_1ps: float = 1.0
    """Deceleration per m/s above the free-road target [1/s]."""
    idm_delta: float = 4.0
    """IDM acceleration exponent [-]."""
    time_gap_s: float = 1.5
    """IDM desired time gap T [s]."""
    min_gap_m: float = 4.0
    """IDM standstill gap s0, bumper to bumper [m]."""
    lost_decel_mps2: float = 2.0
    """Deceleration while the path is held or lost [m/s^2]."""
    held_min_speed_mps: float = 8.0
    """While the path is held the car slows to at most this speed (once lost, to a stop) [m/s]."""

    def __post_init__(self) -> None:
        from bulletdrive.config import check_ranges

        pos = (1e-6, math.inf)
        check_ranges(self, {"target_speed_mps": (0.1, 100.0), "lat_accel_max_mps2": pos, "curve_decel_mps2": pos,
                            "accel_mps2": pos, "comfort_decel_mps2": pos, "speed_gain_1ps": (0, math.inf),
                            "idm_delta": (0.1, 100.0), "time_gap_s": (0, 100.0), "min_gap_m": (0, 1000.0),
                            "lost_decel_mps2": (0, math.inf), "held_min_speed_mps": (0, 100.0)})


class LongitudinalController:
    """``update(state, path, lead_gap_m, lead_speed_mps, dt) -> accel_mps2``; ``last_record``: the log."""

    def __init__(self, params: VehicleParams, config: LongitudinalConfig = LongitudinalConfig(),
                 hold: PathHoldConfig = PathHoldConfig()) -> None:
        self.params = params
        self.config = config
        self.tracker = PathTracker(hold)
        self.reset()

    def reset(self) -> None:
        self.tracker.reset()
        self._loss_t: float | None = None
        self.last_record: dict[str, Any] = {}

    def curve_speed_limit(self, s: np.ndarray, kappa: np.ndarray) -> float:
        """min over the samples of sqrt(a_lat/|κ(s)| + 2 b s) [m/s] (inf on a straight)."""
        cfg = self.config
        k = np.abs(np.asarray(kappa, dtype=float))
        ok = k > 1e-6
        if not ok.any():
            return math.inf
        v2 = cfg.lat_accel_max_mps2 / k[ok] + 2.0 * cfg.curve_decel_mps2 * np.maximum(np.asarray(s)[ok], 0.0)
        return float(np.sqrt(v2.min()))

    def update(self, state: VehicleState, path: PathEstimate | None, lead_gap_m: float | None = None,
               lead_speed_mps: float | None = None, dt: float = 0.02) -> float:
        """Acceleration command [m/s^2] (negative brakes). ``lead_gap_m``: bumper-to-bumper distance to the
        lead vehicle in the lane [m] (None or inf: no lead); ``lead_speed_mps`` its speed [m/s]."""
        cfg = self.config
        v = max(state.vx, 0.0)
        local = self.tracker.update(state, path)
        v0 = cfg.target_speed_mps
        v_curve = math.inf
        if local.status in ("fresh", "held"):
            v_curve = self.curve_speed_limit(local.s, local.kappa)
            v0 = min(v0, v_curve)
        # Free road: IDM approach below v0, proportional braking above it.
        if v <= v0:
            a_free = cfg.accel_mps2 * (1.0 - (v / v0) ** cfg.idm_delta) if v0 > 0 else 0.0
        else:
            a_free = -cfg.speed_gain_1ps * (v - v0)
        lost_for = 0.0
        if local.status == "fresh":
            self._loss_t = None
        else:
            if self._loss_t is None:
                self._loss_t = state.t
            lost_for = state.t - self._loss_t
            # Without a fresh path: brake at lost_decel down to the held floor, or to a stop once lost.
            floor = cfg.held_min_speed_mps if local.status == "held" else 0.0
            if v > floor:
                a_free = min(a_free, -cfg.lost_decel_mps2)
            else:
                a_free = min(a_free, 0.0)
            v0 = min(v0, floor)
        a_gap = math.inf
        if lead_gap_m is not None and math.isfinite(lead_gap_m):
            dv = v - (lead_speed_mps if lead_speed_mps is not None else v)
            brake = 2.0 * math.sqrt(cfg.accel_mps2 * cfg.comfort_decel_mps2)
            s_star = cfg.min_gap_m + max(0.0, v * cfg.time_gap_s + v * dv / brake)
            gap = max(lead_gap_m, 0.1)
            a_gap = cfg.accel_mps2 * (1.0 - (s_star / gap) ** 2)
        accel = min(a_free, a_gap)
        accel = float(min(max(accel, -self.params.decel_max_mps2), self.params.accel_max_mps2))
        self.last_record = {"accel_cmd": accel, "v_target": v0, "v_curve": v_curve, "a_gap": a_gap,
                            "path_status": local.status, "lost_for_s": lost_for}
        return accel
