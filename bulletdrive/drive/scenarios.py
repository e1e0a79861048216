"""Scripted hard cases for the closed loop: situations that a lane keeper must survive without leaving its
lane, set up and driven through the world's public API (``World.spawn_agent``, ``Vehicle.state``,
``AgentTraffic.script_lane``) as hooks of the steppable closed loop (:class:`~bulletdrive.drive.runner.ClosedLoop`
calls ``start(loop)``, ``before_tick(loop)`` and ``estimate(loop, t, estimate)``).

Each scenario is a short stretch of ``track7`` (3 lanes of 3.6 m, the host in the middle lane) chosen where the
case is hardest (a curve where it says so):

``cut_in``
    an agent in the right lane, 2.5 m/s slower than the host, merges into the host's lane 18 m ahead (centre
    to centre, 0.8 s time gap) while the host closes in, on the R = 92 m left curve;
``long_vehicle``
    a 12 m long, 2.6 m wide, 3.5 m tall vehicle overtakes the host in the right lane 0.2 m from the host's right
    line (as close as the host's radar allows without counting it as in its lane), alongside for about 20 s,
    on the R = 64 m left curve where seed 1618 left its lane;
``lead_lane_change_curve``
    the car 25 m ahead in the host's lane changes to the right lane in the middle of the R = 64 m left curve;
``wrong_burst``
    eight consecutive perception outputs (0.8 s) are replaced by a consistent wrong one: the path 0.9 m to
    the left, its heading 0.05 rad off and its curvature doubled (what the CNN gave for one frame with seed
    1618), on the R = 64 m left curve;
``blackout_curve``
    the camera is black for 1.2 s in the R = 62 m right curve (the tightest of track7).

:func:`run_scenario` drives one; the hard-case tests (``tests/drive/test_drive_hard_cases.py``) require 0
departures, 0 collisions and a true lateral error below 25 cm for each.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from bulletdrive.errors import BadInput
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState

TRACK = "track7"
HOST_LANE = 1


class Scenario:
    """Base: a drive setup plus the closed-loop hooks (``start``, ``before_tick``, ``estimate``), which call
    :meth:`setup_world`, :meth:`step` and :meth:`perceive` (no-ops here)."""

    name = ""
    start_s_m = 0.0
    """Host start on the centerline [m]."""
    distance_m = 300.0
    """Distance to drive [m]."""
    blank_camera: tuple[tuple[float, float], ...] = ()
    """Camera blackout intervals [s]."""

    def drive_setup(self, runtime: str = "fast", renderer: str = "auto") -> Any:
        """The :class:`~bulletdrive.drive.runner.DriveSetup` of this scenario (no random agents)."""
        from bulletdrive.drive.runner import DriveSetup

        return DriveSetup(track=TRACK, agents=0, distance_m=self.distance_m, start_s_m=self.start_s_m,
                          lane=HOST_LANE, blank_camera=self.blank_camera, runtime=runtime, renderer=renderer)

    # -- ClosedLoop hooks
    def start(self, loop: Any) -> None:
        self.setup_world(loop.world, loop.host)

    def before_tick(self, loop: Any) -> None:
        self.step(loop.world, loop.host)

    def estimate(self, loop: Any, t: float, estimate: PathEstimate) -> PathEstimate:
        return self.perceive(t, estimate)

    # -- what a scenario overrides
    def setup_world(self, world: Any, host: Any) -> None:
        """Called once after the host is spawned: place the scripted cars."""

    def step(self, world: Any, host: Any) -> None:
        """Called before every physics step (world.t is the current time [s])."""

    def perceive(self, t: float, estimate: PathEstimate) -> PathEstimate:
        """Called with every perception output (image time ``t`` [s]); returns what the controller gets."""
        return estimate


def _host_s(world: Any, host: Any) -> float:
    return float(world.lane_coordinates()[0][host.index])


class CutIn(Scenario):
    name = "cut_in"
    start_s_m = 40.0
    distance_m = 320.0
    trigger_gap_m = 18.0
    """Centre-to-centre distance ahead of the host at which the agent starts its lane change [m] (13.5 m
    bumper to bumper; 12 m centre to centre, with the agent 3.5 m/s slower, was a rear-end collision: the
    host's radar sees a car once its body is within 0.2 m of the host's lane, 1.3 s into the manoeuvre)."""
    speed_mps = 14.0
    """The agent's (fixed) speed [m/s]; the host drives about 16.5 m/s in this curve."""

    def setup_world(self, world: Any, host: Any) -> None:
        self.agent = world.spawn_agent(self.start_s_m + 50.0, HOST_LANE - 1, self.speed_mps,
                                       desired_speed_mps=self.speed_mps)
        world.traffic.script_lane(self.agent.index, None, world.t)
        self.done = False

    def step(self, world: Any, host: Any) -> None:
        if self.done:
            return
        s, _ = world.lane_coordinates()
        if float(s[self.agent.index] - s[host.index]) <= self.trigger_gap_m:
            world.traffic.script_lane(self.agent.index, HOST_LANE, world.t, float(s[self.agent.index]))
            self.done = True


class LongVehicle(Scenario):
    name = "long_vehicle"
    start_s_m = 620.0
    distance_m = 330.0
    params = VehicleParams(length_m=12.0, width_m=2.6, height_m=3.5)
    line_gap_m = 0.2
    """Lateral distance of the long vehicle's side from the host's right line [m]."""
    start_dx_m = -14.0
    """Where the long vehicle starts, centre ahead of the host's centre along the road [m]."""
    rel_speed_mps = 1.5
    """How much faster it drives than the host [m/s]."""

    def setup_world(self, world: Any, host: Any) -> None:
        track = world.track
        self.d = track.lane_center_d(HOST_LANE) - 0.5 * track.lane_width_m - self.line_gap_m \
            - 0.5 * self.params.width_m
        self.dx = self.start_dx_m
        self.truck = world.spawn_agent(self.start_s_m + self.dx, HOST_LANE - 1, 15.0, desired_speed_mps=15.0,
                                       params=self.params)
        world.traffic.script_lane(self.truck.index, None, world.t)
        self._place(world, host)

    def _place(self, world: Any, host: Any) -> None:
        track = world.track
        s = _host_s(world, host) + self.dx
        x, y, _, yaw = (float(v) for v in np.asarray(track.pose(s, self.d), dtype=float)[:4])
        v = host.state.vx + self.rel_speed_mps
        self.truck.state = VehicleState(x=x, y=y, yaw=yaw, vx=v, t=world.t)

    def step(self, world: Any, host: Any) -> None:
        self.dx += self.rel_speed_mps * world.config.dt_s
        self._place(world, host)


class LeadLaneChangeOnCurve(Scenario):
    name = "lead_lane_change_curve"
    start_s_m = 600.0
    distance_m = 300.0
    change_at_s_m = 740.0
    """The car ahead starts its lane change when it reaches this arc length (mid-curve) [m]."""

    def setup_world(self, world: Any, host: Any) -> None:
        self.lead = world.spawn_agent(self.start_s_m + 25.0, HOST_LANE, 14.0, desired_speed_mps=14.0)
        world.traffic.script_lane(self.lead.index, None, world.t)
        self.done = False

    def step(self, world: Any, host: Any) -> None:
        s_lead = float(world.lane_coordinates()[0][self.lead.index])
        if not self.done and s_lead >= self.change_at_s_m:
            world.traffic.script_lane(self.lead.index, HOST_LANE - 1, world.t, s_lead)
            self.done = True


@dataclass
class WrongBurst(Scenario):
    """Replace the perception outputs of ``frames`` consecutive frames from ``t0_s`` by a wrong path."""

    name: str = "wrong_burst"
    start_s_m: float = 640.0
    distance_m: float = 250.0
    t0_s: float = 6.0
    frames: int = 8
    shift_m: float = 0.9
    """The wrong path lies this far to the left of the estimate [m]."""
    heading_error_rad: float = 0.05
    curvature_factor: float = 2.0
    replaced: list[float] = field(default_factory=list)
    """Image times of the frames replaced [s]."""

    def perceive(self, t: float, estimate: PathEstimate) -> PathEstimate:
        if not (t >= self.t0_s - 1e-9 and len(self.replaced) < self.frames and estimate.valid):
            return estimate
        self.replaced.append(t)
        return wrong_estimate(estimate, self.shift_m, self.heading_error_rad, self.curvature_factor)


class BlackoutOnCurve(Scenario):
    name = "blackout_curve"
    start_s_m = 360.0
    distance_m = 250.0
    blank_camera = ((4.5, 5.7),)


def wrong_estimate(est: PathEstimate, shift_m: float, heading_error_rad: float,
                   curvature_factor: float) -> PathEstimate:
    """``est`` with its path moved ``shift_m`` to the left [m], turned by ``heading_error_rad`` [rad] and its
    curvature scaled by ``curvature_factor``: a wrong but self-consistent perception output."""
    a, b, c = est.center
    psi = est.heading_rad + heading_error_rad
    b_new = -math.tan(psi)
    a_new = a * curvature_factor
    c_new = c + shift_m
    xs = est.center_line[:, 0] if len(est.center_line) else np.zeros(0)
    line = np.column_stack([xs, a_new * xs * xs + b_new * xs + c_new])
    return replace(est, offset_m=est.offset_m - shift_m, offset_fit_m=est.offset_fit_m - shift_m,
                   heading_rad=psi, curvature_1pm=est.curvature_1pm * curvature_factor,
                   curvature_raw_1pm=est.curvature_raw_1pm * curvature_factor,
                   center=(a_new, b_new, c_new), center_line=line, reason="injected wrong frame")


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "cut_in": CutIn,
    "long_vehicle": LongVehicle,
    "lead_lane_change_curve": LeadLaneChangeOnCurve,
    "wrong_burst": WrongBurst,
    "blackout_curve": BlackoutOnCurve,
}
"""The hard cases by name."""


def run_scenario(name: str | Scenario, model: str = "oracle", runtime: str = "fast",
                 renderer: str = "auto") -> Any:
    """Drive one scenario (a name of :data:`SCENARIOS` or an instance) with ``model`` perception and the MPC;
    returns the :class:`~bulletdrive.drive.runner.DriveResult` (metrics plus per-frame/per-step log)."""
    from bulletdrive.drive.runner import ClosedLoop

    if isinstance(name, Scenario):
        scenario = name
    elif name in SCENARIOS:
        scenario = SCENARIOS[name]()
    else:
        raise BadInput(f"scenario: expected one of {', '.join(SCENARIOS)}, got {name!r}")
    with ClosedLoop(model, scenario.drive_setup(runtime, renderer), hooks=[scenario]) as loop:
        while loop.tick():
            pass
        result = loop.finish()
    result.extra["scenario"] = scenario
    return result
