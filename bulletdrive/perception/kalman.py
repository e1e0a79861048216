"""The paper's 1-D Kalman filter on the curvature κ (random-walk model, filterpy)."""
from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter


class CurvatureKalman:
    """κ as a random walk: x_k = x_{k-1} + w (variance Q), z_k = x_k + v (variance R).

    The first measurement initialises the state (with variance R), so there is no warm-up bias from an
    arbitrary prior; a frame without a measurement only predicts (the variance grows by Q).
    """

    def __init__(self, r: float = 0.01, q: float = 0.0001) -> None:
        self.r = float(r)
        self.q = float(q)
        self.reset()

    def reset(self) -> None:
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.F = np.array([[1.0]])
        kf.H = np.array([[1.0]])
        kf.R = np.array([[self.r]])
        kf.Q = np.array([[self.q]])
        kf.P = np.array([[self.r]])
        self._kf = kf
        self.initialised = False

    @property
    def value(self) -> float:
        """Current estimate of κ [1/m] (NaN before the first measurement)."""
        return float(self._kf.x[0, 0]) if self.initialised else math.nan

    @property
    def variance(self) -> float:
        return float(self._kf.P[0, 0]) if self.initialised else math.inf

    def step(self, z: float | None) -> float:
        """One frame: predict, then update with measurement ``z`` [1/m] when it is finite. Returns κ."""
        if not self.initialised:
            if z is None or not math.isfinite(z):
                return math.nan
            self._kf.x = np.array([[float(z)]])
            self._kf.P = np.array([[self.r]])
            self.initialised = True
            return self.value
        self._kf.predict()
        if z is not None and math.isfinite(z):
            self._kf.update(np.array([[float(z)]]))
        return self.value
