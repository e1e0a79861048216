"""The ground-truth host driver used for data collection: lane keeping on the true lane centre (pure pursuit
with understeer compensation, on the exact track geometry), an optional commanded lateral offset, smooth
commanded lane changes, a curve speed limit and IDM gap keeping behind any car ahead in its lane(s)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bulletdrive.sim.agents import SpeedProfile, idm_accel, nearest_in_lanes, signed_gap_s
from bulletdrive.sim.vehicle import VX, VY, YAW, ParamArrays, understeer_gradient, wrap_angle
from bulletdrive.types import VehicleParams

if TYPE_CHECKING:  # pragma: no cover
    from bulletdrive.sim.world import Vehicle, World
    from bulletdrive.track import Track


@dataclass(frozen=True)
class DriverConfig:
    """Tuning of :class:`GroundTruthDriver` (SI units)."""

    lat_accel_max_mps2: float = 3.0
    """Lateral acceleration of the curve speed limit [m/s^2]."""
    accel_mps2: float = 1.5
    """IDM maximum acceleration [m/s^2]."""
    comfort_decel_mps2: float = 2.5
    """IDM comfortable deceleration (also the approach deceleration before corners) [m/s^2]."""
    min_gap_m: float = 4.0
    """IDM jam distance [m]."""
    headway_s: float = 1.4
    """IDM time headway [s]."""
    lateral_bandwidth_radps: float = 2.0
    """Natural frequency ω of the lateral error dynamics [rad/s]."""
    lateral_damping: float = 1.0
    """Damping ratio ζ of the lateral error dynamics."""
    preview_s: float = 0.2
    """Curvature feedforward preview (compensates the steering lag and yaw response) [s]."""
    lane_change_duration_s: float = 4.0
    """Duration of a commanded lane change [s]."""
    lane_change_gap_m: float = 5.0
    """A lane change starts only with at least this bumper gap to the cars ahead and behind in the target
    lane [m], plus the two terms below."""
    lane_change_headway_s: float = 0.4
    """... plus this time headway at the speed of the rear car of each pair [s]."""
    lane_change_closing_s: float = 2.0
    """... plus this many seconds of the closing speed [s]."""
    offset_change_duration_s: float = 2.0
    """Duration of the smooth transition to a new commanded lateral offset [s]."""
    lane_margin_m: float = 0.3
    """Margin per side when deciding which lanes a body occupies [m]."""


class _Blend:
    """A quintic transition of a scalar from ``a`` to ``b`` starting at ``t0`` over ``T`` seconds."""

    def __init__(self, value: float) -> None:
        self.a = self.b = value
        self.t0 = -math.inf
        self.T = 1.0

    def start(self, now: float, current: float, target: float, duration: float) -> None:
        self.a, self.b, self.t0, self.T = current, target, now, max(duration, 1e-6)

    def __call__(self, t: float) -> float:
        x = min(max((t - self.t0) / self.T, 0.0), 1.0)
        return self.a + (self.b - self.a) * x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


class GroundTruthDriver:
    """Drives one vehicle of a :class:`~bulletdrive.sim.world.World` on the true lane geometry."""

    def __init__(
        self,
        track: Track,
        params: VehicleParams | None = None,
        target_speed_mps: float = 70.0 / 3.6,
        config: DriverConfig = DriverConfig(),
        lane: int | None = None,
        offset_m: float = 0.0,
    ) -> None:
        params = VehicleParams() if params is None else params
        self.track = track
        self.params = params
        self.target_speed_mps = target_speed_mps
        self.cfg = config
        self._P = ParamArrays.stack([params])
        self._k_us = np.array([understeer_gradient(params)])
        self.profile = SpeedProfile(
            track, config.lat_accel_max_mps2, config.comfort_decel_mps2, v_max_mps=max(target_speed_mps, 1.0)
        )
        self.lane: int | None = lane
        """Lane the driver keeps (None: the lane the car is in at the first update)."""
        self._lane_d: _Blend | None = None if lane is None else _Blend(track.lane_center_d(lane))
        self._offset = _Blend(offset_m)
        self.requested_lane: int | None = None
        """Lane change waiting for a safe gap (None: none)."""
        self._requested_T = config.lane_change_duration_s
        self._t = 0.0
        self.last_gap_m = math.inf
        """Bumper-to-bumper gap to the car ahead at the last update [m] (inf: none)."""

    # ------------------------------------------------------------------ commands
    def set_lane(self, target_lane: int, duration_s: float | None = None) -> None:
        """Change smoothly to ``target_lane`` (0 = rightmost) over ``duration_s`` (default from the config).

        The manoeuvre starts at the first update where the target lane has a safe gap (``requested_lane`` holds
        the request until then; a new request replaces it); before the first update the lane is simply set."""
        if not 0 <= target_lane < self.track.n_lanes:
            raise ValueError(f"lane {target_lane} out of range 0..{self.track.n_lanes - 1}")
        if self._lane_d is None:
            self._lane_d = _Blend(self.track.lane_center_d(target_lane))
            self.lane = target_lane
            self.requested_lane = None
            return
        self.requested_lane = target_lane
        self._requested_T = self.cfg.lane_change_duration_s if duration_s is None else duration_s

    def _start_lane_change(self, t: float) -> None:
        lane = int(self.requested_lane)
        self._lane_d.start(t, self._lane_d(t), self.track.lane_center_d(lane), self._requested_T)
        self.lane = lane
        self.requested_lane = None

    def set_offset(self, offset_m: float, duration_s: float | None = None) -> None:
        """Hold a lateral offset ``offset_m`` from the lane centre (left positive) [m], reached smoothly."""
        T = self.cfg.offset_change_duration_s if duration_s is None else duration_s
        self._offset.start(self._t, self._offset(self._t), float(offset_m), T)

    def reference_offset(self, t: float) -> float:
        """Lateral reference d (from the centerline) at time t [m]."""
        base = self._lane_d(t) if self._lane_d is not None else 0.0
        return base + self._offset(t)

    # ------------------------------------------------------------------ control
    def _gap_is_safe(
        self, world: World, i: int, lane: int, occ: np.ndarray, ds: np.ndarray, X: np.ndarray
    ) -> bool:
        """True when the nearest cars ahead and behind in ``lane`` leave room for a lane change."""
        cfg = self.cfg
        in_lane = occ[:, lane].copy()
        in_lane[i] = False
        v = max(float(X[i, VX]), 0.0)
        half = 0.5 * np.array([veh.params.length_m for veh in world.vehicles])
        for ahead in (True, False):
            j, dist = nearest_in_lanes(ds, in_lane[None, :], ahead=ahead)
            j = int(j[0])
            if j < 0:
                continue
            gap = float(dist[0]) - half[i] - half[j]
            vj = max(float(X[j, VX]), 0.0)
            closing = (v - vj) if ahead else (vj - v)
            need = (
                cfg.lane_change_gap_m
                + cfg.lane_change_headway_s * (v if ahead else vj)
                + cfg.lane_change_closing_s * max(closing, 0.0)
            )
            if gap < need:
                return False
        return True

    def _lateral(self, x: np.ndarray, s: float, d: float, t: float) -> float:
        """Steering [rad]: curvature feedforward of the lane (previewed by the steering/yaw lag) plus a
        critically damped second-order law on the lateral error to the reference, e'' + 2ζω e' + ω² e = 0,
        in the Frenet frame; the curvature demand is turned into a road-wheel angle with the understeer
        gradient, δ = atan((L + K v²) κ)."""
        cfg = self.cfg
        track = self.track
        vx = max(float(x[VX]), 0.5)
        h = 0.05
        ref = self.reference_offset(t)
        ref_d1 = (self.reference_offset(t + h) - self.reference_offset(t - h)) / (2 * h)
        ref_d2 = (self.reference_offset(t + h) - 2 * ref + self.reference_offset(t - h)) / (h * h)
        course = float(x[YAW]) + math.atan2(float(x[VY]), vx)
        psi = float(wrap_angle(course - float(track.heading(s))))
        e = d - ref
        e_dot = vx * math.sin(psi) - ref_d1
        s_pre = s + vx * cfg.preview_s
        k_lane = float(track.curvature_at(s_pre, ref))
        w, z = cfg.lateral_bandwidth_radps, cfg.lateral_damping
        kappa = k_lane + (ref_d2 - 2.0 * z * w * e_dot - w * w * e) / (vx * vx * max(math.cos(psi), 0.3))
        return math.atan(kappa * (self.params.wheelbase_m + float(self._k_us[0]) * vx * vx))

    def update(self, world: World, vehicle: Vehicle, dt: float) -> tuple[float, float]:
        """(steer_rad, accel_mps2) for ``vehicle`` now; ``dt`` is the time until the next update [s]."""
        cfg = self.cfg
        track = self.track
        self._t = t = world.t
        s_all, d_all = world.lane_coordinates()
        i = vehicle.index
        s, d = float(s_all[i]), float(d_all[i])
        if self._lane_d is None:
            lane = int(track.lane_at(s, d))
            self.set_lane(
                lane
                if lane >= 0
                else int(np.argmin([abs(track.lane_center_d(k) - d) for k in range(track.n_lanes)]))
            )
        X = world.state_array()
        # Agents count in the lane they keep or are moving into.
        occ = world.lane_occupancy(cfg.lane_margin_m, claimed=True)
        ds = signed_gap_s(s_all, track.length_m, track.closed)[i : i + 1]
        if self.requested_lane is not None:
            if self.requested_lane == self.lane:
                self.requested_lane = None
            elif self._gap_is_safe(world, i, self.requested_lane, occ, ds, X):
                self._start_lane_change(t)
        # Announce the target lane during the manoeuvre, so agents behind in it keep their distance (not while
        # waiting for a gap: a car alongside would see a leader at a negative gap and brake hard).
        ld = self._lane_d
        changing = ld.a != ld.b and t < ld.t0 + ld.T
        world.claim_lane(vehicle, self.lane if changing else None)
        v = max(float(X[i, VX]), 0.0)
        steer = self._lateral(X[i], s, d, t)

        # Longitudinal: IDM behind the nearest car ahead that occupies a lane the host occupies or targets.
        lead = world.lead_vehicle(vehicle, self.lane, occupancy=occ)
        v0 = min(self.target_speed_mps, float(self.profile(np.array([s]))[0]))
        if lead is not None:
            gap, dv = lead.gap_m, v - lead.speed_mps
        else:
            gap, dv = math.inf, 0.0
        self.last_gap_m = gap
        accel = float(
            idm_accel(
                np.array([v]),
                np.array([v0]),
                np.array([gap]),
                np.array([dv]),
                cfg.accel_mps2,
                cfg.comfort_decel_mps2,
                cfg.min_gap_m,
                cfg.headway_s,
            )[0]
        )
        return steer, accel
