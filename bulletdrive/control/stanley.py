"""Stanley (Thrun et al. 2006, the DARPA Grand Challenge controller), the second baseline: steer by the
heading error at the front axle plus atan(k e / (v + v_soft)) of the front-axle cross-track error, with the
understeer part K_us v² κ of the steady-state steering as feedforward (the kinematic part L κ is already in
the front-axle heading term) and a yaw-rate damping term."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletdrive.control.base import GeometricController, register_controller
from bulletdrive.control.path_hold import LocalPath
from bulletdrive.types import VehicleState


@dataclass(frozen=True)
class StanleyConfig:
    """Settings of the Stanley controller."""

    gain: float = 2.0
    """Cross-track gain k [1/s]."""
    soft_speed_mps: float = 1.0
    """Softening speed added to v in the cross-track term [m/s]."""
    yaw_rate_gain: float = 0.1
    """Damping: δ −= k_r (r − v κ) [s]."""
    slip_compensation: bool = True
    """Measure the heading error with the rear axle's velocity direction (the body axis turned by the rear
    tyres' slip), so the dynamic car needs no cross-track error to hold a curve."""
    curvature_feedforward: bool = True
    """Add the understeer steering K_us v² κ of the path at the front axle."""

    def __post_init__(self) -> None:
        if self.gain < 0 or self.soft_speed_mps <= 0 or self.yaw_rate_gain < 0:
            raise ValueError("need gain >= 0, soft_speed_mps > 0, yaw_rate_gain >= 0")


@register_controller("stanley", StanleyConfig)
class StanleyController(GeometricController):
    """Stanley on the tracked path, errors measured at the front axle; ``config``: a :class:`StanleyConfig`
    (None: its defaults)."""

    config: StanleyConfig

    def _control(self, state: VehicleState, path: LocalPath, dt: float) -> tuple[float, dict[str, Any]]:
        cfg, p = self.config, self.params
        v = max(state.vx, 0.0)
        xs, ys = path.xy[:, 0], path.xy[:, 1]
        lf = p.lf_m
        if xs[0] <= lf <= xs[-1]:
            i = int(np.clip(np.searchsorted(xs, lf), 1, len(xs) - 1))
            w = (lf - xs[i - 1]) / max(xs[i] - xs[i - 1], 1e-12)
            y_f = ys[i - 1] + w * (ys[i] - ys[i - 1])
            tang = math.atan2(ys[i] - ys[i - 1], xs[i] - xs[i - 1])
            s_f = path.s[i - 1] + w * (path.s[i] - path.s[i - 1])
        else:  # degenerate sample (path behind the front axle): fall back to the CG errors
            y_f, tang, s_f = -path.e_y - lf * math.sin(path.e_psi), -path.e_psi, lf
        e_f = -y_f * math.cos(tang)          # front axle left of the path: positive
        e_head = -tang                        # vehicle yaw minus path tangent at the front axle
        if cfg.slip_compensation and v > 1.0:
            e_head += self.rear_slip(state, v)
        kap = float(path.curvature_at(s_f))
        steer = -e_head - math.atan2(cfg.gain * e_f, v + cfg.soft_speed_mps)
        if cfg.curvature_feedforward:
            steer += self.understeer_steer(v, kap)
        steer -= cfg.yaw_rate_gain * (state.yaw_rate - v * kap)
        return steer, {"e_front": e_f, "e_head_front": e_head}
