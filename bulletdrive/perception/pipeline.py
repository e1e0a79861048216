"""The CNN-PP pipeline: image (+ camera model) -> :class:`~bulletdrive.types.PathEstimate`.

One instance per image stream (it keeps the probability history, the RLS fit and the Kalman filter); ``eval``,
``drive`` and ``replay`` all use it. Steps (design §9):
1. lane probability at camera resolution (a CNN segmenter, or the ground-truth mask for the oracle);
2. the paper's RoI lateral offset (:mod:`bulletdrive.perception.roi`);
3. path prediction: history of probability maps, DBSCAN in the metric top-down view, ego-lane pair, parallel
   quadratics by RLS, centre path, κ0 = f''/(1+f'²)^{3/2}, κ = β·κ0, Kalman filter; ψ and a second Δ from the fit;
4. lines and path in the vehicle frame, ready to be mapped back to the camera view (:mod:`.render`).
Degenerate input never raises: it yields an invalid estimate whose ``reason`` says what was wrong.
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Protocol

import cv2
import numpy as np

from bulletdrive.errors import BadInput
from bulletdrive.perception.config import PerceptionConfig
from bulletdrive.perception.fitting import (
    ParallelQuadraticRLS,
    center_path,
    curvature_at,
    fit_fixed_shape,
    heading_from_path,
    line_rms_residual,
    offset_from_path,
)
from bulletdrive.perception.kalman import CurvatureKalman
from bulletdrive.perception.lanes import EgoPair, RowGrid, cluster_points, line_points, select_ego_pair
from bulletdrive.perception.memory import LineMemory
from bulletdrive.perception.roi import roi_offset
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate

RESIDUAL_WINDOW = 20
"""Accepted fits whose median line residual is the usual one (``PerceptionConfig.max_fit_residual_m``)."""
RESIDUAL_WARMUP = 5
"""Accepted fits needed before a fit's residual is judged."""
WIDTH_WINDOW = 20
"""Frames whose two-line fits give the lane width a new pair is judged against (``max_width_change_m``)."""
WIDTH_WARMUP = 5
"""Two-line fits needed among those frames before a pair's width is judged."""


class Segmenter(Protocol):
    """Anything with ``predict(rgb (H, W, 3) uint8) -> prob (H, W) float32`` at the image's resolution."""

    def predict(self, rgb: np.ndarray) -> np.ndarray: ...


class OracleSegmenter:
    """Ground-truth masks through the same steps: the "probability" is the label mask (0/1)."""

    name = "oracle"

    def predict(self, rgb: np.ndarray, gt_mask: np.ndarray | None = None) -> np.ndarray:
        if gt_mask is None:
            raise BadInput("oracle perception needs the ground-truth mask of every frame (gt_mask)")
        return (np.asarray(gt_mask) > 0).astype(np.float32)


class Perception:
    """CNN-PP for one camera. ``segmenter`` may be an :class:`OracleSegmenter`."""

    def __init__(self, camera: Camera, segmenter: Segmenter | None = None,
                 config: PerceptionConfig | None = None) -> None:
        self.camera = camera
        self.segmenter = segmenter if segmenter is not None else OracleSegmenter()
        self.config = config or PerceptionConfig()
        self.grid = RowGrid(camera, self.config)
        self.roi_rows = self.config.roi_row_range(camera.height)
        self.last_prob: np.ndarray | None = None
        """The probability map of the last frame (camera resolution), for display."""
        self.reset()

    def set_camera(self, camera: Camera) -> None:
        """Use another camera model from the next frame on (e.g. a recorded per-frame mount); the state is kept
        when the resolution is unchanged."""
        if camera == self.camera:
            return
        resized = (camera.width, camera.height) != (self.camera.width, self.camera.height)
        self.camera = camera
        self.grid = RowGrid(camera, self.config, rows=None if resized else self.grid.rows)
        self.roi_rows = self.config.roi_row_range(camera.height)
        if resized:
            self.reset()

    def reset(self) -> None:
        """Forget the history, the RLS fit and the Kalman state (start of a new sequence)."""
        self._history: deque[np.ndarray] = deque(maxlen=self.config.history)
        self._roi_history: deque[np.ndarray] = deque(maxlen=self.config.history)
        self.rls = ParallelQuadraticRLS(self.config.rls_forgetting, self.config.rls_ridge)
        self.kalman = CurvatureKalman(self.config.kalman_r, self.config.kalman_q)
        self.memory = LineMemory(self.config.memory_frames, self.config.memory_max_gap_s)
        self._residuals: deque[float] = deque(maxlen=RESIDUAL_WINDOW)  # of the last accepted fits [m]
        self._widths: deque[float] = deque(maxlen=WIDTH_WINDOW)  # per frame: two-line fit's width or NaN [m]
        self._since_fit = 10**9  # frames since the last valid fit
        self._last_theta = np.full(4, np.nan)  # that fit (a, b, c_l, c_r), kept when a rejection resets the RLS
        self._prev_b = math.nan  # slope f'(0) of the last frame's path

    # ------------------------------------------------------------------ entry points
    def process(self, rgb: np.ndarray, t: float = math.nan, gt_mask: np.ndarray | None = None,
                odometry: tuple[float, float] | None = None) -> PathEstimate:
        """Segment ``rgb`` (H, W, 3) uint8 and run the PP steps. ``gt_mask`` is required by the oracle;
        ``odometry`` = (speed [m/s], yaw rate [rad/s]) since the previous frame enables the line memory."""
        t0 = time.perf_counter()
        try:
            if isinstance(self.segmenter, OracleSegmenter):
                prob = self.segmenter.predict(rgb, gt_mask)
            else:
                prob = self.segmenter.predict(rgb)
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001 - a segmenter failure on one frame must not end a drive
            est = self._invalid(f"segmentation failed: {type(e).__name__}: {e}", t)
            self.kalman.step(None)
            self._widths.append(math.nan)
            self.memory.advance(t, odometry)
            est.timings_ms = {"cnn": 1e3 * (time.perf_counter() - t0), "pp": 0.0}
            est.timings_ms["total"] = est.timings_ms["cnn"]
            return est
        cnn_ms = 1e3 * (time.perf_counter() - t0)
        est = self.process_probability(prob, t, odometry)
        est.timings_ms["cnn"] = cnn_ms
        est.timings_ms["total"] = cnn_ms + est.timings_ms["pp"]
        return est

    def process_probability(self, prob: np.ndarray, t: float = math.nan,
                            odometry: tuple[float, float] | None = None) -> PathEstimate:
        """The PP steps on a lane probability map (H, W) in [0, 1] (resized to the camera if needed);
        ``odometry`` as in :meth:`process`."""
        t0 = time.perf_counter()
        self.memory.advance(t, odometry)
        est = self._process(prob, t)
        both = est.valid and est.lines_observed == 2
        self._widths.append(est.lane_width_m if both else math.nan)
        est.timings_ms = {"pp": 1e3 * (time.perf_counter() - t0)}
        return est

    # ------------------------------------------------------------------ implementation
    def _invalid(self, reason: str, t: float) -> PathEstimate:
        return PathEstimate(valid=False, reason=reason, t=t, roi_rows_px=self.roi_rows)

    def _prepare(self, prob: np.ndarray) -> tuple[np.ndarray | None, str]:
        cam = self.camera
        prob = np.asarray(prob)
        if prob.ndim == 3 and prob.shape[2] == 1:
            prob = prob[:, :, 0]
        if prob.ndim != 2 or prob.size == 0:
            return None, f"probability map has shape {prob.shape}, expected (H, W)"
        if not np.issubdtype(prob.dtype, np.number) and prob.dtype != bool:
            return None, f"probability map has dtype {prob.dtype}"
        prob = prob.astype(np.float32, copy=False)
        if not np.isfinite(prob).all():
            return None, "probability map has NaN or infinite values"
        if prob.shape != (cam.height, cam.width):
            prob = cv2.resize(prob, (cam.width, cam.height), interpolation=cv2.INTER_LINEAR)
        return prob, ""

    def _process(self, prob: np.ndarray, t: float) -> PathEstimate:
        """The PP steps on one probability map (the memory already advanced to ``t``)."""
        cfg = self.config
        prob, why = self._prepare(prob)
        if prob is None:
            self.kalman.step(None)
            return self._invalid(why, t)
        self.last_prob = prob
        rows = self.grid.sample(prob)
        share = float((rows >= cfg.threshold).mean()) if rows.size else 0.0
        if share > cfg.max_lane_fraction:
            self.kalman.step(None)
            return self._invalid(f"{share:.0%} of the road area is lane: not a lane image", t)
        r0, r1 = self.roi_rows
        self._history.append(rows)
        self._roi_history.append(prob[r0:r1 + 1])
        strip = prob[r0:r1 + 1] if cfg.roi_map == "current" else self._reduce(self._roi_history, "mean")

        # Step 1: clusters in the top-down view, ego pair.
        pair, reason = self._ego_pair(rows)
        est = PathEstimate(valid=False, reason=reason, t=t, roi_rows_px=self.roi_rows)
        if pair is not None:
            est.points_left, est.points_right = pair.left[:, :2], pair.right[:, :2]
            est.points_other = pair.other[:, :2]

        # Step 2-3: parallel quadratics by RLS, centre path, curvature, heading, Δ_fit.
        own_left, own_right = (pair.left, pair.right) if pair is not None else (None, None)
        theta = self._fit_pair(pair, est) if pair is not None else None
        kappa_raw = math.nan
        if theta is not None:
            kappa_raw = self._set_path(est, pair, theta, own_left, own_right)
        self._since_fit = 0 if theta is not None else self._since_fit + 1
        if theta is not None:
            self.memory.push(own_left, own_right)
            self._last_theta = np.array(theta, float)
        kappa = self.kalman.step(kappa_raw if theta is not None else None)
        if theta is not None and math.isfinite(kappa):
            est.curvature_1pm = kappa
            est.curvature_available = True

        # RoI lateral offset (the paper's baseline, always reported).
        roi = roi_offset(strip, self.roi_rows, self.camera, cfg, theta)
        est.offset_roi_px = roi.delta0_px
        est.roi_centroids_px = (roi.x_left_px, roi.x_right_px)
        if roi.available:
            est.offset_roi_m = roi.offset_m
        self._choose_offset(est)
        return est

    def _ego_pair(self, rows: np.ndarray) -> tuple[EgoPair | None, str]:
        """The ego pair of the history reduced by ``history_reduce``; with "fallback", the history only fills
        in when this frame alone has no usable pair (a frame of occlusion or worn paint)."""
        mode = self.config.history_reduce
        first = rows if mode == "fallback" else self._reduce(self._history, mode)
        pair, reason = self._pair(first)
        if mode == "fallback" and (pair is None or not pair.ok) and len(self._history) > 1:
            pair2, reason2 = self._pair(self._reduce(self._history, "current_or_mean"))
            if pair2 is not None and pair2.ok:
                pair, reason = pair2, reason2
        return pair, reason

    def _fit_pair(self, pair: EgoPair, est: PathEstimate) -> np.ndarray | None:
        """Join the remembered dashes to ``pair`` and fit the parallel quadratics (a, b, c_l, c_r) by RLS; None
        (with ``est.reason``) when the pair is unusable, the fit ill posed, its curvature implausible or its
        lines off this frame's points (``max_fit_residual_m``)."""
        cfg = self.config
        own_left, own_right = pair.left, pair.right
        if not pair.ok and pair.short and self._add_memory(pair):
            # One dash per line in this frame: with the remembered dashes the lines cover enough after all.
            if np.ptp(np.r_[pair.left[:, 0], pair.right[:, 0]]) >= cfg.min_line_span_m:
                pair.ok, est.reason = True, ""
        elif pair.ok:
            self._add_memory(pair)
        if not pair.ok:
            return None
        fl, fr = pair.left, pair.right
        x_cut = cfg.fit_x_max_m
        if x_cut < cfg.x_max_m:
            nl, nr = fl[fl[:, 0] <= x_cut], fr[fr[:, 0] <= x_cut]
            if min(len(nl), len(nr)) >= cfg.min_line_points and np.ptp(np.r_[nl[:, 0], nr[:, 0]]) >= 10.0:
                fl, fr = nl, nr
                own_left, own_right = own_left[own_left[:, 0] <= x_cut], own_right[own_right[:, 0] <= x_cut]
        theta = self._fit(self.rls, fl, fr)
        if not np.isfinite(theta).all():
            est.reason = "parallel fit is ill posed"
            return None
        k_check = 2 * theta[0] / (1 + theta[1] ** 2) ** 1.5
        if abs(k_check) > cfg.max_curvature_1pm:
            est.reason = f"implausible curvature {k_check:.3f} 1/m"
            self.rls.reset()
            return None
        if not self._fit_residual_ok(theta, own_left, own_right, est):
            self.rls.reset()
            return None
        return theta

    def _fit_residual_ok(self, theta: np.ndarray, left: np.ndarray, right: np.ndarray, est: PathEstimate) -> bool:
        """False (with ``est.reason``) when the fit is further off this frame's points than this camera and
        road make it usually (``max_fit_residual_m``, ``fit_residual_ratio``); records accepted residuals."""
        cfg = self.config
        residual = max(line_rms_residual(theta, left, True), line_rms_residual(theta, right, False))
        if not (cfg.max_fit_residual_m > 0 and math.isfinite(residual)):
            return True
        usual = self._residuals
        if len(usual) >= RESIDUAL_WARMUP and residual > max(cfg.max_fit_residual_m,
                                                            cfg.fit_residual_ratio * float(np.median(usual))):
            est.reason = f"lines do not fit two parallel quadratics (residual {residual:.2f} m)"
            return False
        usual.append(residual)
        return True

    def _set_path(self, est: PathEstimate, pair: EgoPair, theta: np.ndarray, own_left: np.ndarray,
                  own_right: np.ndarray) -> float:
        """Make ``est`` valid from the fit ``theta``: range, coefficients, path, ψ, Δ_fit, lane width and the
        sampled lines; returns the raw curvature κ = β·κ0 [1/m]."""
        cfg = self.config
        xs_all = np.concatenate([pair.left[:, 0], pair.right[:, 0]])
        ws_all = np.concatenate([pair.left[:, 2], pair.right[:, 2]])
        own_x = np.concatenate([own_left[:, 0], own_right[:, 0]])
        x_s, x_f = float(own_x.min()), float(own_x.max())  # this frame's own points, not the memory's
        center = center_path(theta, x_s, x_f)
        x_k = x_s if cfg.curvature_point == "start" else float(np.average(xs_all, weights=ws_all))
        kappa_raw = cfg.beta * curvature_at(center, x_k)
        a, b, cl, cr = (float(v) for v in theta)
        est.valid, est.reason = True, ""
        est.lines_observed = pair.observed
        est.coeffs = (a, b, cl, cr)
        est.x_range_m = (x_s, x_f)
        est.curvature_raw_1pm = kappa_raw
        near = self._near_path(pair, center, x_k, x_s, x_f)
        self._prev_b = float(near[1])
        # The reported path is the one Δ and ψ come from (controllers read Δ = -c, ψ = -atan(b) off it).
        est.center = tuple(float(v) for v in near)
        est.heading_rad = heading_from_path(near)
        est.heading_available = True
        est.offset_fit_m = offset_from_path(near)
        est.lane_width_m = (cl - cr) / math.sqrt(1 + b * b)
        w = est.lane_width_m
        if cfg.offset_to_cg_lane and w > 0 and abs(est.offset_fit_m) > 0.5 * w + cfg.cg_lane_margin_m:
            # The CG is outside the lane the two lines bound (a lane change: the camera, ahead of the CG,
            # has crossed the line first): express Δ and the path in the lane that contains the CG.
            k = round(est.offset_fit_m / w)
            est.offset_fit_m -= k * w
            nb = near[1]
            near = np.array([near[0], nb, near[2] + k * w * math.sqrt(1 + nb * nb)])
            est.center = tuple(float(v) for v in near)
        xs = np.linspace(x_s, x_f, cfg.line_samples)
        base = a * xs * xs + b * xs
        est.left_line = np.column_stack([xs, base + cl])
        est.right_line = np.column_stack([xs, base + cr])
        est.center_line = np.column_stack([xs, near[0] * xs * xs + near[1] * xs + near[2]])
        return kappa_raw

    def _near_path(self, pair: EgoPair, center: np.ndarray, x_k: float, x_s: float, x_f: float) -> np.ndarray:
        """The centre path refitted to the points within ``near_fit_m`` (shape held at the full-range
        curvature at ``x_k``, slope prior from the last frame); ``center`` when off or too few points."""
        cfg = self.config
        if not cfg.near_fit_m > 0:
            return center
        nl, nr = pair.left[pair.left[:, 0] <= cfg.near_fit_m], pair.right[pair.right[:, 0] <= cfg.near_fit_m]
        if not (len(nl) >= 3 and len(nr) >= 3 and np.ptp(np.r_[nl[:, 0], nr[:, 0]]) >= cfg.min_line_span_m):
            return center
        # Hold the curvature measured over the full range (unbiased at x_k), not the full-range a.
        x_m = float(np.average(np.r_[nl[:, 0], nr[:, 0]], weights=np.r_[nl[:, 2], nr[:, 2]]))
        slope = 2 * center[0] * x_m + center[1]
        a_near = 0.5 * curvature_at(center, x_k) * (1 + slope * slope) ** 1.5
        sig_b = cfg.heading_prior_sigma_rad
        b_prior = (self._prev_b, (cfg.fit_noise_m / sig_b) ** 2) \
            if sig_b > 0 and self._since_fit == 0 and math.isfinite(self._prev_b) else (0.0, 0.0)
        th_near = fit_fixed_shape(a_near, np.r_[nl[:, 0], nr[:, 0]], np.r_[nl[:, 1], nr[:, 1]],
                                  np.r_[np.ones(len(nl), bool), np.zeros(len(nr), bool)],
                                  np.r_[nl[:, 2], nr[:, 2]], b_prior)
        if np.isfinite(th_near).all():
            return center_path(th_near, x_s, min(x_f, cfg.near_fit_m))
        return center

    def _choose_offset(self, est: PathEstimate) -> None:
        """The default lateral estimate (design §9 item 4): ``offset_default``, else (with
        ``offset_fallback``) the other of fit / RoI that is finite."""
        cfg = self.config
        choices = {"fit": est.offset_fit_m, "roi": est.offset_roi_m}
        order = [cfg.offset_default] + ([k for k in choices if k != cfg.offset_default] if cfg.offset_fallback
                                        else [])
        for name in order:
            if math.isfinite(choices[name]):
                est.offset_m, est.offset_source, est.offset_available = choices[name], name, True
                break

    def _add_memory(self, pair: EgoPair) -> bool:
        """Join the remembered ego-line points to the lines of ``pair`` they continue (after a lane change the
        old left line is the new right one; the old lane's other line is dropped). True when points were
        added."""
        cfg = self.config
        if not len(self.memory) or cfg.memory_weight <= 0 or not np.isfinite(pair.theta).all():
            return False
        # Half a lane width decides between "the same line" and "the neighbouring line" (a lane change).
        tol = 0.5 * abs(float(pair.theta[2] - pair.theta[3]))
        ml, mr = self.memory.matched(pair.theta, tol, cfg.memory_weight, cfg.memory_x_min_m, cfg.x_max_m)
        if len(ml) < 3 and len(mr) < 3:
            return False
        pair.left = np.concatenate([pair.left, ml])
        pair.right = np.concatenate([pair.right, mr])
        return True

    def _pair(self, rows: np.ndarray) -> tuple[EgoPair | None, str]:
        pts, _ = line_points(self.grid, rows >= self.config.threshold, self.config)
        if len(pts) == 0:
            return None, "no lane pixels"
        recent = self._since_fit <= self.config.single_line_max_age
        prev = self._last_theta if recent else None
        pair = select_ego_pair(pts, cluster_points(pts, self.config), self.grid, self.config, prev,
                               self._usual_width())
        return pair, pair.reason

    def _usual_width(self) -> float | None:
        """Median width of the two-line fits among the last ``WIDTH_WINDOW`` frames, if there are
        ``WIDTH_WARMUP`` of them: what a new pair's width is judged against. Widths of one-line frames (the twin
        placed at the last width) never count, so a wrong width cannot keep itself alive; and a run of frames
        whose pairs are all refused lets the judgement lapse."""
        w = np.array([v for v in self._widths if math.isfinite(v)])
        return float(np.median(w)) if len(w) >= WIDTH_WARMUP else None

    def _reduce(self, maps: deque[np.ndarray], mode: str) -> np.ndarray:
        if len(maps) == 1 or mode == "fallback":
            return maps[-1]
        stack = np.stack(maps)
        if mode == "max":
            return stack.max(axis=0)
        mean = stack.mean(axis=0)
        return np.maximum(mean, maps[-1]) if mode == "current_or_mean" else mean

    def _fit(self, rls: ParallelQuadraticRLS, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        x = np.concatenate([left[:, 0], right[:, 0]])
        y = np.concatenate([left[:, 1], right[:, 1]])
        w = np.concatenate([left[:, 2], right[:, 2]])
        is_left = np.concatenate([np.ones(len(left), bool), np.zeros(len(right), bool)])
        k_prior = self.kalman.value if self.kalman.initialised else 0.0
        sig = self.config.curvature_prior_sigma_1pm if self.kalman.initialised else 0.0
        # Prior information on a, (2/σ)², in the units of the normalised normal equations (data information
        # per unit weight times N / noise²).
        lam = self.config.fit_noise_m ** 2 / (max(len(x), 1) * (0.5 * sig) ** 2) if sig > 0 else 0.0
        prior = (0.5 * k_prior, lam)
        now = ParallelQuadraticRLS.solve(x, y, is_left, self.config.rls_ridge, w, prior)
        if self.config.huber_m > 0 and np.isfinite(now).all():
            # One Huber reweighting: dash ends and blurred edges give a few points centimetres off the line.
            r = np.abs(y - ParallelQuadraticRLS.design(x, is_left) @ now)
            w = w * np.minimum(1.0, self.config.huber_m / np.maximum(r, 1e-9))
            now = ParallelQuadraticRLS.solve(x, y, is_left, self.config.rls_ridge, w, prior)
        prev = rls.theta
        # A lane change or a re-picked pair moves c_l/c_r by about a lane width: start the fit afresh.
        if rls.frames and np.isfinite(prev).all() and (
                not np.isfinite(now).all() or max(abs(now[2] - prev[2]), abs(now[3] - prev[3])) > 1.0):
            rls.reset()
        return rls.update(x, y, is_left, w, prior)


def make_perception(model: str, camera: Camera, config: PerceptionConfig | None = None,
                    runtime: str = "torch") -> Perception:
    """A pipeline for ``model``: "oracle", a registered model name ("dsunet", "unet") or a checkpoint path.
    CNN segmenters come from :func:`bulletdrive.models.load_segmenter`."""
    if model == "oracle":
        return Perception(camera, OracleSegmenter(), config)
    if not model:
        raise BadInput("--model: expected dsunet, unet, oracle or a checkpoint path")
    from bulletdrive.models import load_segmenter  # lazy: torch is heavy and perception works without it

    segmenter = load_segmenter(str(model), runtime)
    return Perception(camera, segmenter, config)
