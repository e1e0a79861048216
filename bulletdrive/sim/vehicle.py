"""Vehicle dynamics: a dynamic single-track (bicycle) model with linear tyres, a steering actuator (first-order
lag, rate limit, angle limit), longitudinal acceleration limits and a kinematic fallback at low speed.

Pure numpy and vectorised over vehicles: the state of N vehicles is an (N, 7) array with the columns of
:data:`STATE_COLUMNS` (world x, y [m], yaw [rad], vx, vy [m/s] in the vehicle frame, yaw rate [rad/s], actual
road-wheel steering angle [rad]), so that one call steps every car of a world.

Model (ISO 8855, small slip angles):
    α_f = δ - (v_y + l_f r) / v_x,   α_r = -(v_y - l_r r) / v_x,   F_f = C_f α_f,   F_r = C_r α_r
    dv_y/dt = (F_f cos δ + F_r) / m - v_x r,   dr/dt = (l_f F_f cos δ - l_r F_r) / I_z,   dv_x/dt = a
Below ``v_kin_high`` the lateral states are blended (smoothstep in v_x) towards the kinematic bicycle values
v_y = v_x l_r tan δ / L, r = v_x tan δ / L; below ``v_kin_low`` the model is purely kinematic, which stays
well-conditioned down to standstill. The lateral states are integrated with the exact-in-time update of the
linear tyre dynamics at frozen v_x and δ (matrix exponential of the 2x2 system), so the step is stable for any
dt; the pose uses the mid-step velocities. Speed never goes below zero (no reverse gear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bulletdrive.types import VehicleParams, VehicleState

STATE_COLUMNS = ("x", "y", "yaw", "vx", "vy", "yaw_rate", "steer")
X, Y, YAW, VX, VY, R, STEER = range(7)


@dataclass(frozen=True)
class ParamArrays:
    """Per-vehicle parameters of N vehicles as arrays of shape (N,), for the vectorised step."""

    mass: np.ndarray
    iz: np.ndarray
    lf: np.ndarray
    lr: np.ndarray
    cf: np.ndarray
    cr: np.ndarray
    steer_max: np.ndarray
    steer_rate_max: np.ndarray
    steer_tau: np.ndarray
    accel_max: np.ndarray
    decel_max: np.ndarray

    @classmethod
    def stack(cls, params: list[VehicleParams]) -> ParamArrays:
        def col(name: str) -> np.ndarray:
            return np.array([getattr(p, name) for p in params], dtype=float)

        return cls(
            mass=col("mass_kg"),
            iz=col("iz_kgm2"),
            lf=col("lf_m"),
            lr=col("lr_m"),
            cf=col("cf_npr"),
            cr=col("cr_npr"),
            steer_max=col("steer_max_rad"),
            steer_rate_max=col("steer_rate_max_radps"),
            steer_tau=col("steer_tau_s"),
            accel_max=col("accel_max_mps2"),
            decel_max=col("decel_max_mps2"),
        )

    @property
    def wheelbase(self) -> np.ndarray:
        return self.lf + self.lr


@dataclass(frozen=True)
class ModelConfig:
    """Numerical settings of the single-track model."""

    v_kin_low_mps: float = 2.0
    """Below this speed the lateral motion is purely kinematic [m/s]."""
    v_kin_high_mps: float = 4.0
    """Above this speed the lateral motion is purely dynamic; smoothstep blend in between [m/s]."""


def actuate_steering(steer: np.ndarray, steer_cmd: np.ndarray, p: ParamArrays, dt: float) -> np.ndarray:
    """New road-wheel angle after one step of the actuator: the command is clipped to the angle limit, followed
    by a first-order lag (exact discretisation, time constant ``steer_tau``) whose increment is clipped to the
    rate limit [rad]."""
    lim_a = p.steer_max
    cmd = np.minimum(np.maximum(steer_cmd, -lim_a), lim_a)
    d = (cmd - steer) * -np.expm1(-dt / np.maximum(p.steer_tau, 1e-9))
    lim = p.steer_rate_max * dt
    out = steer + np.minimum(np.maximum(d, -lim), lim)
    return np.minimum(np.maximum(out, -lim_a), lim_a)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def step_dynamics(
    state: np.ndarray,
    steer_cmd: np.ndarray,
    accel_cmd: np.ndarray,
    p: ParamArrays,
    dt: float,
    cfg: ModelConfig = ModelConfig(),
) -> np.ndarray:
    """Advance N vehicles by ``dt`` seconds.

    state: (N, 7) array, columns :data:`STATE_COLUMNS`; steer_cmd [rad] and accel_cmd [m/s^2]: (N,) commands
    (clipped to the actuator limits here). Returns the new (N, 7) state (the input is not modified).
    """
    s = state
    vx0 = s[:, VX]
    delta = actuate_steering(s[:, STEER], steer_cmd, p, dt)
    accel = np.minimum(np.maximum(accel_cmd, -p.decel_max), p.accel_max)
    vx1 = np.maximum(vx0 + accel * dt, 0.0)
    vxm = 0.5 * (vx0 + vx1)

    # Dynamic lateral states: x' = A x + b with x = (v_y, r), at v = max(v_x, v_kin_low), exact in time.
    v = np.maximum(vxm, cfg.v_kin_low_mps)
    cfc = p.cf * np.cos(delta)
    inv_mv = 1.0 / (p.mass * v)
    inv_iv = 1.0 / (p.iz * v)
    c1 = p.lr * p.cr - p.lf * cfc
    a11 = -(cfc + p.cr) * inv_mv
    a12 = c1 * inv_mv - v
    a21 = c1 * inv_iv
    a22 = -(p.lf * p.lf * cfc + p.lr * p.lr * p.cr) * inv_iv
    fd = cfc * delta
    vy_dyn, r_dyn = _exact_linear_step(
        a11, a12, a21, a22, fd / p.mass, p.lf * fd / p.iz, s[:, VY], s[:, R], dt
    )

    if vxm.min() >= cfg.v_kin_high_mps:  # every car is in the dynamic regime (the common case)
        vy1, r1 = vy_dyn, r_dyn
    else:  # kinematic lateral states and the smoothstep blend
        tand = np.tan(delta)
        L = p.wheelbase
        vy_kin = vx1 * p.lr * tand / L
        r_kin = vx1 * tand / L
        w = _smoothstep((vxm - cfg.v_kin_low_mps) / (cfg.v_kin_high_mps - cfg.v_kin_low_mps))
        vy1 = w * vy_dyn + (1.0 - w) * vy_kin
        r1 = w * r_dyn + (1.0 - w) * r_kin

    out = np.empty_like(s)
    yaw_m = s[:, YAW] + 0.5 * dt * (s[:, R] + r1)
    vym = 0.5 * (s[:, VY] + vy1)
    c, sn = np.cos(yaw_m), np.sin(yaw_m)
    out[:, X] = s[:, X] + dt * (vxm * c - vym * sn)
    out[:, Y] = s[:, Y] + dt * (vxm * sn + vym * c)
    out[:, YAW] = s[:, YAW] + dt * 0.5 * (s[:, R] + r1)
    out[:, VX] = vx1
    out[:, VY] = vy1
    out[:, R] = r1
    out[:, STEER] = delta
    return out


def _exact_linear_step(a11, a12, a21, a22, b1, b2, x1, x2, dt):
    """x(dt) for x' = A x + b (2x2, vectorised): the fixed point x* = -A^-1 b plus expm(A dt) (x0 - x*), with
    expm(A t) = e^{m t} [cosh(q t) I + sinh(q t)/q (A - m I)], m = tr(A)/2, q = sqrt(m^2 - det A) (complex q
    covers oscillatory pairs)."""
    det = a11 * a22 - a12 * a21
    xs1 = (a12 * b2 - a22 * b1) / det
    xs2 = (a21 * b1 - a11 * b2) / det
    e1, e2 = x1 - xs1, x2 - xs2
    m = 0.5 * (a11 + a22)
    q = np.sqrt(m * m - det + 0j) + 1e-150  # the tiny real part keeps sinh(qt)/q finite at q = 0
    qt = q * dt
    em = np.exp(m * dt)
    u = em * np.cosh(qt).real
    w = em * (np.sinh(qt) / q).real
    n1 = u * e1 + w * ((a11 - m) * e1 + a12 * e2)
    n2 = u * e2 + w * (a21 * e1 + (a22 - m) * e2)
    return xs1 + n1, xs2 + n2


def understeer_gradient(p: VehicleParams) -> float:
    """K_us of the linear model [rad/(m/s^2)]: steady-state δ = L/R + K_us v^2/R (small angles)."""
    return p.mass_kg / p.wheelbase_m * (p.lr_m / p.cf_npr - p.lf_m / p.cr_npr)


def state_to_array(states: list[VehicleState]) -> np.ndarray:
    """(N, 7) array from a list of :class:`VehicleState` (``t`` is not part of the array)."""
    return np.array([[st.x, st.y, st.yaw, st.vx, st.vy, st.yaw_rate, st.steer] for st in states], dtype=float)


def array_to_state(row: np.ndarray, t: float = 0.0) -> VehicleState:
    """A :class:`VehicleState` from one row of the state array."""
    return VehicleState(
        x=float(row[X]),
        y=float(row[Y]),
        yaw=float(row[YAW]),
        vx=float(row[VX]),
        vy=float(row[VY]),
        yaw_rate=float(row[R]),
        steer=float(row[STEER]),
        t=t,
    )


def step_state(
    state: VehicleState,
    steer_cmd: float,
    accel_cmd: float,
    params: VehicleParams,
    dt: float,
    cfg: ModelConfig = ModelConfig(),
) -> VehicleState:
    """Scalar convenience wrapper of :func:`step_dynamics` for one vehicle (controller tests, tools)."""
    arr = step_dynamics(
        state_to_array([state]),
        np.array([steer_cmd], dtype=float),
        np.array([accel_cmd], dtype=float),
        ParamArrays.stack([params]),
        dt,
        cfg,
    )
    st = array_to_state(arr[0], state.t + dt)
    return st


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle wrapped to [-π, π) [rad]."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi
