"""The general road model: an imported OpenDRIVE route with the :class:`~bulletdrive.track.geometry.Track`
interface, everything a function of s.

Route coordinates: s runs along the route (road after road, each driven along or against its own s), d is
the lateral offset from the *reference line* (left positive), so a road driven against its s has its left
lanes on the route's right. Right-hand traffic drives on the route's right: the *host lanes* are the route's
right-side lanes from the first to the last driving lane across the road.

Host lanes are *slots* 0..n-1 (0 = rightmost), one per chain of lanes joined by lane links through lane
sections, roads and junctions, ordered right to left consistently along the whole route (a topological sort of
the per-section orders). A slot whose lane does not exist at some s has zero width there, so a lane that opens
grows from 0 and one that ends shrinks to 0 (as OpenDRIVE describes them). Line j = 0..n-1 is the right edge
of slot j, line n its left neighbour; lines j < 0 are the outer edges of the non-driving lanes on the right
(shoulders, borders, sidewalks), lines j > n the inner non-driving lanes, the centre line and the opposite
carriageway's lanes, right to left. Each line carries the roadMark records of the lane whose outer boundary it
is (OpenDRIVE's convention), the centre line those of lane 0.

Lane centres, widths and lines have exact first and second derivatives in s (cubic polynomials), so the
curvature of a lane centre at offset d(s) is exact: ((1 - k d)(k (1 - k d) + d'') + d' (k' d + 2 k d')) /
((1 - k d)^2 + d'^2)^1.5.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from bulletdrive.errors import BadInput
from bulletdrive.track.geometry import FORMAT, GRID_STEP_M, VERSION, MarkPiece, Track
from bulletdrive.track.opendrive import (
    Lane,
    Leg,
    OpenDrive,
    RefPiece,
    Road,
    auto_route,
    eval_polys,
    host_side,
    lane_map,
    parse_route,
    parse_xodr,
    parse_xodr_bytes,
    supported_copy,
)
from bulletdrive.track.spec import TrackSpec

MIN_USABLE_WIDTH_M = 2.5  # a lane narrower than this (e.g. tapering out) is not driven in
MAX_JOIN_GAP_M = 0.5  # consecutive roads of a route must meet within this distance


@dataclass
class _Section:
    s0: float
    s1: float
    leg: int
    road: Road
    sign: int
    road_s0: float  # road s at the route s where the leg starts (0 or road length)
    lanes: Any  # opendrive.LaneSection
    host: list[Lane]  # host-side lanes inner -> outer
    opp: list[Lane]
    e_in: list[Lane]
    e_out: list[Lane]
    run: list[Lane]
    slot_lane: list[Lane | None]  # per slot g (0 = rightmost)
    lines: list[tuple[int, Lane | None]]  # (j, lane whose outer edge it is; None = centre), right to left
    s0_leg: float = 0.0  # route s where the leg starts

    def road_s(self, s: np.ndarray) -> np.ndarray:
        """Road s [m] of route s [m] within this section's leg."""
        return self.road_s0 + self.sign * (s - self.s0_leg)


class RoadTrack(Track):
    """An OpenDRIVE route as a track (see the module docstring). Build with :func:`road_from_xodr`."""

    def __init__(self, od: OpenDrive, legs: list[Leg], closed: bool, name: str = "") -> None:
        if not legs:
            raise BadInput(f"{od.source}: empty route")
        for lg in legs:
            if od.roads[lg.road].rule != "RHT":
                raise BadInput(f"{od.source}: road {lg.road} has rule LHT; left-hand traffic is not supported")
        self.od = od
        self.legs = list(legs)
        self.closed = bool(closed)
        self.name = name or Path(od.source).stem
        self.source = {"file": Path(od.source).name, "sha256": od.sha256}
        """The .xodr this route was imported from (file name, SHA-256)."""
        self._leg_s0 = np.concatenate([[0.0], np.cumsum([od.roads[lg.road].length for lg in legs])])
        self.length_m = float(self._leg_s0[-1])
        self._build_pieces()
        self._build_sections()
        self._build_slots()
        self._build_grid()
        self._marks: dict[int, list[MarkPiece]] = {}
        probe = self._probe_s()
        widths = np.concatenate([np.atleast_1d(self.lane_width(g, probe))[np.atleast_1d(self.lane_usable(g, probe))]
                                 for g in range(self.n_lanes)])
        self.lane_width_m = float(np.median(widths)) if len(widths) else 3.5
        self.road_half_width_m = float(np.max(np.abs(np.concatenate(
            [np.asarray(self.host_edges_d(self._grid)[k]) for k in (0, 1)]))))
        self.start = tuple(float(v) for v in (self._grid_xy[0, 0], self._grid_xy[0, 1], self.heading(0.0)))
        lw = [st.width for sec in self._sections for _, ln in sec.lines
              for m in (ln.marks if ln is not None else sec.lanes.lanes[0].marks if 0 in sec.lanes.lanes else [])
              for st in m.stripes]
        line_w = float(np.clip(np.median(lw) if lw else 0.12, 0.05, 0.5))
        edge = 2.0 * (self.road_half_width_m + 1.0)
        self.spec = TrackSpec(seed=0, length_m=min(self.length_m, 100_000.0), lanes=max(1, min(self.n_lanes, 5)),
                              lane_width_m=float(np.clip(self.lane_width_m, 2.0, 6.0)),
                              min_radius_m=max(edge, 1.0 / max(self._kappa_max, 1e-9)), closed=False,
                              line_width_m=min(line_w, 0.25 * float(np.clip(self.lane_width_m, 2.0, 6.0))),
                              name=self.name, shoulder_m=0.0,
                              elevation_m=float(np.ptp(self.elevation(self._grid))),
                              banking_rad=float(np.clip(np.max(np.abs(self.bank(self._grid))), 0, 0.3)))
        self.s_knots = self._grid
        self.kappa_knots = np.asarray(self.curvature(self._grid))

    # ---------------------------------------------------------------- reference line
    def _build_pieces(self) -> None:
        od = self.od
        s0, pieces, sign, local0 = [], [], [], []
        for i, lg in enumerate(self.legs):
            road = od.roads[lg.road]
            geo = [RefPiece(g) for g in road.geometry]
            order = geo if lg.sign > 0 else geo[::-1]
            for p in order:
                start_road = p.g.s if lg.sign > 0 else p.g.s + p.length
                s0.append(self._leg_s0[i] + (start_road if lg.sign > 0 else road.length - start_road))
                pieces.append(p)
                sign.append(lg.sign)
        self._p_s0 = np.array(s0)
        self._pieces = pieces
        self._p_sign = np.array(sign)
        self._p_len = np.array([p.length for p in pieces])
        # heading continuity: each piece's offset (multiple of 2 pi) brings its start near the previous end
        prev = None
        for k, p in enumerate(pieces):
            h_start = float(self._eval_piece(k, np.array([self._p_s0[k]]))[2][0])
            if prev is not None:
                p.hdg_offset += 2 * math.pi * round((prev - h_start) / (2 * math.pi))
                pe = self._eval_piece(k, np.array([self._p_s0[k]]))
                gap = math.hypot(float(pe[0][0]) - prev_xy[0], float(pe[1][0]) - prev_xy[1])
                if gap > MAX_JOIN_GAP_M:
                    raise BadInput(f"{od.source}: route has a {gap:.2f} m gap in the geometry at s={self._p_s0[k]:.1f}"
                                   f" (road {self._road_at(self._p_s0[k] + 1e-6)})")
            end = self._eval_piece(k, np.array([self._p_s0[k] + self._p_len[k]]))
            prev, prev_xy = float(end[2][0]), (float(end[0][0]), float(end[1][0]))
        self._kappa_max = float(max(p.max_abs_curvature() for p in pieces))

    def _road_at(self, s: float) -> str:
        return self.legs[int(np.clip(np.searchsorted(self._leg_s0, s, side="right") - 1, 0, len(self.legs) - 1))].road

    def _eval_piece(self, k: int, s: np.ndarray) -> tuple[np.ndarray, ...]:
        p, sg = self._pieces[k], self._p_sign[k]
        u = s - self._p_s0[k]
        if sg > 0:
            return p.eval(u)
        x, y, h, kap, dk = p.eval(p.length - u)
        return x, y, h + math.pi, -kap, dk

    def _ref(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """x, y, heading, curvature, d curvature/ds of the reference line at route s (already wrapped)."""
        s = np.asarray(s, dtype=float)
        flat = s.ravel()
        idx = np.clip(np.searchsorted(self._p_s0, flat, side="right") - 1, 0, len(self._pieces) - 1)
        out = [np.empty_like(flat) for _ in range(5)]
        for k in np.unique(idx):
            m = idx == k
            vals = self._eval_piece(int(k), flat[m])
            for o, v in zip(out, vals):
                o[m] = v
        return tuple(o.reshape(s.shape) for o in out)

    def _build_grid(self) -> None:
        knots = np.unique(np.concatenate([self._p_s0, [self.length_m],
                                          [sec.s0 for sec in self._sections]]))
        grid = [np.array([0.0])]
        for a, b in zip(knots[:-1], knots[1:]):
            n = max(1, int(math.ceil((b - a) / GRID_STEP_M)))
            grid.append(a + (b - a) * np.arange(1, n + 1) / n)
        self._grid = np.concatenate(grid)
        x, y, _, _, _ = self._ref(np.minimum(self._grid, self.length_m - 1e-9))
        self._grid_xy = np.stack([x, y], axis=1)
        self._tree = cKDTree(self._grid_xy)

    def _probe_s(self) -> np.ndarray:
        return np.linspace(0.0, self.length_m, max(3, int(self.length_m / 10.0)), endpoint=False)

    # ---------------------------------------------------------------- centerline queries
    def heading(self, s: Any) -> float | np.ndarray:
        out = self._ref(self._wrap(s))[2]
        return float(out) if np.ndim(out) == 0 else out

    def curvature(self, s: Any) -> float | np.ndarray:
        out = self._ref(self._wrap(s))[3]
        return float(out) if np.ndim(out) == 0 else out

    def _leg_eval(self, polys_of: str, s: np.ndarray, deriv: int = 0) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        flat = s.ravel()
        li = np.clip(np.searchsorted(self._leg_s0, flat, side="right") - 1, 0, len(self.legs) - 1)
        out = np.zeros_like(flat)
        for i in np.unique(li):
            m = li == i
            lg = self.legs[int(i)]
            road = self.od.roads[lg.road]
            u = flat[m] - self._leg_s0[i]
            rs = u if lg.sign > 0 else road.length - u
            v = eval_polys(getattr(road, polys_of), rs, deriv)
            if polys_of == "superelevation":
                v = v * lg.sign
            out[m] = v * (lg.sign ** deriv)
        return out.reshape(s.shape)

    def elevation(self, s: Any) -> float | np.ndarray:
        out = self._leg_eval("elevation", self._wrap(s))
        return float(out) if np.ndim(out) == 0 else out

    def bank(self, s: Any) -> float | np.ndarray:
        """Road roll at s [rad] (> 0: left edge higher): the file's superelevation (sign flipped on roads driven
        against their s)."""
        out = self._leg_eval("superelevation", self._wrap(s))
        return float(out) if np.ndim(out) == 0 else out

    def pose(self, s: Any, d: Any = 0.0) -> np.ndarray:
        s, d = np.broadcast_arrays(self._wrap(s), np.asarray(d, dtype=float))
        x, y, th, _, _ = self._ref(s)
        z = np.asarray(self.elevation(s)) + d * np.tan(np.asarray(self.bank(s)))
        return np.stack([x - d * np.sin(th), y + d * np.cos(th), np.broadcast_to(z, x.shape), th], axis=-1)

    def closure_error_m(self) -> float:
        end = self._ref(np.array([self.length_m]))
        return float(math.hypot(float(end[0][0]) - self.start[0], float(end[1][0]) - self.start[1]))

    def heading_closure_error_rad(self) -> float:
        end = float(self._ref(np.array([self.length_m]))[2][0])
        return float(end - self.start[2] - 2 * math.pi * round((end - self.start[2]) / (2 * math.pi)))

    @property
    def has_relief(self) -> bool:
        return bool(any(r.elevation and any(p.b or p.c or p.d or p.a for p in r.elevation)
                        or any(p.a or p.b or p.c or p.d for p in r.superelevation)
                        for r in (self.od.roads[lg.road] for lg in self.legs)))

    # ---------------------------------------------------------------- lane sections and slots
    def _build_sections(self) -> None:
        secs: list[_Section] = []
        for i, lg in enumerate(self.legs):
            road = self.od.roads[lg.road]
            hs = host_side(road, lg.sign)
            order = road.sections if lg.sign > 0 else road.sections[::-1]
            for ls in order:
                a, b = (ls.s, ls.s_end) if lg.sign > 0 else (road.length - ls.s_end, road.length - ls.s)
                host = ls.side(hs)
                drv = [k for k, ln in enumerate(host) if ln.drivable]
                lo, hi = (drv[0], drv[-1] + 1) if drv else (0, 0)
                sec = _Section(self._leg_s0[i] + a, self._leg_s0[i] + b, i, road, lg.sign,
                               0.0 if lg.sign > 0 else road.length, ls, host, ls.side(-hs), host[:lo], host[hi:],
                               host[lo:hi], [], [], float(self._leg_s0[i]))
                secs.append(sec)
        self._sections = secs
        self._sec_s0 = np.array([x.s0 for x in secs])

    def _next_lane_map(self, a: _Section, b: _Section) -> dict[int, int]:
        if a.leg == b.leg:
            out = {}
            for ln in a.lanes.lanes.values():
                nxt = ln.successor if a.sign > 0 else ln.predecessor
                if ln.id != 0:
                    out[ln.id] = nxt if nxt is not None else ln.id
            return out
        m = lane_map(self.od, self.legs[a.leg], self.legs[b.leg])
        for ln in a.host:
            m.setdefault(ln.id, ln.id)
        return m

    def _build_slots(self) -> None:
        """Join the drivable lanes of consecutive sections into chains (lane links), order the chains right
        to left and layer them into slots, then list every section's lines by index."""
        secs = self._sections
        chain_of, first_seen, parent = self._lane_chains()
        roots = sorted({_root(parent, c) for c in range(len(parent))})
        # order constraints: in each section, inner (index 0 of run) lies left of outer
        left_of: dict[int, set[int]] = {r: set() for r in roots}
        indeg = {r: 0 for r in roots}
        for i, sec in enumerate(secs):
            ch = [_root(parent, chain_of[i][ln.id]) for ln in sec.run]
            for inner, outer in zip(ch, ch[1:]):  # outer is right of inner
                if inner != outer and inner not in left_of[outer]:
                    left_of[outer].add(inner)
                    indeg[inner] += 1
        slot = _layer_slots(_order_chains(roots, left_of, indeg, first_seen), left_of)
        self.n_lanes = max(1, max(slot.values(), default=0) + 1)
        for i, sec in enumerate(secs):
            sec.slot_lane = [None] * self.n_lanes
            for ln in sec.run:
                g = slot[_root(parent, chain_of[i][ln.id])]
                if sec.slot_lane[g] is None:
                    sec.slot_lane[g] = ln
            sec.lines = _section_lines(sec, self.n_lanes)
        self._line_ids = sorted({j for sec in secs for j, _ in sec.lines})

    def _lane_chains(self) -> tuple[list[dict[int, int]], list[tuple[int, int]], list[int]]:
        """(per section {lane id: chain}, (section, position) where each chain was first seen, the chains'
        union-find parents): a lane continues the chain of the previous section's lane that links to it (a
        closed track's chains are joined across s = 0)."""
        secs = self._sections
        parent: list[int] = []
        chain_of: list[dict[int, int]] = []
        first_seen: list[tuple[int, int]] = []
        for i, sec in enumerate(secs):
            cur: dict[int, int] = {}
            taken: set[int] = set()
            if i > 0:
                m = self._next_lane_map(secs[i - 1], sec)
                inv: dict[int, int] = {}
                for f, t in m.items():
                    if f in chain_of[i - 1] and t not in inv:
                        inv[t] = f
                for ln in sec.run:
                    f = inv.get(ln.id)
                    if f is not None and chain_of[i - 1][f] not in taken:
                        cur[ln.id] = chain_of[i - 1][f]
                        taken.add(cur[ln.id])
            for pos, ln in enumerate(sec.run):
                if ln.id not in cur:
                    parent.append(len(parent))
                    first_seen.append((i, pos))
                    cur[ln.id] = len(parent) - 1
            chain_of.append(cur)
        if self.closed and len(secs) > 1:  # join the chains across s = 0
            m = self._next_lane_map(secs[-1], secs[0])
            for f, t in m.items():
                if f in chain_of[-1] and t in chain_of[0]:
                    a, b = _root(parent, chain_of[-1][f]), _root(parent, chain_of[0][t])
                    if a != b:
                        parent[max(a, b)] = min(a, b)
        return chain_of, first_seen, parent

    def _sec_index(self, s: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self._sec_s0, s, side="right") - 1, 0, len(self._sections) - 1)

    def _cross(self, s: Any, deriv: int = 0) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """Lateral offsets (or their ``deriv``-th s-derivative) of every line at route s: (s, {j: array}),
        NaN where line j does not exist."""
        s = np.atleast_1d(self._wrap(s)).astype(float)
        out: dict[int, np.ndarray] = {j: np.full(s.shape, np.nan) for j in self._line_ids}
        si = self._sec_index(s)
        for i in np.unique(si):
            sec = self._sections[int(i)]
            m = si == i
            rs = sec.road_s(s[m])
            f = sec.sign ** deriv
            dc = sec.sign * f * eval_polys(sec.road.lane_offset, rs, deriv)
            ds_sec = rs - sec.lanes.s
            hs = -1.0  # host side is the route's right (RHT)

            def width(ln: Lane) -> np.ndarray:
                return f * eval_polys(ln.widths, ds_sec, deriv)

            # host side, inner -> outer
            b = dc.copy()
            for ln in sec.e_in:
                b = b + hs * width(ln)
            # slots from the innermost (n-1) to 0
            edges = {}
            for g in range(self.n_lanes - 1, -1, -1):
                ln = sec.slot_lane[g]
                if ln is not None:
                    b = b + hs * width(ln)
                edges[g] = b.copy()
            for ln in sec.e_out:
                b = b + hs * width(ln)
                edges[("out", ln.id)] = b.copy()  # type: ignore[index]
            # opposite side
            ob = dc.copy()
            oedges = []
            for ln in sec.opp:
                ob = ob - hs * width(ln)
                oedges.append(ob.copy())
            # assign to line ids
            n, k1 = self.n_lanes, len(sec.e_in)
            for j, ln in sec.lines:
                if 0 <= j < n:
                    v = edges[j]
                elif j < 0:
                    v = edges[("out", ln.id)]  # type: ignore[index,union-attr]
                elif j < n + k1:  # outer edges of the inner extras: line n = outermost one
                    k = j - n  # 0 = outermost inner extra
                    idx = k1 - 1 - k
                    v = dc + hs * sum((width(x) for x in sec.e_in[: idx + 1]), np.zeros_like(dc))
                elif j == n + k1:
                    v = dc
                else:
                    v = oedges[j - n - k1 - 1]
                out[j][m] = v
        return s, out

    # ---------------------------------------------------------------- lane queries (general interface)
    @property
    def line_ids(self) -> list[int]:
        return list(self._line_ids)

    @property
    def default_lane(self) -> int:
        """The usable lane over most of the route, preferring the rightmost but one (a multi-lane highway's
        middle) ... deterministic: the slot usable at the most probe points, ties to the lower index."""
        s = self._probe_s()
        counts = [int(np.sum(self.lane_usable(g, s))) for g in range(self.n_lanes)]
        best = max(counts)
        cands = [g for g, c in enumerate(counts) if c == best]
        return cands[len(cands) // 2]

    def line_d(self, j: int, s: Any = 0.0) -> float | np.ndarray:
        return self.line_d_at(j, s)

    def line_d_at(self, j: int, s: Any = 0.0, deriv: int = 0) -> float | np.ndarray:
        if j not in self._line_ids:
            raise ValueError(f"line {j} not on this road (lines {self._line_ids[0]}..{self._line_ids[-1]})")
        shape = np.shape(s)
        _, out = self._cross(s, deriv)
        v = out[j].reshape(shape)
        return float(v) if v.ndim == 0 else v

    def lane_center_d(self, lane: int, s: Any = 0.0) -> float | np.ndarray:
        return self.lane_d(lane, s)

    def lane_d(self, lane: int, s: Any = 0.0, deriv: int = 0) -> float | np.ndarray:
        if not 0 <= lane < self.n_lanes:
            raise ValueError(f"lane {lane} out of range 0..{self.n_lanes - 1}")
        shape = np.shape(s)
        _, out = self._cross(s, deriv)
        v = (0.5 * (out[lane] + out[lane + 1])).reshape(shape)
        return float(v) if v.ndim == 0 else v

    def lane_width(self, lane: int, s: Any = 0.0) -> float | np.ndarray:
        if not 0 <= lane < self.n_lanes:
            raise ValueError(f"lane {lane} out of range 0..{self.n_lanes - 1}")
        shape = np.shape(s)
        _, out = self._cross(s)
        v = (out[lane + 1] - out[lane]).reshape(shape)
        return float(v) if v.ndim == 0 else v

    def lane_curvature(self, lane: int, s: Any) -> float | np.ndarray:
        """Exact curvature of the lane centre curve d(s) [1/m] (module docstring)."""
        shape = np.shape(s)
        sw = np.atleast_1d(self._wrap(s))
        _, _, _, k, dk = self._ref(sw)
        _, c0 = self._cross(sw, 0)
        _, c1 = self._cross(sw, 1)
        _, c2 = self._cross(sw, 2)
        d = 0.5 * (c0[lane] + c0[lane + 1])
        d1 = 0.5 * (c1[lane] + c1[lane + 1])
        d2 = 0.5 * (c2[lane] + c2[lane + 1])
        q = 1.0 - k * d
        out = (q * (k * q + d2) + d1 * (dk * d + 2 * k * d1)) / (q * q + d1 * d1) ** 1.5
        out = out.reshape(shape)
        return float(out) if out.ndim == 0 else out

    def curvature_at(self, s: Any, d: Any) -> float | np.ndarray:
        """Curvature of the curve at constant offset d [1/m] (a lane centre: use :meth:`lane_curvature`)."""
        k = np.asarray(self.curvature(s))
        out = k / (1.0 - k * np.asarray(d, dtype=float))
        return float(out) if out.ndim == 0 else out

    def lane_usable(self, lane: int, s: Any) -> bool | np.ndarray:
        if not 0 <= lane < self.n_lanes:
            out = np.zeros(np.shape(s), bool)
            return bool(out) if out.ndim == 0 else out
        shape = np.shape(s)
        sw = np.atleast_1d(self._wrap(s))
        si = self._sec_index(sw)
        drv = np.array([sec.slot_lane[lane] is not None and sec.slot_lane[lane].drivable for sec in self._sections])
        w = np.atleast_1d(self.lane_width(lane, sw))
        out = (drv[si] & (w >= MIN_USABLE_WIDTH_M)).reshape(shape)
        return bool(out) if out.ndim == 0 else out

    def lane_at(self, s: Any, d: Any) -> int | np.ndarray:
        """Host lane containing offset d at s (-1 off the host's lanes; a lane of zero width holds nothing)."""
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        flat_s, flat_d = np.atleast_1d(s).ravel(), np.atleast_1d(d).ravel()
        _, c = self._cross(flat_s)
        out = np.full(flat_s.shape, -1)
        for g in range(self.n_lanes):
            inside = (flat_d >= c[g]) & (flat_d < c[g + 1]) & (c[g + 1] - c[g] > 1e-6)
            out[inside] = g
        out = out.reshape(np.shape(s))
        return int(out) if out.ndim == 0 else out

    def host_lines_d(self, s: Any) -> np.ndarray:
        _, c = self._cross(np.atleast_1d(np.asarray(s, dtype=float)))
        return np.stack([c[j] for j in range(self.n_lanes + 1)], axis=1)

    def lane_end_distance(self, lane: int, s: float, horizon_m: float, step_m: float = 5.0) -> float:
        if not 0 <= lane < self.n_lanes:
            return 0.0
        u = np.arange(0.0, horizon_m + 1e-9, step_m)
        sq = s + u
        if not self.closed:
            keep = sq <= self.length_m
            u, sq = u[keep], sq[keep]
        ok = np.atleast_1d(self.lane_usable(lane, sq))
        bad = np.flatnonzero(~ok)
        return float(u[bad[0]]) if bad.size else math.inf

    @property
    def n_opposite(self) -> int:
        return max((sum(1 for ln in sec.opp if ln.drivable) for sec in self._sections), default=0)

    def opposite_lane_d(self, k: int, s: Any) -> float | np.ndarray:
        """Centre of the k-th driving lane (counted from the centre line) of the opposite carriageway [m]."""
        shape = np.shape(s)
        sw = np.atleast_1d(self._wrap(s)).astype(float)
        _, c = self._cross(sw)
        out = np.full(sw.shape, np.nan)
        si = self._sec_index(sw)
        n = self.n_lanes
        for i in np.unique(si):
            sec = self._sections[int(i)]
            drv = [q for q, ln in enumerate(sec.opp) if ln.drivable]
            if k >= len(drv):
                continue
            q = drv[k]
            j_centre = n + len(sec.e_in)
            inner, outer = (j_centre if q == 0 else j_centre + q), j_centre + 1 + q
            m = si == i
            out[m] = 0.5 * (c[inner][m] + c[outer][m])
        out = out.reshape(shape)
        return float(out) if out.ndim == 0 else out

    def host_edges_d(self, s: Any = 0.0) -> tuple[Any, Any]:
        return self.line_d_at(0, s), self.line_d_at(self.n_lanes, s)

    def present_lanes(self, s: float) -> list[int]:
        _, c = self._cross(np.array([s]))
        return [g for g in range(self.n_lanes) if float(c[g + 1][0] - c[g][0]) > 1e-6]

    def is_dashed(self, j: int) -> bool:
        return any(p.type != "solid" for p in self.mark_pieces(j))

    def dash_intervals(self, j: int, s0: float = 0.0, s1: float | None = None) -> list[tuple[float, float]]:
        s1 = self.length_m if s1 is None else s1
        out = sorted({(max(p.s0, s0), min(p.s1, s1)) for p in self.mark_pieces(j) if p.s1 > s0 and p.s0 < s1})
        return [(float(a), float(b)) for a, b in out]

    # ---------------------------------------------------------------- marks
    def mark_pieces(self, j: int) -> list[MarkPiece]:
        """Painted stripes of line j along the route, from the roadMark records of the lanes it bounds."""
        if j in self._marks:
            return self._marks[j]
        out: list[MarkPiece] = []
        for sec in self._sections:
            for jj, ln in sec.lines:
                if jj != j:
                    continue
                if ln is None:
                    src = sec.lanes.lanes.get(0)
                    if src is None:
                        break
                else:
                    src = ln
                out += self._section_marks(sec, src)
                break
        self._marks[j] = out
        return out

    def _section_marks(self, sec: _Section, lane: Lane) -> list[MarkPiece]:
        out: list[MarkPiece] = []
        base = sec.lanes.s
        recs = lane.marks
        for k, m in enumerate(recs):
            a = base + m.s_offset
            b = base + recs[k + 1].s_offset if k + 1 < len(recs) else sec.lanes.s_end
            b = min(b, sec.lanes.s_end)
            if b <= a:
                continue
            for st in m.stripes:
                if st.dash > 0 and st.gap > 0:
                    period = st.dash + st.gap
                    start = a + st.s_offset
                    n = int(math.ceil((b - start) / period)) + 1
                    iv = [(start + q * period, min(start + q * period + st.dash, b)) for q in range(n)]
                    iv = [(x, y) for x, y in iv if y > x and x < b]
                else:
                    iv = [(a, b)]
                for x, y in iv:
                    ra, rb = self._route_s(sec, x), self._route_s(sec, y)
                    if ra > rb:
                        ra, rb = rb, ra
                    out.append(MarkPiece(float(ra), float(rb), float(sec.sign * st.t_offset), float(st.width),
                                         m.colour, m.type))
        return out

    def _route_s(self, sec: _Section, road_s: float) -> float:
        leg_s0 = self._leg_s0[sec.leg]
        return float(leg_s0 + (road_s if sec.sign > 0 else sec.road.length - road_s))

    def mark_type(self, j: int, s: float) -> str:
        """Mark type of the record that covers s on line j ("none" where no record paints)."""
        si = int(self._sec_index(np.array([float(self._wrap(s))]))[0])
        sec = self._sections[si]
        for jj, ln in sec.lines:
            if jj == j:
                src = ln if ln is not None else sec.lanes.lanes.get(0)
                if src is None or not src.marks:
                    return "none"
                rs = float(sec.road_s(np.array(float(s)))) - sec.lanes.s
                offs = [m.s_offset for m in src.marks]
                k = int(np.clip(np.searchsorted(offs, rs, side="right") - 1, 0, len(offs) - 1))
                return src.marks[k].type if rs >= offs[0] - 1e-9 else "none"
        return "none"

    def surface_sections(self) -> list[tuple[float, float, Any]]:
        out = []
        for i, sec in enumerate(self._sections):
            js = [j for j, _ in sec.lines]

            def cols(s: np.ndarray, js: list[int] = js) -> np.ndarray:
                _, c = self._cross(s)
                arr = np.stack([c[j] for j in js], axis=1)
                return np.sort(arr, axis=1)

            out.append((sec.s0, sec.s1, cols))
        return out

    # ---------------------------------------------------------------- I/O
    def to_json(self) -> dict[str, Any]:
        root = ET.Element("OpenDRIVE")
        used = {lg.road for lg in self.legs}
        for lg in self.legs:
            el = self.od.roads[lg.road].element
            if el is not None and lg.road in used:
                root.append(supported_copy(el))
                used.discard(lg.road)
        names = {lg.road for lg in self.legs}
        for jid, jel in sorted(self.od.junction_elements.items()):
            keep = [c for c in jel.findall("connection") if c.get("incomingRoad") in names
                    and c.get("connectingRoad") in names]
            if keep:
                j = ET.SubElement(root, "junction", dict(jel.attrib))
                for c in keep:
                    j.append(c)
        return {
            "format": FORMAT,
            "version": VERSION,
            "kind": "opendrive",
            "name": self.name,
            "closed": self.closed,
            "length_m": self.length_m,
            "route": [{"road": lg.road, "sign": lg.sign} for lg in self.legs],
            "source": dict(self.source),
            "xodr": ET.tostring(root, encoding="unicode"),
            "spec": self.spec.to_dict(),
        }

    @classmethod
    def from_json(cls, data: Any, where: str = "track.json") -> RoadTrack:
        try:
            text, route = data["xodr"], data["route"]
            legs = [Leg(str(r["road"]), int(r["sign"])) for r in route]
            closed, name, length = bool(data["closed"]), str(data["name"]), float(data["length_m"])
        except (KeyError, TypeError, ValueError) as e:
            raise BadInput(f"{where}: an opendrive track needs xodr, route [{{road, sign}}], closed, name, "
                           f"length_m ({e})") from None
        od = parse_xodr_bytes(text.encode("utf-8"), where)
        for lg in legs:
            if lg.road not in od.roads or lg.sign not in (1, -1):
                raise BadInput(f"{where}: route road {lg.road!r} (sign {lg.sign}) is not in its xodr")
        track = cls(od, legs, closed, name)
        src = data.get("source")
        if isinstance(src, dict) and {"file", "sha256"} <= set(src):
            track.source = {"file": str(src["file"]), "sha256": str(src["sha256"])}
        if abs(track.length_m - length) > 1e-6:
            raise BadInput(f"{where}: length_m {length} does not match the route ({track.length_m})")
        return track

    def __repr__(self) -> str:
        return (f"RoadTrack({self.name!r}, length={self.length_m:.1f} m, roads={len(self.legs)}, "
                f"lanes={self.n_lanes}, closed={self.closed}, max|kappa|={self._kappa_max:.5f} 1/m)")


def road_from_xodr(path: str | Path, route: str | list[str] | None = None, auto: bool = True,
                   min_radius_m: float = 50.0, name: str = "") -> RoadTrack:
    """Import ``path`` (.xodr) as a track: the explicit ``route`` (road ids) or the --auto route."""
    od = parse_xodr(path)
    if route is not None:
        legs, closed = parse_route(od, route)
    else:
        legs, closed = auto_route(od, min_radius_m)
    return RoadTrack(od, legs, closed, name or Path(path).stem)


def _root(parent: list[int], c: int) -> int:
    """The root of chain ``c`` in the union-find ``parent`` (paths halved on the way)."""
    while parent[c] != c:
        parent[c] = parent[parent[c]]
        c = parent[c]
    return c


def _order_chains(roots: list[int], left_of: dict[int, set[int]], indeg: dict[int, int],
                  first_seen: list[tuple[int, int]]) -> list[int]:
    """The chains right to left (a topological order of ``left_of``, ties by first sight; ``indeg`` is used
    up); inconsistent orders (should not happen) fall back to first sight."""
    order: list[int] = []
    ready = sorted([r for r in roots if indeg[r] == 0], key=lambda r: first_seen[r])
    while ready:
        r = ready.pop(0)
        order.append(r)
        for q in sorted(left_of[r], key=lambda q: first_seen[q]):
            indeg[q] -= 1
            if indeg[q] == 0:
                ready.append(q)
        ready.sort(key=lambda q: first_seen[q])
    if len(order) < len(roots):
        order += sorted(set(roots) - set(order), key=lambda r: first_seen[r])
    return order


def _layer_slots(order: list[int], left_of: dict[int, set[int]]) -> dict[int, int]:
    """Longest-path layering: a chain sits just left of the highest chain it must be left of, so chains that
    never share a section (a lane ending before a junction, another starting after it) share a slot."""
    right_of: dict[int, set[int]] = {r: set() for r in left_of}
    for outer, inners in left_of.items():
        for inner in inners:
            right_of[inner].add(outer)
    slot: dict[int, int] = {}
    for r in order:
        slot[r] = max((slot[q] + 1 for q in right_of[r] if q in slot), default=0)
    return slot


def _section_lines(sec: _Section, n: int) -> list[tuple[int, Lane | None]]:
    """(line index, the lane whose outer edge it is) of a section with ``n`` slots: the right non-driving
    lanes (negative indices, outermost first), the slots, the left host lanes, the centre line, the opposite
    side's lanes."""
    lines: list[tuple[int, Lane | None]] = []
    for k, ln in enumerate(reversed(sec.e_out)):  # outermost first
        lines.append((-(len(sec.e_out) - k), ln))
    for g in range(n):
        lines.append((g, sec.slot_lane[g]))
    k1 = len(sec.e_in)
    for k, ln in enumerate(reversed(sec.e_in)):
        lines.append((n + k, ln))
    lines.append((n + k1, None))  # the centre line
    for k, ln in enumerate(sec.opp):
        lines.append((n + k1 + 1 + k, ln))
    return lines
