"""Procedural track generation from a :class:`TrackSpec`, deterministic from its seed.

A loop is a cyclic sequence of corners, each ``clothoid (0 -> kappa) + arc (kappa) + clothoid (kappa -> 0)``,
separated by straights. The corners are drawn at random (turning angle, radius in [min_radius, max_radius],
transition length); their signed turning angles are balanced so they sum to exactly 2 pi. With the corners
fixed, every straight keeps a fixed direction, so the closure conditions (end = start in x and y, total
length = spec length) are *linear* in the straight lengths: a small non-negative least-squares problem gives
straight lengths that close the loop exactly, as close as possible to randomly drawn nominal lengths.
Draws whose corners do not fit, whose straights cannot close the loop, or whose road would overlap itself
are rejected and the next draw from the same random stream is tried.
"""
from __future__ import annotations

import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from bulletdrive.errors import BadInput
from bulletdrive.track.geometry import _GL_W, _GL_X, Track
from bulletdrive.track.spec import TrackSpec

log = logging.getLogger(__name__)

MAX_ATTEMPTS = 400
_MIN_TURN_RAD = math.radians(25.0)
_MAX_TURN_RAD = math.radians(165.0)


def _profile_displacement(lengths: np.ndarray, k0: np.ndarray, k1: np.ndarray) -> tuple[float, float, float]:
    """Displacement (dx, dy) and heading change of consecutive linear-curvature segments starting at heading 0."""
    x = y = th = 0.0
    for length, a, b in zip(lengths, k0, k1):
        n = max(1, int(math.ceil(length)))
        h = length / n
        u = (np.arange(n)[:, None] + _GL_X) * h  # quadrature nodes within the segment
        theta = th + a * u + 0.5 * (b - a) / length * u * u
        x += float((h * np.cos(theta) * _GL_W).sum())
        y += float((h * np.sin(theta) * _GL_W).sum())
        th += 0.5 * (a + b) * length
    return x, y, th


def _draw_corners(spec: TrackSpec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Signed turning angles [rad], radii [m], transition lengths [m] of one random set of corners."""
    r_min, r_max = spec.min_radius_m, spec.corner_radius_max_m
    target = spec.curviness * spec.length_m
    mags, radii, frac = [], [], []
    total = 0.0
    while total < target and len(mags) < 200:
        m = rng.uniform(_MIN_TURN_RAD, _MAX_TURN_RAD)
        r = math.exp(rng.uniform(math.log(r_min), math.log(r_max)))
        u = rng.uniform(0.15, 0.4)
        mags.append(m), radii.append(r), frac.append(u)
        total += m * r * (1.0 + u)
    mags_a, radii_a, frac_a = np.array(mags), np.array(radii), np.array(frac)
    radii_a[rng.integers(len(radii_a))] = r_min  # the tightest corner is exactly at min_radius
    signs = np.ones(len(mags_a))
    if spec.closed:
        if mags_a.sum() < 2.0 * math.pi:
            mags_a *= 2.0 * math.pi / mags_a.sum()
        else:  # make some corners right-handers so that the signed turning is one left turn
            neg_target = 0.5 * (mags_a.sum() - 2.0 * math.pi)
            neg = 0.0
            for i in rng.permutation(len(mags_a)):
                if neg + mags_a[i] <= neg_target + 0.15:
                    signs[i] = -1.0
                    neg += mags_a[i]
            pos = mags_a[signs > 0].sum()
            if pos <= 0:
                return None
            mags_a[signs > 0] *= (2.0 * math.pi + neg) / pos
        if np.any(mags_a > 1.5 * math.pi):
            return None
    else:
        signs = rng.choice([-1.0, 1.0], size=len(mags_a))
    return signs * mags_a, radii_a, frac_a * mags_a * radii_a


def _solve_straights(A: np.ndarray, b: np.ndarray, nominal: np.ndarray) -> np.ndarray | None:
    """min ||S - nominal|| subject to A S = b, S >= 0, by a small active-set loop (None when infeasible)."""
    n = len(nominal)
    free = np.ones(n, dtype=bool)
    s = np.zeros(n)
    for _ in range(n):
        if free.sum() < A.shape[0]:
            return None
        Af = A[:, free]
        resid = b - Af @ nominal[free]
        try:
            lam = np.linalg.solve(Af @ Af.T, resid)
        except np.linalg.LinAlgError:
            return None
        s[:] = 0.0
        s[free] = nominal[free] + Af.T @ lam
        if np.all(s >= 0.0):
            return s
        worst = np.argmin(np.where(free, s, np.inf))
        free[worst] = False
    return None


def _self_intersects(track: Track, clearance_m: float) -> bool:
    """True when two parts of the road that are far apart along s come closer than ``clearance_m``."""
    s = np.arange(0.0, track.length_m, 2.0)
    xy = track.pose(s)[:, :2]
    pairs = cKDTree(xy).query_pairs(clearance_m, output_type="ndarray")
    if len(pairs) == 0:
        return False
    ds = np.abs(s[pairs[:, 0]] - s[pairs[:, 1]])
    if track.closed:
        ds = np.minimum(ds, track.length_m - ds)
    # on a curve of radius >= clearance, points within clearance are at most clearance*pi/2 apart along s
    return bool(np.any(ds > clearance_m * math.pi / 2 + 4.0))


def _attempt(spec: TrackSpec, rng: np.random.Generator) -> Track | None:
    corners = _draw_corners(spec, rng)
    if corners is None:
        return None
    alpha, radius, lc = corners
    kappa = np.sign(alpha) / radius
    arc = np.abs(alpha) * radius - lc
    corner_len = 2.0 * lc + arc
    straight_total = spec.length_m - corner_len.sum()
    if straight_total < 0.03 * spec.length_m:
        return None
    k = len(alpha)
    nominal = rng.exponential(1.0, size=k)
    nominal *= straight_total / nominal.sum()
    heading_in = np.concatenate([[0.0], np.cumsum(alpha)[:-1]])
    if spec.closed:
        dx = dy = 0.0
        for i in range(k):
            cx, cy, _ = _profile_displacement(np.array([lc[i], arc[i], lc[i]]), np.array([0.0, kappa[i], kappa[i]]),
                                              np.array([kappa[i], kappa[i], 0.0]))
            c, s = math.cos(heading_in[i]), math.sin(heading_in[i])
            dx += c * cx - s * cy
            dy += s * cx + c * cy
        heading_straight = heading_in + alpha
        A = np.stack([np.cos(heading_straight), np.sin(heading_straight), np.ones(k)])
        straights = _solve_straights(A, np.array([-dx, -dy, straight_total]), nominal)
        if straights is None:
            return None
    else:
        straights = nominal
    # segments (length, kappa_start, kappa_end): corner i then straight i
    segs: list[tuple[float, float, float]] = []
    for i in range(k):
        segs += [(lc[i], 0.0, kappa[i]), (arc[i], kappa[i], kappa[i]), (lc[i], kappa[i], 0.0)]
        segs.append((straights[i], 0.0, 0.0))
    if spec.closed:  # start in the middle of the longest straight (a start/finish straight)
        j = 4 * int(np.argmax(straights)) + 3
        half = segs[j][0] / 2.0
        segs = [(half, 0.0, 0.0)] + segs[j + 1:] + segs[:j] + [(half, 0.0, 0.0)]
    else:
        segs = [(straights[-1], 0.0, 0.0)] + segs[:-1]
    segs = [sg for sg in segs if sg[0] > 1e-6]
    lengths = np.array([sg[0] for sg in segs])
    s_knots = np.concatenate([[0.0], np.cumsum(lengths)])
    k_knots = np.array([segs[0][1]] + [sg[2] for sg in segs])
    track = Track(spec, s_knots, k_knots)
    if track.closed and track.closure_error_m() > 1e-4:
        return None
    if _self_intersects(track, 2.0 * (spec.road_half_width_m + spec.shoulder_m) + 4.0):
        return None
    lo, hi = track.centerline_xy.min(0), track.centerline_xy.max(0)
    cx, cy = 0.5 * (lo + hi)  # centre the track on the origin (the ground plane is centred there)
    return Track(spec, s_knots, k_knots, start=(-float(cx), -float(cy), 0.0))


def generate_track(spec: TrackSpec) -> Track:
    """A random track satisfying ``spec`` (closed loop or open road), deterministic from ``spec.seed``.

    Raises :class:`BadInput` when no valid track is found (the spec is too tight)."""
    rng = np.random.default_rng(spec.seed)
    for attempt in range(MAX_ATTEMPTS):
        track = _attempt(spec, rng)
        if track is not None:
            log.debug("track %s: accepted draw %d", track.name, attempt)
            return track
    raise BadInput(f"track spec: no valid track found for length_m={spec.length_m:g}, "
                   f"min_radius_m={spec.min_radius_m:g} after {MAX_ATTEMPTS} draws "
                   "(try a longer length, a smaller min radius, lower curviness or another seed)")
