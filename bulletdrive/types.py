"""Shared value types that cross subsystem boundaries: vehicle parameters and state, lane ground truth,
and the perception output :class:`PathEstimate`. Conventions (design §3): SI units; vehicle frame ISO 8855
(x forward, y left, z up, origin at the CG on the ground); lateral offset positive when the vehicle is left
of the lane centre; heading error = vehicle yaw - lane tangent (positive counter-clockwise); curvature
positive for left turns."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class VehicleParams:
    """Single-track (bicycle) model parameters of a passenger car."""

    mass_kg: float = 1500.0
    """Total mass [kg]."""
    iz_kgm2: float = 2500.0
    """Yaw moment of inertia [kg m^2]."""
    lf_m: float = 1.2
    """CG to front axle [m]."""
    lr_m: float = 1.5
    """CG to rear axle [m]."""
    cf_npr: float = 80000.0
    """Front axle cornering stiffness [N/rad]."""
    cr_npr: float = 100000.0
    """Rear axle cornering stiffness [N/rad]."""
    steer_max_rad: float = 0.5
    """Road-wheel steering angle limit [rad]."""
    steer_rate_max_radps: float = 0.6
    """Steering actuator rate limit [rad/s]."""
    steer_tau_s: float = 0.1
    """Steering actuator first-order lag time constant [s]."""
    accel_max_mps2: float = 3.0
    """Longitudinal acceleration limit [m/s^2]."""
    decel_max_mps2: float = 8.0
    """Braking limit (positive number) [m/s^2]."""
    length_m: float = 4.5
    """Body length [m] (for meshes and contacts)."""
    width_m: float = 1.8
    """Body width [m]."""
    height_m: float = 1.45
    """Body height [m]."""

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m


@dataclass
class VehicleState:
    """Planar state of one vehicle in the world frame plus its actuator state."""

    x: float = 0.0
    """World x of the CG [m]."""
    y: float = 0.0
    """World y of the CG [m]."""
    yaw: float = 0.0
    """Heading, counter-clockwise from world x [rad]."""
    vx: float = 0.0
    """Longitudinal speed in the vehicle frame [m/s]."""
    vy: float = 0.0
    """Lateral speed in the vehicle frame (positive left) [m/s]."""
    yaw_rate: float = 0.0
    """Yaw rate [rad/s]."""
    steer: float = 0.0
    """Actual road-wheel steering angle after the actuator [rad]."""
    t: float = 0.0
    """Simulated time [s]."""

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    def copy(self) -> "VehicleState":
        return VehicleState(**self.__dict__)


@dataclass(frozen=True)
class LaneGroundTruth:
    """Exact lane-relative state of the host, from the track geometry."""

    s_m: float
    """Arc length along the track centerline [m]."""
    lane: int
    """Lane index (0 = rightmost lane)."""
    offset_m: float
    """Δ: CG distance to the ego-lane centre, positive when left of it [m]."""
    heading_rad: float
    """ψ: vehicle yaw minus lane tangent [rad]."""
    curvature_1pm: float
    """κ of the lane centre at the host (positive left) [1/m]."""
    lane_width_m: float
    """Width of the ego lane [m]."""


@dataclass
class PathEstimate:
    """Output of the CNN-PP perception pipeline for one frame (all geometry in the vehicle frame).

    The centre path and lines are quadratics y = a x^2 + b x + c in the vehicle frame (x forward, y left), so
    Δ = -c_center at x = 0 and ψ = -atan(b). ``valid`` is False when no usable path exists; ``reason`` says why.
    Float fields that could not be estimated are NaN.
    """

    valid: bool = False
    reason: str = ""
    offset_m: float = math.nan
    """Default lateral estimate Δ [m] (the one controllers use; see ``offset_source``)."""
    offset_source: str = ""
    """Which estimate ``offset_m`` is: "roi" (the paper's RoI centroids) or "fit" (the fitted centre line)."""
    offset_roi_m: float = math.nan
    """The paper's RoI-centroid Δ = α·Δ0 converted to metres [m]."""
    offset_roi_px: float = math.nan
    """The paper's Δ0 in pixels (image centre minus RoI lane centre) [px]."""
    offset_fit_m: float = math.nan
    """Δ from the fitted centre line at x = 0 [m]."""
    heading_rad: float = math.nan
    """ψ from the fit [rad]."""
    curvature_1pm: float = math.nan
    """κ after the Kalman filter [1/m]."""
    curvature_raw_1pm: float = math.nan
    """κ = β κ0 before filtering [1/m]."""
    lane_width_m: float = math.nan
    offset_available: bool = False
    curvature_available: bool = False
    coeffs: tuple[float, float, float, float] = (math.nan, math.nan, math.nan, math.nan)
    """Parallel fit (a, b, c_left, c_right): y = a x^2 + b x + c [1/m, -, m, m]."""
    center: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    """Centre path quadratic (a, b, c) in the vehicle frame."""
    x_range_m: tuple[float, float] = (math.nan, math.nan)
    """Longitudinal extent [x_s, x_f] of the fitted lines [m]."""
    left_line: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Sampled left line (N, 2) vehicle-frame x, y [m]."""
    right_line: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    center_line: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    timings_ms: dict[str, float] = field(default_factory=dict)
    """Per-stage wall times: "cnn", "pp", "total" [ms]."""
    t: float = math.nan
    """Timestamp of the image [s]."""
    heading_available: bool = False
    """ψ was estimated from this frame's fit."""
    lines_observed: int = 0
    """Ego lines seen in this frame: 2; 1 when the other was placed at the previous frame's lane width; 0."""
    points_left: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Top-down points (N, 2) vehicle-frame x, y [m] of the clusters assigned to the left ego line."""
    points_right: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Top-down points of the clusters assigned to the right ego line [m]."""
    points_other: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Top-down lane points not on the ego lines (other lines, DBSCAN noise) [m]."""
    roi_rows_px: tuple[int, int] = (-1, -1)
    """First and last RoI row used for ``offset_roi_*`` [px]."""
    roi_centroids_px: tuple[float, float] = (math.nan, math.nan)
    """RoI centroid columns (x̄l, x̄r) [px]."""

    def summary(self) -> dict[str, float | bool | str]:
        """The scalar results (validity, Δ estimates, ψ, κ, lane width, availability flags) as a flat dict,
        in a fixed order: what logs and per-frame CSVs record of an estimate."""
        return {"valid": bool(self.valid), "reason": self.reason or "", "offset_m": self.offset_m,
                "offset_source": self.offset_source or "", "offset_roi_m": self.offset_roi_m,
                "offset_roi_px": self.offset_roi_px, "offset_fit_m": self.offset_fit_m,
                "heading_rad": self.heading_rad, "curvature_1pm": self.curvature_1pm,
                "curvature_raw_1pm": self.curvature_raw_1pm, "lane_width_m": self.lane_width_m,
                "offset_available": bool(self.offset_available),
                "curvature_available": bool(self.curvature_available)}

    def center_y(self, x: np.ndarray | float) -> np.ndarray | float:
        """Lateral position of the centre path at longitudinal distance x [m]."""
        a, b, c = self.center
        return a * np.asarray(x) ** 2 + b * np.asarray(x) + c

    @classmethod
    def from_ground_truth(cls, offset_m: float, heading_rad: float, curvature_1pm: float,
                          lane_width_m: float = 3.5, x_range_m: tuple[float, float] = (0.0, 40.0),
                          t: float = math.nan) -> "PathEstimate":
        """An exact path for controller tests: the lane centre as seen from a vehicle at offset Δ and heading
        error ψ on a lane of curvature κ (second-order approximation in the vehicle frame)."""
        b = -math.tan(heading_rad)
        c = -offset_m
        a = 0.5 * curvature_1pm * (1.0 + b * b) ** 1.5
        xs = np.linspace(x_range_m[0], x_range_m[1], 20)
        center = np.stack([xs, a * xs**2 + b * xs + c], axis=1)
        half = 0.5 * lane_width_m
        return cls(valid=True, offset_m=offset_m, offset_source="fit", offset_fit_m=offset_m,
                   heading_rad=heading_rad, curvature_1pm=curvature_1pm, curvature_raw_1pm=curvature_1pm,
                   lane_width_m=lane_width_m, offset_available=True, curvature_available=True,
                   coeffs=(a, b, c + half, c - half), center=(a, b, c), x_range_m=x_range_m,
                   left_line=center + [0.0, half], right_line=center - [0.0, half], center_line=center, t=t)
