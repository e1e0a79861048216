"""Lane metrics against hand-checked cases: the official TuSimple LaneEval rules (20 px / cos(angle), 85 % of
points, the -100 rule for missing points, the >4-lanes rule), the CULane 30 px IoU matching, the ego-pair
decoding and the paint-width labels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.models.lane_metrics import (_tusimple_angle, culane_frame, ego_pair_from_prob, rasterise_paint,
                                             tusimple_bench)

Y = list(range(160, 720, 10))  # 56 rows, as TuSimple's h_samples


def vertical(x: float, n: int = len(Y)) -> list[float]:
    return [x] * n


def test_tusimple_perfect_and_offset_lanes() -> None:
    gt = [vertical(400), vertical(800)]
    assert tusimple_bench(gt, gt, Y) == (1.0, 0.0, 0.0)
    # 19 px off: within the 20 px threshold of a vertical lane (cos 0 = 1); 20 px: outside (strict <)
    assert tusimple_bench([vertical(419), vertical(781)], gt, Y) == (1.0, 0.0, 0.0)
    acc, fp, fn = tusimple_bench([vertical(420), vertical(800)], gt, Y)
    assert (acc, fp, fn) == (0.5, 0.5, 0.5)  # one lane 0 % right: unmatched -> 1 FP of 2, 1 FN of 2


def test_tusimple_missing_points_agree_and_85_percent_rule() -> None:
    # gt has points only in the lower half; the prediction none in the upper half either: the upper rows count
    # as correct (both become -100), as in LaneEval.line_accuracy.
    half = len(Y) // 2
    g = [-2] * half + [500] * (len(Y) - half)
    assert tusimple_bench([g], [g], Y) == (1.0, 0.0, 0.0)
    # 9 of 56 points wrong -> 47/56 = 0.839 < 0.85: FN and FP although accuracy is 0.839
    p = [500.0] * len(Y)
    p[:9] = [900.0] * 9
    acc, fp, fn = tusimple_bench([p], [vertical(500)], Y)
    assert math.isclose(acc, 47 / 56) and fp == 1.0 and fn == 1.0
    p[8] = 500.0  # 48/56 = 0.857 >= 0.85: matched
    acc, fp, fn = tusimple_bench([p], [vertical(500)], Y)
    assert math.isclose(acc, 48 / 56) and fp == 0.0 and fn == 0.0


def test_tusimple_angle_threshold() -> None:
    # a lane at 45 degrees: dx/dy = 1 -> threshold 20 / cos(45) = 28.28 px
    g = [100.0 + (y - 160) for y in Y]
    assert math.isclose(_tusimple_angle(np.array(g), np.array(Y, float)), math.pi / 4)
    assert tusimple_bench([[x + 28.0 for x in g]], [g], Y)[0] == 1.0
    assert tusimple_bench([[x + 28.5 for x in g]], [g], Y)[0] == 0.0


def test_tusimple_more_than_four_lanes_and_no_prediction() -> None:
    gt = [vertical(x) for x in (100, 300, 500, 700, 900)]
    pred = [vertical(x) for x in (100, 300, 500, 700)]
    acc, fp, fn = tusimple_bench(pred, gt, Y)
    assert (acc, fp, fn) == (1.0, 0.0, 0.0)  # the worst lane is dropped, one FN forgiven
    assert tusimple_bench([], [vertical(400)], Y) == (0.0, 0.0, 1.0)
    assert tusimple_bench([vertical(400)[:10]], [vertical(400)], Y) == (0.0, 0.0, 1.0)  # bad format


def test_culane_iou_matching() -> None:
    shape = (590, 1640)
    ys = np.arange(590, 250, -10.0)
    a = np.column_stack([np.full(len(ys), 600.0), ys])
    b = np.column_stack([np.full(len(ys), 1000.0), ys])
    assert culane_frame([a, b], [a, b], shape) == (2, 0, 0)
    # cv2 draws a 30 px line 31 px wide: a 12 px shift gives IoU ~ 19/43 = 0.44 -> no match; 8 px: 23/39 = 0.59
    assert culane_frame([a + [12, 0]], [a], shape) == (0, 1, 1)
    assert culane_frame([a + [8, 0]], [a], shape) == (1, 0, 0)
    assert culane_frame([], [a, b], shape) == (0, 0, 2)
    assert culane_frame([a, b, a + [300, 0]], [b], shape) == (1, 2, 0)


def test_ego_pair_decoding_bridges_dashes() -> None:
    H, W = 360, 640
    prob = np.zeros((H, W))
    rows = np.arange(150, H)
    xl = 320 - 0.9 * (rows - 150) - 10
    xr = 320 + 1.1 * (rows - 150) + 10
    for r, a, b in zip(rows, xl, xr):
        if (r // 20) % 2 == 0 or r > 300:  # the left line dashed
            prob[r, max(0, int(a) - 2):int(a) + 3] = 1.0
        prob[r, int(b) - 2:min(W, int(b) + 3)] = 1.0
    prob[200:360, 30:34] = 1.0  # an outer line (road edge) left of the ego-left line
    pair = ego_pair_from_prob(prob)
    ok = np.isfinite(pair.left[rows]) & np.isfinite(pair.right[rows])
    assert ok.mean() > 0.9
    assert np.nanmax(np.abs(pair.left[rows] - (xl + 0.5))) < 2.0
    assert np.nanmax(np.abs(pair.right[rows] - (xr + 0.5))) < 2.0


def _dashed_lane(cam, a: float, heading: float, paint_m: float = 3.0, gap_m: float = 9.0, phase_m: float = 5.0):
    """Paint mask of a curved lane's two dashed lines (y = a x^2 + heading x +- 1.85 in the vehicle frame, paint
    0.15 m wide) through ``cam``, and each line's exact course x per image row (NaN where not in view)."""
    import cv2

    H, W = cam.height, cam.width
    prob = np.zeros((H, W), np.float32)
    x = np.linspace(2.0, 150.0, 3000)
    course = []
    for c in (1.85, -1.85):
        y = a * x**2 + heading * x + c
        uv, depth = cam.project_vehicle(np.column_stack([x, y, np.zeros_like(x)]))
        for k in range(len(x) - 1):
            if (x[k] + phase_m) % (paint_m + gap_m) < paint_m and depth[k] > 0:
                ends = []
                for dy in (-0.075, 0.075):
                    q, _ = cam.project_vehicle(np.array([[x[k], y[k] + dy, 0], [x[k + 1], y[k + 1] + dy, 0]]))
                    ends.append(q)
                poly = np.array([ends[0][0], ends[0][1], ends[1][1], ends[1][0]])
                cv2.fillConvexPoly(prob, np.round(poly).astype(np.int32), 1.0)
        order = np.argsort(uv[:, 1])
        xs = np.interp(np.arange(H), uv[order, 1], uv[order, 0], left=np.nan, right=np.nan)
        course.append(xs)
    return prob, course


def test_ego_pair_with_the_camera_follows_the_lane_through_the_dash_gaps() -> None:
    """A narrow camera (the TuSimple-like preset at 640x360) sees one or two dashes per line: with the camera
    the shared-horizon lane model draws both lines' courses through the gaps, down to the bottom row."""
    from bulletdrive.cameras import load_camera

    cam = load_camera("tusimple").pinhole().scaled(640, 360)
    prob, (left, right) = _dashed_lane(cam, a=1.0 / 3000, heading=0.01)
    pair = ego_pair_from_prob(prob, camera=cam)
    rows = np.arange(int(cam.horizon_v()) + 30, cam.height)
    rows = rows[np.isfinite(left[rows]) & np.isfinite(right[rows])]
    assert len(rows) > 100
    assert np.isfinite(pair.left[rows]).all() and np.isfinite(pair.right[rows]).all()
    assert np.abs(pair.left[rows] - left[rows]).max() < 1.0
    assert np.abs(pair.right[rows] - right[rows]).max() < 1.0
    # Without the camera each line's own quadratic is drawn: still a continuous lane, but looser.
    free = ego_pair_from_prob(prob)
    err_free = np.nanmax(np.abs(free.left[rows] - left[rows]))
    assert err_free > np.abs(pair.left[rows] - left[rows]).max()


def test_paint_width_labels_follow_the_camera() -> None:
    from bulletdrive.sim.camera import Camera

    cam = Camera(width=1280, height=720, fov_y_deg=40.0)
    x = np.linspace(3.0, 60.0, 300)
    lanes = []
    for y0 in (1.85, -1.85):
        uv, _ = cam.project_vehicle(np.column_stack([x, np.full_like(x, y0), np.zeros_like(x)]))
        lanes.append(uv[cam.in_image(uv)])
    m = rasterise_paint(lanes, (720, 1280), cam)
    # width at a near row: 0.15 m at the distance of that row, through the camera
    v = 650
    g = cam.pixel_to_ground(np.array([[cam.cx, v]]))[0]
    a, _ = cam.project_vehicle(np.array([[g[0], 1.85 - 0.075, 0], [g[0], 1.85 + 0.075, 0]]))
    expected = abs(a[0, 0] - a[1, 0])
    row = m[v]
    runs = np.diff(np.concatenate([[0], row, [0]]).astype(int))
    widths = np.nonzero(runs == -1)[0] - np.nonzero(runs == 1)[0]
    assert len(widths) == 2 and np.all(np.abs(widths - expected) <= 2)
    assert expected > 5  # real paint near the car is wider than the 5 px rule
    # far rows: never thinner than 2 px
    far = m[int(cam.horizon_v()) + 12]
    if far.any():
        r = np.diff(np.concatenate([[0], far, [0]]).astype(int))
        assert (np.nonzero(r == -1)[0] - np.nonzero(r == 1)[0]).min() >= 2
    # without a camera: 0.15/3.7 of the labelled lane separation, the same on a flat road
    m2 = rasterise_paint(lanes, (720, 1280), None)
    inter = (m & m2).sum() / max(1, (m | m2).sum())
    assert inter > 0.8


def test_lane_metrics_decode_at_the_lane_threshold_pixel_metrics_at_half() -> None:
    """A map whose lines sit at probability 0.4: the ego-pair decoder of the lane metrics takes them at its
    own threshold (``LANE_THRESHOLD`` 0.3), the paper's pixel metrics (paint width) count them at 0.5 only."""
    from bulletdrive.models.evaluation import RealFrameScorer
    from bulletdrive.models.lane_metrics import LANE_THRESHOLD

    assert 0.0 < LANE_THRESHOLD < 0.4
    from bulletdrive.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["eval-seg"]
    opt = next(a for a in sub._actions if a.dest == "lane_threshold")
    assert opt.default is None and f"default {LANE_THRESHOLD}" in opt.help  # the help names the constant's value
    H, W = 360, 640
    rows = np.arange(150, H)
    lanes = [np.stack([320 - 0.9 * (rows - 150) - 10, rows], 1), np.stack([320 + 1.1 * (rows - 150) + 10, rows], 1)]
    prob = np.zeros((H, W))
    for lane in lanes:
        for x, r in lane:
            prob[int(r), int(x) - 2:int(x) + 3] = 0.4

    class _Frames:  # a CULane-like source: ego lanes 1 (left) and 2 (right)
        frames = [{"raw_file": "f0"}]

        def lane_points(self, i):
            return lanes, [1, 2]

    results = {}
    for thr in (None, 0.5):
        scorer = RealFrameScorer(lane_threshold=thr)
        scorer(_Frames(), 0, np.zeros((H, W, 3), np.uint8), prob, np.zeros((H, W), bool))
        results[thr] = scorer.results()
    assert results[None]["lane_threshold"] == LANE_THRESHOLD
    assert results[None]["culane"]["tp"] == 2 and results[None]["culane"]["fp"] == 0
    assert results[0.5]["culane"]["tp"] == 0 and results[0.5]["culane"]["fn"] == 2
    for r in results.values():  # the pixel metrics: nothing reaches 0.5
        assert r["paint_width"]["tp"] == 0 and r["paint_width"]["fn"] > 0


@pytest.mark.parametrize("value", ["1.5", "0", "nan"])
def test_eval_seg_refuses_a_lane_threshold_outside_0_1(value, tmp_path, capsys) -> None:
    from bulletdrive.cli import main

    assert main(["eval-seg", "--data", str(tmp_path), "--lane-threshold", value, "--quiet"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "--lane-threshold" in err[0] and "Traceback" not in err[0]
