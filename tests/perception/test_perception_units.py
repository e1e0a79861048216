"""Unit tests: RLS, centre path and curvature formulas, Kalman filter, config loading, degenerate input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.config import dump_toml, to_dict
from bulletdrive.errors import BadInput
from bulletdrive.perception import OracleSegmenter, Perception, PerceptionConfig, load_perception_config
from bulletdrive.perception.fitting import (
    ParallelQuadraticRLS,
    center_path,
    curvature_at,
    fit_fixed_shape,
    heading_from_path,
    offset_from_path,
)
from bulletdrive.perception.kalman import CurvatureKalman
from bulletdrive.sim.camera import Camera

from .lane_raster import render_lane_mask

CAM = Camera()


# ----------------------------------------------------------------------------- RLS / fitting
def _lines(theta: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a, b, cl, cr = theta
    xs = np.concatenate([x, x])
    left = np.concatenate([np.ones(len(x), bool), np.zeros(len(x), bool)])
    ys = a * xs**2 + b * xs + np.where(left, cl, cr)
    return xs, ys, left


def test_rls_recovers_exact_parallel_quadratics() -> None:
    theta = np.array([0.004, -0.03, 1.6, -1.9])
    xs, ys, left = _lines(theta, np.linspace(3, 30, 40))
    rls = ParallelQuadraticRLS(forgetting=0.5, ridge=0.0)
    np.testing.assert_allclose(rls.update(xs, ys, left), theta, atol=1e-9)
    np.testing.assert_allclose(ParallelQuadraticRLS.solve(xs, ys, left, 0.0), theta, atol=1e-9)


def test_rls_forgetting_weights_frames_exponentially() -> None:
    """Two frames with different lines: the estimate is the λ-weighted least squares of both."""
    x = np.linspace(3, 30, 30)
    t1, t2 = np.array([0.0, 0.0, 2.0, -1.5]), np.array([0.0, 0.0, 1.0, -2.5])
    for lam in (0.0, 0.3, 1.0):
        rls = ParallelQuadraticRLS(forgetting=lam, ridge=0.0)
        rls.update(*_lines(t1, x))
        got = rls.update(*_lines(t2, x))
        expect = (lam * t1 + t2) / (lam + 1.0)
        np.testing.assert_allclose(got, expect, atol=1e-9)
        assert rls.frames == 2
    rls.reset()
    assert rls.frames == 0 and np.isnan(rls.theta).all()


def test_rls_weights_and_noise() -> None:
    rng = np.random.default_rng(0)
    theta = np.array([-0.002, 0.05, 1.75, -1.75])
    xs, ys, left = _lines(theta, np.linspace(3, 30, 200))
    w = rng.uniform(0.5, 2.0, len(xs))
    est = ParallelQuadraticRLS.solve(xs, ys + rng.normal(0, 0.02, len(xs)), left, 1e-9, w)
    assert np.all(np.abs(est - theta) <= [2e-4, 5e-3, 0.02, 0.02])
    fixed = fit_fixed_shape(-0.002, xs, ys, left)
    np.testing.assert_allclose(fixed, theta, atol=1e-9)


def test_center_path_is_the_middle_line_and_formulas() -> None:
    theta = np.array([0.003, -0.05, 1.7, -1.8])
    f = center_path(theta, 3.0, 25.0)
    np.testing.assert_allclose(f, [0.003, -0.05, -0.05], atol=1e-12)
    # κ0 = f''/(1+f'^2)^{3/2}: a circle of radius 50 has y'' = 1/50 at its apex.
    assert curvature_at(np.array([0.01, 0.0, 0.0]), 0.0) == pytest.approx(0.02)
    slope = 2 * 0.01 * 10 + 0.1
    assert curvature_at(np.array([0.01, 0.1, 0.0]), 10.0) == pytest.approx(0.02 / (1 + slope**2) ** 1.5)
    # Δ > 0 when the path passes right of the CG; ψ = -atan(f'(0)).
    assert offset_from_path(np.array([0.0, 0.0, -0.4])) == pytest.approx(0.4)
    assert offset_from_path(np.array([0.0, math.tan(0.1), -0.4])) == pytest.approx(0.4 * math.cos(0.1))
    assert heading_from_path(np.array([0.0, -math.tan(0.05), 0.0])) == pytest.approx(0.05)


# ----------------------------------------------------------------------------- Kalman
def test_kalman_matches_the_scalar_recursion() -> None:
    """filterpy's filter equals the textbook scalar recursion with R = 0.01, Q = 0.0001."""
    rng = np.random.default_rng(3)
    z = 0.01 + rng.normal(0, 0.002, 60)
    kf = CurvatureKalman(r=0.01, q=0.0001)
    x, P = z[0], 0.01
    assert kf.step(z[0]) == pytest.approx(x)
    for zk in z[1:]:
        P += 0.0001
        K = P / (P + 0.01)
        x += K * (zk - x)
        P *= 1 - K
        assert kf.step(float(zk)) == pytest.approx(x, rel=1e-12)
    assert kf.variance == pytest.approx(P)
    assert abs(kf.value - 0.01) < 0.002 / 2  # smoother than one measurement


def test_kalman_missing_measurements_and_reset() -> None:
    kf = CurvatureKalman()
    assert math.isnan(kf.step(None)) and math.isnan(kf.step(math.nan))
    kf.step(0.02)
    v0 = kf.variance
    assert kf.step(None) == pytest.approx(0.02)
    assert kf.variance == pytest.approx(v0 + kf.q)
    kf.reset()
    assert math.isnan(kf.value)


# ----------------------------------------------------------------------------- config
def test_config_toml_roundtrip_and_unknown_keys(tmp_path) -> None:
    cfg = PerceptionConfig(alpha=0.93, beta=1.02, roi_select="halves", offset_default="roi")
    path = tmp_path / "perception.toml"
    path.write_text(dump_toml(to_dict(cfg)))
    assert load_perception_config(path) == cfg
    path.write_text("[perception]\nalpha = 0.7\n")
    assert load_perception_config(path).alpha == 0.7
    path.write_text("alpha = 0.7\nbogus = 1\n")
    with pytest.raises(BadInput, match="bogus"):
        load_perception_config(path)
    path.write_text('roi_map = "sometimes"\n')
    with pytest.raises(BadInput, match="roi_map"):
        load_perception_config(path)
    path.write_text("threshold = 1.5\n")
    with pytest.raises(BadInput, match="threshold"):
        load_perception_config(path)
    assert load_perception_config(None) == PerceptionConfig()


def test_shipped_config_loads() -> None:
    from importlib import resources
    shipped = resources.files("bulletdrive.perception") / "perception.toml"
    cfg = load_perception_config(str(shipped))
    assert cfg == PerceptionConfig()  # the shipped file documents the defaults: keep it in step


def test_roi_rows_scale_with_height() -> None:
    cfg = PerceptionConfig()
    assert cfg.roi_row_range(480) == (336, 344)
    assert cfg.roi_row_range(720) == (504, 516)
    assert cfg.roi_row_range(240) == (168, 172)


# ----------------------------------------------------------------------------- degenerate input
@pytest.mark.parametrize("name,prob,reason", [
    ("empty", np.zeros((480, 640), np.float32), "no lane pixels"),
    ("all lane", np.ones((480, 640), np.float32), "not a lane image"),
    ("nan", np.full((480, 640), np.nan, np.float32), "NaN"),
    ("some nan", np.where(np.arange(640) % 7 == 0, np.nan, 0.2).astype(np.float32)[None].repeat(480, 0), "NaN"),
    ("inf", np.full((480, 640), np.inf), "NaN"),
    ("1-D", np.zeros(640), "shape"),
    ("empty array", np.zeros((0, 0)), "shape"),
    ("strings", np.full((480, 640), "x"), "dtype"),
])
def test_degenerate_probability_gives_invalid_estimate(name: str, prob: np.ndarray, reason: str) -> None:
    p = Perception(CAM)
    est = p.process_probability(prob, t=2.0)
    assert not est.valid and reason in est.reason
    assert not est.offset_available and not est.curvature_available
    assert math.isnan(est.offset_m) and math.isnan(est.curvature_1pm) and est.t == 2.0


def test_one_line_only_is_invalid_with_reason() -> None:
    mask = render_lane_mask(CAM, 0.0, 0.0, 0.0)
    left_only = mask.copy()
    left_only[:, int(CAM.cx):] = 0
    est = Perception(CAM).process_probability(left_only)
    assert not est.valid and "only left" in est.reason
    assert not est.offset_available  # the RoI has no right pixels either
    assert len(est.points_other) > 0
    right_only = mask.copy()
    right_only[:, : int(CAM.cx)] = 0
    est = Perception(CAM).process_probability(right_only)
    assert not est.valid and "only right" in est.reason


def test_degenerate_frames_do_not_poison_the_stream() -> None:
    """Bad frames in between leave the history untouched: the next good frame is as good as ever."""
    p = Perception(CAM)
    good = render_lane_mask(CAM, 0.0, 0.4, 0.0)
    first = p.process_probability(good)
    for bad in (np.full((480, 640), np.nan), np.ones((480, 640)), np.zeros((3, 3, 3))):
        assert not p.process_probability(bad).valid
    assert len(p._history) == 1  # rejected maps never enter the history
    again = p.process_probability(good)
    assert again.valid and again.offset_m == pytest.approx(first.offset_m, abs=0.01)


def test_probability_at_other_resolution_is_resized() -> None:
    mask = render_lane_mask(CAM, 0.0, -0.5, 0.0).astype(np.float32)
    small = mask[::2, ::2]
    est = Perception(CAM).process_probability(small)
    assert est.valid and est.offset_m == pytest.approx(-0.5, abs=0.05)


def test_oracle_needs_a_mask_and_segmenter_failures_are_caught() -> None:
    p = Perception(CAM, OracleSegmenter())
    with pytest.raises(BadInput):
        p.process(np.zeros((480, 640, 3), np.uint8))

    class Broken:
        def predict(self, rgb: np.ndarray) -> np.ndarray:
            raise RuntimeError("out of memory")

    est = Perception(CAM, Broken()).process(np.zeros((480, 640, 3), np.uint8))
    assert not est.valid and "out of memory" in est.reason and "cnn" in est.timings_ms


def test_history_mean_bridges_a_missing_frame() -> None:
    """The average of the last maps keeps the lines when one frame's map is empty (occlusion)."""
    cfg = PerceptionConfig(history=5, threshold=0.5)
    p = Perception(CAM, config=cfg)
    good = render_lane_mask(CAM, 0.0, 0.3, 0.0).astype(np.float32)
    for _ in range(3):
        p.process_probability(good)
    est = p.process_probability(np.zeros_like(good))
    assert est.valid and est.offset_fit_m == pytest.approx(0.3, abs=0.03)
    assert not math.isfinite(est.offset_roi_m)  # the RoI reads the current frame (roi_map = "current")
    assert est.offset_source == "fit"
    p1 = Perception(CAM, config=PerceptionConfig(history=1))
    p1.process_probability(good)
    assert not p1.process_probability(np.zeros_like(good)).valid


def test_offset_default_and_fallback() -> None:
    mask = render_lane_mask(CAM, 0.0, 0.5, 0.0)
    roi = Perception(CAM, config=PerceptionConfig(offset_default="roi", alpha=1.0)).process_probability(mask)
    assert roi.offset_source == "roi" and roi.offset_m == roi.offset_roi_m
    # Blank the RoI rows: the RoI estimate is gone, the fit remains and is used as the fallback.
    blanked = mask.copy()
    blanked[330:350] = 0
    fb = Perception(CAM, config=PerceptionConfig(offset_default="roi")).process_probability(blanked)
    assert fb.offset_source == "fit" and fb.offset_available and math.isnan(fb.offset_roi_m)
    nofb = Perception(CAM, config=PerceptionConfig(offset_default="roi", offset_fallback=False))
    est = nofb.process_probability(blanked)
    assert not est.offset_available and est.valid


# ----------------------------------------------------------------------------- DBSCAN
def test_kdtree_dbscan_matches_scikit_learn() -> None:
    from sklearn.cluster import DBSCAN

    from bulletdrive.perception.lanes import dbscan_kdtree

    rng = np.random.default_rng(1)
    for _ in range(60):
        X = rng.uniform(0, 10, (int(rng.integers(1, 300)), 2))
        w = rng.integers(1, 4, len(X)).astype(float)
        ref = DBSCAN(eps=0.5, min_samples=3).fit_predict(X, sample_weight=w)
        got = dbscan_kdtree(X, 0.5, 3, w)
        assert np.array_equal(ref == -1, got == -1)
        m = ref >= 0
        pairs = set(zip(ref[m], got[m]))  # a bijection between the two labellings
        assert len(pairs) == len(set(ref[m])) == len(set(got[m]))
    assert dbscan_kdtree(np.zeros((0, 2)), 0.5, 3).shape == (0,)


def test_both_dbscan_implementations_give_the_same_estimate() -> None:
    mask = render_lane_mask(CAM, 1 / 200, 0.3, 0.02, dashed=(True, False), extra_lines=1)
    a = Perception(CAM).process_probability(mask)
    b = Perception(CAM, config=PerceptionConfig(dbscan_impl="sklearn")).process_probability(mask)
    assert a.valid and b.valid
    assert a.offset_m == pytest.approx(b.offset_m, abs=1e-9)
    assert a.curvature_1pm == pytest.approx(b.curvature_1pm, abs=1e-12)


def test_one_line_after_a_good_frame_uses_the_last_lane_width() -> None:
    """A frame that shows only the right line (the left one worn off) right after a good frame: the left line
    is placed at the last lane width; the estimate stays valid and accurate. A fresh pipeline refuses."""
    p = Perception(CAM)
    good = render_lane_mask(CAM, 1 / 300, 0.4, 0.0)
    assert p.process_probability(good).lines_observed == 2
    right_only = good.copy()
    right_only[:, : int(CAM.cx)] = 0
    est = p.process_probability(right_only)
    assert est.valid and est.lines_observed == 1
    assert est.offset_m == pytest.approx(0.4, abs=0.03)
    assert est.lane_width_m == pytest.approx(3.5, abs=0.05)
    assert not Perception(CAM).process_probability(right_only).valid
    off = Perception(CAM, config=PerceptionConfig(single_line_max_age=-1, history=1))
    off.process_probability(good)
    assert not off.process_probability(right_only).valid


# ----------------------------------------------------------------------------- make_perception
def test_make_perception_oracle_and_bad_model() -> None:
    from bulletdrive.perception import make_perception

    p = make_perception("oracle", CAM)
    assert isinstance(p.segmenter, OracleSegmenter) and p.config == PerceptionConfig()
    with pytest.raises(BadInput):
        make_perception("no-such-model", CAM)
    with pytest.raises(BadInput):
        make_perception("/nonexistent/dir/weights.safetensors", CAM)


def test_make_perception_with_a_checkpoint(tmp_path) -> None:
    """A CNN checkpoint goes through bulletdrive.models.load_segmenter; process() times the CNN separately."""
    torch = pytest.importorskip("torch")
    from bulletdrive.models.checkpoint import save_checkpoint
    from bulletdrive.models.registry import create_model
    from bulletdrive.perception import make_perception

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "tiny.safetensors", create_model("dsunet").eval(), {"architecture": "dsunet"})
    p = make_perception(str(ckpt), CAM)
    rgb = np.full((CAM.height, CAM.width, 3), 90, np.uint8)
    est = p.process(rgb, t=0.3)
    assert est.t == 0.3 and est.timings_ms["cnn"] > 0 and est.timings_ms["pp"] > 0
    assert est.timings_ms["total"] == pytest.approx(est.timings_ms["cnn"] + est.timings_ms["pp"])
    assert p.last_prob is not None and p.last_prob.shape == (CAM.height, CAM.width)
    assert est.valid or est.reason  # random weights: whatever comes out is explained, nothing raises


# ----------------------------------------------------------------------------- odometry line memory
def test_motion_transform_is_exact_for_an_arc() -> None:
    from bulletdrive.perception.memory import motion_transform

    # A vehicle on a circle of radius 50 m drives 5 m: a world point's coordinates follow exactly.
    R, s = 50.0, 5.0
    d = s / R
    chord = 2 * R * math.sin(d / 2)
    pts = np.array([[10.0, 2.0, 1.0], [0.0, -1.0, 0.5]])
    got = motion_transform(pts, chord, d)
    # New pose in the old frame: (R sin d, R (1 - cos d)), heading d.
    px, py = pts[:, 0] - R * math.sin(d), pts[:, 1] - R * (1 - math.cos(d))
    expect = np.column_stack([math.cos(d) * px + math.sin(d) * py, -math.sin(d) * px + math.cos(d) * py])
    np.testing.assert_allclose(got[:, :2], expect, atol=1e-12)
    np.testing.assert_array_equal(got[:, 2], pts[:, 2])


def test_line_memory_bridges_dash_gaps_with_odometry() -> None:
    """Driving a R = 150 m curve at 20 m/s (0.1 s frames) between dashed lines: in the frames where a gap lies
    in front of the car the frame alone extrapolates its Δ over metres; with odometry the remembered dashes,
    moved by the vehicle's motion, pin it down."""
    R, off, v, dt = 150.0, 0.5, 20.0, 0.1

    def run(odometry: bool) -> np.ndarray:
        p = Perception(CAM)
        errs = []
        for k in range(15):
            s_centre = v * dt * k * R / (R - off)  # arc length of the lane centre passed so far
            mask = render_lane_mask(CAM, 1 / R, off, 0.0, dashed=(True, True), dash_phase_m=-s_centre)
            est = p.process_probability(mask, t=dt * k, odometry=(v, v / (R - off)) if odometry else None)
            assert est.valid, est.reason
            errs.append(abs(est.offset_m - off))
        return np.array(errs)

    with_mem, without = run(True), run(False)
    assert with_mem.max() < 0.02 and with_mem.mean() < 0.01
    assert without.max() > 0.05  # what the memory fixes
    assert with_mem.mean() < 0.5 * without.mean()


def test_odometry_between_poses_undoes_the_rigid_motion_exactly() -> None:
    """Speed, yaw rate and the CG's sideslip from two poses move a world point's vehicle-frame coordinates
    from the first frame into the second exactly, whatever the motion (here 1.7 m with 0.03 rad of slip)."""
    from bulletdrive.perception.memory import motion_transform, odometry_between

    def to_vehicle(pose: tuple[float, float, float], p: np.ndarray) -> np.ndarray:
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        d = p - [x, y]
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    world = np.array([[30.0, 12.0], [18.0, 3.5], [25.0, 9.0]])
    p0 = (20.0, 5.0, 0.4)
    heading = 0.4 + 0.5 * 0.028 + 0.03  # chord direction: mean heading plus the slip
    p1 = (20.0 + 1.7 * math.cos(heading), 5.0 + 1.7 * math.sin(heading), 0.4 + 0.028)
    odo = odometry_between(1.0, *p0, 1.1, *p1)
    assert odo is not None
    assert odo[0] == pytest.approx(17.0) and odo[1] == pytest.approx(0.28) and odo[2] == pytest.approx(0.03)
    moved = motion_transform(to_vehicle(p0, world), odo[0] * 0.1, odo[1] * 0.1, odo[2])
    np.testing.assert_allclose(moved, to_vehicle(p1, world), atol=1e-9)
    assert odometry_between(1.0, *p0, 1.0, *p1) is None


def test_line_memory_keeps_a_line_through_a_lane_change() -> None:
    """After a change to the left lane the old left line is the new right line: it is kept as such; the old
    right line (now the next lane's) is dropped; a stored line well off both is dropped."""
    from bulletdrive.perception.memory import LineMemory

    m = LineMemory(frames=5, max_gap_s=0.5)
    x = np.linspace(2.0, 12.0, 6)
    m.advance(0.0, (10.0, 0.0))
    m.push(np.column_stack([x, 1.75 + 0 * x, 1 + 0 * x]), np.column_stack([x, -1.75 + 0 * x, 1 + 0 * x]))
    m.advance(0.1, (10.0, 0.0, 0.0))
    theta_same = np.array([0.0, 0.0, 1.75, -1.75])
    left, right = m.matched(theta_same, 1.75, 1.0, -5, 30)
    np.testing.assert_allclose(left[:, 1], 1.75)
    np.testing.assert_allclose(right[:, 1], -1.75)
    theta_changed = np.array([0.0, 0.0, 5.25, 1.75])  # the host now one lane to the left
    left, right = m.matched(theta_changed, 1.75, 0.5, -5, 30)
    assert len(left) == 0
    np.testing.assert_allclose(right[:, 1], 1.75)
    np.testing.assert_allclose(right[:, 0], x - 1.0)
    np.testing.assert_allclose(right[:, 2], 0.5)
    left, right = m.matched(np.array([0.0, 0.0, 9.0, 5.5]), 1.75, 1.0, -5, 30)
    assert len(left) == len(right) == 0


def test_line_memory_needs_the_cg_sideslip_on_a_curve() -> None:
    """Steady cornering on R = 60 m: the CG moves along the lane while the body points 0.015 rad inwards of
    it (sideslip). With the slip in the odometry the remembered dashes land where they are; with speed and
    yaw rate alone every frame of age moves them 2.6 cm sideways."""
    R, off, v, dt, psi = 60.0, 0.3, 17.0, 0.1, 0.015

    def run(slip: bool) -> np.ndarray:
        p = Perception(CAM)
        errs = []
        for k in range(20):
            s_centre = v * dt * k * R / (R - off)
            mask = render_lane_mask(CAM, 1 / R, off, psi, dashed=(True, True), dash_phase_m=-s_centre)
            odo = (v, v / (R - off), -psi) if slip else (v, v / (R - off))
            est = p.process_probability(mask, t=dt * k, odometry=odo)
            assert est.valid, est.reason
            errs.append(abs(est.offset_m - off))
        return np.array(errs[8:])  # once the memory is full

    with_slip, without = run(True), run(False)
    assert with_slip.mean() < 0.01 and with_slip.max() < 0.02
    assert without.mean() > 2 * with_slip.mean()


def test_line_memory_forgets_without_odometry_or_after_a_gap() -> None:
    from bulletdrive.perception.memory import LineMemory

    m = LineMemory(frames=5, max_gap_s=0.5)
    m.advance(0.0, (10.0, 0.0))
    m.push(np.array([[5.0, 1.0, 1.0]]), np.array([[5.0, -1.0, 1.0]]))
    m.advance(0.1, (10.0, 0.0))
    left, _ = m.matched(np.array([0.0, 0.0, 1.0, -1.0]), 1.0, 0.5, -5, 30)
    np.testing.assert_allclose(left, [[4.0, 1.0, 0.5]])
    m.advance(0.9, (10.0, 0.0))  # 0.8 s later: too long
    assert len(m) == 0
    m.push(np.array([[5.0, 1.0, 1.0]]), np.array([[5.0, -1.0, 1.0]]))
    m.advance(1.0, None)
    assert len(m) == 0


def test_a_fit_off_its_points_is_rejected_and_kept_out_of_the_filter() -> None:
    """``max_fit_residual_m``: after clean frames (lines fit to ~1 cm), a frame whose lines are 0.5-1 m off the
    fit (here: seen by a camera pitched 3° away from the model; in seed 10 a car's wheels joined a line) is
    invalid with the residual in the reason and leaves the curvature filter and the line memory alone, so it
    cannot pull the next frames' fits. A camera whose every frame bends the lines so (an uncalibrated one) is
    judged against its own usual residual and keeps its estimates."""
    import dataclasses

    from bulletdrive.perception.fitting import line_rms_residual

    def residual(est):
        return max(line_rms_residual(est.coeffs, est.points_left, True),
                   line_rms_residual(est.coeffs, est.points_right, False))

    clean = render_lane_mask(CAM, 1 / 200, 0.2, 0.0)
    tilted_cam = CAM.with_mount(dataclasses.replace(CAM.mount, pitch_rad=CAM.mount.pitch_rad + math.radians(3)))
    tilted = render_lane_mask(tilted_cam, 1 / 200, 0.2, 0.0)
    p = Perception(CAM)
    for i in range(5):                                       # standing still: the memory keeps every frame
        est = p.process_probability(clean, t=0.1 * i, odometry=(0.0, 0.0))
        assert est.valid and residual(est) < 0.03
    kappa, memory = p.kalman.value, len(p.memory)
    assert memory == 5
    bad = p.process_probability(tilted, t=0.5, odometry=(0.0, 0.0))
    import re

    assert not bad.valid and bad.reason.startswith("lines do not fit")
    assert float(re.search(r"residual ([0-9.]+) m", bad.reason).group(1)) > 0.3
    assert p.kalman.value == kappa and len(p.memory) == memory and p.rls.frames == 0
    assert p.process_probability(clean).valid
    assert Perception(CAM, config=PerceptionConfig(max_fit_residual_m=0)).process_probability(tilted).valid
    q = Perception(CAM)                                      # every frame bent alike: its usual residual
    assert all(q.process_probability(tilted).valid for _ in range(8))


def test_a_blob_between_the_lines_does_not_replace_an_ego_line() -> None:
    """False-positive blobs (glare, a CNN's speckle) near the image centre: after a valid frame the lines that
    continue last frame's win over a blob nearer the centre."""
    import cv2

    p = Perception(CAM)
    good = render_lane_mask(CAM, 1 / 250, -0.4, 0.0, dashed=(True, False))
    first = p.process_probability(good)
    assert first.valid
    noisy = good.copy()
    for u, v in ((330, 470), (300, 430), (345, 400)):
        cv2.circle(noisy, (u, v), 6, 1, -1)
    est = p.process_probability(noisy)
    assert est.valid and est.offset_m == pytest.approx(-0.4, abs=0.03)
    assert est.lane_width_m == pytest.approx(3.5, abs=0.1)


def test_a_car_edge_at_an_implausible_width_change_does_not_replace_a_missing_line() -> None:
    """``max_width_change_m``: after valid frames, the right line's dash is out of view and a car's edge in the
    next lane (1.4 m further right) looks like a line. Paired with the left line it makes a 4.9 m lane, within
    the absolute bounds but 1.4 m wider than the lane's usual width: the pipeline keeps the left line and places
    its twin at the last width (seed 14: such pairs bent the fit and steered the car out of its lane). With the
    rule off, the edge is taken and the offset is 0.7 m off."""
    from .lane_raster import paint_line

    good = render_lane_mask(CAM, 1 / 250, 0.2, 0.0)
    edge = render_lane_mask(CAM, 1 / 250, 0.2, 0.0)
    edge[:, int(CAM.cx):] = 0                               # the right line out of view
    paint_line(edge, CAM, -1.75 - 1.4, 1 / 250, 0.2, 0.0)  # the car's edge
    for change, offset, width in ((0.8, 0.2, 3.5), (0.0, 0.2 + 0.7, 4.9)):
        p = Perception(CAM, config=PerceptionConfig(max_width_change_m=change))
        assert all(p.process_probability(good).valid for _ in range(5))
        est = p.process_probability(edge)
        assert est.valid and est.offset_m == pytest.approx(offset, abs=0.05)
        assert est.lane_width_m == pytest.approx(width, abs=0.1)
        assert est.lines_observed == (1 if change else 2)


def test_a_wrong_width_cannot_keep_itself_alive() -> None:
    """The width a pair is judged against is the median of the recent two-line fits, not the last fit's: a
    sequence that starts on a wrong pair (4.9 m: a line and a car's edge) refuses the right pair only until
    those frames leave the 20-frame window (one-line frames, whose twin sits at the last width, never count),
    then takes it; and a single wrong first frame does not set the width at all (5 two-line fits needed)."""
    from .lane_raster import paint_line

    good = render_lane_mask(CAM, 1 / 250, 0.2, 0.0)
    edge = render_lane_mask(CAM, 1 / 250, 0.2, 0.0)
    edge[:, int(CAM.cx):] = 0
    paint_line(edge, CAM, -1.75 - 1.4, 1 / 250, 0.2, 0.0)
    p = Perception(CAM)
    assert all(p.process_probability(edge).lines_observed == 2 for _ in range(5))   # a 4.9 m "lane"
    widths = [p.process_probability(good).lane_width_m for _ in range(20)]
    assert widths[0] == pytest.approx(4.9, abs=0.1)                                   # refused at first ...
    assert widths[-1] == pytest.approx(3.5, abs=0.05)                                 # ... not for ever
    q = Perception(CAM)
    assert q.process_probability(edge).lane_width_m == pytest.approx(4.9, abs=0.1)
    est = q.process_probability(good)
    assert est.lines_observed == 2 and est.lane_width_m == pytest.approx(3.5, abs=0.05)


def test_offset_is_expressed_in_the_lane_that_contains_the_cg() -> None:
    """Camera ahead of the CG: near a line at a heading, the image shows a lane the CG is not in (yet). Δ and
    the path are then given for the lane containing the CG (design §3); the plain pair offset on request."""
    mask = render_lane_mask(CAM, 0.0, 1.9, math.radians(-8.0))  # CG 0.15 m left of the left line
    est = Perception(CAM).process_probability(mask)
    assert est.valid
    assert est.offset_m == pytest.approx(1.9 - 3.5, abs=0.05)
    assert est.center_y(0.0) == pytest.approx(-est.offset_m, abs=0.05)
    plain = Perception(CAM, config=PerceptionConfig(offset_to_cg_lane=False)).process_probability(mask)
    assert plain.offset_m == pytest.approx(1.9, abs=0.05)
