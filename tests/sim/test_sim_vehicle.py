"""Single-track vehicle model: steady-state cornering, symmetry, actuator limits, low-speed kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.sim.vehicle import (
    STEER,
    VX,
    ParamArrays,
    actuate_steering,
    step_dynamics,
    step_state,
    understeer_gradient,
)
from bulletdrive.types import VehicleParams, VehicleState

P = VehicleParams()
PA = ParamArrays.stack([P])
DT = 0.01


def _hold(vx: float, steer: float, seconds: float, accel: float = 0.0) -> np.ndarray:
    s = np.array([[0.0, 0.0, 0.0, vx, 0.0, 0.0, steer]])
    for _ in range(round(seconds / DT)):
        s = step_dynamics(s, np.array([steer]), np.array([accel]), PA, DT)
    return s[0]


@pytest.mark.parametrize("v", [10.0, 20.0, 30.0])
def test_steady_state_radius_matches_understeer_formula(v: float) -> None:
    delta = 0.02
    s = _hold(v, delta, 20.0)
    radius = math.hypot(s[3], s[4]) / s[5]
    expected = (P.wheelbase_m + understeer_gradient(P) * v * v) / delta
    assert radius == pytest.approx(expected, rel=2e-3)
    assert understeer_gradient(P) > 0  # the default car understeers: the radius grows with speed


def test_mirrored_steering_gives_mirrored_motion() -> None:
    left = np.array([[0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0]])
    right = left.copy()
    for k in range(500):
        cmd = 0.1 * math.sin(0.01 * k)
        left = step_dynamics(left, np.array([cmd]), np.array([0.5]), PA, DT)
        right = step_dynamics(right, np.array([-cmd]), np.array([0.5]), PA, DT)
    mirror = np.array([1, -1, -1, 1, -1, -1, -1])
    np.testing.assert_allclose(right[0], left[0] * mirror, atol=1e-9)
    assert abs(left[0, 1]) > 1.0  # it really turned


def test_straight_line_with_zero_steer() -> None:
    s = _hold(20.0, 0.0, 5.0)
    assert s[0] == pytest.approx(100.0, abs=1e-9)
    assert s[1] == 0.0 and s[2] == 0.0


def test_steering_rate_limit_and_angle_limit_hold() -> None:
    steer = np.zeros(1)
    history = [0.0]
    for _ in range(200):
        steer = actuate_steering(steer, np.array([5.0]), PA, DT)
        history.append(float(steer[0]))
    rates = np.diff(history) / DT
    assert rates.max() <= P.steer_rate_max_radps + 1e-9
    assert rates[:50].min() == pytest.approx(P.steer_rate_max_radps)  # saturated at the start
    assert max(history) == pytest.approx(P.steer_max_rad)  # reaches and holds the angle limit


def test_steering_small_step_is_first_order_lag() -> None:
    # A step small enough to stay under the rate limit follows 1 - exp(-t/tau) exactly.
    small = 0.5 * P.steer_rate_max_radps * P.steer_tau_s
    steer = np.zeros(1)
    for _ in range(10):
        steer = actuate_steering(steer, np.array([small]), PA, DT)
    assert steer[0] == pytest.approx(small * (1 - math.exp(-0.1 / P.steer_tau_s)), rel=1e-12)


def test_low_speed_is_kinematic() -> None:
    delta = 0.3
    s = _hold(1.5, delta, 30.0)
    radius = math.hypot(s[3], s[4]) / s[5]
    kin = math.hypot(P.lr_m, P.wheelbase_m / math.tan(delta))  # CG radius of the kinematic bicycle
    assert radius == pytest.approx(kin, rel=1e-9)
    # The blend region is continuous: radius varies smoothly from the kinematic to the dynamic value.
    speeds = np.linspace(1.5, 4.5, 31)
    st = np.array([[0.0, 0.0, 0.0, v, 0.0, 0.0, 0.05] for v in speeds])
    pa = ParamArrays.stack([P] * len(speeds))
    for _ in range(1500):
        st = step_dynamics(st, np.full(len(speeds), 0.05), np.zeros(len(speeds)), pa, DT)
    radii = np.hypot(st[:, 3], st[:, 4]) / st[:, 5]
    assert np.all(np.abs(np.diff(radii)) < 0.5)
    assert radii[0] == pytest.approx(math.hypot(P.lr_m, P.wheelbase_m / math.tan(0.05)), rel=1e-9)


def test_longitudinal_limits_and_no_reverse() -> None:
    s = _hold(10.0, 0.0, 1.0, accel=100.0)
    assert s[VX] == pytest.approx(10.0 + P.accel_max_mps2, rel=1e-9)
    s = _hold(10.0, 0.0, 3.0, accel=-100.0)
    assert s[VX] == 0.0


def test_step_is_stable_at_large_dt_and_vectorised() -> None:
    states = np.array([[0, 0, 0, v, 0, 0, 0.05] for v in (3.0, 10.0, 40.0)], dtype=float)
    pa = ParamArrays.stack([P, P, P])
    one = states.copy()
    for _ in range(100):
        one = step_dynamics(one, np.full(3, 0.05), np.zeros(3), pa, 0.1)
    assert np.all(np.isfinite(one)) and np.all(np.abs(one[:, 5]) < 1.0)
    # Vectorised rows equal scalar steps.
    st = VehicleState(vx=10.0, steer=0.05)
    for _ in range(100):
        st = step_state(st, 0.05, 0.0, P, 0.1)
    assert st.yaw == pytest.approx(one[1, 2], rel=1e-12)
    assert st.t == pytest.approx(10.0)
    assert one[0, STEER] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "A",
    [
        [[-30.0, -14.0], [1.5, -40.0]],  # real eigenvalues
        [[-8.0, -20.0], [3.0, -9.0]],
    ],
)  # complex pair
def test_lateral_update_is_the_exact_matrix_exponential(A) -> None:
    from scipy.linalg import expm

    from bulletdrive.sim.vehicle import _exact_linear_step

    A = np.array(A)
    b = np.array([0.7, -0.2])
    x0 = np.array([0.3, 0.05])
    dt = 0.05
    xs = -np.linalg.solve(A, b)
    expected = xs + expm(A * dt) @ (x0 - xs)
    got = _exact_linear_step(
        *(np.array([v]) for v in (A[0, 0], A[0, 1], A[1, 0], A[1, 1], b[0], b[1], x0[0], x0[1])), dt
    )
    np.testing.assert_allclose([got[0][0], got[1][0]], expected, rtol=1e-12, atol=1e-15)
