"""Linear lateral/heading error dynamics of a single-track vehicle along a path, with a first-order steering
actuator. Used by the MPC (prediction model), by latency compensation and by tests.

State x = (e_y, ė_y, e_ψ, ė_ψ, δ): lateral error of the CG to the path [m] (positive left of it), its rate
[m/s], heading error (vehicle yaw minus path tangent) [rad], its rate [rad/s], actual road-wheel angle [rad].
Input u = commanded road-wheel angle [rad]; disturbance w = path curvature κ [1/m] (positive left).

``dynamic`` is the linear-tyre error model of Rajamani (Vehicle Dynamics and Control, eq. 2.45) with axle
cornering stiffnesses; ``kinematic`` is the small-angle kinematic bicycle referenced at the CG (ė_y and ė_ψ
then stay zero and are not used). The actuator is δ̇ = (u − δ)/τ.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy.linalg import expm

from bulletdrive.types import VehicleParams

ModelKind = Literal["dynamic", "kinematic"]
NX = 5
EY, EYD, EPSI, EPSID, DELTA = range(NX)


def continuous_matrices(v: float, p: VehicleParams, kind: ModelKind = "dynamic",
                        v_min: float = 3.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, E) of ẋ = A x + B u + E κ at longitudinal speed ``v`` [m/s] (clamped below at ``v_min``, where
    the dynamic model's 1/v terms stay well conditioned)."""
    v = max(float(v), v_min)
    A = np.zeros((NX, NX))
    B = np.zeros(NX)
    E = np.zeros(NX)
    tau = max(p.steer_tau_s, 1e-3)
    A[DELTA, DELTA] = -1.0 / tau
    B[DELTA] = 1.0 / tau
    if kind == "dynamic":
        m, iz, lf, lr, cf, cr = p.mass_kg, p.iz_kgm2, p.lf_m, p.lr_m, p.cf_npr, p.cr_npr
        A[EY, EYD] = 1.0
        A[EYD, EYD] = -(cf + cr) / (m * v)
        A[EYD, EPSI] = (cf + cr) / m
        A[EYD, EPSID] = (cr * lr - cf * lf) / (m * v)
        A[EYD, DELTA] = cf / m
        E[EYD] = ((cr * lr - cf * lf) / (m * v) - v) * v
        A[EPSI, EPSID] = 1.0
        A[EPSID, EYD] = (cr * lr - cf * lf) / (iz * v)
        A[EPSID, EPSI] = (cf * lf - cr * lr) / iz
        A[EPSID, EPSID] = -(cf * lf * lf + cr * lr * lr) / (iz * v)
        A[EPSID, DELTA] = cf * lf / iz
        E[EPSID] = -(cf * lf * lf + cr * lr * lr) / iz
    elif kind == "kinematic":
        L = p.wheelbase_m
        A[EY, EPSI] = v
        A[EY, DELTA] = v * p.lr_m / L
        A[EPSI, DELTA] = v / L
        E[EPSI] = -v
    else:
        raise ValueError(f"unknown model kind {kind!r}")
    return A, B, E


def discretize(A: np.ndarray, B: np.ndarray, E: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """Exact zero-order-hold discretisation (u and κ constant over ``dt`` [s]) via the matrix exponential of
    the augmented system."""
    M = np.zeros((NX + 2, NX + 2))
    M[:NX, :NX] = A
    M[:NX, NX] = B
    M[:NX, NX + 1] = E
    Md = expm(M * dt)
    return Md[:NX, :NX], Md[:NX, NX], Md[:NX, NX + 1]


def steady_state_per_curvature(v: float, p: VehicleParams, kind: ModelKind = "dynamic",
                               v_min: float = 3.0) -> tuple[float, float]:
    """(e_ψ, δ) per unit curvature at steady cornering with zero lateral error: multiply by κ to get the
    heading-error and steering references [rad·m] (the dynamic model's sideslip and understeer included)."""
    if kind == "kinematic":
        return -p.lr_m, p.wheelbase_m
    A, _, E = continuous_matrices(v, p, kind, v_min)
    # Rows ë_y = 0 and ë_ψ = 0 with ė_y = ė_ψ = 0, δ = u: solve for (e_ψ, δ) at κ = 1.
    M = np.array([[A[EYD, EPSI], A[EYD, DELTA]], [A[EPSID, EPSI], A[EPSID, DELTA]]])
    rhs = -np.array([E[EYD], E[EPSID]])
    e_psi, delta = np.linalg.solve(M, rhs)
    return float(e_psi), float(delta)


def measured_state(e_y: float, e_psi: float, kappa: float, vx: float, vy: float, yaw_rate: float,
                   steer: float, kind: ModelKind = "dynamic") -> np.ndarray:
    """Error state from path-relative errors and the vehicle's own sensors (speeds, yaw rate, steering)."""
    if kind == "kinematic":
        return np.array([e_y, 0.0, e_psi, 0.0, steer])
    return np.array([e_y, vy + vx * math.sin(e_psi), e_psi, yaw_rate - vx * kappa, steer])


def propagate(x: np.ndarray, u: float, kappa: float, v: float, dt: float, p: VehicleParams,
              kind: ModelKind = "dynamic", v_min: float = 3.0) -> np.ndarray:
    """x after ``dt`` [s] with the command ``u`` and curvature ``kappa`` held (latency compensation)."""
    if dt <= 0.0:
        return np.asarray(x, dtype=float).copy()
    A, B, E = continuous_matrices(v, p, kind, v_min)
    Ad, Bd, Ed = discretize(A, B, E, dt)
    return Ad @ x + Bd * u + Ed * kappa
