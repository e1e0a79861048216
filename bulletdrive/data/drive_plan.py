"""How the host drives during collection: the ground-truth driver plus a seeded schedule of lateral-offset
targets, lane changes and short steering pulses (heading perturbations), so that the dataset covers
off-centre and yawed poses, not only a car glued to the lane centre."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

CAR_HALF_WIDTH_M = 0.9


@dataclass
class _Event:
    t: float
    kind: str  # "offset" | "lane"
    value: float


@dataclass
class _Pulse:
    t0: float
    t1: float
    steer_rad: float


@dataclass
class HostManoeuvres:
    """A seeded manoeuvre schedule over ``duration_s`` of simulated time (drawn at construction)."""

    track: Any
    rng: np.random.Generator
    duration_s: float
    event_gap_s: tuple[float, float] = (1.5, 4.0)
    """Time between two offset/lane events [s]."""
    lane_change_prob: float = 0.2
    """Share of events that are lane changes (on multi-lane roads)."""
    pulse_prob: float = 0.5
    """Probability that an event also starts a steering pulse."""
    pulse_steer_rad: float = 0.025
    """Largest steering pulse amplitude [rad] (road wheel)."""
    pulse_duration_s: tuple[float, float] = (0.3, 0.8)
    s0_m: float = field(init=False)
    lane0: int = field(init=False)
    offset0_m: float = field(init=False)
    speed0_mps: float = field(init=False)
    target_speed_mps: float = field(init=False)

    def __post_init__(self) -> None:
        rng, tr = self.rng, self.track
        self.max_offset_m = max(0.0, min(0.9, 0.5 * tr.lane_width_m - CAR_HALF_WIDTH_M))
        self.target_speed_mps = float(rng.uniform(12.0, 70.0 / 3.6))
        self.speed0_mps = float(self.target_speed_mps * rng.uniform(0.8, 1.0))
        if tr.closed:
            self.s0_m = float(rng.uniform(0.0, tr.length_m))
        else:
            need = self.duration_s * self.target_speed_mps + 60.0
            self.s0_m = float(rng.uniform(30.0, max(30.0, tr.length_m - need)))
        usable = [k for k in range(tr.n_lanes) if tr.lane_usable_ahead(k, self.s0_m, 60.0)] or [tr.default_lane]
        self.lane0 = int(usable[int(rng.integers(len(usable)))])  # a lane that exists here (imported roads)
        self.offset0_m = float(rng.uniform(-1.0, 1.0) * self.max_offset_m)
        self.events: list[_Event] = []
        self.pulses: list[_Pulse] = []
        lane = self.lane0
        t = float(rng.uniform(*self.event_gap_s))
        while t < self.duration_s:
            if tr.n_lanes > 1 and rng.random() < self.lane_change_prob:
                choices = [k for k in (lane - 1, lane + 1) if 0 <= k < tr.n_lanes]
                lane = int(choices[int(rng.integers(len(choices)))])
                self.events.append(_Event(t, "lane", lane))
            else:
                self.events.append(_Event(t, "offset", float(rng.uniform(-1.0, 1.0) * self.max_offset_m)))
            if rng.random() < self.pulse_prob:
                dur = float(rng.uniform(*self.pulse_duration_s))
                self.pulses.append(_Pulse(t, t + dur, float(rng.uniform(-1.0, 1.0) * self.pulse_steer_rad)))
            t += float(rng.uniform(*self.event_gap_s))
        self._next = 0
        self._lane = self.lane0
        self._offset = self.offset0_m

    def apply(self, t: float, driver: Any) -> None:
        """Send the driver every event due at simulated time ``t``."""
        while self._next < len(self.events) and self.events[self._next].t <= t:
            ev = self.events[self._next]
            if ev.kind == "lane":
                self._lane = int(ev.value)
                self._offset = 0.0
                driver.set_offset(0.0)
                driver.set_lane(self._lane)
            else:
                self._offset = ev.value
                driver.set_offset(ev.value)
            self._next += 1

    def steer_bias(self, t: float) -> float:
        """Steering added to the driver's command at time ``t`` [rad]: a half-sine while a pulse is on."""
        for pl in self.pulses:
            if pl.t0 <= t < pl.t1:
                return pl.steer_rad * math.sin(math.pi * (t - pl.t0) / (pl.t1 - pl.t0))
        return 0.0

    def state(self, t: float) -> dict[str, Any]:
        """What the host was asked to do at time ``t`` (recorded per frame)."""
        return {
            "target_lane": self._lane,
            "target_offset_m": self._offset,
            "steer_bias_rad": self.steer_bias(t),
        }
