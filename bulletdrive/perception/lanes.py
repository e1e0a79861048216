"""Lane pixels to metric top-down points, DBSCAN clusters and the ego-lane pair (paper §III-B, step 1).

Speed: the probability map is max-pooled into small cells whose ground positions (inverse perspective mapping
through :meth:`Camera.pixel_to_ground`) are computed once per camera; a frame then only gathers the lane cells,
merges them into metric bins (so the near field, which covers many pixels per metre, does not outweigh the far
field) and runs DBSCAN on a few hundred points.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from sklearn.cluster import DBSCAN

from bulletdrive.perception.config import PerceptionConfig
from bulletdrive.perception.fitting import ParallelQuadraticRLS
from bulletdrive.sim.camera import Camera


class RowGrid:
    """The sampled image rows of one camera, their ground geometry and the flat-ground homography."""

    def __init__(self, camera: Camera, config: PerceptionConfig, rows: np.ndarray | None = None) -> None:
        """``rows`` reuses the sampled rows of an earlier grid (same resolution), so a probability history
        sampled on them stays valid when only the camera mount changes."""
        H, W = camera.height, camera.width
        scale = config.scale_px(H)
        self.stride = stride = max(1, round(config.row_stride_px * scale))
        horizon = camera.horizon_v()
        v0 = math.ceil(horizon + config.horizon_margin_px * scale) if math.isfinite(horizon) else 0
        v0 = min(max(v0, 0), H - 1)
        rows_given = rows
        # Rows from the bottom up, every ``stride`` rows, but every row where that would skip more than
        # ``max_row_gap_m`` of ground (the far field, where one row covers metres).
        all_rows = np.arange(v0, H, dtype=float)
        gx_all = camera.pixel_to_ground(np.column_stack([np.full(len(all_rows), camera.cx), all_rows]))[:, 0]
        x_at = dict(zip(range(v0, H), gx_all))
        rows, v = [], H - 1
        while v >= v0:
            x = x_at[v]
            if not math.isfinite(x) or x > config.x_max_m * 1.2:
                break
            rows.append(v)
            step = stride
            nxt = x_at.get(v - stride, math.nan)
            if stride > 1 and (not math.isfinite(nxt) or nxt - x > config.max_row_gap_m):
                step = 1
            v -= step
        self.rows = np.array(rows[::-1], dtype=int) if rows_given is None else np.asarray(rows_given, dtype=int)
        self.width = W
        Hg = camera.ground_homography()  # maps to ideal pixels: distorted pixels are undistorted first
        self.H_inv = np.linalg.inv(Hg)
        self._camera = camera if camera.distorted else None
        ref = self.H_inv @ np.array([camera.cx, H - 1.0, 1.0])
        self._sign = 1.0 if ref[2] >= 0 else -1.0  # homogeneous sign of points in front of the camera
        # Ground spacing between sampled rows at the centre column: the weight of a point (equal weight per
        # metre of line, so the pixel-dense near field does not swamp the far field).
        g = camera.pixel_to_ground(np.column_stack([np.full(len(self.rows), camera.cx), self.rows.astype(float)]))
        gx = g[:, 0]
        spacing = np.abs(np.gradient(gx)) if len(gx) > 1 else np.ones(len(gx))
        self.row_weight = np.clip(np.nan_to_num(spacing, nan=1.0), 0.02, 1.0)
        self.px_per_m_row = np.where(np.isfinite(gx) & (gx > 0), camera.fx / np.maximum(gx - camera.mount.x_m, 0.1),
                                     camera.fx)
        bottom = camera.pixel_to_ground(np.array([[camera.cx, H - 1.0]]))[0]
        if not np.isfinite(bottom).all():
            bottom = np.array([config.x_min_m, camera.mount.y_m])
        self.x_near = float(max(bottom[0], config.x_min_m))
        """Nearest visible ground distance straight ahead (bottom row, centre column) [m]."""
        self.y_ref = float(bottom[1])
        """Lateral position of the image centre at the bottom row: left/right of it = left/right line [m]."""

    def sample(self, prob: np.ndarray) -> np.ndarray:
        """The sampled rows of ``prob``: (n_rows, W)."""
        return prob[self.rows]

    def to_ground(self, uv: np.ndarray) -> np.ndarray:
        """Flat-ground vehicle-frame points (N, 2) of pixels (N, 2) (NaN at or above the horizon); pixels of a
        distorted camera are undistorted through the camera model first."""
        if self._camera is not None:
            uv = self._camera.undistort_pixels(uv)
        h = np.column_stack([uv, np.ones(len(uv))]) @ self.H_inv.T
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = h[:, :2] / h[:, 2:3]
        xy[~(np.isfinite(xy).all(axis=1) & (h[:, 2] * self._sign > 0))] = np.nan
        return xy


def line_points(grid: RowGrid, lane: np.ndarray, config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Runs of lane pixels in the sampled rows ``lane`` (n_rows, W) bool -> top-down points (N, 3): x, y [m]
    and weight, plus their pixels (N, 2). Each run gives one point at its sub-pixel centre column."""
    n, W = lane.shape
    padded = np.zeros((n, W + 2), np.int8)
    padded[:, 1:-1] = lane
    d = np.diff(padded, axis=1)
    rs, cs = np.nonzero(d == 1)
    _, ce = np.nonzero(d == -1)
    if rs.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 2))
    u = 0.5 * (cs + ce - 1)
    width_px = ce - cs
    v = grid.rows[rs].astype(float)
    uv = np.column_stack([u, v])
    xy = grid.to_ground(uv)
    with np.errstate(invalid="ignore"):
        ok = (np.isfinite(xy).all(axis=1) & (xy[:, 0] >= config.x_min_m) & (xy[:, 0] <= config.x_max_m)
              & (np.abs(xy[:, 1]) <= config.y_max_m)
              & (width_px <= config.max_run_m * grid.px_per_m_row[rs] + 2)
              & (cs > 0) & (ce < W))  # a run cut by the image border has a biased centre
    xy = xy[ok]
    w = grid.row_weight[rs[ok]] / (1.0 + (xy[:, 0] / config.weight_far_m) ** 2)
    pts = np.column_stack([xy, w])
    return pts, uv[ok]


def cluster_points(pts: np.ndarray, config: PerceptionConfig) -> np.ndarray:
    """DBSCAN labels (N,) of top-down points, -1 = noise. Points are merged into metric bins first (the bins are
    clustered, x scaled by ``dbscan_x_scale``), then every point takes its bin's label."""
    if len(pts) == 0:
        return np.zeros(0, dtype=int)
    kx = np.floor(pts[:, 0] / config.bin_x_m).astype(np.int64)
    ky = np.floor(pts[:, 1] / config.bin_y_m).astype(np.int64)
    _, inv, counts = np.unique(kx * 1_000_003 + ky, return_inverse=True, return_counts=True)
    bx = np.bincount(inv, weights=pts[:, 0]) / counts
    by = np.bincount(inv, weights=pts[:, 1]) / counts
    scaled = np.column_stack([bx * config.dbscan_x_scale, by])
    # A bin weighs as many points as it holds, so one dense near-field bin is not mistaken for noise.
    if config.dbscan_impl == "sklearn":
        labels = DBSCAN(eps=config.dbscan_eps_m, min_samples=config.dbscan_min_samples).fit_predict(
            scaled, sample_weight=counts)
    else:
        labels = dbscan_kdtree(scaled, config.dbscan_eps_m, config.dbscan_min_samples, counts)
    return labels[inv]


def dbscan_kdtree(X: np.ndarray, eps: float, min_samples: float, sample_weight: np.ndarray | None = None
                  ) -> np.ndarray:
    """DBSCAN with the semantics of :class:`sklearn.cluster.DBSCAN` (Euclidean, neighbourhoods with distance
    <= eps including the point itself, core when the neighbourhood's weight >= min_samples, clusters = connected
    core points, border points join a neighbouring core's cluster, the rest -1), built from a scipy KD-tree
    pair query and connected components. Same partition as scikit-learn (a border point next to two clusters
    may join either), at about 0.2 ms instead of 2-6 ms of scikit-learn's per-call overhead for a few hundred
    points."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(X)
    labels = np.full(n, -1, dtype=int)
    if n == 0:
        return labels
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, dtype=float)
    pairs = cKDTree(X).query_pairs(eps, output_type="ndarray")
    i, j = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, int), np.zeros(0, int))
    weight = w + np.bincount(i, weights=w[j], minlength=n) + np.bincount(j, weights=w[i], minlength=n)
    core = weight >= min_samples
    if not core.any():
        return labels
    both = core[i] & core[j]
    graph = coo_matrix((np.ones(int(both.sum())), (i[both], j[both])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    core_idx = np.flatnonzero(core)
    _, labels[core_idx] = np.unique(comp[core_idx], return_inverse=True)
    # Border points: reached from a core point, not core themselves.
    for a, b in ((i, j), (j, i)):
        m = core[a] & ~core[b]
        labels[b[m]] = labels[a[m]]
    return labels


@dataclass
class EgoPair:
    """The two cluster sets that bound the ego lane: points (N, 3) = vehicle-frame x, y [m] and weight."""

    ok: bool
    reason: str
    left: np.ndarray
    right: np.ndarray
    other: np.ndarray
    theta: np.ndarray
    """One-frame parallel fit (a, b, c_l, c_r) of ``left``/``right``."""
    observed: int = 2
    """Ego lines seen in the image: 2, or 1 when the other was placed at the previous lane width."""
    short: bool = False
    """Rejected only because the lines cover less than ``min_line_span_m`` (remembered points may fix it)."""


def _intercept(p: np.ndarray, x_eval: float, shape: np.ndarray | None = None) -> float:
    """Lateral position of a cluster (N, 3) extrapolated to ``x_eval`` [m]: along last frame's line shape
    (a, b) when given (a far dash or a curved line extrapolates badly on its own), else a straight line (the
    mean when the cluster is short)."""
    x, y, w = p[:, 0], p[:, 1], p[:, 2]
    if shape is not None and np.isfinite(shape[:2]).all():
        a, b = float(shape[0]), float(shape[1])
        return float(np.average(y - a * x * x - b * x, weights=w) + a * x_eval * x_eval + b * x_eval)
    if np.ptp(x) < 2.0:
        return float(np.average(y, weights=w))
    b, c = np.polyfit(x, y, 1, w=np.sqrt(w))
    return float(b * x_eval + c)


def _predict(theta: np.ndarray, x: np.ndarray, left: bool) -> np.ndarray:
    a, b, cl, cr = theta
    return a * x * x + b * x + (cl if left else cr)


def _fit(left: np.ndarray, right: np.ndarray, ridge: float, shape: np.ndarray | None = None,
         force_shape: bool = False) -> np.ndarray:
    """One-frame parallel fit of (N, 3) point sets for association: quadratic from 8 m of coverage, linear
    (a = 0) below, and below 4 m only the offsets c_l, c_r with the shape (a, b) of ``shape`` (last frame's
    fit), where given."""
    x = np.concatenate([left[:, 0], right[:, 0]])
    y = np.concatenate([left[:, 1], right[:, 1]])
    w = np.sqrt(np.concatenate([left[:, 2], right[:, 2]]))
    is_left = np.concatenate([np.ones(len(left), bool), np.zeros(len(right), bool)])
    if (force_shape or np.ptp(x) < 4.0) and shape is not None and np.isfinite(shape).all():
        a, b = float(shape[0]), float(shape[1])
        r = y - a * x * x - b * x
        ww = w * w
        return np.array([a, b, np.average(r[is_left], weights=ww[is_left]),
                         np.average(r[~is_left], weights=ww[~is_left])])
    if np.ptp(x) >= 8.0:
        return ParallelQuadraticRLS.solve(x, y, is_left, ridge, w * w)
    H = ParallelQuadraticRLS.design(x, is_left)[:, 1:]
    sol, *_ = np.linalg.lstsq(H * w[:, None], y * w, rcond=None)
    return np.array([0.0, *sol])


def select_ego_pair(pts: np.ndarray, labels: np.ndarray, grid: RowGrid, config: PerceptionConfig,
                    prev: np.ndarray | None = None, width: float | None = None) -> EgoPair:
    """Pick the clusters nearest left/right of the image centre at the bottom, then grow each line with the
    other clusters (dashes further ahead) that lie on the pair's parallel fit.

    ``prev`` is the last frame's fit (a, b, c_l, c_r), if recent: when one ego line is missing or too short,
    the line that continues one of ``prev``'s lines is kept and the other is placed at ``prev``'s lane width
    (``EgoPair.observed`` = 1). ``width`` is the lane's usual width of the recent frames, if known: a pair more
    than ``max_width_change_m`` off it is not taken."""
    empty = np.zeros((0, 3))
    x_ref, y_ref = (0.0, 0.0) if config.ego_reference == "cg" else (grid.x_near, grid.y_ref)
    shape = prev if prev is not None and np.isfinite(prev).all() else None  # the usable last fit
    clusters = _clusters(pts, labels, config, x_ref, shape)
    if not clusters:
        return EgoPair(False, "no lane-line clusters", empty, empty, pts, np.full(4, np.nan))
    lefts, rights = _side_candidates(clusters, grid, config, x_ref, y_ref, shape)
    pair, res = _best_pair(clusters, _plausible_pairs(clusters, lefts, rights, config, width), pts, labels,
                           config, shape)
    if pair is not None:
        left_p, right_p, other_p, theta = res
        weak = [len(left_p) < config.min_line_points, len(right_p) < config.min_line_points]
        if not any(weak):
            return _checked(EgoPair(True, "", left_p, right_p, other_p, theta), config)
        if shape is None or all(weak):
            return EgoPair(False, "too few points on an ego line", left_p, right_p, other_p, theta)
        seed, seed_left = (pair[1], False) if weak[0] else (pair[0], True)
    else:
        if not lefts or not rights:
            why = f"only {'left' if lefts else 'right'} lane line(s) found"
        else:
            w = clusters[lefts[0]][2] - clusters[rights[0]][2]
            why = f"no line pair with a plausible lane width (nearest pair {w:.2f} m)"
        found = _continuing_cluster(clusters, shape, x_ref) if shape is not None else None
        if found is None:
            return EgoPair(False, why, empty, empty, pts, np.full(4, np.nan))
        seed, seed_left = found
    return _one_line_pair(clusters, seed, seed_left, shape, pts, labels, config)


def _clusters(pts: np.ndarray, labels: np.ndarray, config: PerceptionConfig, x_ref: float,
              shape: np.ndarray | None) -> list[tuple[np.ndarray, float, float]]:
    """(points, nearest x [m], lateral intercept at ``x_ref`` [m]) of each cluster big enough to count."""
    clusters = []
    for k in np.unique(labels):
        if k < 0:
            continue
        p = pts[labels == k]
        if len(p) < config.min_cluster_points:
            continue
        clusters.append((p, float(p[:, 0].min()), _intercept(p, x_ref, shape)))
    return clusters


def _side_candidates(clusters: list, grid: RowGrid, config: PerceptionConfig, x_ref: float, y_ref: float,
                     shape: np.ndarray | None) -> tuple[list[int], list[int]]:
    """Indices of the clusters left and right of the reference, nearest first (those starting within
    ``seed_reach_m`` where any do); with a last fit, those near its lines come first."""

    def candidates(side: int) -> list[int]:
        near = [i for i, (_, xmin, y0) in enumerate(clusters)
                if side * (y0 - y_ref) > 0 and xmin <= grid.x_near + config.seed_reach_m]
        if not near:
            near = [i for i, (_, _, y0) in enumerate(clusters) if side * (y0 - y_ref) > 0]
        return sorted(near, key=lambda i: abs(clusters[i][2] - y_ref))

    lefts, rights = candidates(+1), candidates(-1)
    if shape is None:
        return lefts, rights
    # Lines persist from frame to frame, blobs and glare do not: rank by the distance to last frame's lines.
    a, b, cl, cr = shape
    base = a * x_ref ** 2 + b * x_ref

    def near_prev(cands: list[int], c: float) -> list[int]:
        close = sorted((i for i in cands if abs(clusters[i][2] - (base + c)) <= config.prev_match_m),
                       key=lambda i: abs(clusters[i][2] - (base + c)))
        return close + [i for i in cands if i not in close]

    return near_prev(lefts, cl), near_prev(rights, cr)


def _plausible_pairs(clusters: list, lefts: list[int], rights: list[int], config: PerceptionConfig,
                     width: float | None = None) -> list[tuple[int, int]]:
    """(left, right) candidate pairs in rank order (nearest the reference first) with a plausible width: within
    the lane-width bounds and, where the usual ``width`` is known, within ``max_width_change_m`` of it."""
    lo, hi = config.min_lane_width_m, config.max_lane_width_m
    if width is not None and config.max_width_change_m > 0:
        lo, hi = max(lo, width - config.max_width_change_m), min(hi, width + config.max_width_change_m)
    ranked: list[tuple[int, int]] = []
    for rank in range(len(lefts) + len(rights)):
        for i in range(min(rank + 1, len(lefts))):
            j = rank - i
            if j < len(rights) and lo <= clusters[lefts[i]][2] - clusters[rights[j]][2] <= hi:
                ranked.append((lefts[i], rights[j]))
    return ranked


def _best_pair(clusters: list, ranked: list[tuple[int, int]], pts: np.ndarray, labels: np.ndarray,
               config: PerceptionConfig, shape: np.ndarray | None
               ) -> tuple[tuple[int, int] | None, tuple | None]:
    """The first ``pair_candidates`` pairs are grown and the one whose lines find the most support (1 m bins
    of x covered) wins, so a compact blob between the lines does not beat the real line when the real one is
    seen further ahead: (pair, its grown (left, right, other, theta)) or (None, None)."""
    pair, res, best = None, None, -1.0
    for cand in ranked[: max(1, config.pair_candidates)]:
        left, right = [clusters[cand[0]][0]], [clusters[cand[1]][0]]
        grown = _grow(clusters, cand, left, right, pts, labels, config, shape)
        score = _support(grown[0]) + _support(grown[1])
        if score > best + 1e-9:
            pair, res, best = cand, grown, score
    return pair, res


def _continuing_cluster(clusters: list, shape: np.ndarray, x_ref: float) -> tuple[int, bool] | None:
    """(index, is left) of the cluster that continues one of last frame's lines (within 0.8 m), or None."""
    a, b, cl, cr = shape
    base = a * x_ref ** 2 + b * x_ref
    best = min(((abs(y0 - (base + c)), i, c == cl) for i, (_, _, y0) in enumerate(clusters) for c in (cl, cr)),
               default=None)
    if best is None or best[0] > 0.8:
        return None
    return best[1], best[2]


def _one_line_pair(clusters: list, seed: int, seed_left: bool, prev: np.ndarray, pts: np.ndarray,
                   labels: np.ndarray, config: PerceptionConfig) -> EgoPair:
    """The pair from the one line seen (cluster ``seed``) and its twin at ``prev``'s lane width."""
    width = float(prev[2] - prev[3])
    p = clusters[seed][0]
    twin = p.copy()
    twin[:, 1] += -width if seed_left else width
    seeds = ([p], [twin]) if seed_left else ([twin], [p])
    left_p, right_p, other_p, theta = _grow(clusters, (seed,), seeds[0], seeds[1], pts, labels, config, prev)
    strong = left_p if seed_left else right_p
    if len(strong) < config.min_line_points:
        return EgoPair(False, "too few points on the one ego line seen", left_p, right_p, other_p, theta)
    return _checked(EgoPair(True, "", left_p, right_p, other_p, theta, observed=1), config)


def _grow(clusters: list, used: tuple[int, ...], left: list[np.ndarray], right: list[np.ndarray], pts: np.ndarray,
          labels: np.ndarray, config: PerceptionConfig, shape: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Add the clusters that lie on the current parallel fit, nearest first, refitting after each."""
    use_shape = shape is not None and np.isfinite(shape).all()

    def fits() -> tuple[np.ndarray, np.ndarray | None, float, float]:
        """The parallel fit of the lines so far, the fit with last frame's shape, and their x range."""
        lp, rp = np.concatenate(left), np.concatenate(right)
        theta = _fit(lp, rp, config.rls_ridge, shape)
        # Each cluster is also tried against last frame's shape with this frame's offsets: seeds that are
        # short, or a first fit bent by a dash end, extrapolate badly; the road's shape changes little.
        alt = _fit(lp, rp, config.rls_ridge, shape, force_shape=True) if use_shape else None
        xs = np.concatenate([lp[:, 0], rp[:, 0]])
        return theta, alt, float(xs.min()), float(xs.max())

    theta, alt, x_lo, x_hi = fits()
    rest = sorted((i for i in range(len(clusters)) if i not in used), key=lambda i: clusters[i][1])
    other = [pts[labels < 0]]
    for i in rest:
        p = clusters[i][0]
        # The fit is trusted less the further it is extrapolated (before or beyond the points it has seen).
        gap = max(0.0, float(p[:, 0].min()) - x_hi, x_lo - float(p[:, 0].max()))
        tol = config.assoc_tol_m + 0.1 * gap
        tol = min(tol, 0.3 * config.min_lane_width_m + config.assoc_tol_m)
        # Median distance to the left and right line of each fit (one call: small-array medians are costly).
        lines = [_predict(f, p[:, 0], side) for f in (theta, alt) if f is not None for side in (True, False)]
        med = np.median(np.abs(p[:, 1] - np.array(lines)), axis=1)
        res_l, res_r = float(med[0::2].min()), float(med[1::2].min())
        if min(res_l, res_r) < tol:
            (left if res_l <= res_r else right).append(p)
            theta, alt, x_lo, x_hi = fits()
        else:
            other.append(p)
    other_p = np.concatenate(other) if other else np.zeros((0, 3))
    return np.concatenate(left), np.concatenate(right), other_p, theta


def _support(p: np.ndarray) -> float:
    """Evidence for a line: the number of 1 m bins of x its points cover."""
    return float(len(np.unique(np.floor(p[:, 0])))) if len(p) else 0.0


def _checked(pair: EgoPair, config: PerceptionConfig) -> EgoPair:
    span = np.ptp(np.concatenate([pair.left[:, 0], pair.right[:, 0]]))
    if span < config.min_line_span_m:
        return EgoPair(False, f"ego lines cover only {span:.1f} m", pair.left, pair.right, pair.other, pair.theta,
                       pair.observed, short=True)
    return pair
