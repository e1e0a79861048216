"""MPC and baselines in openpilot's spirit: null command on a straight, mirror symmetry, a lateral step
without overshoot, bounds, and a failed solve that falls back instead of returning NaN."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.control import MPCConfig, MPCController, make_controller
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState
from tests.control.helpers import circle_errors, drive, straight_errors

P = VehicleParams()
NAMES = ["mpc", "pure_pursuit", "stanley"]


@pytest.mark.parametrize("name", NAMES)
def test_control_straight_zero_error_gives_zero_steering(name):
    c = make_controller(name, P)
    for i in range(20):
        st = VehicleState(x=0.4 * i, vx=19.0, t=0.02 * i)
        u, rec = c.update(st, PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=st.t), 0.02)
        assert u == pytest.approx(0.0, abs=1e-12)
    assert rec["path_status"] == "fresh"


def _mirror_sequence(name, sign):
    """Feed a fixed pseudo-random sequence of states and paths (mirrored by ``sign``); return the commands."""
    rng = np.random.default_rng(7)
    c = make_controller(name, P)
    out = []
    for i in range(40):
        d, psi, k = rng.uniform(-0.8, 0.8), rng.uniform(-0.08, 0.08), rng.uniform(-0.015, 0.015)
        vy, r, steer = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.05, 0.05)
        st = VehicleState(x=0.0, y=0.0, yaw=0.0, vx=rng.uniform(8, 20), vy=sign * vy, yaw_rate=sign * r,
                          steer=sign * steer, t=0.02 * i)
        path = PathEstimate.from_ground_truth(sign * d, sign * psi, sign * k, t=st.t)
        out.append(c.update(st, path, 0.02)[0])
    return np.array(out)


@pytest.mark.parametrize("name", NAMES)
def test_control_mirrored_inputs_give_mirrored_command(name):
    a, b = _mirror_sequence(name, 1.0), _mirror_sequence(name, -1.0)
    assert np.abs(a).max() > 0.01  # the sequence really steers
    np.testing.assert_allclose(b, -a, rtol=0, atol=1e-6)


def test_control_mpc_lateral_step_converges_without_overshoot():
    c = make_controller("mpc", P)
    tr = drive(c, VehicleState(y=1.0, vx=19.4), straight_errors, 8.0)
    e = tr.arr("offset")
    assert e.min() >= -0.10          # at most 10 % overshoot of the 1 m step
    t = tr.arr("t")
    assert np.abs(e[t > 4.0]).max() < 0.02
    assert np.abs(e[-1]) < 1e-3
    assert not any(r["fallback"] for r in tr.records)


@pytest.mark.parametrize("name", ["pure_pursuit", "stanley"])
def test_control_baselines_lateral_step_converge(name):
    tr = drive(make_controller(name, P), VehicleState(y=1.0, vx=19.4), straight_errors, 8.0)
    e, t = tr.arr("offset"), tr.arr("t")
    assert e.min() >= -0.25
    assert np.abs(e[t > 5.0]).max() < 0.03


@pytest.mark.parametrize("name,tol", [("mpc", 0.03), ("pure_pursuit", 0.08), ("stanley", 0.08)])
def test_control_steady_curve_tracked(name, tol):
    """A 60 m radius (the track7 minimum) at 70 km/h: lateral acceleration 6.3 m/s²."""
    tr = drive(make_controller(name, P), VehicleState(vx=19.4), lambda s: circle_errors(s, 60.0), 12.0)
    e, t = tr.arr("offset"), tr.arr("t")
    assert np.abs(e[t > 6.0]).max() < tol


@pytest.mark.parametrize("name", NAMES)
def test_control_bounds_hold(name):
    c = make_controller(name, P)
    tr = drive(c, VehicleState(y=4.0, yaw=0.3, vx=15.0), straight_errors, 4.0)
    u = tr.arr("steer_cmd")
    assert np.abs(u).max() <= P.steer_max_rad + 1e-12
    du = np.diff(np.concatenate([[0.0], u]))
    assert np.abs(du).max() <= P.steer_rate_max_radps * 0.02 + 1e-12
    assert np.abs(du).max() >= 0.99 * P.steer_rate_max_radps * 0.02  # the rate bound was active


def test_control_mpc_plan_respects_constraints():
    cfg = MPCConfig(steer_limit_rad=0.05, steer_rate_limit_radps=0.3)
    c = MPCController(P, cfg)
    st = VehicleState(y=0.0, vx=19.0)
    c.update(st, PathEstimate.from_ground_truth(2.0, 0.1, 0.01), 0.02)
    plan = c._plan
    assert np.abs(plan).max() <= 0.05 + 1e-9
    assert np.abs(plan).max() >= 0.05 - 1e-6  # saturated on such a large error
    assert np.abs(np.diff(plan)).max() <= 0.3 * cfg.dt_s + 1e-9
    assert abs(plan[0]) <= 0.3 * 0.02 + 1e-9


def test_control_mpc_nonfinite_input_falls_back_not_nan():
    c = make_controller("mpc", P)
    st = VehicleState(vx=19.0)
    u0, _ = c.update(st, PathEstimate.from_ground_truth(0.5, 0.0, 0.0, t=0.0), 0.02)
    bad = VehicleState(vx=19.0, vy=math.nan, t=0.02)
    u1, rec = c.update(bad, PathEstimate.from_ground_truth(0.5, 0.0, 0.0, t=0.02), 0.02)
    assert math.isfinite(u1) and rec["fallback"] and rec["solver_status"] == "non-finite input"
    assert c.fallbacks == 1
    # A NaN path is rejected by the path tracker: the controller keeps steering on the last good path.
    nan_path = PathEstimate.from_ground_truth(math.nan, 0.0, 0.0, t=0.04)
    u2, rec2 = c.update(VehicleState(vx=19.0, t=0.04), nan_path, 0.02)
    assert math.isfinite(u2) and rec2["path_status"] == "held" and c.tracker.rejected == 1


def test_control_mpc_failed_solve_uses_shifted_previous_plan():
    c = MPCController(P, MPCConfig())
    st = VehicleState(vx=19.0)
    u0, rec = c.update(st, PathEstimate.from_ground_truth(1.0, 0.0, 0.0, t=0.0), 0.02)
    plan = c._plan.copy()
    assert not rec["fallback"]

    def failing_solver(**kw):
        raise RuntimeError("forced failure")
    c._solver = failing_solver
    steer_prev = u0
    for i, t in enumerate([0.05, 0.10, 0.15]):
        st = VehicleState(vx=19.0, steer=steer_prev, t=t)
        u, rec = c.update(st, PathEstimate.from_ground_truth(1.0, 0.0, 0.0, t=t), 0.05)
        assert rec["fallback"] and math.isfinite(u)
        k = int(round(t / c.config.dt_s))
        expect = np.clip(plan[k], steer_prev - P.steer_rate_max_radps * 0.05,
                         steer_prev + P.steer_rate_max_radps * 0.05)
        assert u == pytest.approx(expect, abs=1e-12)
        steer_prev = u
    assert c.fallbacks == 3


def test_control_mpc_iteration_limit_counts_as_failure():
    c = MPCController(P, MPCConfig(max_iter=1, steer_limit_rad=0.02))
    u, rec = c.update(VehicleState(vx=19.0), PathEstimate.from_ground_truth(3.0, 0.2, 0.0), 0.02)
    assert math.isfinite(u)
    assert rec["fallback"] and c.fallbacks == 1


def test_control_mpc_solve_time_is_small():
    c = make_controller("mpc", P)
    tr = drive(c, VehicleState(y=0.5, vx=19.4), straight_errors, 3.0)
    ms = np.array([r["solve_ms"] for r in tr.records])
    assert np.median(ms) < 20.0  # ~0.2 ms on a quiet core; only catches a rebuild-per-step regression


def test_control_kinematic_model_converges_at_low_speed():
    """The kinematic prediction model ignores tyre slip, so it is only a fair model at low speed."""
    c = MPCController(P, MPCConfig(model="kinematic"))
    tr = drive(c, VehicleState(y=1.0, vx=5.0), straight_errors, 8.0)
    e = tr.arr("offset")
    assert e.min() >= -0.10 and abs(e[-1]) < 0.01
