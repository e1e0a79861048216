"""Closed-loop helpers for controller tests: exact lane-relative errors for a straight lane (y = 0) and a
circular lane, and a loop that drives the single-track model of bulletdrive.sim.vehicle."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bulletdrive.sim.vehicle import step_state
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState


def straight_errors(st: VehicleState) -> tuple[float, float, float]:
    """(Δ, ψ, κ) of a vehicle w.r.t. the lane centre y = 0 heading +x."""
    return st.y, math.atan2(math.sin(st.yaw), math.cos(st.yaw)), 0.0


def circle_errors(st: VehicleState, radius: float) -> tuple[float, float, float]:
    """(Δ, ψ, κ) w.r.t. a left-turning circular lane centre through the origin heading +x (centre (0, R))."""
    dx, dy = st.x, st.y - radius
    tang = math.atan2(dy, dx) + math.pi / 2
    psi = math.atan2(math.sin(st.yaw - tang), math.cos(st.yaw - tang))
    return radius - math.hypot(dx, dy), psi, 1.0 / radius


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    offset: list[float] = field(default_factory=list)
    steer_cmd: list[float] = field(default_factory=list)
    records: list[dict] = field(default_factory=list)

    def arr(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name))


def drive(controller, state: VehicleState, errors, seconds: float, params: VehicleParams = VehicleParams(),
          dt_ctrl: float = 0.02, dt_phys: float = 0.01, camera_dt: float = 0.02, blank=None) -> Trace:
    """Closed loop: a perfect path estimate every ``camera_dt`` (none while ``blank(t)`` is true), the
    controller every ``dt_ctrl``, physics every ``dt_phys``; constant speed (zero acceleration)."""
    tr = Trace()
    path = None
    n_sub = int(round(dt_ctrl / dt_phys))
    next_cam = 0.0
    for _ in range(int(round(seconds / dt_ctrl))):
        if state.t >= next_cam - 1e-9:
            next_cam += camera_dt
            if blank is not None and blank(state.t):
                path = PathEstimate(valid=False, reason="blanked", t=state.t)
            else:
                d, psi, k = errors(state)
                path = PathEstimate.from_ground_truth(d, psi, k, t=state.t)
        u, rec = controller.update(state, path, dt_ctrl)
        for _ in range(n_sub):
            state = step_state(state, u, 0.0, params, dt_phys)
        tr.t.append(state.t)
        tr.offset.append(errors(state)[0])
        tr.steer_cmd.append(u)
        tr.records.append(rec)
    return tr
