"""Ego-motion compensated memory of the ego-line points of the last frames (the paper's "average of the last 5
maps", done in the metric top-down view where the vehicle's motion can be undone).

Averaging probability maps in the image erases whatever moves in the image (dashes, the far field, everything
during a heading change). Here the top-down points of the last frames' ego lines are moved into the current
vehicle frame with the vehicle's odometry (speed and yaw rate over the time between frames) and added to this
frame's points: a dash that has left the image below is still there, 1-2 m ahead of or behind the CG, so Δ at
x = 0 becomes an interpolation instead of an extrapolation.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

Odometry = tuple[float, float] | tuple[float, float, float]
"""(speed [m/s], yaw rate [rad/s]) or (speed, yaw rate, sideslip [rad]) of the CG since the previous frame."""


def odometry_between(t0: float, x0: float, y0: float, yaw0: float,
                     t1: float, x1: float, y1: float, yaw1: float) -> tuple[float, float, float] | None:
    """(speed, yaw rate, sideslip) of the CG between two poses (world x, y [m], yaw [rad]) at t0 < t1 [s]: the
    chord length over the time, the yaw change over the time and the chord's angle to the mean heading. On a
    curve the CG moves sideways (sideslip ≈ 0.6 m × κ for the default car, 1 cm per 10 Hz frame at R = 60 m):
    undoing the motion without it moves remembered points that much per frame of age. None for t1 <= t0."""
    dt = t1 - t0
    if not dt > 0:
        return None
    dyaw = math.remainder(yaw1 - yaw0, 2 * math.pi)
    dist = math.hypot(x1 - x0, y1 - y0)
    slip = math.remainder(math.atan2(y1 - y0, x1 - x0) - yaw0 - 0.5 * dyaw, 2 * math.pi) if dist > 1e-9 else 0.0
    return dist / dt, dyaw / dt, slip


def motion_transform(points: np.ndarray, distance_m: float, yaw_change_rad: float,
                     slip_rad: float = 0.0) -> np.ndarray:
    """Vehicle-frame points (N, >=2) of the previous frame in the current frame, after the vehicle drove an arc
    of chord ``distance_m`` while turning by ``yaw_change_rad`` (left positive), the chord at ``slip_rad`` to
    the mean heading (the CG's sideslip). Extra columns are kept."""
    if len(points) == 0:
        return points
    d = yaw_change_rad
    dx, dy = distance_m * math.cos(0.5 * d + slip_rad), distance_m * math.sin(0.5 * d + slip_rad)
    c, s = math.cos(d), math.sin(d)
    out = points.copy()
    px, py = points[:, 0] - dx, points[:, 1] - dy
    out[:, 0] = c * px + s * py
    out[:, 1] = -s * px + c * py
    return out


class LineMemory:
    """The ego-line points (x, y, weight) of up to ``frames`` earlier frames, kept in the current vehicle frame."""

    def __init__(self, frames: int = 5, max_gap_s: float = 0.5) -> None:
        self.frames = int(frames)
        self.max_gap_s = float(max_gap_s)
        self.reset()

    def reset(self) -> None:
        self._items: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=max(self.frames, 1))
        self._t = math.nan

    def __len__(self) -> int:
        return len(self._items) if self.frames > 0 else 0

    def advance(self, t: float, odometry: Odometry | None) -> None:
        """Move the stored points to the frame at time ``t`` [s] with ``odometry`` = (speed [m/s], yaw rate
        [rad/s][, sideslip [rad]]) over the interval; without odometry, a usable time step or within
        ``max_gap_s``, forget."""
        dt = t - self._t
        ok = (odometry is not None and math.isfinite(dt) and 0.0 < dt <= self.max_gap_s
              and all(math.isfinite(v) for v in odometry))
        self._t = t
        if not ok:
            self._items.clear()
            return
        dist, dyaw = float(odometry[0]) * dt, float(odometry[1]) * dt
        slip = float(odometry[2]) if len(odometry) > 2 else 0.0
        self._items = deque(((motion_transform(l, dist, dyaw, slip), motion_transform(r, dist, dyaw, slip))
                             for l, r in self._items), maxlen=self._items.maxlen)

    def push(self, left: np.ndarray, right: np.ndarray) -> None:
        """Store this frame's ego-line points (N, 3)."""
        if self.frames > 0:
            self._items.append((left.copy(), right.copy()))

    def matched(self, theta: np.ndarray, tol_m: float, weight: float, x_min: float, x_max: float
                ) -> tuple[np.ndarray, np.ndarray]:
        """The stored points with x in [x_min, x_max] assigned to this frame's ego lines θ = (a, b, c_l, c_r):
        each stored line (one frame, one side) joins the line its points lie nearest to (median distance)
        when that is below ``tol_m``, else it is dropped. After a lane change the old left line is the new
        right line (or the reverse) and is kept as such. Weights scaled by ``weight``: (left, right)."""
        a, b, cl, cr = (float(v) for v in theta)
        out: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
        for item in self._items if len(self) else ():
            for p in item:
                p = p[(p[:, 0] >= x_min) & (p[:, 0] <= x_max)]
                if len(p) == 0:
                    continue
                base = a * p[:, 0] ** 2 + b * p[:, 0]
                res = [float(np.median(np.abs(p[:, 1] - base - c))) for c in (cl, cr)]
                side = int(res[1] < res[0])
                if res[side] < tol_m:
                    q = p.copy()
                    q[:, 2] *= weight
                    out[side].append(q)
        return tuple(np.concatenate(o) if o else np.zeros((0, 3)) for o in out)  # type: ignore[return-value]
