"""Latency compensation by odometry and the hold of the last path during perception dropouts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.control import PathHoldConfig, PathTracker, make_controller
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState
from tests.control.helpers import circle_errors, drive


def _moving_states(yaw=0.0, v=20.0, vy=1.0, dt=0.02, n=11):
    """Straight motion at heading ``yaw`` with a sideways drift ``vy`` (world frame) from y = 0.3."""
    return [VehicleState(x=v * math.cos(yaw) * dt * i, y=0.3 + (v * math.sin(yaw) + vy) * dt * i, yaw=yaw,
                         vx=v, t=dt * i) for i in range(n)]


@pytest.mark.parametrize("yaw,tol", [(0.0, 1e-12), (0.05, 1e-3)])
def test_control_path_latency_compensated_by_odometry(yaw, tol):
    """A path from an image 0.2 s old gives the errors of now (lane centre y = 0). With a heading error the
    2nd-order path of ``from_ground_truth`` (c = -Δ along the vehicle's y axis) is off by Δ(1 - cos ψ)."""
    states = _moving_states(yaw)
    tr = PathTracker()
    img = states[0]
    path = PathEstimate.from_ground_truth(img.y, img.yaw, 0.0, t=img.t)  # seen at t = 0
    for st in states[:-1]:
        tr.update(st, None)
    now = states[-1]                     # 0.2 s later, 4 m further, further left
    local = tr.update(now, path)
    assert local.e_y == pytest.approx(now.y, abs=tol)
    assert local.e_psi == pytest.approx(yaw, abs=1e-12)
    assert local.status == "fresh"
    # Without latency compensation (image time unknown = now) the error would be the stale one.
    local2 = PathTracker().update(now, PathEstimate.from_ground_truth(img.y, img.yaw, 0.0, t=math.nan))
    assert local2.e_y == pytest.approx(img.y, abs=tol)


def test_control_path_on_circle_matches_ground_truth_after_motion():
    """Along a 60 m circle the compensated path gives the true errors 0.3 s after the image (mm level)."""
    R = 60.0
    tr = PathTracker()
    st0 = VehicleState(x=0.0, y=0.2, yaw=0.03, vx=15.0, t=0.0)
    d, psi, k = circle_errors(st0, R)
    path = PathEstimate.from_ground_truth(d, psi, k, t=0.0)
    tr.update(st0, path)
    # Move the vehicle rigidly by 4.5 m along its heading (no turning): errors are known exactly.
    st1 = VehicleState(x=4.5 * math.cos(0.03), y=0.2 + 4.5 * math.sin(0.03), yaw=0.03, vx=15.0, t=0.3)
    local = tr.update(st1, path)
    d1, psi1, _ = circle_errors(st1, R)
    assert local.e_y == pytest.approx(d1, abs=2e-3)   # 2nd-order path approximation of from_ground_truth
    assert local.e_psi == pytest.approx(psi1, abs=1e-3)
    assert local.kappa0 == pytest.approx(1 / R, rel=5e-3)  # a parabola, not a circle, away from its vertex


def test_control_path_hold_then_lost():
    cfg = PathHoldConfig(hold_s=1.0)
    tr = PathTracker(cfg)
    st = VehicleState(vx=10.0)
    first = PathEstimate.from_ground_truth(0.1, 0.0, 0.01, x_range_m=(0.0, 20.0), t=0.0)
    assert tr.update(st, first).status == "fresh"
    blank = PathEstimate(valid=False, reason="no lane pixels")
    local = tr.update(VehicleState(x=5.0, vx=10.0, t=0.5), blank)
    assert local.status == "held" and local.age_s == pytest.approx(0.5)
    assert local.e_y == pytest.approx(0.1 - 0.01 * 25 / 2, abs=0.01)    # still the held (curving) path
    assert tr.update(VehicleState(x=11.0, vx=10.0, t=1.1), blank).status == "lost"
    assert tr.rejected == 1


def test_control_path_curvature_decays_beyond_seen_range():
    cfg = PathHoldConfig(decay_m=10.0, curvature_source="filtered")
    tr = PathTracker(cfg)
    local = tr.update(VehicleState(vx=10.0), PathEstimate.from_ground_truth(0.0, 0.0, 0.02,
                                                                             x_range_m=(0.0, 20.0)))
    k_seen = local.curvature_at(10.0)
    assert k_seen == pytest.approx(0.02, rel=0.02)
    assert local.curvature_at(30.0) == pytest.approx(k_seen * math.exp(-1.0), rel=0.1)
    assert local.curvature_at(59.0) < 0.05 * k_seen
    # From the quadratic itself: the parabola's own curvature 2a / (1 + y'^2)^1.5 over the seen range.
    quad = PathTracker(PathHoldConfig(decay_m=10.0, curvature_source="quadratic"))
    local = quad.update(VehicleState(vx=10.0), PathEstimate.from_ground_truth(0.0, 0.0, 0.02,
                                                                               x_range_m=(0.0, 20.0)))
    assert local.curvature_at(10.0) == pytest.approx(0.02 / (1 + 0.2**2) ** 1.5, rel=1e-3)


def test_control_path_fusion_averages_noise_without_motion_lag():
    """Noisy measurements of a straight lane while the car drifts: the fused offset follows the true
    (odometry-moved) offset with less noise than the measurements."""
    rng = np.random.default_rng(3)
    tr = PathTracker(PathHoldConfig(fusion_gain=0.3))
    err_meas, err_fused = [], []
    for i in range(100):
        t = 0.1 * i
        st = VehicleState(x=2.0 * i, y=0.2 + 0.01 * i, yaw=0.0, vx=20.0, t=t)
        noise = rng.normal(0, 0.05)
        local = tr.update(st, PathEstimate.from_ground_truth(st.y + noise, 0.0, 0.0, t=t))
        if i > 10:
            err_meas.append(noise)
            err_fused.append(local.e_y - st.y)
    assert np.std(err_fused) < 0.6 * np.std(err_meas)
    assert abs(np.mean(err_fused)) < 0.01  # the drift (0.1 m/s) causes no lag bias


def test_control_path_outlier_is_ignored_then_accepted():
    """A consistent jump (the held path was the wrong one) is taken once it has lasted ``outlier_reset_s``."""
    tr = PathTracker(PathHoldConfig(outlier_gate_m=0.5, outlier_reset_s=0.2))
    for i in range(3):
        st = VehicleState(x=2.0 * i, t=0.1 * i)
        tr.update(st, PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i))
    ys = []
    for i in range(3, 6):   # the perception jumps to the next lane (3.5 m)
        st = VehicleState(x=2.0 * i, t=0.1 * i)
        ys.append(tr.update(st, PathEstimate.from_ground_truth(3.5, 0.0, 0.0, t=0.1 * i)).e_y)
    assert ys[0] == pytest.approx(0.0, abs=1e-9) and ys[1] == pytest.approx(0.0, abs=1e-9)
    assert ys[2] == pytest.approx(3.5, abs=1e-9) and tr.outliers == 3


def test_control_path_erratic_outliers_never_reset_the_path():
    """Seed 1618 on track7 (a car beside the lane): 1.6 s of frames off by -1.4..+1.0 m with wild headings,
    disagreeing with each other. They are ignored (the path is held), never taken as a restart."""
    tr = PathTracker(PathHoldConfig())
    for i in range(5):
        tr.update(VehicleState(x=2.0 * i, vx=20.0, t=0.1 * i),
                  PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i))
    wrong = [(-0.63, 0.175), (4.25, 0.0), (-1.43, -0.246), (0.98, -0.206), (-1.09, -0.636), (0.77, -0.37),
             (-0.86, -0.18), (0.70, 0.25), (-1.2, 0.1), (0.9, -0.3), (-0.8, 0.2), (1.1, 0.0), (-0.7, -0.2)]
    for k, (off, psi) in enumerate(wrong):
        i = 5 + k
        local = tr.update(VehicleState(x=2.0 * i, vx=20.0, t=0.1 * i),
                          PathEstimate.from_ground_truth(off, psi, 0.0, t=0.1 * i))
        assert abs(local.e_y) < 1e-9 and abs(local.e_psi) < 1e-9
    assert tr.outliers == len(wrong) and local.status == "held"


def test_control_path_heading_outlier_is_ignored():
    """A frame with the right offset but a wild heading (0.27 rad, seen with the CNN on track7) is gated
    by its disagreement 10 m ahead; ordinary heading noise is fused."""
    tr = PathTracker(PathHoldConfig(outlier_gate_m=0.6, fusion_gain=0.4, fusion_huber_m=0.0))
    for i in range(3):
        st = VehicleState(x=2.0 * i, t=0.1 * i)
        tr.update(st, PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i))
    local = tr.update(VehicleState(x=6.0, t=0.3), PathEstimate.from_ground_truth(-0.1, 0.27, 0.0, t=0.3))
    assert local.e_psi == pytest.approx(0.0, abs=1e-9) and tr.outliers == 1
    local = tr.update(VehicleState(x=8.0, t=0.4), PathEstimate.from_ground_truth(0.0, 0.03, 0.0, t=0.4))
    assert local.e_psi == pytest.approx(0.4 * 0.03, abs=1e-3) and tr.outliers == 1


def _tracker_after(offsets: list[float]) -> tuple[PathTracker, float]:
    """A tracker on a straight path at 0, then one frame per offset (10 Hz, 20 m/s); the last e_y."""
    tr = PathTracker(PathHoldConfig(fusion_gain=0.4, fusion_huber_m=0.15, outlier_gate_m=0.6))
    for i in range(3):
        tr.update(VehicleState(x=2.0 * i, t=0.1 * i), PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i))
    local = None
    for i, d in enumerate(offsets, start=3):
        local = tr.update(VehicleState(x=2.0 * i, t=0.1 * i), PathEstimate.from_ground_truth(d, 0.0, 0.0, t=0.1 * i))
    return tr, local.e_y


def test_control_path_fusion_weight_beyond_fusion_huber_m():
    """Inside the gate, a frame 0.5 m off moves the path by fusion_gain × 0.15² / 0.5 when it also disagrees
    with the previous frame (erratic), by fusion_gain × 0.15 when it agrees with it (consistent); noise below
    fusion_huber_m is fused at the full gain."""
    tr, e = _tracker_after([0.5])
    assert e == pytest.approx(0.4 * 0.15**2 / 0.5, abs=1e-6) and tr.outliers == 0
    tr, e2 = _tracker_after([0.5, e + 0.05])
    assert e2 == pytest.approx(e + 0.4 * 0.05, abs=1e-6)
    tr, e = _tracker_after([0.5, 0.5])
    assert e == pytest.approx(0.4 * 0.15**2 / 0.5 + 0.4 * 0.15, abs=1e-6)


def test_control_path_consistent_frames_pull_the_path_erratic_ones_do_not():
    """One second of frames 0.55 m off: when they agree with each other (the tracked path is what is off) the
    path follows them (Huber weight); when every other one is 0.1 m off instead (erratic perception, e.g. a
    car covering a line: frame-to-frame jumps of 0.45 m) it stays near the frames it trusted (redescending
    weight; Huber's would end at 0.175 m)."""
    tr, e = _tracker_after([0.55] * 10)
    assert e > 0.4 and tr.outliers == 0
    tr, e = _tracker_after([0.55, 0.1] * 5)
    assert e < 0.13 and tr.outliers == 0


@pytest.mark.parametrize("name", ["mpc", "pure_pursuit", "stanley"])
def test_control_blanked_camera_holds_lane_on_curve(name):
    """1 s without any path in a 100 m radius curve at 70 km/h: the held path keeps the car in its lane."""
    c = make_controller(name, VehicleParams())
    tr = drive(c, VehicleState(vx=19.4), lambda s: circle_errors(s, 100.0), 9.0, camera_dt=0.1,
               blank=lambda t: 5.0 <= t < 6.0)
    e, t = tr.arr("offset"), tr.arr("t")
    status = [r["path_status"] for r in tr.records]
    assert "held" in status and "lost" not in status
    assert np.abs(e[t > 4.0]).max() < 0.15   # far inside the lane (body-to-line margin 0.85 m)
    steady = np.abs(e[(t > 4.0) & (t < 5.0)]).max()
    assert np.abs(e[(t > 5.0) & (t < 6.5)]).max() < steady + 0.08


def test_control_lost_path_relaxes_steering_to_zero():
    c = make_controller("mpc", VehicleParams())
    tr = drive(c, VehicleState(vx=15.0), lambda s: circle_errors(s, 80.0), 8.0, camera_dt=0.1,
               blank=lambda t: t >= 3.0)
    u, t = tr.arr("steer_cmd"), tr.arr("t")
    assert abs(u[(t > 2.5) & (t < 3.0)].mean()) > 0.02
    assert [r["path_status"] for r in tr.records][-1] == "lost"
    assert abs(u[-1]) < 0.2 * abs(u[(t > 2.5) & (t < 3.0)].mean())
    assert np.all(np.isfinite(u))


def test_control_path_gate_sees_errors_that_cancel_at_one_distance():
    """Seed 1618: a frame 0.37 m off with a 0.1 rad heading and doubled curvature agrees with the path 10 m
    ahead (the errors cancel there) but is 0.65 m off 5 m ahead: an outlier, not fused."""
    k = 0.0157
    tr = PathTracker(PathHoldConfig())
    for i in range(3):   # standing still: every frame sees the same path
        tr.update(VehicleState(t=0.1 * i), PathEstimate.from_ground_truth(0.0, 0.0, k, t=0.1 * i))
    wrong = PathEstimate.from_ground_truth(0.37, 0.1, k + 0.018, t=0.3)
    a, b, c = wrong.center
    assert abs(a * 100 + b * 10 + c - (0.5 * k * 100)) < 0.6          # within the gate 10 m ahead
    before = tr.update(VehicleState(t=0.3), None)
    local = tr.update(VehicleState(t=0.3), wrong)
    assert tr.outliers == 1 and local.e_y == pytest.approx(before.e_y, abs=1e-9)


def test_control_lost_path_is_reacquired_only_by_two_agreeing_frames():
    """Seed 10 on track7: after 1.5 s of erratic frames the path was lost and the next single valid frame (a
    heading 0.2 rad off) was taken whole, steering the car out of its lane. Once the path is lost, a frame is
    taken only when the previous one, moved by odometry, agrees with it within the outlier gate."""
    tr = PathTracker(PathHoldConfig(hold_s=0.5))
    st = lambda i: VehicleState(x=2.0 * i, vx=20.0, t=0.1 * i)  # noqa: E731
    for i in range(3):
        tr.update(st(i), PathEstimate.from_ground_truth(0.0, 0.0, 0.0, t=0.1 * i))
    for i in range(3, 10):                                       # 0.7 s without a valid frame: lost
        local = tr.update(st(i), PathEstimate(valid=False, reason="no lane pixels"))
    assert local.status == "lost"
    erratic = [(0.5, 0.2), (-0.5, -0.18), (0.4, 0.15)]
    for k, (off, psi) in enumerate(erratic):
        i = 10 + k
        local = tr.update(st(i), PathEstimate.from_ground_truth(off, psi, 0.0, t=0.1 * i))
        assert local.status == "lost" and abs(local.e_y) < 1e-9    # still the old path, not the wrong frame
    assert tr.outliers == len(erratic)
    i = 13
    tr.update(st(i), PathEstimate.from_ground_truth(0.05, 0.0, 0.0, t=0.1 * i))   # disagrees with (0.4, 0.15)
    assert tr.outliers == len(erratic) + 1
    i = 14
    local = tr.update(st(i), PathEstimate.from_ground_truth(0.06, 0.0, 0.0, t=0.1 * i))  # agrees: re-acquired
    assert local.status == "fresh" and local.e_y == pytest.approx(0.06, abs=1e-6)
    assert tr.outliers == len(erratic) + 1
