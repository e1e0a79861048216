"""Exact lane labels from the segmentation of the same render that produced the RGB image.

Every lane line is its own PyBullet body (``World.line_bodies``: body id -> line index j), so a pixel's body
id says which painted line it shows; paint hidden behind a car shows the car's id instead and is therefore
never labelled. From that:

- ``lanes``: per-pixel line ids relative to the host's lane k (docs/architecture.md): 1 ego-left (line k+1),
  2 ego-right (line k), 3 next left (k+2), 4 next right (k-1), 5 (k+3), 6 (k-2), ...; 0 background.
- ``mask``: 1 where ``lanes`` is 1 or 2 (the two lines bounding the ego lane, the paper's label).
- TuSimple lanes, in the TuSimple convention (a lane is the line's course, not its paint: the real
  benchmark's labels run through the gaps between dashes): for each visible line, x of its exact projected
  geometry at each ``h_samples`` row, from the farthest row where its paint is seen down to where it leaves
  the image (-2 outside that extent), lines ordered left to right (:func:`tusimple_course`).
  :func:`tusimple_from_lanes` gives the paint-only samples (the centroid of the line's pixels per row).
- ``gt``: the host's exact lane-relative state from the track geometry (``World.ground_truth``).

On imported roads (the general road model) line indices may skip lanes that do not exist at the host's s (a
lane that opens or ends has zero width there), and lines beyond the host's lanes (shoulders, the centre line,
the opposite carriageway) have j < 0 or j > n: lines are counted among the lanes present at the host's s
(:func:`line_ranks`), so "ego-left" is always the next painted line left of the host. White and yellow paint
are both lane lines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth

#: Label legend written into datasets (id -> meaning).
LANE_ID_LEGEND: dict[int, str] = {
    0: "background",
    1: "ego-left line",
    2: "ego-right line",
    3: "next left line",
    4: "next right line",
    5: "second left line",
    6: "second right line",
    7: "third left line",
    8: "third right line",
}


@dataclass
class FrameLabels:
    """Labels of one rendered frame (all images (H, W) uint8)."""

    mask: np.ndarray
    """1 on the two lines bounding the ego lane, else 0."""
    lanes: np.ndarray
    """Per-pixel line ids (see module docstring), 0 background."""
    tusimple_lanes: list[list[int]]
    """Per visible line (left to right): x [px] of the line's course per ``h_samples`` row, -2 beyond its
    visible extent (:func:`tusimple_course`)."""
    h_samples: list[int]
    """Image rows of the TuSimple samples [px]."""
    gt: LaneGroundTruth
    tusimple_ids: list[int] = field(default_factory=list)
    """``lanes`` id of each entry of ``tusimple_lanes``."""


def line_label_id(j: int, lane: int) -> int:
    """``lanes`` id of line ``j`` seen from lane ``lane`` (1 ego-left, 2 ego-right, 3 next left, ...)."""
    if j > lane:
        return 1 + 2 * (j - lane - 1)
    return 2 + 2 * (lane - j)


def default_h_samples(camera: Camera, step_px: int | None = None) -> list[int]:
    """TuSimple sample rows for ``camera``: every ``step_px`` rows (default H/48, i.e. 10 at 480) from the
    first multiple of the step at least 2 % of the height below the horizon, to the bottom row."""
    step = int(step_px or max(1, round(camera.height / 48)))
    horizon = camera.horizon_v()
    if not math.isfinite(horizon):
        horizon = -1.0
    start = max(0.0, horizon + 0.02 * camera.height)
    first = int(math.ceil(start / step) * step)
    return list(range(first, camera.height, step))


def line_ranks(track: Any, s: float) -> tuple[dict[int, int], int, int]:
    """Position of every line of ``track`` counted over the host lanes present at s: ({j: rank}, rank of the
    first present lane, number of present lanes). Lanes of zero width at s are skipped, so consecutive ranks
    are neighbouring painted lines there."""
    n = int(track.n_lanes)
    present = [int(g) for g in track.present_lanes(s)] if hasattr(track, "present_lanes") else list(range(n))
    ids = list(getattr(track, "line_ids", range(n + 1)))
    ranks: dict[int, int] = {}
    for j in ids:
        if j <= 0:
            ranks[j] = j
        elif j <= n:
            ranks[j] = sum(1 for g in present if g < j)
        else:
            ranks[j] = len(present) + (j - n)
    return ranks, 0, len(present)


def lane_id_image(seg: np.ndarray, line_bodies: dict[int, int], lane: int,
                  ranks: dict[int, int] | None = None) -> np.ndarray:
    """Per-pixel line ids (uint8) from a body-id segmentation ``seg`` (H, W) int, for the host in ``lane``;
    ``ranks`` (from :func:`line_ranks`, with ``lane`` the host's rank) maps line indices first."""
    seg = np.asarray(seg)
    top = max([int(seg.max()) if seg.size else 0] + [int(b) for b in line_bodies]) + 2
    lut = np.zeros(top, dtype=np.uint8)
    for body, j in line_bodies.items():
        r = ranks.get(int(j), int(j)) if ranks is not None else int(j)
        lut[int(body) + 1] = min(255, line_label_id(r, lane))
    return lut[np.clip(seg, -1, top - 2) + 1]


def tusimple_from_lanes(
    lanes: np.ndarray, h_samples: list[int], line_order: list[int] | None = None, min_points: int = 2
) -> tuple[list[list[int]], list[int]]:
    """TuSimple x-per-row lists from a per-pixel id image: for each id, the rounded centroid column of its
    pixels in each ``h_samples`` row, -2 where the row has none. Ids with fewer than ``min_points`` visible
    samples are dropped. Returns (lanes, ids); ``line_order`` fixes the id order (default: left to right
    by mean x)."""
    rows = lanes[np.asarray(h_samples, dtype=int)] if h_samples else np.zeros((0, lanes.shape[1]), np.uint8)
    cols = np.arange(lanes.shape[1], dtype=np.float64)
    ids = [int(i) for i in np.unique(rows) if i != 0]
    out: dict[int, list[int]] = {}
    for i in ids:
        hit = rows == i
        n = hit.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cx = (hit * cols).sum(axis=1) / n
        xs = [int(math.floor(c + 0.5)) if k > 0 else -2 for c, k in zip(cx, n)]
        if sum(k > 0 for k in n) >= min_points:
            out[i] = xs
    if line_order is None:
        order = sorted(out, key=lambda i: float(np.mean([x for x in out[i] if x >= 0])))
    else:
        order = [i for i in line_order if i in out]
    return [out[i] for i in order], order


#: How far ahead [m] of the host a line's course is projected for the TuSimple lanes.
COURSE_RANGE_M = 400.0


def course_offsets(step_m: float = 0.5, near_m: float = 60.0, growth: float = 1.02) -> np.ndarray:
    """Arc lengths ahead of the host [m] at which a line's course is sampled: every ``step_m`` up to
    ``near_m``, then steps growing by ``growth`` (a fixed share of the distance, so a fraction of a pixel
    apart in the image) up to :data:`COURSE_RANGE_M`."""
    near = np.arange(0.0, near_m, step_m)
    far = near_m * growth ** np.arange(int(math.ceil(math.log(COURSE_RANGE_M / near_m) / math.log(growth))) + 1)
    return np.concatenate([near, far])


def tusimple_course(track: Any, camera: Camera, T_world_vehicle: np.ndarray, s_host: float,
                    lines: dict[int, int], lanes: np.ndarray, h_samples: list[int]) -> dict[int, list[int]]:
    """TuSimple lanes of the listed lines (``lanes`` id -> line j): x [px] where line j's exact course (the
    track geometry through ``camera`` on the vehicle at ``T_world_vehicle``, lens distortion included)
    crosses each ``h_samples`` row, nearest crossing first; -2 above the farthest row where the id's paint
    is visible in ``lanes``, outside the image (unless the row shows the paint: then the border column), or
    where the course does not reach the row. Gaps between dashes and occlusions are bridged, as in the
    TuSimple benchmark's labels."""
    W = camera.width
    rows = np.asarray(h_samples, dtype=float)
    s = s_host + course_offsets()
    if not getattr(track, "closed", True):
        s = s[s <= float(track.length_m)]
    out: dict[int, list[int]] = {lid: [-2] * len(rows) for lid in lines}
    todo = [(lid, j, np.nonzero((lanes == lid).any(axis=1))[0]) for lid, j in lines.items()]
    todo = [t for t in todo if len(t[2])]
    if not todo or len(s) < 2:
        return out
    n = len(s)
    d = np.concatenate([np.broadcast_to(track.line_d_at(j, s), (n,)) for _, j, _ in todo])
    uv, depth = camera.project_world(track.pose(np.tile(s, len(todo)), d)[:, :3], T_world_vehicle)
    for m, (lid, _, vis) in enumerate(todo):
        u, v, ok = uv[m * n:(m + 1) * n, 0], uv[m * n:(m + 1) * n, 1], depth[m * n:(m + 1) * n] > 0.1
        with np.errstate(invalid="ignore"):
            a, b = v[:-1, None] - rows[None, :], v[1:, None] - rows[None, :]
            cross = (ok[:-1] & ok[1:])[:, None] & (a * b <= 0) & (a != b) & (rows >= vis.min())[None, :]
        k = np.nonzero(cross.any(axis=0))[0]  # sample rows the course reaches
        i = cross[:, k].argmax(axis=0)  # its nearest crossing of each
        x = u[i] + (u[i + 1] - u[i]) * (rows[k] - v[i]) / (v[i + 1] - v[i])
        seen = (lanes[rows[k].astype(int)] == lid).any(axis=1)  # paint seen: a centre just outside is kept
        keep = ((x >= -0.5) & (x < W - 0.5)) | seen
        xs = np.full(len(rows), -2, dtype=int)
        xs[k[keep]] = np.clip(np.floor(x[keep] + 0.5), 0, W - 1).astype(int)
        out[lid] = xs.tolist()
    return out


def make_labels(
    world: Any, host: Any, camera: Camera, seg: np.ndarray, h_samples: list[int] | None = None
) -> FrameLabels:
    """Labels for ``host`` from ``seg`` (the body-id segmentation of the render of ``camera`` on ``host``).

    ``world`` provides ``line_bodies`` (body id -> line j), ``track`` and ``ground_truth(host)``."""
    gt: LaneGroundTruth = world.ground_truth(host)
    track = world.track
    n_lanes = int(track.n_lanes)
    lane = min(max(int(gt.lane), 0), n_lanes - 1)
    ranks, _, n_present = line_ranks(track, float(gt.s_m))
    rank = ranks.get(lane, lane) if 0 <= lane <= n_lanes else lane
    lanes = lane_id_image(seg, world.line_bodies, rank, ranks)
    mask = ((lanes == 1) | (lanes == 2)).astype(np.uint8)
    hs = list(h_samples) if h_samples is not None else default_h_samples(camera)
    # Left to right in the world: highest line rank first.
    order = list(dict.fromkeys(line_label_id(r, rank) for r in sorted(set(ranks.values()), reverse=True)))
    seen = set(np.unique(lanes).tolist()) - {0}  # any paint of the line, not only in sample rows (dots)
    line_of = {line_label_id(r, rank): j for j, r in ranks.items()}
    course = tusimple_course(track, camera, host.pose_matrix(), float(gt.s_m),
                             {i: line_of[i] for i in order if i in seen and i in line_of}, lanes, hs)
    ids = [i for i in order if i in course and sum(x >= 0 for x in course[i]) >= 2]
    tl = [course[i] for i in ids]
    return FrameLabels(mask=mask, lanes=lanes, tusimple_lanes=tl, h_samples=hs, gt=gt, tusimple_ids=ids)


def ground_truth_record(gt: LaneGroundTruth, host: Any) -> dict[str, Any]:
    """The per-frame ground-truth fields of a dataset frame (design §7) for ``host`` (a Vehicle)."""
    st = host.state
    T = host.pose_matrix()
    yaw = math.atan2(T[1, 0], T[0, 0])
    return {
        "s": gt.s_m,
        "lane": int(gt.lane),
        "offset_m": gt.offset_m,
        "heading_rad": gt.heading_rad,
        "curvature_1pm": gt.curvature_1pm,
        "lane_width_m": gt.lane_width_m,
        "speed_mps": st.speed,
        "steer_rad": st.steer,
        "t": st.t,
        "pose": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3]), "yaw": yaw},
        "T_world_vehicle": np.asarray(T, dtype=float).round(9).tolist(),
    }
