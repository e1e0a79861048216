"""The small statistics every report shares: mean absolute error, availability percentage and the paper's
centred moving average, with one empty-input convention.

Empty input (no finite pair, no flag) gives ``math.nan``, never an exception; :func:`bulletdrive.io.dumps_json`
writes NaN as ``null``, so a figure that could not be measured is ``null`` in every metrics.json
(docs/formats.md)."""
from __future__ import annotations

import math

import numpy as np


def mae(est: np.ndarray, gt: np.ndarray, ok: np.ndarray | None = None) -> float:
    """Mean absolute error [unit of the inputs] over the pairs where ``ok`` holds (all when None) and both
    values are finite; NaN when there is none."""
    est, gt = np.asarray(est, dtype=float), np.asarray(gt, dtype=float)
    m = np.isfinite(est) & np.isfinite(gt)
    if ok is not None:
        m &= np.asarray(ok, dtype=bool)
    return float(np.mean(np.abs(est[m] - gt[m]))) if m.any() else math.nan


def percent(flags: np.ndarray) -> float:
    """Share of true ``flags`` [%]; NaN for no flags."""
    a = np.asarray(flags, dtype=bool)
    return float(100.0 * a.mean()) if a.size else math.nan


def moving_average(x: np.ndarray, n: int = 11) -> np.ndarray:
    """Centred ``n``-sample average ignoring NaN (the paper's 11-frame averaging of Fig. 4); NaN where no
    finite value lies in the window. Windows are cut at the ends."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    h = n // 2
    cs = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    cc = np.concatenate([[0.0], np.cumsum(ok.astype(float))])
    lo = np.clip(np.arange(len(x)) - h, 0, len(x))
    hi = np.clip(np.arange(len(x)) + h + 1, 0, len(x))
    s, c = cs[hi] - cs[lo], cc[hi] - cc[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / c, np.nan)
