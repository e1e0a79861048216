"""Longitudinal control: speed target, curvature speed limit, IDM gap keeping, slowing down when lost."""
from __future__ import annotations

import math

import pytest

from bulletdrive.control import LongitudinalConfig, LongitudinalController
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState

P = VehicleParams()


def _run(ctrl, v0, seconds, path_fn, lead=None, dt=0.02):
    """Integrate v' = a (point mass); ``lead(t, x)`` -> (gap, speed) or None. Returns final speed and log."""
    x, v, t = 0.0, v0, 0.0
    log = []
    for _ in range(int(seconds / dt)):
        st = VehicleState(x=x, vx=v, t=t)
        gap, lv = lead(t, x) if lead else (None, None)
        a = ctrl.update(st, path_fn(t), gap, lv, dt)
        log.append((t, v, a, ctrl.last_record["path_status"]))
        v = max(v + a * dt, 0.0)
        x += v * dt
        t += dt
    return v, log


def test_control_longitudinal_reaches_target_speed_on_straight():
    c = LongitudinalController(P)
    v, _ = _run(c, 5.0, 40.0, lambda t: PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=t))
    assert v == pytest.approx(70 / 3.6, abs=0.3)
    assert v <= 70 / 3.6 + 1e-9


def test_control_longitudinal_curve_speed_limit():
    cfg = LongitudinalConfig(lat_accel_max_mps2=4.0)
    c = LongitudinalController(P, cfg)
    v, _ = _run(c, 19.4, 20.0, lambda t: PathEstimate.from_ground_truth(0.0, 0.0, 1 / 60.0, t=t))
    assert v == pytest.approx(math.sqrt(4.0 * 60.0), abs=0.3)
    assert c.curve_speed_limit([0.0, 30.0], [0.0, 1 / 60.0]) == pytest.approx(math.sqrt(240 + 2 * 2.0 * 30))


def test_control_longitudinal_gap_keeping_never_collides():
    c = LongitudinalController(P)
    lead_x0, lead_v = 40.0, 12.0
    x, vv, t, gmin = 0.0, 19.4, 0.0, math.inf
    for _ in range(3000):
        g = lead_x0 + lead_v * t - x - P.length_m   # bumper-to-bumper gap to a slower car ahead
        gmin = min(gmin, g)
        a = c.update(VehicleState(x=x, vx=vv, t=t), PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=t), g,
                     lead_v, 0.02)
        vv = max(vv + a * 0.02, 0.0)
        x += vv * 0.02
        t += 0.02
    assert vv == pytest.approx(lead_v, abs=0.2)
    assert gmin > 4.0
    assert g == pytest.approx(4.0 + lead_v * 1.5, abs=1.5)   # IDM equilibrium ~ s0 + v T


def test_control_longitudinal_slows_when_perception_lost_and_recovers():
    c = LongitudinalController(P)
    good = [PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i) for i in range(400)]
    blank = PathEstimate(valid=False, reason="blank")

    def path(t):
        return blank if 5.0 <= t < 6.0 else good[int(t / 0.1)]
    v, log = _run(c, 19.4, 20.0, path)
    v_at = {round(t, 2): vv for t, vv, _, _ in log}
    assert v_at[5.98] < v_at[4.98] - 1.0              # slowed during the 1 s dropout
    assert {s for t, _, _, s in log if 5.05 < t < 5.95} == {"held"}
    assert v == pytest.approx(70 / 3.6, abs=0.5)      # and recovered
    c.reset()
    v, log = _run(c, 19.4, 15.0, lambda t: good[int(t / 0.1)] if t < 2.0 else blank)
    assert log[-1][3] == "lost" and v < 0.5           # lost for good: it stops
