"""Label-free quality figures of a replay (lane width and its spread, Δ jitter, left/right agreement,
availability): exact values on constructed frames, and plausible values on a replayed sim run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bulletdrive.replay.metrics import label_free_figures, line_residuals
from bulletdrive.types import PathEstimate


def _row(valid=True, off=0.0, width=3.6, k=0.001, lines=2, roi=None, res=(0.02, 0.03)) -> dict:
    return {"valid": valid, "offset_m": off, "offset_available": valid, "curvature_1pm": k,
            "curvature_available": valid, "lane_width_m": width if valid else math.nan,
            "offset_roi_m": off if roi is None else roi, "offset_fit_m": off, "lines_observed": lines,
            "fit_residual_left_m": res[0], "fit_residual_right_m": res[1]}


def test_figures_on_constructed_frames() -> None:
    rows = [_row(off=0.10), _row(off=0.12, width=3.7), _row(off=0.11, width=3.5, roi=0.15),
            _row(valid=False, lines=0), _row(off=0.20, width=4.2, lines=1)]
    lf = label_free_figures(rows)
    assert lf["frames"] == 5 and lf["ego_lane_pct"] == 80.0 and lf["two_lines_pct"] == 60.0
    assert lf["lane_width_m_median"] == pytest.approx(3.65)
    assert lf["lane_width_within_pct"] == 75.0  # 4.2 m is 0.55 m off the median
    # jitter over consecutive frames with Δ: |0.02|, |0.01| (the invalid frame breaks 0.11 -> 0.20)
    assert lf["offset_jitter_m_median"] == pytest.approx(0.015)
    assert lf["offset_roi_fit_diff_m_median"] == pytest.approx(0.0)
    assert lf["line_residual_left_m_median"] == pytest.approx(0.02)
    assert label_free_figures([])["ego_lane_pct"] is None


def test_line_residuals_of_points_on_and_off_the_fit() -> None:
    est = PathEstimate.from_ground_truth(0.0, 0.0, 0.0, lane_width_m=3.6)
    x = np.linspace(5, 30, 10)
    est.points_left = np.column_stack([x, np.full(10, 1.8)])
    est.points_right = np.column_stack([x, np.full(10, -1.8) + np.where(np.arange(10) % 2, 0.1, -0.1)])
    left, right = line_residuals(est)
    assert left == pytest.approx(0.0, abs=1e-12) and right == pytest.approx(0.1)
    assert all(math.isnan(v) for v in line_residuals(PathEstimate()))
