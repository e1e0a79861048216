"""Track geometry: a centerline parameterised by arc length with a piecewise-linear curvature profile.

The profile (straights, clothoid transitions, arcs) is given by knots ``(s_i, kappa_i)``; between knots the
curvature is linear in s, so the heading is an exact piecewise quadratic and the curvature is known exactly.
Positions are integrated once on a dense grid (knots included, spacing <= 1 m) with 6-point Gauss-Legendre
quadrature per cell (error ~1e-15 m per cell), and any other s is reached from the grid point below it with
the same quadrature, so ``pose`` is exact to well below a micrometre. ``frenet`` projects world points back
onto the centerline with a KD-tree on the grid followed by Newton steps.

Lanes (see docs/architecture.md): lane k (0 = rightmost) has its centre at d = (k + 0.5) w - n w / 2;
line j = 0..n lies at d = j w - n w / 2; lines 0 and n are solid edges, the others dashed separators.

The *general road model* (:class:`bulletdrive.track.road.RoadTrack`, imported OpenDRIVE roads) has the same
interface with everything a function of s: lane sections, per-lane widths, a lane offset, marks per line along
s, elevation and superelevation, lines beyond the host's lanes (shoulders, the opposite carriageway). A
procedural track is its constant special case; the methods taking ``s`` below ignore it here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_text, dumps_json, read_json
from bulletdrive.track.spec import TrackSpec

FORMAT = "bulletdrive.track"
VERSION = 2  # written; version 1 (no "kind") is still read
MAX_PROFILE_KNOTS = 1_000_000
"""Most curvature knots a track.json profile may hold."""
GRID_STEP_M = 1.0
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W = 0.5 * _GL_W
_N_HILLS = 2  # elevation: this many smooth hills per lap


BOTTS_DOT_M = 0.10
"""Side of a Botts' dot (a raised marker, drawn as a square) [m]."""
BOTTS_SPACING_M = 1.22
"""Distance between Botts' dots along a line [m] (4 ft, the Californian spacing)."""


@dataclass(frozen=True)
class MarkPiece:
    """One painted stripe of a lane line over [s0, s1] of the centerline [m]: lateral offset from the line
    [m] (left positive), width [m], colour ("white" / "yellow") and the mark type of its record."""

    s0: float
    s1: float
    offset_m: float
    width_m: float
    colour: str
    type: str


class Track:
    """Centerline + lanes. Pure geometry (no PyBullet). Build with :func:`generate_track`,
    :meth:`Track.load` or :meth:`Track.from_json`."""

    def __init__(self, spec: TrackSpec, s_knots: np.ndarray, kappa_knots: np.ndarray,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """``s_knots`` (M+1,) strictly increasing from 0 [m]; ``kappa_knots`` (M+1,) curvature at the knots
        [1/m], linear in between; ``start`` = (x, y, heading) of the centerline at s = 0 [m, m, rad]."""
        s_knots = np.asarray(s_knots, dtype=float)
        kappa_knots = np.asarray(kappa_knots, dtype=float)
        if s_knots.ndim != 1 or s_knots.shape != kappa_knots.shape or len(s_knots) < 2:
            raise BadInput("track profile: s_m and kappa_1pm must be lists of the same length >= 2")
        if s_knots[0] != 0.0 or np.any(np.diff(s_knots) <= 0) or not np.all(np.isfinite(s_knots)):
            raise BadInput("track profile: s_m must start at 0 and increase strictly")
        if not np.all(np.isfinite(kappa_knots)):
            raise BadInput("track profile: kappa_1pm must be finite numbers")
        self.spec = spec
        self.name: str = spec.name or f"seed{spec.seed}"
        self.closed: bool = spec.closed
        self.n_lanes: int = spec.lanes
        self.lane_width_m: float = spec.lane_width_m
        self.road_half_width_m: float = spec.road_half_width_m
        self.s_knots = s_knots
        self.kappa_knots = kappa_knots
        self.start = tuple(float(v) for v in start)
        self.length_m: float = float(s_knots[-1])
        self._seg_len = np.diff(s_knots)
        self._dk = np.diff(kappa_knots) / self._seg_len  # curvature slope per segment [1/m^2]
        # heading at knots: exact integral of the linear curvature
        dtheta = 0.5 * (kappa_knots[:-1] + kappa_knots[1:]) * self._seg_len
        self._theta_knots = self.start[2] + np.concatenate([[0.0], np.cumsum(dtheta)])
        self._kappa_max = float(np.max(np.abs(kappa_knots)))
        self._build_grid()
        self._period = self._dash_period()

    # ---------------------------------------------------------------- construction helpers
    def _build_grid(self) -> None:
        n_cells = np.maximum(1, np.ceil(self._seg_len / GRID_STEP_M).astype(int))
        grid = [np.array([0.0])]
        seg_of_cell = []
        for i, n in enumerate(n_cells):
            t = self.s_knots[i] + self._seg_len[i] * np.arange(1, n + 1) / n
            t[-1] = self.s_knots[i + 1]
            grid.append(t)
            seg_of_cell.append(np.full(n, i))
        self._grid = np.concatenate(grid)
        self._grid_seg = np.concatenate(seg_of_cell)
        a, b = self._grid[:-1], self._grid[1:]
        dx, dy = self._integrate(a, b, self._grid_seg)
        x0, y0, _ = self.start
        self._grid_xy = np.stack([x0 + np.concatenate([[0.0], np.cumsum(dx)]),
                                  y0 + np.concatenate([[0.0], np.cumsum(dy)])], axis=1)
        self._tree = cKDTree(self._grid_xy)

    def _theta_in_seg(self, s: np.ndarray, seg: np.ndarray) -> np.ndarray:
        u = s - self.s_knots[seg]
        return self._theta_knots[seg] + self.kappa_knots[seg] * u + 0.5 * self._dk[seg] * u * u

    def _integrate(self, a: np.ndarray, b: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Displacement from s=a to s=b (both inside segment ``seg``) by Gauss-Legendre quadrature."""
        h = (b - a)[..., None]
        t = a[..., None] + h * _GL_X
        th = self._theta_in_seg(t, seg[..., None])
        return (h * np.cos(th) * _GL_W).sum(-1), (h * np.sin(th) * _GL_W).sum(-1)

    def _wrap(self, s: Any) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        if self.closed:
            s = np.mod(s, self.length_m)
        else:
            s = np.clip(s, 0.0, self.length_m)
        return s

    def _seg_index(self, s: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.s_knots, s, side="right") - 1, 0, len(self._seg_len) - 1)

    # ---------------------------------------------------------------- centerline queries
    def heading(self, s: Any) -> float | np.ndarray:
        """Centerline tangent direction at arc length s [rad] (continuous, not wrapped to +-pi)."""
        s = self._wrap(s)
        out = self._theta_in_seg(s, self._seg_index(s))
        return float(out) if out.ndim == 0 else out

    def curvature(self, s: Any) -> float | np.ndarray:
        """Exact centerline curvature at arc length s [1/m] (> 0 turning left)."""
        s = self._wrap(s)
        out = np.interp(s, self.s_knots, self.kappa_knots)
        return float(out) if np.ndim(out) == 0 else out

    def curvature_at(self, s: Any, d: Any) -> float | np.ndarray:
        """Curvature of the parallel curve at lateral offset d [m]: kappa / (1 - kappa d) [1/m]."""
        k = np.asarray(self.curvature(s))
        out = k / (1.0 - k * np.asarray(d, dtype=float))
        return float(out) if out.ndim == 0 else out

    def elevation(self, s: Any) -> float | np.ndarray:
        """Height of the centerline above z = 0 [m] (smooth hills; 0 for a flat track)."""
        s = self._wrap(s)
        h = self.spec.elevation_m
        out = 0.5 * h * (1.0 - np.cos(2.0 * math.pi * _N_HILLS * s / self.length_m)) if h else np.zeros_like(s)
        return float(out) if np.ndim(out) == 0 else out

    def bank(self, s: Any) -> float | np.ndarray:
        """Road roll at s [rad], right-hand about the tangent (> 0: left edge higher); banked into turns, so
        a left turn (kappa > 0) has its right (outer) edge higher: bank < 0."""
        k = np.asarray(self.curvature(s))
        b = self.spec.banking_rad
        out = -b * k / self._kappa_max if (b and self._kappa_max > 0) else np.zeros_like(k)
        return float(out) if np.ndim(out) == 0 else out

    def pose(self, s: Any, d: Any = 0.0) -> np.ndarray:
        """World pose of the point at arc length s [m] and lateral offset d [m] (left positive).

        Vectorised over broadcast s and d; returns (..., 4) = x, y, z [m], heading [rad]."""
        s, d = np.broadcast_arrays(self._wrap(s), np.asarray(d, dtype=float))
        j = np.clip(np.searchsorted(self._grid, s, side="right") - 1, 0, len(self._grid) - 2)
        seg = self._grid_seg[j]
        dx, dy = self._integrate(self._grid[j], s, seg)
        th = self._theta_in_seg(s, seg)
        x = self._grid_xy[j, 0] + dx - d * np.sin(th)
        y = self._grid_xy[j, 1] + dy + d * np.cos(th)
        z = np.asarray(self.elevation(s)) + d * np.tan(np.asarray(self.bank(s)))
        return np.stack([x, y, np.broadcast_to(z, x.shape), th], axis=-1)

    def frenet(self, xy: Any, iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 2) [m] onto the centerline: returns s (N,) in [0, length) and signed
        lateral offset d (N,) [m] (left positive). Accurate to well below 1 mm on the road."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))[:, :2]
        _, idx = self._tree.query(xy)
        s = self._grid[idx]
        for _ in range(iterations):
            p = self.pose(s)
            rx, ry = xy[:, 0] - p[:, 0], xy[:, 1] - p[:, 1]
            c, sn = np.cos(p[:, 3]), np.sin(p[:, 3])
            along, d = rx * c + ry * sn, -rx * sn + ry * c
            denom = np.maximum(1.0 - self.curvature(s) * d, 0.05)
            s = s + along / denom
            if not self.closed:
                s = np.clip(s, 0.0, self.length_m)
        p = self.pose(s)
        d = -(xy[:, 0] - p[:, 0]) * np.sin(p[:, 3]) + (xy[:, 1] - p[:, 1]) * np.cos(p[:, 3])
        return self._wrap(s), d

    def closure_error_m(self) -> float:
        """Distance between the centerline points at s = 0 and s = length [m] (0 for a perfect loop)."""
        end = self._grid_xy[-1]
        return float(math.hypot(end[0] - self.start[0], end[1] - self.start[1]))

    def heading_closure_error_rad(self) -> float:
        """Heading at s = length minus heading at 0, minus one full turn [rad]."""
        return float(self._theta_knots[-1] - self._theta_knots[0] - 2.0 * math.pi)

    @property
    def max_abs_curvature(self) -> float:
        """max |kappa| over the track [1/m] (attained at a knot, the profile being piecewise linear)."""
        return self._kappa_max

    @property
    def centerline_xy(self) -> np.ndarray:
        """Dense centerline samples (G, 2) [m] on the integration grid (spacing <= 1 m, knots included)."""
        return self._grid_xy

    @property
    def grid_s(self) -> np.ndarray:
        """Arc lengths (G,) [m] of :attr:`centerline_xy`."""
        return self._grid

    # ---------------------------------------------------------------- lanes and lines
    def lane_center_d(self, lane: int) -> float:
        """Lateral offset of the centre of lane ``lane`` (0 = rightmost) [m]."""
        if not 0 <= lane < self.n_lanes:
            raise ValueError(f"lane {lane} out of range 0..{self.n_lanes - 1}")
        return (lane + 0.5) * self.lane_width_m - self.road_half_width_m

    def line_d(self, j: int) -> float:
        """Lateral offset of lane line j (0 = right edge, n = left edge) [m]."""
        if not 0 <= j <= self.n_lanes:
            raise ValueError(f"line {j} out of range 0..{self.n_lanes}")
        return j * self.lane_width_m - self.road_half_width_m

    def lane_at(self, s: Any, d: Any) -> int | np.ndarray:
        """Lane index containing lateral offset d [m] (-1 when off the road); s is accepted for symmetry
        (the lane layout does not vary along the track)."""
        d = np.asarray(d, dtype=float)
        k = np.floor((d + self.road_half_width_m) / self.lane_width_m).astype(int)
        out = np.where(np.abs(d) <= self.road_half_width_m, np.clip(k, 0, self.n_lanes - 1), -1)
        out = np.broadcast_to(out, np.broadcast_shapes(np.shape(s), out.shape))
        return int(out) if out.ndim == 0 else out

    def line_polyline(self, j: int, s0: float = 0.0, s1: float | None = None,
                      step_m: float = 1.0) -> np.ndarray:
        """World points (N, 3) [m] of lane line j from s0 to s1 (default: the whole track), ~step_m apart;
        the end points are included. For a closed track s1 may exceed the length (wraps)."""
        s1 = self.length_m if s1 is None else s1
        n = max(1, int(math.ceil((s1 - s0) / step_m)))
        s = np.linspace(s0, s1, n + 1)
        return self.pose(s, self.line_d_at(j, s))[:, :3]

    def is_dashed(self, j: int) -> bool:
        """True for the separators between lanes, False for the two solid edge lines."""
        self.line_d(j)
        return 0 < j < self.n_lanes

    def _dash_period(self) -> float:
        p = self.spec.dash_m + self.spec.gap_m
        if self.closed:  # a whole number of periods per lap so the pattern is seamless at s = 0
            p = self.length_m / max(1, round(self.length_m / p))
        return p

    @property
    def dash_period_m(self) -> float:
        """Dash + gap along s [m] (the gap is stretched slightly so a lap holds whole periods)."""
        return self._period

    def dash_intervals(self, j: int, s0: float = 0.0, s1: float | None = None) -> list[tuple[float, float]]:
        """Painted intervals [(s_start, s_end)] of line j within [s0, s1] (arc length of the centerline [m]).
        Solid lines give one interval; dashes start at multiples of the dash period."""
        s1 = self.length_m if s1 is None else s1
        if s1 <= s0:
            return []
        if not self.is_dashed(j):
            return [(float(s0), float(s1))]
        p, dash = self._period, min(self.spec.dash_m, 0.9 * self._period)
        k0, k1 = int(math.floor(s0 / p)), int(math.ceil(s1 / p))
        out = []
        for k in range(k0, k1 + 1):
            a, b = max(s0, k * p), min(s1, k * p + dash)
            if b > a:
                out.append((float(a), float(b)))
        return out

    # ---------------------------------------------------------------- general road model (constant here)
    @property
    def line_ids(self) -> list[int]:
        """Indices j of every lane line (0..n here; imported roads add lines beyond the host's lanes)."""
        return list(range(self.n_lanes + 1))

    @property
    def default_lane(self) -> int:
        """The lane a drive starts in when none is given (the middle one)."""
        return self.n_lanes // 2

    @property
    def has_relief(self) -> bool:
        """True when the road has elevation or banking anywhere."""
        return bool(self.spec.elevation_m or self.spec.banking_rad)

    def lane_d(self, lane: int, s: Any = 0.0) -> float | np.ndarray:
        """Lateral offset of the centre of ``lane`` at s [m] (broadcast over s)."""
        out = np.broadcast_to(np.asarray(self.lane_center_d(lane), dtype=float), np.shape(s))
        return float(out) if out.ndim == 0 else out.copy()

    def line_d_at(self, j: int, s: Any = 0.0) -> float | np.ndarray:
        """Lateral offset of line j at s [m] (NaN where the line does not exist)."""
        out = np.broadcast_to(np.asarray(self.line_d(j), dtype=float), np.shape(s))
        return float(out) if out.ndim == 0 else out.copy()

    def lane_width(self, lane: int, s: Any = 0.0) -> float | np.ndarray:
        """Width of ``lane`` at s [m]."""
        self.lane_center_d(lane)
        out = np.full(np.shape(s), self.lane_width_m)
        return float(out) if out.ndim == 0 else out

    def lane_curvature(self, lane: int, s: Any) -> float | np.ndarray:
        """Exact curvature of the centre curve of ``lane`` at s [1/m]."""
        return self.curvature_at(s, self.lane_center_d(lane))

    def lane_usable(self, lane: int, s: Any) -> bool | np.ndarray:
        """True where ``lane`` exists, is a driving lane of the host's direction and is wide enough to drive."""
        ok = 0 <= lane < self.n_lanes
        out = np.full(np.shape(s), ok)
        return bool(out) if out.ndim == 0 else out

    def lane_usable_ahead(self, lane: int, s: float, ahead_m: float) -> bool:
        """True when ``lane`` is usable from s to s + ahead_m (or to the end of an open road)."""
        if not 0 <= lane < self.n_lanes:
            return False
        end = s + ahead_m if self.closed else min(s + ahead_m, self.length_m)
        if end <= s:
            return bool(self.lane_usable(lane, s))
        return bool(np.all(self.lane_usable(lane, np.linspace(s, end, max(2, int((end - s) / 2.0) + 1)))))

    def host_lines_d(self, s: Any) -> np.ndarray:
        """Lateral offsets (len(s), n_lanes + 1) of the host's lines 0..n at stations s [m]."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        row = np.array([self.line_d(j) for j in range(self.n_lanes + 1)])
        return np.broadcast_to(row, (len(s), len(row))).copy()

    def lane_end_distance(self, lane: int, s: float, horizon_m: float, step_m: float = 5.0) -> float:
        """Distance from s to where ``lane`` stops being usable within ``horizon_m`` [m] (inf: it goes on;
        the end of an open road does not count)."""
        if not 0 <= lane < self.n_lanes:
            return 0.0
        return math.inf

    @property
    def n_opposite(self) -> int:
        """Number of driving lanes of the opposite carriageway (0: none, as on procedural tracks)."""
        return 0

    def opposite_lane_d(self, k: int, s: Any) -> float | np.ndarray:
        """Centre offset of opposite driving lane k (0 = nearest the centre line) at s [m], NaN where absent."""
        raise ValueError(f"{self.name} has no opposite carriageway")

    def host_edges_d(self, s: Any = 0.0) -> tuple[Any, Any]:
        """Lateral offsets of the right and left edges of the host's carriageway at s [m]."""
        return self.line_d_at(0, s), self.line_d_at(self.n_lanes, s)

    def surface_sections(self) -> list[tuple[float, float, Any]]:
        """Road surface as [(s0, s1, cols)]: ``cols(s)`` gives (len(s), K) increasing lateral offsets [m] of the
        surface strip's columns (edges, lines) at stations s."""
        edge = self.road_half_width_m + self.spec.shoulder_m
        cols = np.array([-edge] + [self.line_d(j) for j in range(self.n_lanes + 1)] + [edge])
        return [(0.0, self.length_m, lambda s: np.broadcast_to(cols, (len(s), len(cols))))]

    def mark_pieces(self, j: int) -> list[MarkPiece]:
        """Painted stripes of line j along the whole track."""
        kind = "broken" if self.is_dashed(j) else "solid"
        return [MarkPiece(a, b, 0.0, self.spec.line_width_m, "white", kind)
                for a, b in self.dash_intervals(j, 0.0, self.length_m)]

    def mark_type(self, j: int, s: float) -> str:
        """Mark type of line j at s ("solid", "broken", ...)."""
        return "broken" if self.is_dashed(j) else "solid"

    def present_lanes(self, s: float) -> list[int]:
        """Host lanes that exist at s, right to left."""
        return list(range(self.n_lanes))

    # ---------------------------------------------------------------- I/O
    def to_json(self) -> dict[str, Any]:
        """Everything needed to rebuild this exact geometry: the spec, the start pose and the profile."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "kind": "profile",
            "name": self.name,
            "spec": self.spec.to_dict(),
            "length_m": self.length_m,
            "start": {"x_m": self.start[0], "y_m": self.start[1], "heading_rad": self.start[2]},
            "profile": {"s_m": [float(v) for v in self.s_knots], "kappa_1pm": [float(v) for v in self.kappa_knots]},
        }

    def dumps(self) -> str:
        """track.json text: key-sorted, floats in shortest round-trip form (byte-stable)."""
        return dumps_json(self.to_json()) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write track.json atomically (``path`` may be a folder, then ``path/track.json``)."""
        path = Path(path)
        if path.suffix != ".json":
            path = path / "track.json"
        atomic_write_text(path, self.dumps())
        return path

    @classmethod
    def from_json(cls, data: Any, where: str = "track.json") -> Track:
        """Rebuild a track from :meth:`to_json` output; a missing or wrong field raises BadInput naming it."""
        def get(obj: Any, key: str, path: str) -> Any:
            if not isinstance(obj, dict):
                raise BadInput(f"{where}: {path} must be an object")
            if key not in obj:
                raise BadInput(f"{where}: missing field {path + '.' if path else ''}{key}")
            return obj[key]

        fmt = get(data, "format", "")
        if fmt != FORMAT:
            raise BadInput(f"{where}: format must be {FORMAT!r}, got {fmt!r}")
        version = get(data, "version", "")
        if version not in (1, VERSION):
            raise BadInput(f"{where}: version must be 1 or {VERSION}, got {version!r}")
        kind = data.get("kind", "profile") if version >= 2 else "profile"
        if kind == "opendrive":
            from bulletdrive.track.road import RoadTrack

            return RoadTrack.from_json(data, where)
        if kind != "profile":
            raise BadInput(f"{where}: kind must be 'profile' or 'opendrive', got {kind!r}")
        spec_d = get(data, "spec", "")
        for f in fields(TrackSpec):
            get(spec_d, f.name, "spec")
        try:
            spec = TrackSpec.from_dict(spec_d, where="spec")
        except BadInput as e:
            raise BadInput(f"{where}: {e}") from None
        start = get(data, "start", "")
        st = tuple(get(start, k, "start") for k in ("x_m", "y_m", "heading_rad"))
        prof = get(data, "profile", "")
        s_m, k = get(prof, "s_m", "profile"), get(prof, "kappa_1pm", "profile")
        length = get(data, "length_m", "")
        try:
            if any(isinstance(v, (bool, str)) for v in (*st, length)):
                raise TypeError("not a number")
            st = tuple(float(v) for v in st)
            s_arr = np.asarray(s_m, dtype=float)
            k_arr = np.asarray(k, dtype=float)
            length = float(length)
        except (TypeError, ValueError, OverflowError):
            raise BadInput(f"{where}: start, profile and length_m must hold numbers") from None
        for name, v in (("start.x_m", st[0]), ("start.y_m", st[1]), ("start.heading_rad", st[2]),
                        ("length_m", length)):
            if not math.isfinite(v) or abs(v) > 1e7:
                raise BadInput(f"{where}: {name}: expected a finite number of magnitude below 1e7, got {v!r}")
        if s_arr.ndim != 1 or k_arr.ndim != 1:
            raise BadInput(f"{where}: profile.s_m and profile.kappa_1pm must be lists of numbers")
        if len(s_arr) > MAX_PROFILE_KNOTS:
            raise BadInput(f"{where}: profile has {len(s_arr)} knots, at most {MAX_PROFILE_KNOTS} are accepted")
        k_max = float(np.max(np.abs(k_arr))) if k_arr.size and np.all(np.isfinite(k_arr)) else 0.0
        if k_max > (1.0 + 1e-6) / spec.min_radius_m:
            raise BadInput(f"{where}: profile.kappa_1pm reaches {k_max:.6g} 1/m, beyond the spec's own "
                           f"min_radius_m {spec.min_radius_m:g} m (|kappa| <= {1.0 / spec.min_radius_m:.6g})")
        try:
            track = cls(spec, s_arr, k_arr, st)
        except BadInput as e:
            raise BadInput(f"{where}: {e}") from None
        if abs(track.length_m - length) > 1e-6:
            raise BadInput(f"{where}: length_m {length} does not match the profile ({track.length_m})")
        if track.closed:
            gap = track.closure_error_m()
            if gap > 1e-3 or abs(track.heading_closure_error_rad()) > 1e-6:
                raise BadInput(f"{where}: profile does not close the loop (gap {gap:.3g} m, heading "
                               f"{track.heading_closure_error_rad():.3g} rad)")
        return track

    @classmethod
    def load(cls, path: str | Path) -> Track:
        """Read a track.json (or a folder holding one, or an OpenDRIVE .xodr file: its --auto route)."""
        path = Path(path)
        if path.suffix.lower() == ".xodr":
            from bulletdrive.track.road import road_from_xodr

            return road_from_xodr(path)
        if path.is_dir():
            path = path / "track.json"
        return cls.from_json(read_json(path), where=str(path))

    def __repr__(self) -> str:
        return (f"Track({self.name!r}, length={self.length_m:.1f} m, lanes={self.n_lanes}, "
                f"width={self.lane_width_m} m, max|kappa|={self._kappa_max:.5f} 1/m)")
