"""Pure pursuit (Coulter 1992), the geometric baseline: steer the rear axle onto a circle through a target
point on the path one look-ahead distance away, with the look-ahead growing with speed. Two corrections for
the dynamic car (optional): the angle to the target is measured from the rear axle's velocity direction
(which the rear tyres' slip turns away from the body axis in a curve), and the understeer steering
K_us v² κ_pp is added."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletdrive.control.base import GeometricController, register_controller
from bulletdrive.control.path_hold import LocalPath
from bulletdrive.types import VehicleState


@dataclass(frozen=True)
class PurePursuitConfig:
    """Settings of the pure-pursuit controller."""

    lookahead_min_m: float = 6.0
    """Shortest look-ahead distance from the rear axle [m]."""
    lookahead_time_s: float = 1.0
    """Look-ahead distance per unit speed [s] (L_d = max(min, t v))."""
    understeer_compensation: bool = True
    """Add K_us v² κ so the dynamic (understeering) car follows the pursued arc."""
    slip_compensation: bool = True
    """Measure the target angle from the rear axle's velocity direction instead of the body axis."""

    def __post_init__(self) -> None:
        if self.lookahead_min_m <= 0 or self.lookahead_time_s < 0:
            raise ValueError("need lookahead_min_m > 0 and lookahead_time_s >= 0")


def point_at_distance(xy: np.ndarray, origin: tuple[float, float], dist: float) -> tuple[float, float]:
    """First point of the polyline ``xy`` at Euclidean distance ``dist`` from ``origin`` (linear
    interpolation between samples; the last point if the polyline never gets that far)."""
    d = np.hypot(xy[:, 0] - origin[0], xy[:, 1] - origin[1])
    idx = np.nonzero(d >= dist)[0]
    if idx.size == 0:
        return float(xy[-1, 0]), float(xy[-1, 1])
    i = int(idx[0])
    if i == 0:
        return float(xy[0, 0]), float(xy[0, 1])
    w = (dist - d[i - 1]) / max(d[i] - d[i - 1], 1e-12)
    p = xy[i - 1] + w * (xy[i] - xy[i - 1])
    return float(p[0]), float(p[1])


@register_controller("pure_pursuit", PurePursuitConfig)
class PurePursuitController(GeometricController):
    """Pure pursuit on the tracked path (vehicle frame, rear-axle reference); ``config``: a
    :class:`PurePursuitConfig` (None: its defaults)."""

    config: PurePursuitConfig

    def _control(self, state: VehicleState, path: LocalPath, dt: float) -> tuple[float, dict[str, Any]]:
        cfg, p = self.config, self.params
        v = max(state.vx, 0.0)
        ld = max(cfg.lookahead_min_m, cfg.lookahead_time_s * v)
        rear = (-p.lr_m, 0.0)
        tx, ty = point_at_distance(path.xy, rear, ld)
        alpha = math.atan2(ty - rear[1], tx - rear[0])
        if cfg.slip_compensation and v > 1.0:
            alpha -= self.rear_slip(state, v)
        k_pp = 2.0 * math.sin(alpha) / ld
        steer = math.atan(p.wheelbase_m * k_pp)
        if cfg.understeer_compensation:
            steer += self.understeer_steer(v, k_pp)
        return steer, {"lookahead_m": ld, "target_x": tx, "target_y": ty, "kappa_pp": k_pp}
