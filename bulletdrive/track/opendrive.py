"""ASAM OpenDRIVE (.xodr) import: parse the road subset bulletdrive drives on and chain roads into a route.

Supported (everything else is reported once and ignored): ``planView`` geometry ``line``, ``arc``, ``spiral``
(clothoid, closed form with :func:`scipy.special.fresnel`), ``poly3`` and ``paramPoly3`` (``pRange`` arcLength
or normalized); ``elevationProfile``, ``lateralProfile/superelevation``; ``lanes/laneOffset``; lane sections
with their lanes (``type``, ``width`` polynomials, ``roadMark`` records with optional explicit ``type/line``
stripes, lane ``link``); road ``link`` (predecessor/successor road or junction, contact point) and
``junction/connection`` with its ``laneLink`` records; the road ``rule`` (RHT/LHT).

No well-kept Python parser covers this subset: ``pyopendrive`` is not on PyPI (``pip download pyopendrive``
finds no distribution) and the converters that are (opendrive2lanelet, ...) discretise the reference line into
polylines, which loses the exact curvature. So this is the standard library's XML parser plus numpy/scipy.

A *route* is a list of (road id, direction): +1 drives a road along its s, -1 against it. Consecutive roads
must be linked (road link, or a junction connection to/from a connecting road). :func:`auto_route` finds by a
deterministic bounded depth-first search the longest chain of roads with driving lanes in the host's direction
whose reference line is nowhere tighter than a minimum radius, without repeating a road; closed routes (the
last road links back to the first) rank before open ones.
"""
from __future__ import annotations

import hashlib
import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import fresnel

from bulletdrive.errors import BadInput
from bulletdrive.track.geometry import BOTTS_DOT_M, BOTTS_SPACING_M

log = logging.getLogger(__name__)

#: Lane types a vehicle may drive in.
DRIVABLE_TYPES = frozenset({"driving", "entry", "exit", "onramp", "offramp", "connectingramp", "bidirectional"})
#: Mark types understood (anything else is painted as nothing, reported once).
MARK_TYPES = frozenset({"none", "solid", "broken", "solid solid", "solid broken", "broken solid", "broken broken",
                        "curb", "botts dots", "grass", "edge"})
DEFAULT_DASH_M, DEFAULT_GAP_M = 3.0, 9.0  # a "broken" mark without explicit <type><line> stripes
DEFAULT_MARK_WIDTH_M = 0.12
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
# elements we read (children of road / lanes / lane ...); other children are reported as ignored
_ROAD_CHILDREN = {"link", "planView", "elevationProfile", "lateralProfile", "lanes", "type"}
_LANE_CHILDREN = {"link", "width", "roadMark"}
_TOP_CHILDREN = {"header", "road", "junction"}
_REPORTED: set[str] = set()


def supported_copy(road_el: ET.Element) -> ET.Element:
    """A copy of a <road> element without the children this importer ignores (kept in track.json)."""
    import copy

    el = copy.deepcopy(road_el)
    for c in list(el):
        if c.tag not in _ROAD_CHILDREN:
            el.remove(c)
    for lane in el.iter("lane"):
        for c in list(lane):
            if c.tag not in _LANE_CHILDREN:
                lane.remove(c)
    return el


# ------------------------------------------------------------------ data
@dataclass(frozen=True)
class Poly:
    """Cubic a + b ds + c ds^2 + d ds^3 valid from ``s`` [m] (ds = s' - s)."""

    s: float
    a: float
    b: float
    c: float
    d: float


class PolySet:
    """Piecewise cubic: records sorted by s, each valid from its s to the next one's."""

    def __init__(self, polys: list[Poly]) -> None:
        self.polys = sorted(polys, key=lambda p: p.s)
        self.starts = np.array([p.s for p in self.polys])
        self.co = np.array([[p.a, p.b, p.c, p.d] for p in self.polys]).reshape(-1, 4)
        self.const = (len(self.polys) == 1 and not (self.co[0, 1] or self.co[0, 2] or self.co[0, 3]))

    def __iter__(self):  # noqa: ANN204
        return iter(self.polys)

    def __len__(self) -> int:
        return len(self.polys)

    def __call__(self, s: np.ndarray, deriv: int = 0) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        if not self.polys:
            return np.zeros_like(s)
        if self.const:
            return np.full_like(s, self.co[0, 0] if deriv == 0 else 0.0)
        i = np.clip(np.searchsorted(self.starts, s, side="right") - 1, 0, len(self.polys) - 1)
        co = self.co[i]
        u = s - self.starts[i]
        a, b, c, d = co[..., 0], co[..., 1], co[..., 2], co[..., 3]
        if deriv == 0:
            return a + u * (b + u * (c + u * d))
        if deriv == 1:
            return b + u * (2 * c + 3 * d * u)
        return 2 * c + 6 * d * u


def eval_polys(polys: PolySet | list[Poly], s: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Piecewise cubic at s [m]; ``deriv`` 0, 1 or 2 gives value or derivatives."""
    if not isinstance(polys, PolySet):
        polys = PolySet(list(polys))
    return polys(s, deriv)


@dataclass(frozen=True)
class Stripe:
    """One painted stripe of a road mark: lateral offset from the boundary (road t direction, left positive)
    [m], width [m], dash and gap [m] (gap 0: continuous), start offset of the dash pattern [m]."""

    t_offset: float
    width: float
    dash: float
    gap: float
    s_offset: float = 0.0


@dataclass(frozen=True)
class RoadMark:
    """A roadMark record of one lane boundary, from ``s_offset`` within its lane section [m]."""

    s_offset: float
    type: str
    colour: str  # "white" or "yellow"
    stripes: tuple[Stripe, ...]


@dataclass
class Lane:
    id: int
    type: str
    widths: PolySet
    marks: list[RoadMark]
    predecessor: int | None = None
    successor: int | None = None

    @property
    def drivable(self) -> bool:
        return self.type.lower() in DRIVABLE_TYPES


@dataclass
class LaneSection:
    s: float
    lanes: dict[int, Lane]  # by id, centre lane 0 included (marks only)
    s_end: float = 0.0

    def side(self, sign: int) -> list[Lane]:
        """Lanes on one side, inner to outer (sign +1: left, ids 1, 2, ...; -1: right, ids -1, -2, ...)."""
        ids = sorted((i for i in self.lanes if i * sign > 0), key=abs)
        return [self.lanes[i] for i in ids]


@dataclass(frozen=True)
class Link:
    element_type: str  # "road" or "junction"
    element_id: str
    contact: str  # "start" / "end" ("" for junctions)


@dataclass(frozen=True)
class Geometry:
    """One planView record; ``kind`` line/arc/spiral/poly3/paramPoly3 with its parameters."""

    s: float
    x: float
    y: float
    hdg: float
    length: float
    kind: str
    params: tuple[float, ...] = ()
    normalized: bool = False


@dataclass
class Road:
    id: str
    length: float
    junction: str
    rule: str
    geometry: list[Geometry]
    elevation: PolySet
    superelevation: PolySet
    lane_offset: PolySet
    sections: list[LaneSection]
    predecessor: Link | None
    successor: Link | None
    element: ET.Element | None = field(default=None, repr=False)

    def section_index(self, s: np.ndarray) -> np.ndarray:
        starts = np.array([sec.s for sec in self.sections])
        return np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.sections) - 1)


@dataclass(frozen=True)
class Connection:
    incoming: str
    connecting: str
    contact: str
    lane_links: tuple[tuple[int, int], ...]


@dataclass
class OpenDrive:
    """A parsed file: roads by id, junction connections by junction id, what was ignored."""

    roads: dict[str, Road]
    junctions: dict[str, list[Connection]]
    ignored: list[str]
    source: str
    sha256: str
    junction_elements: dict[str, ET.Element] = field(default_factory=dict, repr=False)


# ------------------------------------------------------------------ parsing
class _Ctx:
    def __init__(self, where: str) -> None:
        self.where = where
        self.ignored: dict[str, None] = {}

    def ignore(self, what: str) -> None:
        self.ignored.setdefault(what, None)

    def num(self, el: ET.Element, key: str, what: str, default: float | None = None) -> float:
        v = el.get(key)
        if v is None:
            if default is not None:
                return default
            raise BadInput(f"{self.where}: <{what}> has no attribute {key!r}")
        try:
            x = float(v)
        except ValueError:
            raise BadInput(f"{self.where}: <{what}> attribute {key}={v!r} is not a number") from None
        if not math.isfinite(x):
            raise BadInput(f"{self.where}: <{what}> attribute {key}={v!r} is not finite")
        return x

    def poly(self, el: ET.Element, what: str, s_key: str = "s") -> Poly:
        return Poly(self.num(el, s_key, what, 0.0), *(self.num(el, k, what, 0.0) for k in "abcd"))


def _link(el: ET.Element | None, tag: str) -> Link | None:
    if el is None:
        return None
    x = el.find(tag)
    if x is None or x.get("elementId") is None:
        return None
    return Link(x.get("elementType", "road"), x.get("elementId", ""), x.get("contactPoint", ""))


def _parse_mark(ctx: _Ctx, el: ET.Element, what: str, inner: int) -> RoadMark:
    """``inner``: road-t direction towards the road centre (+1 right lanes and centre lane, -1 left lanes)."""
    typ = " ".join(el.get("type", "none").lower().split())
    if typ not in MARK_TYPES:
        ctx.ignore(f"roadMark type {typ!r} (painted as none)")
        typ = "none"
    colour = el.get("color", "standard").lower()
    if colour not in ("standard", "white", "yellow"):
        ctx.ignore(f"roadMark color {colour!r} (painted white)")
    colour = "yellow" if colour == "yellow" else "white"
    width = ctx.num(el, "width", what, DEFAULT_MARK_WIDTH_M) or DEFAULT_MARK_WIDTH_M
    s_off = ctx.num(el, "sOffset", what, 0.0)
    stripes: list[Stripe] = []
    if typ in ("none", "curb", "grass", "edge"):  # no paint
        return RoadMark(s_off, typ, colour, ())
    tdef = el.find("type")
    if tdef is not None and tdef.findall("line"):
        for ln in tdef.findall("line"):
            w = ctx.num(ln, "width", what + "/type/line", width) or width
            dash = ctx.num(ln, "length", what + "/type/line", 0.0)
            gap = ctx.num(ln, "space", what + "/type/line", 0.0)
            if dash < 0 or gap < 0:
                raise BadInput(f"{ctx.where}: <{what}/type/line> has a negative length or space")
            if dash == 0 or gap == 0:
                dash, gap = 0.0, 0.0
            stripes.append(Stripe(ctx.num(ln, "tOffset", what, 0.0), w, dash, gap,
                                  ctx.num(ln, "sOffset", what, 0.0)))
        return RoadMark(s_off, typ, colour, tuple(stripes))
    if typ == "botts dots":  # raised markers: a row of square dots (track.geometry: size, spacing)
        return RoadMark(s_off, typ, colour, (Stripe(0.0, BOTTS_DOT_M, BOTTS_DOT_M,
                                                    BOTTS_SPACING_M - BOTTS_DOT_M),))
    kinds = typ.split()
    if len(kinds) == 1:
        offs = [0.0]
    else:  # two stripes, a stripe width apart; the first is the inner (centre lane: the left) one
        offs = [inner * width, -inner * width]
    for k, o in zip(kinds, offs):
        dash, gap = (DEFAULT_DASH_M, DEFAULT_GAP_M) if k == "broken" else (0.0, 0.0)
        stripes.append(Stripe(o, width, dash, gap))
    return RoadMark(s_off, typ, colour, tuple(stripes))


def _parse_geometry(ctx: _Ctx, g: ET.Element, rid: str) -> Geometry:
    what = f"road {rid} planView/geometry"
    s, x, y, hdg, length = (ctx.num(g, k, what) for k in ("s", "x", "y", "hdg", "length"))
    if length <= 0:
        raise BadInput(f"{ctx.where}: road {rid} <geometry s={s:g}> has a non-positive length {length:g}")
    kids = [c for c in g if isinstance(c.tag, str)]
    if len(kids) != 1:
        raise BadInput(f"{ctx.where}: road {rid} <geometry s={s:g}> must hold exactly one of line/arc/spiral/"
                       f"poly3/paramPoly3")
    k = kids[0]
    w = f"{what}/{k.tag}"
    if k.tag == "line":
        return Geometry(s, x, y, hdg, length, "line")
    if k.tag == "arc":
        return Geometry(s, x, y, hdg, length, "arc", (ctx.num(k, "curvature", w),))
    if k.tag == "spiral":
        return Geometry(s, x, y, hdg, length, "spiral", (ctx.num(k, "curvStart", w), ctx.num(k, "curvEnd", w)))
    if k.tag == "poly3":
        return Geometry(s, x, y, hdg, length, "poly3", tuple(ctx.num(k, c, w) for c in "abcd"))
    if k.tag == "paramPoly3":
        pr = k.get("pRange", "normalized")
        if pr not in ("normalized", "arcLength"):
            raise BadInput(f"{ctx.where}: road {rid} <paramPoly3 pRange={pr!r}>: expected arcLength or normalized")
        keys = ("aU", "bU", "cU", "dU", "aV", "bV", "cV", "dV")
        return Geometry(s, x, y, hdg, length, "paramPoly3", tuple(ctx.num(k, c, w) for c in keys),
                        normalized=pr == "normalized")
    raise BadInput(f"{ctx.where}: road {rid} <geometry s={s:g}> has an unknown shape <{k.tag}>")


def _parse_lane(ctx: _Ctx, el: ET.Element, rid: str) -> Lane:
    try:
        lid = int(el.get("id", ""))
    except ValueError:
        raise BadInput(f"{ctx.where}: road {rid} <lane id={el.get('id')!r}> is not an integer") from None
    what = f"road {rid} lane {lid}"
    widths = [ctx.poly(w, what + "/width", "sOffset") for w in el.findall("width")]
    if not widths and el.findall("border"):
        ctx.ignore("lane <border> (lane outlines; the lane is taken as 0 m wide)")
    marks = [_parse_mark(ctx, m, what + "/roadMark", -1 if lid > 0 else 1) for m in el.findall("roadMark")]
    for c in el:
        if isinstance(c.tag, str) and c.tag not in _LANE_CHILDREN and c.tag != "border":
            ctx.ignore(f"lane <{c.tag}>")
    ln = el.find("link")
    pred = succ = None
    if ln is not None:
        p, s_ = ln.find("predecessor"), ln.find("successor")
        try:
            pred = int(p.get("id")) if p is not None and p.get("id") is not None else None
            succ = int(s_.get("id")) if s_ is not None and s_.get("id") is not None else None
        except ValueError:
            raise BadInput(f"{ctx.where}: {what} <link> lane ids must be integers") from None
    marks.sort(key=lambda m: m.s_offset)
    return Lane(lid, el.get("type", "none"), PolySet(widths or [Poly(0.0, 0.0, 0.0, 0.0, 0.0)]), marks, pred, succ)


def _parse_road(ctx: _Ctx, r: ET.Element) -> Road:
    rid = r.get("id")
    if rid is None:
        raise BadInput(f"{ctx.where}: a <road> has no id")
    length = ctx.num(r, "length", f"road {rid}")
    if length <= 0:
        raise BadInput(f"{ctx.where}: road {rid} has a non-positive length {length:g}")
    for c in r:
        if isinstance(c.tag, str) and c.tag not in _ROAD_CHILDREN:
            ctx.ignore(f"road <{c.tag}>")
    pv = r.find("planView")
    if pv is None or not pv.findall("geometry"):
        raise BadInput(f"{ctx.where}: road {rid} has no <planView> geometry")
    geoms = sorted((_parse_geometry(ctx, g, rid) for g in pv.findall("geometry")), key=lambda g: g.s)
    end = geoms[-1].s + geoms[-1].length
    if abs(end - length) > 1e-3 * max(1.0, length) or abs(geoms[0].s) > 1e-6:
        raise BadInput(f"{ctx.where}: road {rid} geometry covers s {geoms[0].s:g}..{end:g} but the road length "
                       f"is {length:g}")
    for a, b in zip(geoms, geoms[1:]):
        if abs(a.s + a.length - b.s) > 1e-3:
            raise BadInput(f"{ctx.where}: road {rid} <geometry s={b.s:g}> does not start where the previous one "
                           f"ends (s={a.s + a.length:g})")
    ep = r.find("elevationProfile")
    elev = sorted((ctx.poly(e, f"road {rid} elevation") for e in (ep.findall("elevation") if ep is not None else [])),
                  key=lambda p: p.s)
    lp = r.find("lateralProfile")
    sup: list[Poly] = []
    if lp is not None:
        sup = sorted((ctx.poly(e, f"road {rid} superelevation") for e in lp.findall("superelevation")),
                     key=lambda p: p.s)
        for c in lp:
            if isinstance(c.tag, str) and c.tag != "superelevation":
                ctx.ignore(f"lateralProfile <{c.tag}>")
    lanes = r.find("lanes")
    if lanes is None or not lanes.findall("laneSection"):
        raise BadInput(f"{ctx.where}: road {rid} has no <lanes>/<laneSection>")
    offs = sorted((ctx.poly(o, f"road {rid} laneOffset") for o in lanes.findall("laneOffset")), key=lambda p: p.s)
    sections = []
    for sec in lanes.findall("laneSection"):
        s0 = ctx.num(sec, "s", f"road {rid} laneSection")
        if sec.get("singleSide") == "true":
            ctx.ignore("laneSection singleSide")
        ls = {}
        for side in ("left", "center", "right"):
            for el in (sec.find(side).findall("lane") if sec.find(side) is not None else []):
                lane = _parse_lane(ctx, el, rid)
                if (side == "left" and lane.id <= 0) or (side == "right" and lane.id >= 0) or \
                        (side == "center" and lane.id != 0):
                    raise BadInput(f"{ctx.where}: road {rid} laneSection s={s0:g}: lane {lane.id} is in <{side}>")
                ls[lane.id] = lane
        sections.append(LaneSection(s0, ls))
    sections.sort(key=lambda x: x.s)
    if sections[0].s > 1e-6 or sections[-1].s >= length:
        raise BadInput(f"{ctx.where}: road {rid} lane sections must start at s=0 and lie within the road")
    for a, b in zip(sections, sections[1:]):
        a.s_end = b.s
    sections[-1].s_end = length
    sections = [x for x in sections if x.s_end - x.s > 1e-9]
    link = r.find("link")
    rule = r.get("rule", "RHT").upper()
    if rule not in ("RHT", "LHT"):
        raise BadInput(f"{ctx.where}: road {rid} rule={rule!r}: expected RHT or LHT")
    return Road(rid, length, r.get("junction", "-1"), rule, geoms, PolySet(elev), PolySet(sup), PolySet(offs), sections,
                _link(link, "predecessor"), _link(link, "successor"), r)


def parse_xodr(path: str | Path) -> OpenDrive:
    """Parse an .xodr file. Malformed XML or impossible values raise BadInput naming the element."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file") from None
    except IsADirectoryError:
        raise BadInput(f"{path}: is a folder, expected an .xodr file") from None
    return parse_xodr_bytes(data, str(path))


def parse_xodr_bytes(data: bytes, where: str = "<xodr>") -> OpenDrive:
    """Parse .xodr content (see :func:`parse_xodr`)."""
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise BadInput(f"{where}: malformed XML ({e})") from None
    if root.tag != "OpenDRIVE":
        raise BadInput(f"{where}: root element is <{root.tag}>, expected <OpenDRIVE>")
    ctx = _Ctx(where)
    for c in root:
        if isinstance(c.tag, str) and c.tag not in _TOP_CHILDREN:
            ctx.ignore(f"<{c.tag}>")
    roads: dict[str, Road] = {}
    for r in root.findall("road"):
        road = _parse_road(ctx, r)
        if road.id in roads:
            raise BadInput(f"{where}: road id {road.id} appears twice")
        roads[road.id] = road
    if not roads:
        raise BadInput(f"{where}: no <road> elements")
    junctions: dict[str, list[Connection]] = {}
    jel: dict[str, ET.Element] = {}
    for j in root.findall("junction"):
        jid = j.get("id", "")
        conns = []
        for c in j.findall("connection"):
            try:
                ll = tuple((int(x.get("from")), int(x.get("to"))) for x in c.findall("laneLink"))
            except (TypeError, ValueError):
                raise BadInput(f"{where}: junction {jid} connection {c.get('id')}: laneLink from/to must be "
                               f"integers") from None
            conns.append(Connection(c.get("incomingRoad", ""), c.get("connectingRoad", ""),
                                    c.get("contactPoint", "start"), ll))
        for c in j:
            if isinstance(c.tag, str) and c.tag != "connection":
                ctx.ignore(f"junction <{c.tag}>")
        junctions[jid] = conns
        jel[jid] = j
    ignored = list(ctx.ignored)
    if ignored and where not in _REPORTED:  # reported once per file and process
        _REPORTED.add(where)
        log.warning("%s: ignored (not supported): %s", where, "; ".join(ignored))
    return OpenDrive(roads, junctions, ignored, where, hashlib.sha256(data).hexdigest(), jel)


# ------------------------------------------------------------------ reference line
class RefPiece:
    """One geometry record evaluated exactly at local arc length u in [0, length] [m]: x, y, heading,
    curvature and its derivative along s."""

    def __init__(self, g: Geometry) -> None:
        self.g = g
        self.length = g.length
        self.hdg_offset = 0.0  # multiple of 2 pi making the heading continuous along a route
        if g.kind in ("poly3", "paramPoly3"):
            self._setup_param()

    # --- parametric curves (poly3 / paramPoly3): exact arc-length parameterisation by quadrature + Newton
    def _coeffs(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.g.params
        if self.g.kind == "poly3":
            return np.array([0.0, 1.0, 0.0, 0.0]), np.array(p[:4])
        return np.array(p[:4]), np.array(p[4:8])

    def _uv(self, p: np.ndarray, deriv: int) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for c in self._cu, self._cv:
            if deriv == 0:
                out.append(c[0] + p * (c[1] + p * (c[2] + p * c[3])))
            elif deriv == 1:
                out.append(c[1] + p * (2 * c[2] + 3 * c[3] * p))
            elif deriv == 2:
                out.append(2 * c[2] + 6 * c[3] * p)
            else:
                out.append(np.full_like(p, 6 * c[3]))
        return out[0], out[1]

    def _speed(self, p: np.ndarray) -> np.ndarray:
        du, dv = self._uv(p, 1)
        return np.hypot(du, dv)

    def _arc(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        h = (b - a)[..., None]
        return (h * self._speed(a[..., None] + h * _GL_X) * _GL_W).sum(-1)

    def _setup_param(self) -> None:
        self._cu, self._cv = self._coeffs()
        if self.g.kind == "poly3":
            # u is the parameter; its end is where the arc length reaches the record length
            self._pmax = self._poly3_end()
        else:
            self._pmax = 1.0 if self.g.normalized else self.length
        n = max(16, int(math.ceil(self.length)))
        self._p_grid = np.linspace(0.0, self._pmax, n + 1)
        cell = self._arc(self._p_grid[:-1], self._p_grid[1:])
        self._a_grid = np.concatenate([[0.0], np.cumsum(cell)])
        total = self._a_grid[-1]
        if not total > 0 or np.any(self._speed(np.linspace(0, self._pmax, 4 * n + 1)) < 1e-9):
            raise BadInput(f"{self.g.kind} at s={self.g.s:g}: the curve is degenerate (zero speed)")
        self._scale = total / self.length  # true arc length per unit of record s (1 for consistent files)

    def _poly3_end(self) -> float:
        u = self.length
        for _ in range(60):
            a = self._arc(np.array([0.0]), np.array([u]))[0]
            step = (a - self.length) / float(self._speed(np.array([u]))[0])
            u -= step
            if abs(step) < 1e-13:
                break
        if not u > 0:
            raise BadInput(f"poly3 at s={self.g.s:g}: cannot reach its length")
        return u

    def param(self, u: np.ndarray) -> np.ndarray:
        """Curve parameter p at local record arc length u [m] (inverse of the arc-length integral)."""
        target = np.clip(u, 0.0, self.length) * self._scale
        j = np.clip(np.searchsorted(self._a_grid, target, side="right") - 1, 0, len(self._p_grid) - 2)
        p0, a0 = self._p_grid[j], self._a_grid[j]
        frac = (target - a0) / np.maximum(self._a_grid[j + 1] - a0, 1e-300)
        p = p0 + frac * (self._p_grid[j + 1] - p0)
        for _ in range(4):
            p = p - (a0 + self._arc(p0, p) - target) / self._speed(p)
        return p

    def eval(self, u: np.ndarray, d_only: bool = False) -> tuple[np.ndarray, ...]:
        """x, y, heading [rad], curvature [1/m], d curvature / ds [1/m^2] at local arc length u [m]."""
        g = self.g
        u = np.asarray(u, dtype=float)
        c, s = math.cos(g.hdg), math.sin(g.hdg)
        if g.kind in ("line", "arc", "spiral"):
            if g.kind == "line":
                k0, dk = 0.0, 0.0
            elif g.kind == "arc":
                k0, dk = g.params[0], 0.0
            else:
                k0, dk = g.params[0], (g.params[1] - g.params[0]) / g.length
            k = k0 + dk * u
            th = k0 * u + 0.5 * dk * u * u
            lx, ly = _clothoid_xy(k0, dk, u)
            x = g.x + c * lx - s * ly
            y = g.y + s * lx + c * ly
            return x, y, g.hdg + self.hdg_offset + th, k, np.full_like(u, dk)
        p = self.param(u)
        pu, pv = self._uv(p, 0)
        du, dv = self._uv(p, 1)
        ddu, ddv = self._uv(p, 2)
        dddu, dddv = self._uv(p, 3)
        x = g.x + c * pu - s * pv
        y = g.y + s * pu + c * pv
        D = du * du + dv * dv
        N = du * ddv - dv * ddu
        k = N / D ** 1.5
        dN = du * dddv - dv * dddu
        dD = 2 * (du * ddu + dv * ddv)
        dk_dp = dN / D ** 1.5 - 1.5 * N * dD / D ** 2.5
        sp = np.sqrt(D)
        # continuous local heading: atan2 of the tangent relative to its direction at p = 0
        th0 = math.atan2(float(self._uv(np.array(0.0), 1)[1]), float(self._uv(np.array(0.0), 1)[0]))
        th = th0 + np.angle(np.exp(1j * (np.arctan2(dv, du) - th0)))
        return x, y, g.hdg + self.hdg_offset + th, k, dk_dp / sp

    def max_abs_curvature(self) -> float:
        """max |kappa| over the piece [1/m]."""
        g = self.g
        if g.kind == "line":
            return 0.0
        if g.kind == "arc":
            return abs(g.params[0])
        if g.kind == "spiral":
            return max(abs(g.params[0]), abs(g.params[1]))
        u = np.linspace(0.0, g.length, max(33, int(g.length * 4) + 1))
        return float(np.max(np.abs(self.eval(u)[3])))


def _clothoid_xy(k0: float, dk: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local displacement of a curve with curvature k0 + dk u starting at heading 0 (exact closed forms: line,
    arc, or Fresnel integrals for a clothoid; 8-point Gauss-Legendre on <= 1 m cells when the Fresnel form
    would cancel badly)."""
    if dk == 0.0:
        if abs(k0) < 1e-12:
            return u.copy(), 0.5 * k0 * u * u
        return np.sin(k0 * u) / k0, (1.0 - np.cos(k0 * u)) / k0
    sq = math.sqrt(abs(dk) / math.pi)
    t0 = k0 / dk * sq if dk else 0.0
    if abs(t0) < 30.0 and abs(t0) + sq * float(np.max(u, initial=0.0)) < 60.0:
        sig = 1.0 if dk > 0 else -1.0
        phi0 = -k0 * k0 / (2.0 * dk)
        t = (u + k0 / dk) * sq
        S, C = fresnel(t)
        S0, C0 = fresnel(t0)
        dC, dS = C - C0, sig * (S - S0)
        f = 1.0 / sq
        return f * (math.cos(phi0) * dC - math.sin(phi0) * dS), f * (math.sin(phi0) * dC + math.cos(phi0) * dS)
    # numeric: split [0, u] into cells of <= 1 m
    u = np.asarray(u, dtype=float)
    n = max(1, int(math.ceil(float(np.max(np.abs(u), initial=0.0)))))
    edges = u[..., None] * (np.arange(n + 1) / n)
    a, b = edges[..., :-1], edges[..., 1:]
    h = (b - a)[..., None]
    tt = a[..., None] + h * _GL_X
    th = k0 * tt + 0.5 * dk * tt * tt
    return (h * np.cos(th) * _GL_W).sum((-1, -2)), (h * np.sin(th) * _GL_W).sum((-1, -2))


# ------------------------------------------------------------------ routes
@dataclass(frozen=True)
class Leg:
    """One road of a route, driven along its s (``sign`` +1) or against it (-1)."""

    road: str
    sign: int


def host_side(road: Road, sign: int) -> int:
    """Road lane side (+1 left, -1 right) whose lanes travel in the route direction ``sign``."""
    side = -1 if road.rule == "RHT" else 1
    return side * sign


def _host_driving_ids(road: Road, sign: int, at_end: bool | None = None) -> set[int]:
    side = host_side(road, sign)
    secs = road.sections if at_end is None else [road.sections[-1 if at_end else 0]]
    return {ln.id for sec in secs for ln in sec.side(side) if ln.drivable}


def exits(od: OpenDrive, leg: Leg) -> list[Leg]:
    """Legs a vehicle can continue on after ``leg`` (road links and junction connections), in file order."""
    road = od.roads[leg.road]
    link = road.successor if leg.sign > 0 else road.predecessor
    if link is None:
        return []
    out: list[Leg] = []
    if link.element_type == "road":
        if link.element_id in od.roads:
            out.append(Leg(link.element_id, 1 if link.contact != "end" else -1))
    elif link.element_type == "junction":
        my_end = "end" if leg.sign > 0 else "start"
        for c in od.junctions.get(link.element_id, []):
            if c.incoming != leg.road or c.connecting not in od.roads:
                continue
            cr = od.roads[c.connecting]
            sign = 1 if c.contact != "end" else -1
            back = cr.predecessor if sign > 0 else cr.successor
            if back is not None and back.element_type == "road" and back.element_id == leg.road and \
                    back.contact and back.contact != my_end:
                continue  # this connection joins the other end of the incoming road
            lg = Leg(c.connecting, sign)
            if lg not in out:
                out.append(lg)
    return out


def lane_map(od: OpenDrive, a: Leg, b: Leg) -> dict[int, int]:
    """Lane ids of road ``a`` (at its exit end) -> lane ids of road ``b`` (at its entry end)."""
    ra, rb = od.roads[a.road], od.roads[b.road]
    sec_a = ra.sections[-1 if a.sign > 0 else 0]
    sec_b = rb.sections[0 if b.sign > 0 else -1]
    out: dict[int, int] = {}
    if rb.junction != "-1" and ra.junction == "-1":
        for c in od.junctions.get(rb.junction, []):
            if c.incoming == a.road and c.connecting == b.road:
                out.update({f: t for f, t in c.lane_links if f in sec_a.lanes and t in sec_b.lanes})
    for ln in sec_a.lanes.values():
        if ln.id == 0 or ln.id in out:
            continue
        nxt = ln.successor if a.sign > 0 else ln.predecessor
        if nxt is not None and nxt in sec_b.lanes:
            out[ln.id] = nxt
    for ln in sec_b.lanes.values():  # links written only on b's side
        prv = ln.predecessor if b.sign > 0 else ln.successor
        if ln.id != 0 and prv is not None and prv in sec_a.lanes and prv not in out:
            out[prv] = ln.id
    return out


def _connects(od: OpenDrive, a: Leg, b: Leg) -> bool:
    ids_a = _host_driving_ids(od.roads[a.road], a.sign, at_end=a.sign > 0)
    ids_b = _host_driving_ids(od.roads[b.road], b.sign, at_end=b.sign < 0)
    m = lane_map(od, a, b)
    if not m:
        return bool(ids_a and ids_b)
    return any(f in ids_a and t in ids_b for f, t in m.items())


def road_max_curvature(road: Road) -> float:
    return max(RefPiece(g).max_abs_curvature() for g in road.geometry)


def parse_route(od: OpenDrive, road_ids: str | list[str]) -> tuple[list[Leg], bool]:
    """Legs of an explicit route (comma-separated road ids, directions inferred from the links) and whether it
    is closed. An unknown id or two consecutive roads that are not linked raise BadInput."""
    ids = [r.strip() for r in (road_ids.split(",") if isinstance(road_ids, str) else road_ids) if r.strip()]
    if not ids:
        raise BadInput("--route: expected comma-separated road ids")
    for r in ids:
        if r not in od.roads:
            raise BadInput(f"--route: unknown road id {r!r} in {od.source}")
    if len(set(ids)) != len(ids):
        raise BadInput("--route: a road appears twice")
    best: list[Leg] | None = None
    for s0 in (1, -1):
        legs = [Leg(ids[0], s0)]
        for r in ids[1:]:
            nxt = [lg for lg in exits(od, legs[-1]) if lg.road == r]
            if not nxt:
                break
            legs.append(nxt[0])
        if len(legs) == len(ids) and _host_driving_ids(od.roads[ids[0]], s0):
            best = legs
            break
        if best is None or len(legs) > len(best):
            best = legs
    if best is None or len(best) != len(ids):
        k = len(best) if best else 1
        raise BadInput(f"--route: road {ids[k - 1]} does not connect to road {ids[k]} (a gap in the route)")
    closed = best[0] in exits(od, best[-1])
    return best, closed


def auto_route(od: OpenDrive, min_radius_m: float = 50.0, budget: int = 200_000) -> tuple[list[Leg], bool]:
    """The longest route (closed loops first) along driving lanes with no road tighter than ``min_radius_m``
    and no road twice, by a depth-first search over at most ``budget`` expansions, deterministic (roads in
    file order, exits in file order)."""
    if min_radius_m <= 0:
        raise BadInput(f"--min-radius: expected a positive radius, got {min_radius_m}")
    kmax = 1.0 / min_radius_m
    ok_road = {rid: road_max_curvature(r) <= kmax + 1e-12 for rid, r in od.roads.items()}
    nodes = [Leg(rid, s) for rid in od.roads for s in (1, -1)
             if ok_road[rid] and _host_driving_ids(od.roads[rid], s)]
    node_set = set(nodes)
    succ: dict[Leg, list[Leg]] = {}
    for n in nodes:
        succ[n] = [m for m in exits(od, n) if m in node_set and _connects(od, n, m)]
    length = {rid: r.length for rid, r in od.roads.items()}
    best: tuple[tuple[int, float], list[Leg]] = ((-1, -1.0), [])
    count = 0
    for start in nodes:
        if count >= budget:
            break
        if od.roads[start.road].junction != "-1" and any(n.road != start.road for n in nodes
                                                         if od.roads[n.road].junction == "-1"):
            continue  # start on an ordinary road when there is one
        path, used = [start], {start.road}
        total = length[start.road]
        if (0, total) > best[0]:
            best = ((0, total), [start])
        stack = [iter(succ[start])]
        while stack and count < budget:
            nxt = next(stack[-1], None)
            if nxt is None:
                stack.pop()
                last = path.pop()
                used.discard(last.road)
                total -= length[last.road]
                continue
            count += 1
            if nxt == start:
                key = (1, total)
                if key > best[0]:
                    best = (key, list(path))
                continue
            if nxt.road in used:
                continue
            path.append(nxt)
            used.add(nxt.road)
            total += length[nxt.road]
            key = (0, total)
            if key > best[0]:
                best = (key, list(path))
            stack.append(iter(succ[nxt]))
    if not best[1]:
        raise BadInput(f"{od.source}: no road with driving lanes and radius >= {min_radius_m:g} m")
    return best[1], best[0][0] == 1
