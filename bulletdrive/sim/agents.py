"""Agent traffic: lane keeping (pure pursuit on the lane centre), IDM car following and MOBIL lane changes
executed as smooth quintic lateral manoeuvres. Vectorised over vehicles; every random choice comes from the
``numpy.random.Generator`` the world passes in.

Lane membership is by footprint: a vehicle occupies every lane its body (plus a margin) overlaps, and an agent
that has started a lane change also claims its target lane, so a car straddling two lanes is a leader in both
and two agents never merge into the same gap. Leaders are any vehicle ahead in a lane the agent uses, the host
included. The host is the follower/leader of agents like any other car (its IDM desired speed is the host
maximum).

The building blocks (:func:`idm_accel`, :func:`pursuit_steer`, :class:`SpeedProfile`, :func:`lane_occupancy`,
:func:`nearest_in_lanes`) are shared with the ground-truth host driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bulletdrive.sim.vehicle import VX, VY, YAW, ParamArrays, R, X, Y

if TYPE_CHECKING:  # pragma: no cover
    from bulletdrive.track import Track


@dataclass(frozen=True)
class AgentConfig:
    """Behaviour of the agent cars (SI units). The maximum speed comes from ``WorldConfig``."""

    desired_speed_min_frac: float = 0.55
    """Lowest desired speed as a fraction of the agent maximum speed."""
    desired_speed_max_frac: float = 0.97
    """Highest desired speed as a fraction of the agent maximum speed (desired speeds are uniform between)."""
    speed_change_period_s: float = 60.0
    """Mean time between two re-draws of an agent's desired speed (exponentially distributed) [s]; drivers
    do not hold one speed for ever, which keeps the traffic mixing on a loop. 0 disables."""
    accel_mps2: float = 1.5
    """IDM maximum acceleration a [m/s^2]."""
    comfort_decel_mps2: float = 2.0
    """IDM comfortable deceleration b [m/s^2]."""
    min_gap_m: float = 3.0
    """IDM jam distance s0 (bumper to bumper) [m]."""
    headway_min_s: float = 1.0
    """Lowest IDM time headway T [s] (uniform per agent up to ``headway_max_s``)."""
    headway_max_s: float = 1.6
    """Highest IDM time headway T [s]."""
    lat_accel_max_mps2: float = 3.0
    """Lateral acceleration of the curve speed limit of an agent driving at the maximum speed [m/s^2]; an
    agent with desired speed v0 uses (v0 / v_max)^2 of it, so slower drivers are slower in corners too and
    speed differences (hence overtaking) persist on curvy tracks."""
    lookahead_min_m: float = 7.0
    """Pure-pursuit lookahead at standstill [m]."""
    lookahead_time_s: float = 0.8
    """Pure-pursuit lookahead per unit speed [s]."""
    lane_change_duration_s: float = 4.0
    """Duration of the quintic lateral manoeuvre of a lane change [s]."""
    lane_change_cooldown_s: float = 8.0
    """Minimum time between the end of one lane change and the start of the next [s]."""
    politeness: float = 0.3
    """MOBIL politeness factor p."""
    change_threshold_mps2: float = 0.2
    """MOBIL switching threshold Δa_th [m/s^2]."""
    keep_right_bias_mps2: float = 0.3
    """MOBIL asymmetry: a change to the left needs this much more advantage, to the right this much less."""
    safe_decel_mps2: float = 3.0
    """MOBIL safety criterion: no follower may need to brake harder than this [m/s^2]."""
    safe_gap_m: float = 4.0
    """Lane changes also need at least this bumper-to-bumper gap in front and behind [m]."""
    decision_period_s: float = 1.0
    """Mean time between two lane-change decisions of one agent [s]."""
    control_period_s: float = 0.05
    """Period of the agents' steering/acceleration updates [s] (the dynamics run at the world step)."""
    lane_margin_m: float = 0.3
    """Margin added to each side of a body when computing which lanes it occupies [m]."""


# ---------------------------------------------------------------------------------------------- helpers
def idm_accel(
    v: np.ndarray,
    v0: np.ndarray,
    gap: np.ndarray,
    dv: np.ndarray,
    a: float | np.ndarray,
    b: float | np.ndarray,
    s0: float | np.ndarray,
    T: float | np.ndarray,
) -> np.ndarray:
    """Intelligent Driver Model acceleration [m/s^2] (vectorised).

    v: own speed, v0: desired speed, dv = v - v_leader [m/s]; gap: bumper-to-bumper distance [m] (inf when no
    leader). Uses the free-road exponent 4; gaps are floored at 0.1 m."""
    v = np.asarray(v, dtype=float)
    s_star = s0 + np.maximum(0.0, v * T + v * dv / (2.0 * np.sqrt(a * b)))
    free = 1.0 - (v / np.maximum(v0, 0.1)) ** 4
    inter = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
    return a * (free - inter)


def quintic(tau: np.ndarray) -> np.ndarray:
    """Smooth 0 -> 1 step with zero velocity and acceleration at both ends: 10t^3 - 15t^4 + 6t^5."""
    t = np.minimum(np.maximum(tau, 0.0), 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def pursuit_steer(state: np.ndarray, target_xy: np.ndarray, p: ParamArrays, k_us: np.ndarray) -> np.ndarray:
    """Pure-pursuit steering angles [rad] for vehicles (rows of the (N, 7) state) towards world points
    ``target_xy`` (N, 2), from the rear axle along its velocity direction, with the understeer gradient
    ``k_us`` [rad/(m/s^2)] compensating the dynamic model's steady-state steering (δ = (L + K v²) c)."""
    c, s = np.cos(state[:, YAW]), np.sin(state[:, YAW])
    rx = state[:, X] - p.lr * c
    ry = state[:, Y] - p.lr * s
    vx = np.maximum(state[:, VX], 0.5)
    course = state[:, YAW] + np.arctan2(state[:, VY] - p.lr * state[:, R], vx)
    dx, dy = target_xy[:, 0] - rx, target_xy[:, 1] - ry
    ld = np.maximum(np.hypot(dx, dy), 1.0)
    alpha = np.arctan2(dy, dx) - course
    curv = 2.0 * np.sin(alpha) / ld
    return np.arctan(curv * (p.wheelbase + k_us * state[:, VX] ** 2))


class SpeedProfile:
    """Curve speed limit along the track: v(s) = sqrt(a_lat / |κ|), lowered ahead of corners so that the
    approach needs at most ``decel`` [m/s^2]; sampled every ``step_m`` on the centerline (both passes wrap on
    closed tracks)."""

    def __init__(
        self,
        track: Track,
        lat_accel_mps2: float,
        decel_mps2: float = 1.5,
        v_max_mps: float = 60.0,
        step_m: float = 1.0,
    ) -> None:
        n = max(math.ceil(track.length_m / step_m), 2)
        self.step_m = track.length_m / n
        self.length_m = track.length_m
        self.closed = bool(track.closed)
        s = np.arange(n) * self.step_m
        # Largest |κ| of any lane at each s (the inner lane is the tightest).
        k = np.abs(np.asarray(track.curvature(s)))
        k_lane = k / np.maximum(1.0 - k * track.road_half_width_m, 0.2)
        v = np.minimum(np.sqrt(lat_accel_mps2 / np.maximum(k_lane, 1e-9)), v_max_mps)
        # Backward pass: v(s) <= sqrt(v(s + ds)^2 + 2 b ds).
        lim = 2.0 * decel_mps2 * self.step_m
        for _ in range(2 if self.closed else 1):
            for i in range(n - 1, -1, -1):
                j = i + 1
                if j == n:
                    if not self.closed:
                        continue
                    j = 0
                v[i] = min(v[i], math.sqrt(v[j] * v[j] + lim))
        self.v = v

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Speed limit [m/s] at arc lengths s [m]."""
        i = np.asarray(np.floor(np.asarray(s) / self.step_m), dtype=int)
        i = np.mod(i, len(self.v)) if self.closed else np.clip(i, 0, len(self.v) - 1)
        return self.v[i]


def lane_occupancy(d: np.ndarray, half_width: np.ndarray, track: Track, margin: float,
                   s: np.ndarray | None = None) -> np.ndarray:
    """(N, n_lanes) bool: which lanes each body (centre offset d, half width, at arc length s) overlaps, margin
    included; lanes of zero width at s hold nobody."""
    if s is None:
        k = np.arange(track.n_lanes)
        right = (k * track.lane_width_m - track.road_half_width_m)[None, :]
        left = right + track.lane_width_m
    else:
        lines = track.host_lines_d(np.asarray(s, dtype=float))
        right, left = lines[:, :-1], lines[:, 1:]
    lo = (d - half_width - margin)[:, None]
    hi = (d + half_width + margin)[:, None]
    return (hi > right) & (lo < left) & (left - right > 1e-6)


def signed_gap_s(s: np.ndarray, length_m: float, closed: bool) -> np.ndarray:
    """(N, N) arc-length distance from vehicle i (row) forward to vehicle j (column), in [-L/2, L/2) on a
    closed track [m]."""
    ds = s[None, :] - s[:, None]
    if closed:
        ds = np.mod(ds + 0.5 * length_m, length_m) - 0.5 * length_m
    return ds


def nearest_in_lanes(ds: np.ndarray, mask: np.ndarray, ahead: bool) -> tuple[np.ndarray, np.ndarray]:
    """For each row i: index of the nearest j ahead (ds > 0; ``ahead``) or behind (ds <= 0) among the
    columns where ``mask[i, j]``; returns (index (N,) with -1 when none, |ds| (N,) with inf when none)."""
    if ahead:
        dist = np.where(mask & (ds > 0.0), ds, np.inf)
    else:
        dist = np.where(mask & (ds <= 0.0), -ds, np.inf)
    j = np.argmin(dist, axis=1) if dist.shape[1] else np.zeros(dist.shape[0], dtype=int)
    best = dist[np.arange(dist.shape[0]), j] if dist.shape[1] else np.full(dist.shape[0], np.inf)
    return np.where(np.isfinite(best), j, -1), best


# ---------------------------------------------------------------------------------------------- traffic
@dataclass
class TrafficSnapshot:
    """Lane coordinates and sizes of all vehicles of a world at one instant (index = world vehicle index)."""

    s: np.ndarray
    """Arc length of each CG on the centerline [m]."""
    d: np.ndarray
    """Lateral offset of each CG [m] (left positive)."""
    v: np.ndarray
    """Longitudinal speed [m/s]."""
    length: np.ndarray
    half_width: np.ndarray
    v0: np.ndarray
    """IDM desired speed of each vehicle (host: its maximum) [m/s]."""
    headway: np.ndarray
    """IDM time headway of each vehicle [s]."""
    claim: np.ndarray | None = None
    """Lane each vehicle announced it is moving into (-1: none), e.g. the host during a commanded lane
    change; the lane counts as occupied by that vehicle."""


class AgentTraffic:
    """Decision and control state of the agents of one world (arrays over the agents, in spawn order)."""

    def __init__(self, track: Track, config: AgentConfig, max_speed_mps: float) -> None:
        self.track = track
        self.cfg = config
        self.max_speed_mps = max_speed_mps
        self.profile = SpeedProfile(
            track, config.lat_accel_max_mps2, config.comfort_decel_mps2, v_max_mps=max_speed_mps
        )
        self.vehicle_index = np.zeros(0, dtype=int)
        """World vehicle index of each agent."""
        self.v0 = np.zeros(0)
        self.headway = np.zeros(0)
        self.lane = np.zeros(0, dtype=int)
        """Lane each agent keeps (the target lane during a lane change)."""
        self.lc_from_d = np.zeros(0)
        self.lc_t0 = np.full(0, -np.inf)
        self.next_decision_t = np.zeros(0)
        self.next_speed_t = np.zeros(0)
        self.lane_changes = 0
        """Number of lane changes started so far."""
        self.lane_change_log: list[tuple[float, int, int, int]] = []
        """(t [s], world vehicle index, from lane, to lane) of every lane change started."""

    def add(self, vehicle_index: int, lane: int, rng: np.random.Generator, t: float) -> None:
        """Register a new agent driving in ``lane``; draws its desired speed and headway from ``rng``."""
        c = self.cfg
        v0 = self._draw_speed(rng)
        T = rng.uniform(c.headway_min_s, c.headway_max_s)
        self.vehicle_index = np.append(self.vehicle_index, vehicle_index)
        self.v0 = np.append(self.v0, v0)
        self.headway = np.append(self.headway, T)
        self.lane = np.append(self.lane, lane)
        self.lc_from_d = np.append(self.lc_from_d, 0.0)
        self.lc_t0 = np.append(self.lc_t0, -np.inf)
        self.next_decision_t = np.append(self.next_decision_t, t + rng.uniform(0.0, c.decision_period_s))
        self.next_speed_t = np.append(self.next_speed_t, t + self._speed_hold(rng))

    def _speed_hold(self, rng: np.random.Generator, size: int | None = None) -> float | np.ndarray:
        p = self.cfg.speed_change_period_s
        if p <= 0:
            return math.inf if size is None else np.full(size, math.inf)
        return rng.exponential(p, size=size)

    def _draw_speed(self, rng: np.random.Generator, size: int | None = None) -> float | np.ndarray:
        c = self.cfg
        return self.max_speed_mps * rng.uniform(c.desired_speed_min_frac, c.desired_speed_max_frac, size=size)

    def __len__(self) -> int:
        return len(self.vehicle_index)

    # ------------------------------------------------------------------ lateral reference
    def _lane_center(self, lane: np.ndarray, s: np.ndarray) -> np.ndarray:
        out = np.empty(len(lane))
        for k in np.unique(lane):
            m = lane == k
            out[m] = self.track.lane_d(int(k), s[m])
        return out

    def reference_d(self, t: float | np.ndarray, s: np.ndarray) -> np.ndarray:
        """Lateral reference offset of every agent at time t and arc lengths s [m]: its lane's centre plus a
        quintic blend-out of the offset it had from that lane when its lane change started."""
        tau = (np.asarray(t) - self.lc_t0) / self.cfg.lane_change_duration_s
        to = self._lane_center(self.lane, np.asarray(s, dtype=float))
        return to + self.lc_from_d * (1.0 - quintic(tau))

    def changing(self, t: float) -> np.ndarray:
        """Bool per agent: a lane change is in progress at time t."""
        return (t - self.lc_t0) < self.cfg.lane_change_duration_s

    def script_lane(self, vehicle_index: int, lane: int | None, t: float, s_m: float = math.nan) -> None:
        """Scripted agent (scenarios): it makes no lane-change decisions of its own from now on; with ``lane``,
        it starts a lane change to that lane at time ``t`` [s] from its arc length ``s_m`` [m] (the usual
        quintic manoeuvre)."""
        a = int(np.flatnonzero(self.vehicle_index == vehicle_index)[0])
        self.next_decision_t[a] = np.inf
        if lane is not None and int(lane) != int(self.lane[a]):
            now = float(self.reference_d(t, np.full(len(self.vehicle_index), float(s_m)))[a])
            self.lc_from_d[a] = now - float(self.track.lane_d(int(lane), float(s_m)))
            self.lc_t0[a] = t
            self.lane_change_log.append((t, int(vehicle_index), int(self.lane[a]), int(lane)))
            self.lane[a] = int(lane)
            self.lane_changes += 1

    # ------------------------------------------------------------------ control
    def control(
        self,
        state: np.ndarray,
        params: ParamArrays,
        k_us: np.ndarray,
        snap: TrafficSnapshot,
        t: float,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Steering [rad] and acceleration [m/s^2] commands of every agent; may start lane changes."""
        c = self.cfg
        ai = self.vehicle_index
        track = self.track
        occ = lane_occupancy(snap.d, snap.half_width, track, c.lane_margin_m, snap.s)
        if snap.claim is not None and (snap.claim >= 0).any():
            who = np.flatnonzero(snap.claim >= 0)
            occ[who, snap.claim[who]] = True
        ds = signed_gap_s(snap.s, track.length_m, track.closed)
        np.fill_diagonal(ds, np.nan)
        # Agents claim their target lane during a lane change.
        uses = occ.copy()
        uses[ai, self.lane] = True
        # A vehicle j is relevant to agent i when j occupies any lane i uses.
        rel = (uses[ai].astype(np.int8) @ occ.T.astype(np.int8)) > 0
        lead, dist = nearest_in_lanes(ds[ai], rel, ahead=True)
        accel = self._idm_to(ai, lead, dist, snap)

        redraw = np.flatnonzero(t >= self.next_speed_t)
        if redraw.size:
            self.v0[redraw] = self._draw_speed(rng, redraw.size)
            snap.v0[ai[redraw]] = self.v0[redraw]
            self.next_speed_t[redraw] = t + self._speed_hold(rng, redraw.size)
        # Merges: an agent whose lane ends ahead must leave it (the end also stops it, see _idm_to).
        for a in np.flatnonzero(~self.changing(t)):
            i = int(ai[a])
            horizon = 30.0 + 8.0 * max(float(snap.v[i]), 0.0)
            if track.lane_end_distance(int(self.lane[a]), float(snap.s[i]), horizon) < math.inf:
                self._consider_lane_change(int(a), accel[a], lead[a], occ, uses, ds, snap, t, forced=True)
        due = np.flatnonzero((t >= self.next_decision_t) & ~self.changing(t))
        if due.size:
            self.next_decision_t[due] = t + c.decision_period_s * rng.uniform(0.5, 1.5, size=due.size)
            for a in due:
                if t - self.lc_t0[a] < c.lane_change_duration_s + c.lane_change_cooldown_s:
                    continue
                self._consider_lane_change(int(a), accel[a], lead[a], occ, uses, ds, snap, t)

        # Lateral: pure pursuit on the (possibly blended) reference offset.
        v = np.maximum(state[ai, VX], 0.0)
        ld = c.lookahead_min_m + c.lookahead_time_s * v
        d_t = self.reference_d(t + ld / np.maximum(v, 1.0), snap.s[ai] + ld)
        target = track.pose(snap.s[ai] + ld, d_t)[:, :2]
        sub = ParamArrays(*(getattr(params, f)[ai] for f in ParamArrays.__dataclass_fields__))
        steer = pursuit_steer(state[ai], target, sub, k_us[ai])
        return steer, accel

    def _idm_to(
        self, idx: np.ndarray, lead: np.ndarray, dist: np.ndarray, snap: TrafficSnapshot
    ) -> np.ndarray:
        """IDM acceleration of vehicles ``idx`` behind leaders ``lead`` (-1: none) at centre distance dist."""
        c = self.cfg
        has = lead >= 0
        lj = np.where(has, lead, 0)
        k = np.asarray(self.track.curvature(snap.s[idx]))
        scale = np.minimum(np.maximum(1.0 - k * snap.d[idx], 0.5), 1.5)  # centerline arc -> lane arc length
        gap = np.where(has, dist * scale - 0.5 * (snap.length[idx] + snap.length[lj]), np.inf)
        dv = np.where(has, snap.v[idx] - snap.v[lj], 0.0)
        if not self.track.closed:  # the end of an open road is a standing obstacle
            end_gap = self.track.length_m - snap.s[idx] - 0.5 * snap.length[idx]
            at_end = end_gap < gap
            gap = np.where(at_end, end_gap, gap)
            dv = np.where(at_end, snap.v[idx], dv)
        # so is the end of a lane that ends (before the agent has moved out of it)
        lane_of = {int(v): int(k) for k, v in enumerate(self.vehicle_index)}
        for q, i in enumerate(idx):
            a = lane_of.get(int(i))
            if a is None:
                continue
            e = self.track.lane_end_distance(int(self.lane[a]), float(snap.s[i]), 30.0 + 8.0 * float(snap.v[i]))
            if e < math.inf and e - 0.5 * snap.length[i] < gap[q]:
                gap[q] = max(e - 0.5 * snap.length[i], 0.1)
                dv[q] = snap.v[i]
        caution = np.minimum(snap.v0[idx] / self.max_speed_mps, 1.0)
        v0 = np.minimum(snap.v0[idx], self.profile(snap.s[idx]) * caution)
        return idm_accel(
            snap.v[idx], v0, gap, dv, c.accel_mps2, c.comfort_decel_mps2, c.min_gap_m, snap.headway[idx]
        )

    def _consider_lane_change(
        self,
        a: int,
        acc_now: float,
        lead_now: int,
        occ: np.ndarray,
        uses: np.ndarray,
        ds: np.ndarray,
        snap: TrafficSnapshot,
        t: float,
        forced: bool = False,
    ) -> None:
        """MOBIL: change to the adjacent lane with the best incentive that passes the safety criterion. Never
        into a lane that ends within the look-ahead; ``forced`` (the agent's own lane ends) drops the incentive
        test."""
        c = self.cfg
        i = int(self.vehicle_index[a])
        lane = int(self.lane[a])
        best, best_gain = -1, -np.inf
        others = np.arange(len(snap.s)) != i
        # Old follower: nearest vehicle behind i among those that use a lane i occupies.
        behind_rel = others & (occ[:, uses[i]].any(axis=1))
        old_f, old_f_dist = nearest_in_lanes(ds[i : i + 1], behind_rel[None, :], ahead=False)
        old_f, old_f_dist = int(old_f[0]), float(old_f_dist[0])
        s_i = float(snap.s[i])
        horizon = 30.0 + 8.0 * max(float(snap.v[i]), 0.0)
        for k in (lane - 1, lane + 1):
            if not 0 <= k < self.track.n_lanes:
                continue
            if not self.track.lane_usable_ahead(k, s_i, horizon):
                continue
            in_k = others & occ[:, k]
            # Agents heading into lane k count as in it.
            in_k[self.vehicle_index[self.lane == k]] = True
            in_k[i] = False
            lf, lf_dist = nearest_in_lanes(ds[i : i + 1], in_k[None, :], ahead=True)
            nf, nf_dist = nearest_in_lanes(ds[i : i + 1], in_k[None, :], ahead=False)
            lf, lf_dist, nf, nf_dist = int(lf[0]), float(lf_dist[0]), int(nf[0]), float(nf_dist[0])
            half_len = 0.5 * snap.length
            if lf >= 0 and lf_dist - half_len[i] - half_len[lf] < c.safe_gap_m:
                continue
            if nf >= 0 and nf_dist - half_len[i] - half_len[nf] < c.safe_gap_m:
                continue
            acc_new = float(self._idm_to(np.array([i]), np.array([lf]), np.array([lf_dist]), snap)[0])
            gain_followers = 0.0
            if nf >= 0:
                nf_old = float(
                    self._idm_to(np.array([nf]), np.array([lf]), np.array([lf_dist + nf_dist]), snap)[0]
                )
                nf_new = float(self._idm_to(np.array([nf]), np.array([i]), np.array([nf_dist]), snap)[0])
                if nf_new < -c.safe_decel_mps2:
                    continue
                gain_followers += nf_new - nf_old
            if old_f >= 0:
                of_old = float(
                    self._idm_to(np.array([old_f]), np.array([i]), np.array([old_f_dist]), snap)[0]
                )
                lead_dist = float(ds[i, lead_now]) if lead_now >= 0 else np.inf
                of_new = float(
                    self._idm_to(
                        np.array([old_f]), np.array([lead_now]), np.array([old_f_dist + lead_dist]), snap
                    )[0]
                )
                gain_followers += of_new - of_old
            bias = c.keep_right_bias_mps2 if k > lane else -c.keep_right_bias_mps2
            gain = acc_new - acc_now + c.politeness * gain_followers - c.change_threshold_mps2 - bias
            if forced:
                gain = acc_new + 1e3
            if gain > 0 and gain > best_gain:
                best, best_gain = k, gain
        if best >= 0:
            self.lc_from_d[a] = float(self.reference_d(t, snap.s[self.vehicle_index])[a]) - float(
                self.track.lane_d(best, s_i))
            self.lc_t0[a] = t
            self.lane[a] = best
            self.lane_changes += 1
            self.lane_change_log.append((t, i, lane, best))


def agent_summary(traffic: AgentTraffic) -> dict[str, Any]:
    """Per-agent desired speeds [m/s] and the lane-change count, for logs and tests."""
    return {
        "desired_speed_mps": traffic.v0.tolist(),
        "headway_s": traffic.headway.tolist(),
        "lane_changes": traffic.lane_changes,
    }


class OncomingTraffic:
    """Cars on the opposite carriageway of an imported road: each keeps the centre of its opposite lane driving
    against s (pure pursuit), at its desired speed capped by the curve speed profile, with IDM behind the
    nearest oncoming car ahead of it in its lane. On an open road a car that reaches the start re-enters at the
    far end (``recycle``)."""

    def __init__(self, track: Track, config: AgentConfig, max_speed_mps: float) -> None:
        self.track = track
        self.cfg = config
        self.max_speed_mps = max_speed_mps
        self.profile = SpeedProfile(track, config.lat_accel_max_mps2, config.comfort_decel_mps2,
                                    v_max_mps=max_speed_mps)
        self.vehicle_index = np.zeros(0, dtype=int)
        self.lane = np.zeros(0, dtype=int)
        self.v0 = np.zeros(0)

    def __len__(self) -> int:
        return len(self.vehicle_index)

    def add(self, vehicle_index: int, lane: int, v0: float) -> None:
        """Register oncoming car ``vehicle_index`` in opposite lane ``lane`` with desired speed v0 [m/s]."""
        self.vehicle_index = np.append(self.vehicle_index, vehicle_index)
        self.lane = np.append(self.lane, lane)
        self.v0 = np.append(self.v0, v0)

    def control(self, state: np.ndarray, params: ParamArrays, k_us: np.ndarray,
                snap: TrafficSnapshot) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """(steer [rad], accel [m/s^2]) per oncoming car and the world indices of cars to re-enter."""
        c, track = self.cfg, self.track
        oi = self.vehicle_index
        s, v = snap.s[oi], np.maximum(state[oi, VX], 0.0)
        ld = c.lookahead_min_m + c.lookahead_time_s * v
        s_t = s - ld
        if not track.closed:
            s_t = np.clip(s_t, 0.0, track.length_m)
        d_t = np.array([float(track.opposite_lane_d(int(k), float(q))) for k, q in zip(self.lane, s_t)])
        d_t = np.where(np.isfinite(d_t), d_t, snap.d[oi])
        target = track.pose(s_t, d_t)[:, :2]
        sub = ParamArrays(*(getattr(params, f)[oi] for f in ParamArrays.__dataclass_fields__))
        steer = pursuit_steer(state[oi], target, sub, k_us[oi])
        gap = np.full(len(oi), np.inf)
        dv = np.zeros(len(oi))
        for a in range(len(oi)):
            same = np.flatnonzero((self.lane == self.lane[a]) & (np.arange(len(oi)) != a))
            if same.size:
                ahead = s[a] - s[same]  # they drive towards smaller s
                if track.closed:
                    ahead = np.mod(ahead, track.length_m)
                ok = ahead > 0
                if ok.any():
                    b = same[ok][np.argmin(ahead[ok])]
                    gap[a] = float(np.min(ahead[ok])) - 0.5 * (snap.length[oi[a]] + snap.length[oi[b]])
                    dv[a] = v[a] - v[b]
        v0 = np.minimum(self.v0, self.profile(s))
        accel = idm_accel(v, v0, gap, dv, c.accel_mps2, c.comfort_decel_mps2, c.min_gap_m, np.full(len(oi), 1.5))
        recycle = [int(i) for i, q in zip(oi, s) if not track.closed and q < 12.0]
        return steer, accel, recycle
