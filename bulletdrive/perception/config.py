"""Every parameter of the CNN-PP perception pipeline in one frozen, TOML-loadable dataclass.

Pixel quantities are given for a reference image height of 480 rows and scaled with the camera's actual
height, and image rows are fractions of the height, so the same config works at 640x480 and at 1280x720.
Clustering and fitting happen in the metric top-down (bird's-eye) view, so their parameters are metres.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from bulletdrive.config import from_dict, load_toml

REFERENCE_HEIGHT_PX = 480
"""Image height the pixel-valued parameters refer to [px]."""
MAX_HISTORY = 50
"""Most probability maps (``history``) and remembered frames (``memory_frames``) a config may ask for: each
map is a float32 image [frames]."""


@dataclass(frozen=True)
class PerceptionConfig:
    """CNN-PP parameters (paper §III, design §9). Defaults reproduce the paper where it gives a value."""

    # --- segmentation output
    threshold: float = 0.5
    """Probability at or above which a pixel is a lane pixel [-]."""
    max_lane_fraction: float = 0.25
    """A frame whose share of lane pixels below the horizon exceeds this is rejected as not a lane image [-]."""

    # --- lateral offset from the RoI (paper §III-A)
    roi_rows: tuple[float, float] = (336 / 480, 344 / 480)
    """First and last RoI row as fractions of the image height (inclusive; paper: rows 336-344 of 480) [-]."""
    roi_map: Literal["current", "history"] = "current"
    """Probability map the RoI centroids are taken from: this frame's, or the history average."""
    roi_select: Literal["halves", "ego_lines"] = "halves"
    """"halves": the paper's centroids of all lane pixels left/right of cx. "ego_lines": only RoI pixels near
    the two fitted ego lines (robust to masks that show more lanes); falls back to "halves" without a fit."""
    roi_ego_band_m: float = 0.6
    """Half-width of the band around a projected ego line that "ego_lines" keeps, on the ground [m]."""
    roi_to_metres: Literal["ipm", "lane_width"] = "ipm"
    """Pixels to metres: "ipm" maps the two centroids to the ground through the camera model; "lane_width"
    scales Δ0 by ``lane_width_m`` over the centroid distance (needs no camera calibration)."""
    lane_width_m: float = 3.5
    """Nominal lane width for ``roi_to_metres = "lane_width"`` [m]."""
    alpha: float = 0.6
    """Paper's correction Δ = α·Δ_metric of the RoI estimate (the paper's 0.6; ``bulletdrive calibrate`` fits
    it; with the metric "ipm" conversion the fitted value is close to 1) [-]."""

    # --- probability history (paper: average of the last 5 maps)
    history: int = 5
    """Number of probability maps averaged for path prediction [frames]."""
    history_reduce: Literal["mean", "max", "current_or_mean", "fallback"] = "fallback"
    """How the history maps are used for path prediction: the paper's "mean"; "max" (keeps moving dashes but
    smears them); "current_or_mean" (a pixel is lane in this frame's map or in the history mean); "fallback":
    this frame's map alone, and "current_or_mean" only when this frame yields no ego pair. Without ego-motion
    compensation the mean erases what moves in the image by more than its width within the history (dashes,
    the far field at 70 km/h and 10 Hz) and lags behind heading changes, so "fallback" measures best
    (docs/results.md); it still bridges a frame of occlusion or worn paint."""

    memory_frames: int = 8
    """With odometry (``process(..., odometry=(speed, yaw_rate[, sideslip]))``), the ego-line points of this
    many earlier frames, moved into the current vehicle frame, join this frame's fit (the paper's 5-map
    average, with the motion undone). 8 frames at 10 Hz span one period of the dashes (3 m paint, 9 m gap) at
    60 km/h, so a dash beside the CG is remembered while both lines show a gap near the car; 0 disables
    [frames]."""
    memory_weight: float = 1.0
    """Weight of a remembered point relative to one of this frame [-]."""
    memory_x_min_m: float = -4.0
    """Remembered points behind this x (vehicle frame) are dropped [m]."""
    memory_max_gap_s: float = 0.5
    """Frames further apart than this break the memory [s]."""

    # --- pixel sampling for path prediction
    row_stride_px: float = 2.0
    """Every this many rows (at 480 rows, scaled with the height) the lane pixels' runs give one point each, at
    the run's centre column (sub-pixel) [px]."""
    max_row_gap_m: float = 0.75
    """Where ``row_stride_px`` rows would skip more ground than this (the far field), every row is used [m]."""
    max_run_m: float = 1.0
    """Runs of lane pixels wider than this on the ground are not line paint and are ignored [m]."""
    horizon_margin_px: float = 4.0
    """Rows within this distance below the horizon are ignored (at 480 rows, scaled) [px]."""

    # --- inverse perspective mapping / top-down view
    x_min_m: float = 0.0
    """Nearest longitudinal distance (vehicle frame, from the CG) used for path prediction [m]."""
    x_max_m: float = 30.0
    """Farthest longitudinal distance used for path prediction [m]."""
    fit_x_max_m: float = 22.0
    """The parallel fit uses the ego-line points up to this x when they still cover 10 m (points further out
    still find and associate the lines): on tight curves a quadratic over 30 m bends its ends [m]."""
    y_max_m: float = 12.0
    """Largest lateral distance used for path prediction [m]."""
    bin_x_m: float = 0.5
    """For DBSCAN, top-down points are merged into bins of this length (equalises the near/far density and
    bounds the cost); every point then takes its bin's cluster [m]."""
    bin_y_m: float = 0.1
    """Lateral bin size for DBSCAN [m]."""

    # --- DBSCAN (scikit-learn) in the top-down view
    dbscan_eps_m: float = 0.5
    """DBSCAN neighbourhood radius in the scaled top-down view [m]."""
    dbscan_min_samples: int = 3
    """DBSCAN core-point neighbour count; a bin counts as many points as it holds [points]."""
    dbscan_x_scale: float = 0.25
    """Longitudinal distances are multiplied by this before DBSCAN, so a cluster reaches eps/scale along a line
    but only eps across it [-]."""
    dbscan_impl: Literal["kdtree", "sklearn"] = "kdtree"
    """DBSCAN implementation: scikit-learn's, or the same algorithm on a scipy KD-tree (identical clusters,
    tested; ~10x faster for the few hundred points per frame because scikit-learn's per-call overhead is
    2-6 ms)."""
    min_cluster_points: int = 3
    """Clusters with fewer binned points are ignored [points]."""

    # --- choosing and growing the ego pair
    ego_reference: Literal["cg", "bottom"] = "bottom"
    """The ego lines are the clusters nearest left/right of: "bottom", the image centre at the bottom row (the
    paper's picture; measured best, docs/results.md); "cg", the CG's lateral position at x = 0 (the ground
    truth's definition, but it needs an extrapolation that flips lines while crossing them)."""
    seed_reach_m: float = 15.0
    """Seed clusters for the ego pair must start within this distance of the nearest visible ground [m]."""
    pair_candidates: int = 3
    """How many plausible ego-line pairs (nearest the reference first) are grown; the best supported wins."""
    prev_match_m: float = 0.8
    """After a valid frame, candidate ego lines within this of last frame's lines (at the reference point) are
    tried first, nearest first, so a blob between the lines does not replace the ego line [m]."""
    assoc_tol_m: float = 0.35
    """Other clusters join an ego line when their median distance to its seed fit is below this [m]."""
    min_lane_width_m: float = 2.2
    """Smallest plausible ego-lane width [m]."""
    max_lane_width_m: float = 5.5
    """Largest plausible ego-lane width [m]."""
    max_width_change_m: float = 0.8
    """An ego pair whose width differs by more than this from the lane's usual width (the median of the
    two-line fits among the last 20 frames, once there are 5) is not taken: a lane's width changes by
    centimetres from frame to frame, an ego line paired with a car's edge or the next lane's line does not
    (with no pair left, the line that continues the last fit is kept with its twin at the last width); 0
    disables [m]."""
    single_line_max_age: int = 3
    """When only one ego line is seen, the other is placed at the lane width of a fit at most this many frames
    old (0 disables; a fresh pipeline never does it) [frames]."""
    min_line_points: int = 4
    """Fewest binned points an ego line needs [points]."""
    min_line_span_m: float = 3.0
    """Shortest longitudinal extent the two ego lines together must cover [m]."""

    # --- parallel quadratic fit (recursive least squares)
    rls_forgetting: float = 0.0
    """RLS forgetting factor λ per frame (0: this frame only; 1: never forget). Without ego-motion
    compensation the lines of earlier frames are stale: on track7 at 10 Hz any memory (0.3, 0.6, 0.85)
    measured worse than none (docs/results.md), so the default fits each frame afresh [-]."""
    huber_m: float = 0.03
    """Scale of one Huber reweighting of the fit residuals (points further off count less); 0 disables [m]."""
    weight_far_m: float = 7.0
    """Point weight = ground length per sampled row / (1 + (x / weight_far_m)²): equal weight per metre of line
    near the car, less where a pixel covers more ground (track7 validation recording: 15 -> 7 m with
    ``fit_x_max_m`` 30 -> 22 m took sMAE Δ from 4.9 to 3.8 cm, 8.3 to 5.4 cm without odometry) [m]."""
    curvature_prior_sigma_1pm: float = 0.003
    """Standard deviation of a Gaussian prior on the fit's curvature, centred on the Kalman filter's current κ
    (none before the filter has a value): a pseudo-observation a = κ_prior/2 with the information (2/σ)². Where the lines
    span 3-30 m the data outweigh it a thousandfold; where one short dash per side is all there is (the shape
    cannot be told from the heading on a tight curve) it decides the shape; 0 disables [1/m]."""
    heading_prior_sigma_rad: float = 0.0
    """Standard deviation of a prior on the path slope f'(0) centred on the last frame's (only right after a
    valid frame), in the near-range refit for Δ and ψ; weighed against the data with ``fit_noise_m`` per
    point. 0 disables [rad]."""
    fit_noise_m: float = 0.03
    """Assumed lateral noise of one top-down point, to weigh the data against the curvature prior [m]."""
    max_curvature_1pm: float = 0.05
    """A fit with |κ| above this (R < 20 m) is implausible and rejected [1/m]."""
    max_fit_residual_m: float = 0.3
    """A fit whose RMS lateral residual on either ego line (this frame's fitted points: out to
    ``fit_x_max_m`` where the near points suffice; a quadratic extrapolated past that is off a clothoid by
    decimetres) exceeds both this and ``fit_residual_ratio`` times the median residual of the last 20
    accepted fits is rejected: the points are not two parallel lines the way this camera and road usually
    give them (a car's wheels or edges joined a line). In the simulator lines fit to 1-4 cm and such a fit is
    0.5-2 m off its points; the rejection keeps it out of the line memory and the curvature filter, whose
    prior would otherwise pull the next frames' fits (seed 10 of the robustness sweep, docs/results.md). A
    camera pitched 1° / 2° away from its model bends the top-down lines to 0.13 / 0.27 m: the limit lets a
    car's pitching pass. Judged only after 5 accepted fits and against their median, so a camera model that
    bends every frame's lines (an uncalibrated camera: 0.5-1 m on TuSimple with the default mount) is not
    rejected wholesale; 0 disables [m]."""
    fit_residual_ratio: float = 4.0
    """See ``max_fit_residual_m`` [-]."""
    rls_ridge: float = 1e-6
    """Tikhonov regularisation of the RLS information matrix (keeps short or straight lines well posed) [-]."""

    near_fit_m: float = 12.0
    """Δ_fit and ψ come from a second parallel fit of the points with x <= this (a quadratic is exact enough
    there even on tight curves, where the full-range fit bends its ends); 0 uses the full-range fit [m]."""

    # --- curvature
    curvature_point: Literal["start", "mean"] = "mean"
    """Where κ0 = f''/(1+f'²)^{3/2} is evaluated: the paper's x_s, or the weighted mean x of the fitted points.
    A quadratic fitted to a circle seen at a heading has |f''| of the whole range, so at x_s it overestimates
    |κ| by up to 5-7% on R = 100 m; at the mean x the error is below 0.5%."""
    beta: float = 1.0
    """κ = β·κ0 (1 for the metric top-down view; the paper used 12 for a pixel top-down view) [-]."""
    kalman_r: float = 0.01
    """Kalman measurement noise variance of κ (paper) [(1/m)^2]."""
    kalman_q: float = 0.0001
    """Kalman process noise variance of κ per frame (paper) [(1/m)^2]."""

    # --- output
    offset_default: Literal["fit", "roi"] = "fit"
    """Which lateral estimate is ``PathEstimate.offset_m`` (design §9 item 4)."""
    offset_to_cg_lane: bool = True
    """When the fitted Δ says the CG lies outside the lane its two lines bound (during a lane change the camera,
    ahead of the CG, sees the next lane's lines first), express Δ and the path in the lane containing the CG
    (design §3's definition) by shifting them one lane width."""
    cg_lane_margin_m: float = 0.0
    """``offset_to_cg_lane`` acts only beyond half a lane width plus this. With the CG on a line either side is
    a few centimetres of noise away; on track7 a margin of 0.1 m spared the oracle one such frame but cost
    DSUNet 13 (its masks show the lane the camera, ahead of the CG, is in) [m]."""
    offset_fallback: bool = True
    """Use the other lateral estimate when the default one is unavailable in a frame."""
    line_samples: int = 20
    """Points per sampled line in the output [points]."""

    def __post_init__(self) -> None:
        import dataclasses

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if any(isinstance(x, float) and not math.isfinite(x) for x in vals):
                raise ValueError(f"{f.name}: expected a finite number, got {v!r}")
        r0, r1 = self.roi_rows
        checks = [
            (self.history <= MAX_HISTORY, f"history must be <= {MAX_HISTORY} [frames]"),
            (0 <= self.memory_frames <= MAX_HISTORY, f"memory_frames must be in [0, {MAX_HISTORY}] [frames]"),
            (2 <= self.line_samples <= 1000, "line_samples must be in [2, 1000]"),
            (1 <= self.pair_candidates <= 20, "pair_candidates must be in [1, 20]"),
            (self.lane_width_m > 0, "lane_width_m must be > 0"),
            (self.min_lane_width_m > 0, "min_lane_width_m must be > 0"),
            (0.0 < self.threshold < 1.0, "threshold must be in (0, 1)"),
            (0.0 < self.max_lane_fraction <= 1.0, "max_lane_fraction must be in (0, 1]"),
            (0.0 <= r0 <= r1 < 1.0, "roi_rows must be fractions 0 <= first <= last < 1"),
            (self.history >= 1, "history must be >= 1"),
            (self.row_stride_px >= 1.0, "row_stride_px must be >= 1"),
            (self.x_max_m > self.x_min_m, "x_max_m must exceed x_min_m"),
            (self.bin_x_m > 0 and self.bin_y_m > 0, "bin sizes must be positive"),
            (self.dbscan_eps_m > 0 and self.dbscan_x_scale > 0, "DBSCAN eps and x scale must be positive"),
            (self.dbscan_min_samples >= 1, "dbscan_min_samples must be >= 1"),
            (0.0 <= self.rls_forgetting <= 1.0, "rls_forgetting must be in [0, 1]"),
            (self.kalman_r > 0 and self.kalman_q >= 0, "kalman_r must be > 0 and kalman_q >= 0"),
            (self.min_lane_width_m < self.max_lane_width_m, "min_lane_width_m must be below max_lane_width_m"),
            (self.line_samples >= 2, "line_samples must be >= 2"),
            (self.max_fit_residual_m >= 0, "max_fit_residual_m must be >= 0"),
            (self.max_width_change_m >= 0, "max_width_change_m must be >= 0"),
            (self.fit_residual_ratio >= 1, "fit_residual_ratio must be >= 1"),
            (all(math.isfinite(v) for v in (self.alpha, self.beta, self.lane_width_m)),
             "alpha, beta and lane_width_m must be finite"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)

    def scale_px(self, height: int) -> float:
        """Factor from reference pixels (480 rows) to pixels of an image ``height`` rows tall [-]."""
        return height / REFERENCE_HEIGHT_PX

    def roi_row_range(self, height: int) -> tuple[int, int]:
        """Inclusive RoI rows (r0, r1) for an image ``height`` rows tall [px]."""
        r0 = round(self.roi_rows[0] * height)
        r1 = round(self.roi_rows[1] * height)
        return min(r0, height - 1), min(max(r1, r0), height - 1)


def load_perception_config(path: str | Path | None) -> PerceptionConfig:
    """The config in TOML file ``path`` (a top-level table, or a ``[perception]`` section); defaults for None.
    Unknown keys are a :class:`~bulletdrive.errors.BadInput`."""
    if path is None:
        return PerceptionConfig()
    data = load_toml(path)
    if "perception" in data and isinstance(data["perception"], dict) and len(data) == 1:
        data = data["perception"]
    return from_dict(PerceptionConfig, data, where=str(path))


def _attribute_docs() -> dict[str, str]:
    """First line of each field's attribute docstring (parsed from this module's source)."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(PerceptionConfig))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(getattr(nxt, "value", None), ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def config_to_toml(config: PerceptionConfig, header: str = "") -> str:
    """TOML text of ``config``, every key preceded by its documentation as a comment (loads back equal)."""
    import textwrap

    from bulletdrive.config import dump_toml, to_dict

    docs = _attribute_docs()
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []
    for key, value in to_dict(config).items():
        if docs.get(key):
            lines.extend("# " + part for part in textwrap.wrap(docs[key], 106))
        lines.append(dump_toml({key: value}).strip())
    return "\n".join(lines) + "\n"
