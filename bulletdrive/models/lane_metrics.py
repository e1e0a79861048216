"""Lane-level metrics on real labelled frames, so the figures compare with published lane detectors:

- the official TuSimple metric (``LaneEval.bench`` of github.com/TuSimple/tusimple-benchmark
  evaluate/lane.py, re-implemented line by line): per frame accuracy, FP and FN from lane x at the
  ``h_samples`` rows, 20 px / cos(angle of the labelled lane) point threshold, a lane matched at >= 85 % of
  its points; means over frames;
- the CULane metric (the official tool's rule, as in its Python ports): lanes drawn as 30 px wide lines,
  IoU between every prediction and label, Hungarian matching, a match counts at IoU > 0.5; F1 over frames;
- the decoding of a probability map into an ego pair of lanes (:func:`ego_pair_from_prob`), and
- the ego pair rasterised at the paint's projected width (:func:`rasterise_paint`, 0.15 m on the ground
  through a camera model, at least 2 px) for the pixel metrics.

Everything here scores; nothing is fitted to the labels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

TUSIMPLE_PIXEL_THRESH = 20.0
TUSIMPLE_PT_THRESH = 0.85
CULANE_WIDTH_PX = 30
CULANE_IOU = 0.5
PAINT_WIDTH_M = 0.15
MIN_PAINT_PX = 2.0
LANE_THRESHOLD = 0.3
"""Probability at which :func:`ego_pair_from_prob` takes a pixel as lane for the lane metrics (the pixel
metrics keep the paper's 0.5): a lane detector's decoder may use more of the map than a pixel classifier.
Chosen on the simulated TuSimple-camera set C (0.2 / 0.25 / 0.3 / 0.35 / 0.4 / 0.5, TuSimple accuracy of
r7 0.547 / 0.547 / 0.600 / 0.597 / 0.581 / 0.554; the shipped DSUNet 0.550 at 0.3 against 0.517 at 0.5), set C2
scored afterwards (r7 0.649 against 0.621); never on real labels (docs/results.md)."""


# ---------------------------------------------------------------------- TuSimple (LaneEval)
def _tusimple_angle(xs: np.ndarray, ys: np.ndarray) -> float:
    """LaneEval.get_angle: arctan of the least-squares slope dx/dy over the valid points (0 with < 2)."""
    ok = xs >= 0
    xs, ys = xs[ok], ys[ok]
    if len(xs) > 1:
        if np.ptp(ys) == 0:
            return 0.0
        k = np.polyfit(ys.astype(float), xs.astype(float), 1)[0]  # == sklearn LinearRegression's coef_
        return float(np.arctan(k))
    return 0.0


def _tusimple_line_accuracy(pred: np.ndarray, gt: np.ndarray, thresh: float) -> float:
    """LaneEval.line_accuracy: invalid points (< 0) become -100 on both sides (so two missing points agree),
    then the fraction of rows with |pred - gt| < thresh."""
    pred = np.where(pred >= 0, pred, -100.0)
    gt = np.where(gt >= 0, gt, -100.0)
    return float(np.sum(np.abs(pred - gt) < thresh)) / len(gt)


def tusimple_bench(pred: Sequence[Sequence[float]], gt: Sequence[Sequence[float]],
                   y_samples: Sequence[float]) -> tuple[float, float, float]:
    """LaneEval.bench for one frame (run time not scored): (accuracy, FP rate, FN rate). ``pred``/``gt``: lanes
    as x [px] per ``y_samples`` row (negative: no point)."""
    ys = np.asarray(y_samples, float)
    if any(len(p) != len(ys) for p in pred):
        return 0.0, 0.0, 1.0
    gts = [np.asarray(g, float) for g in gt]
    preds = [np.asarray(p, float) for p in pred]
    threshs = [TUSIMPLE_PIXEL_THRESH / math.cos(_tusimple_angle(g, ys)) for g in gts]
    line_accs = []
    fn, matched = 0.0, 0.0
    for g, th in zip(gts, threshs):
        accs = [_tusimple_line_accuracy(p, g, th) for p in preds]
        max_acc = max(accs) if accs else 0.0
        if max_acc < TUSIMPLE_PT_THRESH:
            fn += 1
        else:
            matched += 1
        line_accs.append(max_acc)
    fp = len(preds) - matched
    if len(gts) > 4 and fn > 0:
        fn -= 1
    s = sum(line_accs)
    if len(gts) > 4:
        s -= min(line_accs)
    return (s / max(min(4.0, len(gts)), 1.0), fp / len(preds) if len(preds) > 0 else 0.0,
            fn / max(len(gts), 1.0))


# ---------------------------------------------------------------------- CULane
def _culane_interp(pts: np.ndarray, n: int = 5) -> np.ndarray:
    """The CULane tools' lane interpolation: a parametric spline through the points (degree min(3, N-1)),
    ``n`` samples per segment; straight segments where the spline cannot be fitted."""
    pts = np.asarray(pts, float)
    if len(pts) < 2:
        return pts
    try:
        from scipy.interpolate import splev, splprep

        k = min(3, len(pts) - 1)
        tck, u = splprep([pts[:, 0], pts[:, 1]], s=0, t=n, k=k)
        u = np.linspace(0.0, 1.0, num=(len(u) - 1) * n + 1)
        return np.array(splev(u, tck)).T
    except (ValueError, TypeError):  # repeated points etc.
        return pts


def _lane_image(pts: np.ndarray, shape: tuple[int, int], width: int) -> np.ndarray:
    import cv2

    img = np.zeros(shape, np.uint8)
    p = np.round(pts).astype(np.int32)
    for a, b in zip(p[:-1], p[1:]):
        cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, thickness=width)
    if len(p) == 1:
        cv2.circle(img, (int(p[0][0]), int(p[0][1])), width // 2, 1, -1)
    return img.astype(bool)


def culane_frame(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], shape: tuple[int, int],
                 width: int = CULANE_WIDTH_PX, iou_threshold: float = CULANE_IOU) -> tuple[int, int, int]:
    """(TP, FP, FN) of one frame: ``pred``/``gt`` lanes as (N, 2) pixel (x, y) arrays, image ``shape`` (H, W)."""
    from scipy.optimize import linear_sum_assignment

    pred = [np.asarray(p, float) for p in pred if len(p)]
    gt = [np.asarray(g, float) for g in gt if len(g)]
    if not pred or not gt:
        return 0, len(pred), len(gt)
    pm = [_lane_image(_culane_interp(p), shape, width) for p in pred]
    gm = [_lane_image(_culane_interp(g), shape, width) for g in gt]
    ious = np.zeros((len(pm), len(gm)))
    for i, a in enumerate(pm):
        for j, b in enumerate(gm):
            union = np.count_nonzero(a | b)
            ious[i, j] = np.count_nonzero(a & b) / union if union else 0.0
    r, c = linear_sum_assignment(1.0 - ious)
    tp = int(np.sum(ious[r, c] > iou_threshold))
    return tp, len(pred) - tp, len(gt) - tp


# ---------------------------------------------------------------------- decoding the ego pair
@dataclass
class EgoPair:
    """Two decoded lanes: x [px] per row of ``rows`` (NaN: no point); ``left``/``right``."""

    rows: np.ndarray
    left: np.ndarray
    right: np.ndarray

    def lanes(self) -> list[np.ndarray]:
        return [x for x in (self.left, self.right) if np.isfinite(x).any()]

    def at(self, rows: Sequence[int]) -> list[list[float]]:
        """The lanes as TuSimple x lists at ``rows`` (-2: no point); empty lanes dropped."""
        idx = {int(r): k for k, r in enumerate(self.rows)}
        out = []
        for x in self.lanes():
            out.append([float(x[idx[int(r)]]) if int(r) in idx and np.isfinite(x[idx[int(r)]]) else -2.0
                        for r in rows])
        return out

    def points(self) -> list[np.ndarray]:
        """The lanes as (N, 2) pixel arrays (x, y)."""
        return [np.column_stack([x[np.isfinite(x)], self.rows[np.isfinite(x)]]) for x in self.lanes()]


def _runs(row: np.ndarray) -> np.ndarray:
    d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
    s, e = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    return 0.5 * (s + e - 1)


def ego_pair_from_prob(prob: np.ndarray, threshold: float = LANE_THRESHOLD, camera: Any | None = None,
                       row_step: int = 1, gate_frac: float = 0.03, min_points: int = 6, max_gap_frac: float = 0.4,
                       window_frac: float = 0.1) -> EgoPair:
    """Decode the ego-left and ego-right lanes from a probability map (H, W): lane pixels at ``threshold``,
    runs per row, tracked from the bottom row up (each line starts at the run nearest the image centre on its
    side, then follows the run nearest the straight line fitted to its points of the last ``window_frac``·H
    rows, within ``gate_frac``·W; at most ``max_gap_frac``·H rows without a run, so the gaps between dashes
    are bridged). Each line is drawn as a lane detector outputs it: continuous, from its topmost point down to
    the bottom row.

    With ``camera`` (a flat road seen through a pinhole, lens distortion undone first) both lines are fitted
    together by the lane model that shares the horizon row v_h: x = A/(v - v_h) + B + C_i (v - v_h) (a
    parabolic lane on flat ground: A from the curvature, B from the heading, C_i from each line's offset), so
    one dash per line still gives the lane's course. Without a camera each line gets its own quadratic x(v).
    The choices (model, window, gap) were measured on simulated TuSimple-camera frames with exact labels
    (docs/results.md), never on real labels."""
    H, W = prob.shape
    tracks = _track_lines(prob >= threshold, row_step, max(4.0, gate_frac * W), max_gap_frac * H,
                          window_frac * H)
    rows = np.arange(H, dtype=float)
    pts = [np.array(tr) if len(tr) >= min_points else np.zeros((0, 2)) for tr in tracks]
    if camera is not None and math.isfinite(camera.horizon_v()):
        left, right = _shared_horizon_fit(pts, camera, H, W, min_points)
    else:
        left, right = (_quadratic_line(p, H, W) for p in pts)
    both = np.isfinite(left) & np.isfinite(right)
    crossed = both & (left >= right)
    left[crossed] = np.nan
    right[crossed] = np.nan
    return EgoPair(rows.astype(int), left, right)


def _track_lines(lane: np.ndarray, row_step: int, gate: float, max_gap: float,
                 window: float) -> list[list[tuple[float, float]]]:
    """The ego-left and ego-right lines' (x, v) points, tracked from the bottom row up (see
    :func:`ego_pair_from_prob`)."""
    H, W = lane.shape
    cx = (W - 1) / 2
    tracks: list[list[tuple[float, float]]] = [[], []]
    gaps = [0, 0]
    dead = [False, False]
    for v in range(H - 1, -1, -row_step):
        xs = _runs(lane[v])
        taken = set()
        for side in (0, 1):
            if dead[side]:
                continue
            tr = tracks[side]
            if not tr:
                cand = xs[xs < cx] if side == 0 else xs[xs >= cx]
                if len(cand):
                    tr.append((float(cand.max() if side == 0 else cand.min()), float(v)))
                    gaps[side] = 0
                continue
            p = np.array(tr)
            p = p[p[:, 1] <= p[-1, 1] + window]
            pred = float(np.polyval(np.polyfit(p[:, 1], p[:, 0], 1), v)) if np.ptp(p[:, 1]) >= 2 else tr[-1][0]
            if len(xs):
                k = int(np.argmin(np.abs(xs - pred)))
                if abs(xs[k] - pred) <= gate and k not in taken:
                    tr.append((float(xs[k]), float(v)))
                    taken.add(k)
                    gaps[side] = 0
                    continue
            gaps[side] += row_step
            if gaps[side] > max_gap:
                dead[side] = True
    return tracks


def _quadratic_line(p: np.ndarray, H: int, W: int) -> np.ndarray:
    """x per row of one line's own quadratic x(v) through its points ``p`` (N, 2), from its topmost point down."""
    x = np.full(H, np.nan)
    if len(p):
        deg = 2 if np.ptp(p[:, 1]) > 0.1 * H else 1
        coef = np.polyfit(p[:, 1], p[:, 0], deg)
        top = int(p[:, 1].min())
        xs = np.polyval(coef, np.arange(top, H, dtype=float))
        xs[(xs < 0) | (xs > W - 1)] = np.nan
        x[top:] = xs
    return x


def _shared_horizon_fit(pts: list[np.ndarray], camera: Any, H: int, W: int, min_points: int,
                        margin_px: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """x per row of both lines from the shared-horizon lane model (see :func:`ego_pair_from_prob`), fitted by
    least squares in undistorted pixels; the curvature term only where the points span 10 % of the rows."""
    cam = camera.scaled(W, H) if (camera.width, camera.height) != (W, H) else camera
    vh = cam.horizon_v()
    ideal = [cam.undistort_pixels(p) if len(p) and cam.distorted else p for p in pts]
    ideal = [p[p[:, 1] > vh + margin_px] if len(p) else p for p in ideal]
    sides = [i for i in (0, 1) if len(ideal[i]) >= min_points]
    out = [np.full(H, np.nan), np.full(H, np.nan)]
    if not sides:
        return out[0], out[1]
    blocks, rhs = [], []
    for k, i in enumerate(sides):
        d = ideal[i][:, 1] - vh
        a = np.zeros((len(d), 2 + len(sides)))
        a[:, 0], a[:, 1], a[:, 2 + k] = 1.0 / d, 1.0, d
        blocks.append(a)
        rhs.append(ideal[i][:, 0])
    A = np.vstack(blocks)
    if max(np.ptp(ideal[i][:, 1]) for i in sides) < 0.1 * H:
        A[:, 0] = 0.0
    theta = np.linalg.lstsq(A, np.concatenate(rhs), rcond=None)[0]
    for k, i in enumerate(sides):
        top = float(pts[i][:, 1].min())
        v = np.linspace(max(float(ideal[i][:, 1].min()), vh + margin_px), 2.0 * H, 4 * H)
        d = v - vh
        curve = np.column_stack([theta[0] / d + theta[1] + theta[2 + k] * d, v])
        if cam.distorted:
            curve = cam.distort_pixels(curve)
        order = np.argsort(curve[:, 1])
        r = np.arange(int(math.ceil(top)), H, dtype=float)
        x = np.interp(r, curve[order, 1], curve[order, 0], left=np.nan, right=np.nan)
        x[(x < 0) | (x > W - 1)] = np.nan
        out[i][r.astype(int)] = x
    return out[0], out[1]


# ---------------------------------------------------------------------- paint-width labels
def rasterise_paint(lanes: Sequence[np.ndarray], shape: tuple[int, int], camera: Any | None = None,
                    width_m: float = PAINT_WIDTH_M, min_px: float = MIN_PAINT_PX,
                    lane_width_m: float = 3.7) -> np.ndarray:
    """0/1 mask (H, W) of ``lanes`` ((N, 2) pixel point arrays) drawn at the paint's projected width: each
    point goes to the flat ground through ``camera`` (undistorting), ±``width_m``/2 across the line on the
    ground is projected back, and consecutive points' quads are filled; never thinner than ``min_px``.
    Without a camera the (horizontal) width at a row is ``width_m / lane_width_m`` of the labelled lanes'
    separation there
    (a flat road's lane width in pixels is linear in the row; rows with one lane use that line's fit)."""
    import cv2

    H, W = shape
    img = np.zeros((H, W), np.uint8)
    half_vecs: list[np.ndarray] = []
    lanes = [np.asarray(p, float).reshape(-1, 2) for p in lanes]
    if camera is None:
        fit = _lane_width_fit(lanes)
    for pts in lanes:
        if len(pts) < 2:
            half_vecs.append(np.zeros((len(pts), 2)))
            continue
        if camera is not None:
            g = camera.pixel_to_ground(pts)
            dg = np.gradient(g, axis=0)
            ng = np.column_stack([-dg[:, 1], dg[:, 0]])
            ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-9)
            ua, _ = camera.project_vehicle(np.column_stack([g + 0.5 * width_m * ng, np.zeros(len(g))]))
            ub, _ = camera.project_vehicle(np.column_stack([g - 0.5 * width_m * ng, np.zeros(len(g))]))
            hv = 0.5 * (ua - ub)  # the projected half-width across the paint
        elif fit is not None:
            hv = np.column_stack([0.5 * width_m / lane_width_m * np.maximum(np.polyval(fit, pts[:, 1]), 0.0),
                                  np.zeros(len(pts))])
        else:
            hv = np.full((len(pts), 2), np.nan)
        length = np.linalg.norm(hv, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            grow = np.where(np.isfinite(length) & (length < 0.5 * min_px), 0.5 * min_px / np.maximum(length, 1e-9), 1.0)
        hv = np.where((length < 1e-9)[:, None], np.array([0.5 * min_px, 0.0]), hv * grow[:, None])
        half_vecs.append(hv)
    for pts, hv in zip(lanes, half_vecs):
        for k in range(len(pts) - 1):
            if not (np.isfinite(hv[k]).all() and np.isfinite(hv[k + 1]).all()):
                continue
            quad = np.array([pts[k] + hv[k], pts[k + 1] + hv[k + 1], pts[k + 1] - hv[k + 1], pts[k] - hv[k]])
            cv2.fillConvexPoly(img, np.round(quad * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return img


def _lane_width_fit(lanes: list[np.ndarray]) -> np.ndarray | None:
    """Linear fit (np.polyval coefficients) of the pixel separation of the first two lanes vs row."""
    if len(lanes) < 2:
        return None
    a, b = (p[np.argsort(p[:, 1])] for p in lanes[:2])
    if len(a) < 2 or len(b) < 2:
        return None
    lo, hi = max(a[0, 1], b[0, 1]), min(a[-1, 1], b[-1, 1])
    if not hi > lo:
        return None
    rows = np.linspace(lo, hi, 20)
    xa = np.interp(rows, a[:, 1], a[:, 0])
    xb = np.interp(rows, b[:, 1], b[:, 0])
    return np.polyfit(rows, np.abs(xb - xa), 1)


# ---------------------------------------------------------------------- accumulation
@dataclass
class LaneScores:
    """Running TuSimple (frame means) and CULane (TP/FP/FN) scores of the ego pair."""

    tusimple_frames: int = 0
    accuracy_sum: float = 0.0
    fp_sum: float = 0.0
    fn_sum: float = 0.0
    culane_tp: int = 0
    culane_fp: int = 0
    culane_fn: int = 0
    per_frame: list[dict[str, Any]] = field(default_factory=list)

    def add_tusimple(self, acc: float, fp: float, fn: float) -> None:
        self.tusimple_frames += 1
        self.accuracy_sum += acc
        self.fp_sum += fp
        self.fn_sum += fn

    def add_culane(self, tp: int, fp: int, fn: int) -> None:
        self.culane_tp += tp
        self.culane_fp += fp
        self.culane_fn += fn

    def as_dict(self) -> dict[str, Any]:
        n = self.tusimple_frames
        tp, fp, fn = self.culane_tp, self.culane_fp, self.culane_fn
        p = tp / (tp + fp) if tp + fp else math.nan
        r = tp / (tp + fn) if tp + fn else math.nan
        return {
            "tusimple": {"frames": n, "accuracy": self.accuracy_sum / n if n else math.nan,
                         "fp": self.fp_sum / n if n else math.nan, "fn": self.fn_sum / n if n else math.nan},
            "culane": {"tp": tp, "fp": fp, "fn": fn, "precision": p, "recall": r,
                       "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else math.nan,
                       "width_px": CULANE_WIDTH_PX, "iou": CULANE_IOU},
        }
