"""The path every lateral controller tracks: the latest valid :class:`~bulletdrive.types.PathEstimate`,
moved into the current vehicle frame by odometry, and held when perception drops out.

Latency compensation: an estimate describes the road as seen at its image time ``path.t``; the tracker keeps a
short history of the vehicle's own poses (odometry), interpolates the pose at ``path.t`` and expresses the
path in the current vehicle frame, so e_y and e_ψ are those of *now*, not of the image.

Lost perception (design §10): when the estimate is invalid the last valid path is held for at most
``hold_s`` seconds (status ``held``); its curvature beyond the range the camera saw decays to zero with
distance (``decay_m``), since the road there was never observed. After ``hold_s`` the status is ``lost``:
lateral controllers relax the steering to zero and the longitudinal controller brakes.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bulletdrive.types import PathEstimate, VehicleState

PathStatus = Literal["fresh", "held", "lost", "none"]


@dataclass(frozen=True)
class PathHoldConfig:
    """How the controllers use, compensate and hold the perceived path."""

    hold_s: float = 1.5
    """Longest time the last valid path is used after perception drops out [s]."""
    decay_m: float = 15.0
    """Beyond the fitted range, the held curvature decays to zero with this distance constant [m]."""
    fresh_s: float = 0.5
    """A valid path older than this (image time to now) counts as ``held`` even if the input is valid [s]."""
    curvature_source: Literal["filtered", "quadratic"] = "quadratic"
    """``quadratic``: the centre quadratic (a, b, c) as fitted, fused over frames like the offset and heading
    (no filter lag: the Kalman-filtered κ lags a clothoid by about a second at the paper's noise settings);
    ``filtered``: the estimate's Kalman-filtered κ, constant over the seen range."""
    preview_m: float = 60.0
    """Length of the sampled path ahead of the vehicle [m]."""
    step_m: float = 1.0
    """Spacing of the sampled path [m]."""
    history_s: float = 4.0
    """Odometry history kept for latency compensation [s]."""
    fusion_gain: float = 0.4
    """Weight of a new measurement's offset and heading against the previous path moved by odometry into the
    new image's frame (1: no fusion). The road does not move, so this averages perception noise without
    lagging the car's own motion."""
    fusion_huber_m: float = 0.15
    """A measurement inside the outlier gate that deviates from the predicted path by more than this (the
    largest deviation up to ``outlier_gate_ahead_m`` ahead) is fused with a reduced weight; ordinary noise
    (a few cm) is fused at the full gain. If it agrees (within this) with the previous measurement moved by
    odometry, perception is consistent and the tracked path is probably what is off (a curvature step the
    fused path lags, a long hold): Huber weight ``fusion_gain × fusion_huber_m / deviation``, one frame moves
    the path by at most 6 cm and a run of such frames pulls it steadily over. If it disagrees with the
    previous measurement as well (where that one saw the same stretch of road), perception is erratic (a car
    covering a line): redescending weight
    ``fusion_gain × (fusion_huber_m / deviation)²`` (a frame 0.5 m off moves the path by 1.8 cm), so a run
    of erratic frames just inside the gate cannot walk the path away; 0 disables [m]."""
    outlier_gate_m: float = 0.6
    """A measurement whose path differs from the predicted one by more than this anywhere from the vehicle
    to ``outlier_gate_ahead_m`` ahead is ignored like a missing frame (the path is held) [m] ..."""
    outlier_gate_ahead_m: float = 10.0
    """The outlier gate and the fusion weight compare the paths from the image's vehicle position to this far
    ahead [m]."""
    outlier_reset_s: float = 1.0
    """... unless such measurements, each agreeing with the previous one moved by odometry (within the
    gate), have come in for this long: then the held path was the wrong one and the tracker starts over from
    the latest measurement. Measurements that disagree with the path and with each other (erratic
    perception, e.g. a car beside the lane confusing the segmentation) never reset it; the path is then held
    and, after ``hold_s``, lost [s]."""
    lost_steer_tau_s: float = 1.0
    """Once the path is lost, the steering command relaxes to zero with this time constant [s]."""

    def __post_init__(self) -> None:
        from bulletdrive.config import check_ranges

        inf = math.inf
        check_ranges(self, {"hold_s": (0, 60.0), "decay_m": (1e-3, inf), "fresh_s": (0, 60.0),
                            "preview_m": (1.0, 1000.0), "step_m": (0.05, 100.0), "history_s": (0, 60.0),
                            "fusion_gain": (0, 1.0), "outlier_gate_m": (0, inf), "outlier_gate_ahead_m": (0, inf),
                            "fusion_huber_m": (0, inf), "outlier_reset_s": (0, 60.0),
                            "lost_steer_tau_s": (0, 600.0)})
        if self.preview_m / self.step_m > 20_000:
            raise ValueError(f"preview_m / step_m = {self.preview_m / self.step_m:.0f} samples; at most 20000")


@dataclass(frozen=True)
class LocalPath:
    """The tracked path in the current vehicle frame (ISO 8855, origin at the CG)."""

    status: PathStatus
    e_y: float
    """Lateral error of the CG to the path, positive when the vehicle is left of it [m]."""
    e_psi: float
    """Heading error: vehicle yaw minus path tangent [rad]."""
    kappa0: float
    """Path curvature at the vehicle [1/m]."""
    s: np.ndarray
    """Arc length of the samples ahead, starting at 0 at the vehicle's projection [m]."""
    xy: np.ndarray
    """(M, 2) path points in the current vehicle frame [m]."""
    kappa: np.ndarray
    """(M,) curvature at the samples [1/m]."""
    age_s: float
    """Time since the image the path came from [s]."""

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        """Curvature at arc length ``s`` ahead [1/m] (held constant past the last sample)."""
        return np.interp(s, self.s, self.kappa)


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def path_quadratic(path: PathEstimate,
                   curvature_source: str = "filtered") -> tuple[float, float, float] | None:
    """(a, b, c) of the centre path y = a x² + b x + c in the estimate's vehicle frame, using the estimate's
    default lateral offset and heading at x = 0; None if the estimate is unusable."""
    if not path.valid:
        return None
    a, b, c = (float(v) for v in path.center)
    if math.isfinite(path.offset_m):
        c = -float(path.offset_m)
    if math.isfinite(path.heading_rad):
        b = -math.tan(float(path.heading_rad))
    if curvature_source == "filtered" and math.isfinite(path.curvature_1pm) and math.isfinite(b):
        a = 0.5 * float(path.curvature_1pm) * (1.0 + b * b) ** 1.5
    if not _finite(a, b, c):
        return None
    return a, b, c


class PathTracker:
    """Holds the latest valid path with the vehicle pose it refers to and produces a :class:`LocalPath`."""

    def __init__(self, config: PathHoldConfig = PathHoldConfig()) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._history: deque[tuple[float, float, float, float]] = deque()
        self._quad: tuple[float, float, float] | None = None
        self._kappa = math.nan
        self._x_end = math.nan
        self._pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._path_t = math.nan
        self._last_input: PathEstimate | None = None
        self._input_ok = False
        self._raw: tuple[tuple[float, float, float], tuple[float, float, float], float, float] | None = None
        """Latest valid measurement, fused or not: (quadratic, image pose, end of its seen range [m], image
        time [s])."""
        self._candidate: tuple[tuple[float, float, float], tuple[float, float, float], float] | None = None
        """Latest outlier: (quadratic, image pose, time of the first outlier of the consistent run)."""
        self.outliers = 0
        """Measurements ignored: they disagreed with the held path by more than the gate, or (once the path
        was lost) with the previous measurement."""
        self.rejected = 0
        """Number of distinct estimates that were invalid or non-finite."""

    def _pose_at(self, t: float) -> tuple[float, float, float]:
        h = self._history
        if not math.isfinite(t) or t >= h[-1][0]:
            return h[-1][1:]
        if t <= h[0][0]:
            return h[0][1:]
        ts = np.fromiter((e[0] for e in h), float, len(h))
        i = int(np.searchsorted(ts, t))
        t0, x0, y0, a0 = h[i - 1]
        t1, x1, y1, a1 = h[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        da = math.atan2(math.sin(a1 - a0), math.cos(a1 - a0))
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0), a0 + w * da

    def update(self, state: VehicleState, path: PathEstimate | None) -> LocalPath:
        """Record odometry, accept ``path`` if it is a new valid estimate, and return the path as seen now."""
        cfg = self.config
        h = self._history
        if h and state.t < h[-1][0]:
            h.clear()  # time went backwards: a new run
        h.append((state.t, state.x, state.y, state.yaw))
        while len(h) > 2 and h[0][0] < state.t - cfg.history_s:
            h.popleft()
        if path is not None and path is not self._last_input:
            self._last_input = path
            quad = path_quadratic(path, cfg.curvature_source)
            self._input_ok = quad is not None
            if quad is None:
                self.rejected += 1
            else:
                t_img = float(path.t) if math.isfinite(path.t) else state.t
                self._accept(quad, float(path.curvature_1pm), path.x_range_m, min(t_img, state.t))
        if self._quad is None:
            return LocalPath("none", math.nan, math.nan, math.nan, np.zeros(1), np.zeros((1, 2)), np.zeros(1),
                             math.inf)
        age = state.t - self._path_t
        if age > cfg.hold_s:
            status: PathStatus = "lost"
        elif path is not None and path is self._last_input and self._input_ok and age <= cfg.fresh_s:
            status = "fresh"
        else:
            status = "held"
        return self._local(state, status, age)

    def _accept(self, quad: tuple[float, float, float], kappa: float, x_range: tuple[float, float],
                t_img: float) -> None:
        """Take a new measurement of the path, fused with the previous one moved into the new image frame."""
        cfg = self.config
        pose = self._pose_at(t_img)
        x_end = float(x_range[1]) if math.isfinite(x_range[1]) else 30.0
        x_start = float(x_range[0]) if math.isfinite(x_range[0]) else 0.0
        a, b, c = quad
        w = cfg.fusion_gain
        x0, x1 = max(0.0, min(x_start, 5.0)), max(x_end, 10.0)
        if self._quad is not None and t_img - self._path_t > cfg.hold_s:
            if not self._confirmed(quad, pose, t_img, x0, x1):
                self.outliers += 1
                self._raw = (quad, pose, x_end, t_img)
                return  # re-acquisition waits for a second, agreeing measurement
        elif self._quad is not None:
            pred = self._moved(pose, x0, x1)
            dev = self._deviation(pred, quad)
            if dev > cfg.outlier_gate_m:
                self.outliers += 1
                if not self._restart_on(quad, pose, t_img, x0, x1):
                    self._raw = (quad, pose, x_end, t_img)
                    return  # an outlier: keep the held path
            else:
                self._candidate = None
                if w < 1.0:
                    w *= self._fusion_weight(dev, quad, pose, x0, x1)
                    b = w * b + (1.0 - w) * pred[1]
                    c = w * c + (1.0 - w) * pred[2]
                    if cfg.curvature_source == "quadratic":
                        a = w * a + (1.0 - w) * pred[0]
        self._candidate = None
        self._raw = (quad, pose, x_end, t_img)
        self._quad = (a, b, c)
        self._kappa = kappa if cfg.curvature_source == "filtered" and math.isfinite(kappa) else math.nan
        self._x_end = x_end
        self._path_t = t_img
        self._pose = pose

    def _confirmed(self, quad: tuple[float, float, float], pose: tuple[float, float, float], t_img: float,
                   x0: float, x1: float) -> bool:
        """Once the path was lost (the held one is older than ``hold_s``, so there is nothing to gate on):
        True when the previous measurement, at most ``hold_s`` old and covering the same stretch of road,
        agrees with this one within the outlier gate once moved by odometry. A single frame of erratic
        perception after a dropout can then not steer the car; two consistent ones re-acquire the path."""
        raw = self._raw
        if raw is None or t_img - raw[3] > self.config.hold_s or not self._saw_ahead(raw, pose):
            return False
        prev = self._moved(pose, x0, x1, quad=raw[0], from_pose=raw[1])
        return self._deviation(prev, quad) <= self.config.outlier_gate_m

    def _saw_ahead(self, raw: tuple, pose: tuple[float, float, float]) -> bool:
        """Whether the measurement ``raw`` saw the road from ``pose`` to ``outlier_gate_ahead_m`` ahead."""
        return (math.hypot(pose[0] - raw[1][0], pose[1] - raw[1][1]) + self.config.outlier_gate_ahead_m
                <= raw[2])

    def _fusion_weight(self, dev: float, quad: tuple[float, float, float], pose: tuple[float, float, float],
                       x0: float, x1: float) -> float:
        """Factor of ``fusion_gain`` for an in-gate measurement ``dev`` metres off the predicted path (see
        :attr:`PathHoldConfig.fusion_huber_m`)."""
        h = self.config.fusion_huber_m
        if h <= 0 or dev <= h:
            return 1.0
        raw = self._raw
        if raw is None or not self._saw_ahead(raw, pose):
            return h / dev  # no earlier frame saw this stretch of road (a gap): no sign of erratic perception
        prev = self._moved(pose, x0, x1, quad=raw[0], from_pose=raw[1])
        if self._deviation(prev, quad) <= h:
            return h / dev  # consistent with the previous frame: the tracked path is probably off
        return (h / dev) ** 2  # erratic: disagrees with the path and with the previous frame

    def _deviation(self, pred: tuple[float, float, float], quad: tuple[float, float, float]) -> float:
        """Disagreement of two paths in one frame [m]: the largest lateral distance between them from the
        vehicle to ``outlier_gate_ahead_m`` ahead (five points; catches heading and curvature outliers, and
        an offset error that a wrong heading and curvature cancel at one distance)."""
        xs = np.linspace(0.0, self.config.outlier_gate_ahead_m, 5)
        da, db, dc = (p - q for p, q in zip(pred, quad))
        return float(np.max(np.abs(da * xs * xs + db * xs + dc)))

    def _restart_on(self, quad: tuple[float, float, float], pose: tuple[float, float, float], t_img: float,
                    x0: float, x1: float) -> bool:
        """Record an outlier; True when the outliers have agreed with each other for ``outlier_reset_s``."""
        cand = self._candidate
        t_first = t_img
        if cand is not None:
            prev = self._moved(pose, x0, x1, quad=cand[0], from_pose=cand[1])
            if self._deviation(prev, quad) <= self.config.outlier_gate_m:
                t_first = cand[2]
        self._candidate = (quad, pose, t_first)
        return t_img - t_first >= self.config.outlier_reset_s - 1e-9

    def _moved(self, pose: tuple[float, float, float], x0: float, x1: float,
               quad: tuple[float, float, float] | None = None,
               from_pose: tuple[float, float, float] | None = None) -> tuple[float, float, float]:
        """The held quadratic (or ``quad`` seen from ``from_pose``) expressed in the frame of ``pose``
        (least-squares refit over [x0, x1])."""
        a, b, c = self._quad if quad is None else quad  # type: ignore[misc]
        px, py, pyaw = self._pose if from_pose is None else from_pose
        qx, qy, qyaw = pose
        cp, sp = math.cos(pyaw), math.sin(pyaw)
        dx = cp * (qx - px) + sp * (qy - py)
        dy = -sp * (qx - px) + cp * (qy - py)
        dyaw = qyaw - pyaw
        xs = dx + np.linspace(x0, x1, 12)
        ys = a * xs**2 + b * xs + c
        cy, sy = math.cos(dyaw), math.sin(dyaw)
        rx, ry = xs - dx, ys - dy
        xn, yn = cy * rx + sy * ry, -sy * rx + cy * ry
        A = np.stack([xn**2, xn, np.ones_like(xn)], axis=1)
        sol = np.linalg.lstsq(A, yn, rcond=None)[0]
        return float(sol[0]), float(sol[1]), float(sol[2])

    def _local(self, state: VehicleState, status: PathStatus, age: float) -> LocalPath:
        cfg = self.config
        a, b, c = self._quad  # type: ignore[misc]
        px, py, pyaw = self._pose
        # Current vehicle pose in the frame of the path's image.
        cp, sp = math.cos(pyaw), math.sin(pyaw)
        dxw, dyw = state.x - px, state.y - py
        dx = cp * dxw + sp * dyw
        dy = -sp * dxw + cp * dyw
        dyaw = math.atan2(math.sin(state.yaw - pyaw), math.cos(state.yaw - pyaw))
        # Samples of the centre path in the image frame, from the vehicle's projection forward.
        n = max(2, int(cfg.preview_m / cfg.step_m) + 1)
        xs = dx + np.arange(n) * cfg.step_m
        in_range = xs <= self._x_end
        ys = a * xs**2 + b * xs + c
        slope = 2.0 * a * xs + b
        if math.isfinite(self._kappa):
            kap = np.full(n, self._kappa)  # the estimate's (filtered) road curvature, over the seen range
        else:
            kap = 2.0 * a / (1.0 + slope**2) ** 1.5
        if not in_range.all():
            # Beyond the seen range: integrate the curvature decaying with distance from the end point.
            x_e = max(self._x_end, dx)
            y_e = a * x_e**2 + b * x_e + c
            th_e = math.atan(2.0 * a * x_e + b)
            k_e = self._kappa if math.isfinite(self._kappa) \
                else 2.0 * a / (1.0 + (2.0 * a * x_e + b) ** 2) ** 1.5
            s_out = (xs[~in_range] - x_e)
            ks = k_e * np.exp(-s_out / cfg.decay_m)
            th = th_e + k_e * cfg.decay_m * (1.0 - np.exp(-s_out / cfg.decay_m))
            ds = np.diff(np.concatenate([[0.0], s_out]))
            thm = np.concatenate([[th_e], th[:-1]]) * 0.5 + th * 0.5
            xs = xs.copy()
            xs[~in_range] = x_e + np.cumsum(ds * np.cos(thm))
            ys[~in_range] = y_e + np.cumsum(ds * np.sin(thm))
            kap[~in_range] = ks
        # Into the current vehicle frame.
        cy, sy = math.cos(dyaw), math.sin(dyaw)
        rx, ry = xs - dx, ys - dy
        xy = np.stack([cy * rx + sy * ry, -sy * rx + cy * ry], axis=1)
        seg = np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1]))
        s = np.concatenate([[0.0], np.cumsum(seg)])
        y0 = a * dx**2 + b * dx + c
        t0 = math.atan(2.0 * a * dx + b)
        e_y = (dy - y0) * math.cos(t0)
        e_psi = math.atan2(math.sin(dyaw - t0), math.cos(dyaw - t0))
        return LocalPath(status, float(e_y), float(e_psi), float(kap[0]), s, xy, kap, float(age))
