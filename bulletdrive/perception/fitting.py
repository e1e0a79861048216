"""Parallel lane-line fit and the driving path (paper §III-B, steps 2-3).

Two lines in the metric top-down view share a quadratic shape: y = a x² + b x + c_l (left) and
y = a x² + b x + c_r (right), x forward and y left in the vehicle frame [m]. The parameters
θ = (a, b, c_l, c_r) are estimated by recursive least squares with exponential forgetting over frames.
The driving path is the quadratic through the start and end of the middle line with the lines' tangent at the
start; its curvature at x_s is κ0 = f''/(1 + f'²)^{3/2}.
"""
from __future__ import annotations

import math

import numpy as np


class ParallelQuadraticRLS:
    """Recursive least squares for θ = (a, b, c_l, c_r), information form with forgetting.

    Each :meth:`update` adds one frame: the information matrix and vector are scaled by λ and the frame's
    normal equations (normalised by its point count, so every frame weighs the same) are added. This is exactly
    exponentially weighted RLS (the estimate equals the weighted batch least squares solution); the information
    form is used because a frame brings hundreds of points at once.
    """

    def __init__(self, forgetting: float = 0.3, ridge: float = 1e-6) -> None:
        self.forgetting = float(forgetting)
        self.ridge = float(ridge)
        self.reset()

    def reset(self) -> None:
        self.A = np.zeros((4, 4))
        self.g = np.zeros(4)
        self.theta = np.full(4, np.nan)
        self.frames = 0

    @staticmethod
    def design(x: np.ndarray, left: np.ndarray) -> np.ndarray:
        """Regressor rows [x², x, 1, 0] for left-line points and [x², x, 0, 1] for right-line points."""
        x = np.asarray(x, dtype=float)
        left = np.asarray(left, dtype=bool)
        H = np.empty((len(x), 4))
        H[:, 0] = x * x
        H[:, 1] = x
        H[:, 2] = left
        H[:, 3] = ~left
        return H

    @staticmethod
    def normal_equations(x: np.ndarray, y: np.ndarray, left: np.ndarray,
                         w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Weighted normal equations (HᵀWH, HᵀWy), normalised by the total weight."""
        H = ParallelQuadraticRLS.design(x, left)
        w = np.ones(len(H)) if w is None else np.asarray(w, dtype=float)
        total = max(float(w.sum()), 1e-12)
        Hw = H * w[:, None]
        return Hw.T @ H / total, Hw.T @ np.asarray(y, dtype=float) / total

    @staticmethod
    def solve(x: np.ndarray, y: np.ndarray, left: np.ndarray, ridge: float = 1e-6,
              w: np.ndarray | None = None, prior: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """One-frame weighted least squares θ (no memory); ``prior`` = (a_prior, weight) adds a pseudo
        observation of a. NaN when ill posed."""
        A, g = ParallelQuadraticRLS.normal_equations(x, y, left, w)
        A[0, 0] += prior[1]
        g[0] += prior[1] * prior[0]
        try:
            return np.linalg.solve(A + ridge * np.eye(4), g)
        except np.linalg.LinAlgError:
            return np.full(4, np.nan)

    def update(self, x: np.ndarray, y: np.ndarray, left: np.ndarray, w: np.ndarray | None = None,
               prior: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Add one frame of points (x, y) [m] labelled left/right, weights ``w`` (and a pseudo observation
        ``prior`` = (a_prior, weight) of a); returns the new θ."""
        A, g = self.normal_equations(x, y, left, w)
        A[0, 0] += prior[1]
        g[0] += prior[1] * prior[0]
        lam = self.forgetting if self.frames else 0.0
        self.A = lam * self.A + A
        self.g = lam * self.g + g
        try:
            self.theta = np.linalg.solve(self.A + self.ridge * np.eye(4), self.g)
        except np.linalg.LinAlgError:
            self.theta = np.full(4, np.nan)
        self.frames += 1
        return self.theta


def fit_fixed_shape(a: float, x: np.ndarray, y: np.ndarray, left: np.ndarray,
                    w: np.ndarray | None = None, b_prior: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Weighted least squares of (b, c_l, c_r) with the quadratic coefficient ``a`` held fixed: the near-range
    refit for Δ and ψ. ``b_prior`` = (b0, weight) adds the pseudo observation b = b0 with ``weight`` in units
    of one point of mean weight. Returns θ = (a, b, c_l, c_r); NaN when ill posed."""
    H = ParallelQuadraticRLS.design(x, left)
    w = np.ones(len(H)) if w is None else np.asarray(w, dtype=float)
    sw = np.sqrt(w)
    rhs = (np.asarray(y, dtype=float) - a * H[:, 0]) * sw
    M = H[:, 1:] * sw[:, None]
    if b_prior[1] > 0:
        s0 = math.sqrt(b_prior[1] * float(np.mean(w)))
        M = np.vstack([M, [s0, 0.0, 0.0]])
        rhs = np.append(rhs, s0 * b_prior[0])
    sol, _, rank, _ = np.linalg.lstsq(M, rhs, rcond=None)
    if rank < 3:
        return np.full(4, np.nan)
    return np.array([a, *sol])


def line_rms_residual(theta: np.ndarray | tuple, points: np.ndarray, left: bool) -> float:
    """RMS lateral distance [m] of top-down points (N, >=2) to the left (``left``) or right line of the
    parallel fit θ = (a, b, c_l, c_r); NaN without points or without a finite fit."""
    a, b, cl, cr = (float(v) for v in theta)
    c = cl if left else cr
    p = np.asarray(points, float)
    if p.ndim != 2 or not len(p) or not all(math.isfinite(v) for v in (a, b, c)):
        return math.nan
    r = p[:, 1] - (a * p[:, 0] ** 2 + b * p[:, 0] + c)
    return float(np.sqrt(np.mean(r**2)))


def center_path(theta: np.ndarray, x_s: float, x_f: float) -> np.ndarray:
    """The driving path f(x) = a x² + b x + c (paper step 3): through the middle line's points at x_s and x_f
    with the lines' tangent at x_s. Returns (a, b, c)."""
    a, b, cl, cr = (float(v) for v in theta)

    def mid(x: float) -> float:
        return a * x * x + b * x + 0.5 * (cl + cr)

    slope = 2 * a * x_s + b
    # Conditions: f(x_s) = m(x_s), f(x_f) = m(x_f), f'(x_s) = m'(x_s).
    M = np.array([[x_s * x_s, x_s, 1.0], [x_f * x_f, x_f, 1.0], [2 * x_s, 1.0, 0.0]])
    rhs = np.array([mid(x_s), mid(x_f), slope])
    try:
        return np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError:
        return np.array([a, b, 0.5 * (cl + cr)])


def curvature_at(coeffs: np.ndarray, x: float) -> float:
    """κ0 = f''(x) / (1 + f'(x)²)^{3/2} of y = a x² + b x + c [1/m] (positive turning left)."""
    a, b = float(coeffs[0]), float(coeffs[1])
    d1 = 2 * a * x + b
    return 2 * a / (1 + d1 * d1) ** 1.5


def offset_from_path(coeffs: np.ndarray) -> float:
    """Δ from the path at x = 0: the CG's distance to the line, positive when the line passes to its right
    (−c·cos ψ with tan ψ = −b) [m]."""
    b, c = float(coeffs[1]), float(coeffs[2])
    return -c / math.sqrt(1 + b * b)


def heading_from_path(coeffs: np.ndarray) -> float:
    """ψ = −atan(f'(0)): vehicle yaw minus path tangent [rad]."""
    return -math.atan(float(coeffs[1]))
