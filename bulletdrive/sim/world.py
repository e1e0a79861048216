"""The simulated world: one PyBullet DIRECT client holding the track scenery and the car bodies, the vehicle
states of the host and the agents, fixed-step stepping, contacts and lane ground truth.

Vehicle motion comes from the single-track model (:mod:`bulletdrive.sim.vehicle`), stepped for all cars at
once; car bodies are static PyBullet bodies placed kinematically. Poses are pushed to PyBullet at the end of
every :meth:`World.step` call (so a render after a step always sees the current scene) and, for the cars
involved, whenever two cars come close enough to touch during the sub-steps (so contacts are never missed).
Every PyBullet call passes ``physicsClientId``; worlds share no state.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p

from bulletdrive.errors import BadInput
from bulletdrive.sim import render as _render
from bulletdrive.sim.agents import (
    AgentConfig,
    AgentTraffic,
    OncomingTraffic,
    TrafficSnapshot,
    lane_occupancy,
    nearest_in_lanes,
    signed_gap_s,
)
from bulletdrive.sim.camera import vehicle_pose_matrix
from bulletdrive.sim.cars import CAR_COLORS, HOST_COLOR, CarFactory, Color, body_center_x
from bulletdrive.sim.scenery import load_scenery
from bulletdrive.sim.vehicle import (
    STEER,
    VY,
    R,
    VX,
    YAW,
    ParamArrays,
    X,
    Y,
    array_to_state,
    step_dynamics,
    understeer_gradient,
    wrap_angle,
)
from bulletdrive.types import LaneGroundTruth, VehicleParams, VehicleState

if TYPE_CHECKING:  # pragma: no cover
    from bulletdrive.track import Track

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorldConfig:
    """World settings (SI units)."""

    dt_s: float = 0.01
    """Fixed integration step [s] (100 Hz)."""
    n_agents: int = 6
    """Agents spawned by :meth:`World.spawn_agents` when ``n`` is not given."""
    agent_max_speed_mps: float = 67.0 / 3.6
    """Agent maximum speed [m/s]; desired speeds are drawn below it."""
    host_max_speed_mps: float = 70.0 / 3.6
    """Host maximum speed [m/s] (the host's desired speed as seen by agents' MOBIL)."""
    seed: int = 0
    """Seed of the world's random stream (agent placement, desired speeds, decisions)."""
    host_visible: bool = False
    """Give the host a visual shape. Off by default: the ego camera must never see its own body (the host
    keeps its collision shape for contacts)."""
    renderer: str = "auto"
    """Rendering back end the client is prepared for ("auto", "egl", "tiny"); see sim.render.prepare_client."""
    scenery: bool = True
    """Load the road, ground and lane-line meshes (off only for dynamics-only tools)."""
    agent_shapes: tuple[tuple[float, float, float], ...] = ()
    """Body (length, width, height) [m] of the agents in spawn order, cycling (vans, trucks: the realistic
    scene's traffic); empty: every agent has ``vehicle``'s body. The dynamics parameters stay ``vehicle``'s."""
    scenery_loader: Any = None
    """Callable (client, track) -> (bodies by name, line body id -> line index) that loads the scenery instead
    of :func:`bulletdrive.sim.scenery.load_scenery` (the realistic scene's, :mod:`bulletdrive.scene`)."""
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    """Parameters of every car (host and agents)."""
    agents: AgentConfig = field(default_factory=AgentConfig)
    """Agent behaviour."""
    spawn_spacing_m: float = 30.0
    """Longitudinal spacing of the spawn slots and the minimum gap to a car in the same lane [m]."""
    recycle_agents: bool = True
    """Open roads: agents near the end re-enter at the start (oncoming ones at the far end)."""

    def __post_init__(self) -> None:
        if not (self.dt_s > 0 and math.isfinite(self.dt_s)):
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if self.n_agents < 0:
            raise ValueError(f"n_agents must be >= 0, got {self.n_agents}")


@dataclass(frozen=True)
class LeadVehicle:
    """The car ahead of a vehicle in its lane(s), as :meth:`World.lead_vehicle` finds it."""

    index: int
    """Vehicle id of the lead car."""
    gap_m: float
    """Bumper-to-bumper gap along the lane, measured at the follower's lateral offset [m]."""
    speed_mps: float
    """Longitudinal speed of the lead car [m/s]."""


class Vehicle:
    """A car of a world. ``state`` reads/writes the world's state arrays; ``command`` sets the inputs that the
    following steps apply (host); agents are commanded by the world itself."""

    def __init__(
        self, world: World, index: int, body_id: int, params: VehicleParams, color: Color, is_host: bool
    ) -> None:
        self._world = world
        self.index = index
        """Position of this car in the world's arrays (also its stable ``id``)."""
        self.id = index
        self.body_id = body_id
        self.params = params
        self.color = color
        self.is_host = is_host

    @property
    def state(self) -> VehicleState:
        """Current state (a copy; assign a VehicleState to teleport the car)."""
        return array_to_state(self._world._X[self.index], self._world.t)

    @state.setter
    def state(self, st: VehicleState) -> None:
        self._world._X[self.index] = (st.x, st.y, st.yaw, st.vx, st.vy, st.yaw_rate, st.steer)
        self._world._relocate(self.index)
        self._world._push_poses()

    def command(self, steer_rad: float, accel_mps2: float) -> None:
        """Road-wheel steering angle [rad] and longitudinal acceleration [m/s^2] demanded from the next step on
        (the actuator lag, rate and angle limits and the acceleration limits are applied by the model)."""
        self._world._steer_cmd[self.index] = steer_rad
        self._world._accel_cmd[self.index] = accel_mps2

    def pose_matrix(self) -> np.ndarray:
        """T_world_vehicle (4x4): CG on the road surface, yaw from the state, pitch/roll from the road."""
        return self._world._pose_matrix(self.index)

    def __repr__(self) -> str:
        kind = "host" if self.is_host else "agent"
        return f"Vehicle({kind} id={self.id} body={self.body_id})"


class World:
    """One simulated world (see the module docstring). Use as a context manager or call :meth:`close`."""

    def __init__(self, track: Track, config: WorldConfig = WorldConfig(), reuse_client: bool = False) -> None:
        """The world takes a reset PyBullet client this process kept, if there is one of its renderer
        (:func:`sim.render.connect_client`); ``reuse_client`` keeps its own at :meth:`close` for the next
        World instead of disconnecting it (for a process that builds one world after another: a collection
        worker, Gym resets)."""
        self.track = track
        self.config = config
        self._reuse_client = reuse_client
        self.client, self.render_kind = _render.connect_client(config.renderer)
        try:
            self._setup()
        except BaseException:
            self._reuse_client = False  # a half-built world is not worth keeping
            self.close()
            raise

    def _setup(self) -> None:
        config, track = self.config, self.track
        self.t = 0.0
        self._k = 0
        self.rng = np.random.default_rng(config.seed)
        self.host: Vehicle | None = None
        self.agents: list[Vehicle] = []
        self.vehicles: list[Vehicle] = []
        self.line_bodies: dict[int, int] = {}
        self.scenery_bodies: dict[str, int] = {}
        if config.scenery:
            loader = config.scenery_loader or load_scenery
            self.scenery_bodies, self.line_bodies = loader(self.client, track)
        self._cars = CarFactory(self.client)
        self._X = np.zeros((0, 7))
        self._steer_cmd = np.zeros(0)
        self._accel_cmd = np.zeros(0)
        self._params: list[VehicleParams] = []
        self._P = ParamArrays.stack([])
        self._k_us = np.zeros(0)
        self._s = np.zeros(0)
        self._d = np.zeros(0)
        self._s_t = np.zeros(0)
        self._s_valid = np.zeros(0, dtype=bool)
        self._bodies: list[int] = []
        self._length = np.zeros(0)
        self._half_width = np.zeros(0)
        self._reach = np.zeros(0)
        self._claim = np.zeros(0, dtype=int)
        self._traffic = AgentTraffic(track, config.agents, config.agent_max_speed_mps)
        self._oncoming = OncomingTraffic(track, config.agents, config.agent_max_speed_mps)
        self.oncoming: list[Vehicle] = []
        """Cars on the opposite carriageway (imported roads, :meth:`spawn_oncoming`)."""
        self._control_every = max(1, round(config.agents.control_period_s / config.dt_s))
        self._touching: set[tuple[int, int]] = set()
        self._contact_free_steps = 0
        self.contact_events: list[tuple[float, int, int]] = []
        """(t [s], vehicle id a, vehicle id b) each time two cars start touching (a < b)."""
        self._has_relief = bool(track.has_relief)

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        """Disconnect the PyBullet client, or keep it for reuse (idempotent)."""
        if self.client is not None and self.client >= 0:
            _render.disconnect_client(self.client, self.render_kind, keep=self._reuse_client)
            self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ spawning
    def _add_vehicle(
        self, s_m: float, d_m: float, speed_mps: float, color: Color, is_host: bool, visible: bool,
        reverse: bool = False,
        params: VehicleParams | None = None,
    ) -> Vehicle:
        params = self.config.vehicle if params is None else params
        pose = np.asarray(self.track.pose(s_m, d_m), dtype=float)
        if reverse:  # driving against s (the opposite carriageway)
            pose[3] += math.pi
        body = self._cars.create(params, color, visible=visible)
        index = len(self.vehicles)
        vehicle = Vehicle(self, index, body, params, color, is_host)
        self.vehicles.append(vehicle)
        self._bodies.append(body)
        self._params.append(params)
        self._P = ParamArrays.stack(self._params)
        self._k_us = np.array([understeer_gradient(q) for q in self._params])
        row = np.array([[pose[0], pose[1], pose[3], speed_mps, 0.0, 0.0, 0.0]])
        self._X = np.vstack([self._X, row])
        self._steer_cmd = np.append(self._steer_cmd, 0.0)
        self._accel_cmd = np.append(self._accel_cmd, 0.0)
        s_w = float(np.mod(s_m, self.track.length_m)) if self.track.closed else float(s_m)
        self._s = np.append(self._s, s_w)
        self._d = np.append(self._d, d_m)
        self._s_t = np.append(self._s_t, self.t)
        self._s_valid = np.append(self._s_valid, True)
        self._length = np.append(self._length, params.length_m)
        self._half_width = np.append(self._half_width, 0.5 * params.width_m)
        self._claim = np.append(self._claim, -1)
        # Radius of the circle around the CG that contains the body (contact pre-filter).
        self._reach = np.append(
            self._reach, math.hypot(0.5 * params.length_m + abs(body_center_x(params)), 0.5 * params.width_m)
        )
        self._push_poses([index])
        self._contact_free_steps = 0
        return vehicle

    def _relocate(self, i: int) -> None:
        """After a teleport: project car i afresh (Track.frenet) and re-enable contact checks."""
        s, d = self.track.frenet(self._X[i : i + 1, [X, Y]])
        self._s[i], self._d[i], self._s_t[i] = float(s[0]), float(d[0]), self.t
        self._s_valid[i] = True
        self._contact_free_steps = 0

    def spawn_host(self, s_m: float, lane: int, offset_m: float = 0.0, speed_mps: float = 15.0) -> Vehicle:
        """Place the host at arc length s_m [m] in ``lane`` (0 = rightmost) at lateral offset ``offset_m`` from
        the lane centre [m], aligned with the lane, at ``speed_mps``."""
        if self.host is not None:
            raise RuntimeError("this world already has a host")
        d = float(self.track.lane_d(lane, s_m)) + offset_m
        self.host = self._add_vehicle(s_m, d, speed_mps, HOST_COLOR, True, self.config.host_visible)
        return self.host

    def spawn_agents(self, n: int | None = None, rng: np.random.Generator | None = None) -> list[Vehicle]:
        """Spawn ``n`` agents (default ``config.n_agents``) on free slots ahead of and behind the host (or
        around s = 0 without a host): slots every ``spawn_spacing_m`` in every lane, drawn without replacement
        from ``rng`` (default: the world's seeded generator), skipping slots closer than the spacing to a car
        in the same lane. Returns the new agents."""
        n = self.config.n_agents if n is None else int(n)
        rng = self.rng if rng is None else rng
        track = self.track
        spacing = self.config.spawn_spacing_m
        s_ref = self._s[self.host.index] if self.host is not None else 0.0
        reach = (
            min(0.45 * track.length_m, spacing * max(4, n + 2)) if track.closed else spacing * max(4, n + 2)
        )
        offsets = np.arange(spacing, reach + 1e-9, spacing)
        offsets = np.concatenate([offsets, -offsets])
        slots = [(float(o), k) for o in offsets for k in range(track.n_lanes)]
        ahead = 2.0 * spacing
        order = rng.permutation(len(slots))
        new: list[Vehicle] = []
        for idx in order:
            if len(new) == n:
                break
            off, lane = slots[idx]
            s = s_ref + off
            if not track.closed and not (10.0 <= s <= track.length_m - 10.0):
                continue
            if not track.lane_usable_ahead(lane, float(track._wrap(s)), ahead):
                continue  # never spawn into a lane that ends (or does not exist) here
            d = float(track.lane_d(lane, s))
            if self._slot_taken(s, d, spacing):
                continue
            speed = rng.uniform(0.6, 0.9) * self.config.agent_max_speed_mps
            new.append(self.spawn_agent(s, lane, speed, rng=rng))
        if len(new) < n:
            raise BadInput(
                f"agents: only {len(new)} of {n} agents fit on track {track.name!r} "
                f"({spacing:g} m spawn spacing); ask for fewer agents"
            )
        return new

    def spawn_agent(
        self,
        s_m: float,
        lane: int,
        speed_mps: float,
        desired_speed_mps: float | None = None,
        rng: np.random.Generator | None = None,
        params: VehicleParams | None = None,
    ) -> Vehicle:
        """Place one agent at arc length s_m [m] on the centre of ``lane``; it starts at
        min(speed_mps, desired speed). The desired speed is drawn from ``rng`` (and re-drawn now and then, see
        ``AgentConfig.speed_change_period_s``) unless given, in which case it is fixed [m/s]. ``params``: this
        car's own body and dynamics (e.g. a long vehicle), default ``config.vehicle``."""
        rng = self.rng if rng is None else rng
        color = CAR_COLORS[len(self.agents) % len(CAR_COLORS)]
        if params is None and self.config.agent_shapes:
            length, width, height = self.config.agent_shapes[len(self.agents) % len(self.config.agent_shapes)]
            params = replace(self.config.vehicle, length_m=length, width_m=width, height_m=height)
        vehicle = self._add_vehicle(s_m, float(self.track.lane_d(lane, s_m)), speed_mps, color, False, True,
                                    params=params)
        self._traffic.add(vehicle.index, lane, rng, self.t)
        if desired_speed_mps is not None:  # a fixed desired speed (never re-drawn)
            self._traffic.v0[-1] = desired_speed_mps
            self._traffic.next_speed_t[-1] = math.inf
        self._X[vehicle.index, VX] = min(speed_mps, float(self._traffic.v0[-1]))
        self.agents.append(vehicle)
        return vehicle

    def spawn_oncoming(self, n: int, rng: np.random.Generator | None = None, speed_mps: float | None = None
                       ) -> list[Vehicle]:
        """Spawn ``n`` cars on the opposite carriageway of an imported road, driving against s, on free slots
        every ``spawn_spacing_m`` ahead of the host (or of s = 0), in the opposite driving lanes."""
        rng = self.rng if rng is None else rng
        track = self.track
        if n <= 0:
            return []
        if track.n_opposite == 0:
            raise BadInput(f"oncoming agents: track {track.name!r} has no opposite carriageway")
        spacing = self.config.spawn_spacing_m
        s_ref = self._s[self.host.index] if self.host is not None else 0.0
        slots = [(float(o), k) for o in np.arange(2 * spacing, 2 * spacing * (n + 3), spacing)
                 for k in range(track.n_opposite)]
        new: list[Vehicle] = []
        for idx in rng.permutation(len(slots)):
            if len(new) == n:
                break
            off, k = slots[idx]
            s = s_ref + off
            if not track.closed and not (20.0 <= s <= track.length_m - 10.0):
                continue
            s = float(track._wrap(s))
            d = float(track.opposite_lane_d(k, s))
            if not math.isfinite(d) or self._slot_taken(s, d, spacing):
                continue
            v0 = float(rng.uniform(0.6, 0.9) * self.config.agent_max_speed_mps) if speed_mps is None else speed_mps
            color = CAR_COLORS[(len(self.agents) + len(self.oncoming)) % len(CAR_COLORS)]
            vehicle = self._add_vehicle(s, d, v0, color, False, True, reverse=True)
            self._oncoming.add(vehicle.index, k, v0)
            self.oncoming.append(vehicle)
            new.append(vehicle)
        if len(new) < n:
            raise BadInput(f"oncoming agents: only {len(new)} of {n} fit on track {track.name!r}")
        return new

    def _slot_taken(self, s: float, d: float, spacing: float) -> bool:
        if not self.vehicles:
            return False
        ds = self._s - s
        if self.track.closed:
            L = self.track.length_m
            ds = np.mod(ds + 0.5 * L, L) - 0.5 * L
        same_lane = np.abs(self._d - d) < 0.5 * float(self.track.lane_width_m)
        return bool(np.any(same_lane & (np.abs(ds) < spacing - 1e-6)))

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance ``n`` fixed steps of ``config.dt_s``: agents update their commands every
        ``agents.control_period_s``, the host keeps its last command, all cars move by the single-track
        model; contacts between cars are detected at every step."""
        dt = self.config.dt_s
        n_agents = len(self._traffic) + len(self._oncoming)
        for _ in range(int(n)):
            if n_agents and self._k % self._control_every == 0:
                self._control_agents()
            self._X = step_dynamics(self._X, self._steer_cmd, self._accel_cmd, self._P, dt)
            self._k += 1
            self.t = self._k * dt
            self._s_valid[:] = False
            self._detect_contacts()
        self._push_poses()

    def _control_agents(self) -> None:
        snap = self.snapshot()
        if len(self._traffic):
            steer, accel = self._traffic.control(self._X, self._P, self._k_us, snap, self.t, self.rng)
            ai = self._traffic.vehicle_index
            self._steer_cmd[ai] = steer
            self._accel_cmd[ai] = accel
            if not self.track.closed and self.config.recycle_agents:
                self._recycle_agents(snap)
        if len(self._oncoming):
            steer, accel, recycle = self._oncoming.control(self._X, self._P, self._k_us, snap)
            oi = self._oncoming.vehicle_index
            self._steer_cmd[oi] = steer
            self._accel_cmd[oi] = accel
            for i in recycle:  # open road: re-enter at the far end, same lane and speed
                k = int(self._oncoming.lane[list(oi).index(i)])
                s = self.track.length_m - 12.0
                d = float(self.track.opposite_lane_d(k, s))
                if not math.isfinite(d) or self._slot_taken(s, d, self.config.spawn_spacing_m):
                    continue
                pose = np.asarray(self.track.pose(s, d), dtype=float)
                self._X[i, [X, Y, YAW]] = pose[0], pose[1], pose[3] + math.pi
                self._X[i, VY] = 0.0
                self._X[i, R] = 0.0
                self._relocate(i)

    def _recycle_agents(self, snap: TrafficSnapshot) -> None:
        """Open road: an agent within 25 m of the end re-enters at s = 12 m (a free slot in a lane that goes
        on), so traffic does not pile up at the end of the road."""
        tr = self._traffic
        for a, i in enumerate(tr.vehicle_index):
            if snap.s[i] < self.track.length_m - 25.0:
                continue
            s = 12.0
            for lane in sorted(range(self.track.n_lanes), key=lambda k: abs(k - int(tr.lane[a]))):
                if not self.track.lane_usable_ahead(lane, s, 60.0):
                    continue
                d = float(self.track.lane_d(lane, s))
                if self._slot_taken(s, d, self.config.spawn_spacing_m):
                    continue
                pose = np.asarray(self.track.pose(s, d), dtype=float)
                self._X[i, [X, Y, YAW]] = pose[0], pose[1], pose[3]
                self._X[i, VY] = 0.0
                self._X[i, R] = 0.0
                tr.lane[a] = lane
                tr.lc_from_d[a] = 0.0
                tr.lc_t0[a] = -math.inf
                self._relocate(int(i))
                break

    def snapshot(self) -> TrafficSnapshot:
        """Lane coordinates, speeds and sizes of all cars now (index = vehicle id)."""
        s, d = self.lane_coordinates()
        v0 = np.full(len(self.vehicles), self.config.host_max_speed_mps)
        headway = np.full(len(self.vehicles), 1.2)
        ai = self._traffic.vehicle_index
        v0[ai] = self._traffic.v0
        headway[ai] = self._traffic.headway
        return TrafficSnapshot(
            s=s,
            d=d,
            v=self._X[:, VX].copy(),
            length=self._length,
            half_width=self._half_width,
            v0=v0,
            headway=headway,
            claim=self._claim.copy(),
        )

    def claim_lane(self, vehicle: Vehicle, lane: int | None) -> None:
        """Announce that ``vehicle`` (typically the host) is moving into ``lane`` (None: no claim); agents
        then treat it as occupying that lane too (they yield behind it and do not merge next to it)."""
        self._claim[vehicle.index] = -1 if lane is None else int(lane)

    def lane_occupancy(self, margin_m: float, claimed: bool = False) -> np.ndarray:
        """(N, n_lanes) bool: the lanes each car's body overlaps now, its half width widened by ``margin_m``
        per side [m]; with ``claimed`` every agent also counts in the lane it keeps or is moving into."""
        s, d = self.lane_coordinates()
        occ = lane_occupancy(d, self._half_width, self.track, margin_m, s)  # lanes along s (imported roads)
        if claimed:
            tr = self._traffic
            occ[tr.vehicle_index, tr.lane] = True
        return occ

    def lead_vehicle(
        self,
        vehicle: Vehicle,
        lane: int | None = None,
        margin_m: float = 0.2,
        occupancy: np.ndarray | None = None,
    ) -> LeadVehicle | None:
        """The nearest car ahead of ``vehicle`` that occupies a lane ``vehicle`` occupies or ``lane`` (the lane
        it keeps or moves into): the one "radar" of the host's longitudinal control and of the ground-truth
        driver. Occupancy is :meth:`lane_occupancy` with ``margin_m`` [m] unless given; the gap is measured
        along the centerline, scaled to the follower's lateral offset, minus the two half lengths. None: no car
        ahead."""
        if len(self.vehicles) < 2:
            return None
        track = self.track
        s_all, d_all = self.lane_coordinates()
        occ = self.lane_occupancy(margin_m) if occupancy is None else occupancy
        i = vehicle.index
        uses = occ[i].copy()
        if lane is not None:
            uses[lane] = True
        mask = occ[:, uses].any(axis=1)
        mask[i] = False
        ds = signed_gap_s(s_all, track.length_m, track.closed)[i : i + 1]
        lead, dist = nearest_in_lanes(ds, mask[None, :], ahead=True)
        j = int(lead[0])
        if j < 0:
            return None
        k = float(track.curvature(float(s_all[i])))
        gap = float(dist[0]) * (1.0 - k * float(d_all[i])) - 0.5 * (
            vehicle.params.length_m + self.vehicles[j].params.length_m
        )
        return LeadVehicle(index=j, gap_m=gap, speed_mps=float(self._X[j, VX]))

    def lane_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Centerline arc length s [m] and lateral offset d [m] of every car's CG now (index = vehicle id).

        Tracked incrementally: the last projection is advanced by the distance driven since, then refined by
        Newton steps on the track geometry until the correction is below 5 cm (then the result is accurate to
        ~0.1 mm; ``ground_truth`` uses ``Track.frenet``)."""
        stale = ~self._s_valid
        if stale.any():
            idx = np.flatnonzero(stale)
            xy = self._X[idx][:, [X, Y]]
            track = self.track
            s0 = self._s[idx]
            k0 = np.asarray(track.curvature(s0))
            along_s = np.cos(self._X[idx, YAW] - np.asarray(track.heading(s0)))  # -1 for oncoming cars
            s = s0 + along_s * self._X[idx, VX] * (self.t - self._s_t[idx]) / np.maximum(1.0 - k0 * self._d[idx], 0.05)
            for _ in range(8):
                pose = track.pose(s)
                rx, ry = xy[:, 0] - pose[:, 0], xy[:, 1] - pose[:, 1]
                c, sn = np.cos(pose[:, 3]), np.sin(pose[:, 3])
                along, d = rx * c + ry * sn, -rx * sn + ry * c
                k = np.asarray(track.curvature(s))
                s = s + along / np.maximum(1.0 - k * d, 0.05)
                s = np.mod(s, track.length_m) if track.closed else np.clip(s, 0.0, track.length_m)
                # After a Newton step from within 5 cm, s is off by ~|κ| along² < 0.1 mm and d (measured at
                # the previous s) by less still.
                if float(np.abs(along).max()) < 0.05:
                    break
            self._s[idx] = s
            self._d[idx] = d
            self._s_t[idx] = self.t
            self._s_valid[idx] = True
        return self._s.copy(), self._d.copy()

    # ------------------------------------------------------------------ poses and contacts
    def _attitude(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """z [m], pitch and roll [rad] (ISO 8855) of cars ``idx``: on the road surface, following its slope
        and bank (zeros on a flat track)."""
        yaw = self._X[idx, YAW]
        if self._has_relief:
            s, d = self.lane_coordinates()
            s, d = s[idx], d[idx]
            z = self.track.pose(s, d)[:, 2]
            h = 0.5
            dz_ds = (self.track.pose(s + h, d)[:, 2] - self.track.pose(s - h, d)[:, 2]) / (2 * h)
            # Road slope along the car's heading; rolls with the bank.
            head = np.asarray(self.track.heading(s))
            psi = wrap_angle(yaw - head)
            pitch = -np.arctan(dz_ds * np.cos(psi))
            roll = np.asarray(self.track.bank(s)) * np.cos(psi)
        else:
            z = np.zeros(len(idx))
            pitch = np.zeros(len(idx))
            roll = np.zeros(len(idx))
        return z, pitch, roll

    def _orientation_and_z(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quaternions (M, 4) xyzw and z (M,) of cars ``idx``."""
        yaw = self._X[idx, YAW]
        z, pitch, roll = self._attitude(idx)
        cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
        cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
        cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
        q = np.stack(
            [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ],
            axis=1,
        )
        return q, z

    def _push_poses(self, idx: list[int] | np.ndarray | None = None) -> None:
        """Move the PyBullet bodies of cars ``idx`` (default: all) to their current states."""
        if not self.vehicles or self.client < 0:
            return
        idx = np.arange(len(self.vehicles)) if idx is None else np.asarray(idx, dtype=int)
        q, z = self._orientation_and_z(idx)
        for m, i in enumerate(idx):
            p.resetBasePositionAndOrientation(
                self._bodies[i], (self._X[i, X], self._X[i, Y], z[m]), q[m], physicsClientId=self.client
            )

    def _near_pairs(self) -> list[tuple[int, int]]:
        """Car pairs whose bounding circles overlap (candidates for a contact). Also sets how many steps
        no pair can close the smallest remaining clearance, so the next checks can be skipped."""
        n = len(self.vehicles)
        if n < 2:
            return []
        dx = self._X[:, X][:, None] - self._X[:, X][None, :]
        dy = self._X[:, Y][:, None] - self._X[:, Y][None, :]
        lim = self._reach[:, None] + self._reach[None, :]
        dist = np.sqrt(dx * dx + dy * dy) - lim
        iu = np.triu_indices(n, 1)
        clearance = dist[iu]
        gap = float(clearance.min())
        if gap > 0.0:
            # Two cars close at most 2 v_max + Δv per second; 2 m/s margin for the speed gained meanwhile.
            v_close = 2.0 * float(np.abs(self._X[:, VX]).max()) + 2.0
            self._contact_free_steps = int(gap / (v_close * self.config.dt_s))
            return []
        self._contact_free_steps = 0
        hit = clearance <= 0.0
        return list(zip(iu[0][hit].tolist(), iu[1][hit].tolist()))

    def _query(self, pairs: list[tuple[int, int]]) -> set[tuple[int, int]]:
        out = set()
        for a, b in pairs:
            if p.getClosestPoints(self._bodies[a], self._bodies[b], 0.0, physicsClientId=self.client):
                out.add((a, b))
        return out

    def _detect_contacts(self) -> None:
        if self._contact_free_steps > 0:
            self._contact_free_steps -= 1
            return
        pairs = self._near_pairs()
        if not pairs and not self._touching:
            return
        touching = set()
        if pairs:
            self._push_poses(sorted({i for pr in pairs for i in pr}))
            touching = self._query(pairs)
        for pr in touching - self._touching:
            self.contact_events.append((self.t, pr[0], pr[1]))
        self._touching = touching

    def contacts(self) -> list[tuple[int, int]]:
        """Vehicle id pairs (a < b) whose bodies touch now (PyBullet ``getClosestPoints`` at distance 0)."""
        pairs = self._near_pairs()
        if pairs:
            self._push_poses(sorted({i for pr in pairs for i in pr}))
        return sorted(self._query(pairs))

    @property
    def lane_changes(self) -> int:
        """Lane changes the agents have started so far."""
        return self._traffic.lane_changes

    @property
    def traffic(self) -> AgentTraffic:
        """The agents' decision state (desired speeds, lanes, lane-change log)."""
        return self._traffic

    # ------------------------------------------------------------------ ground truth
    def _pose_matrix(self, i: int) -> np.ndarray:
        z, pitch, roll = self._attitude(np.array([i]))
        return vehicle_pose_matrix(
            float(self._X[i, X]),
            float(self._X[i, Y]),
            float(self._X[i, YAW]),
            float(z[0]),
            float(pitch[0]),
            float(roll[0]),
        )

    def ground_truth(self, vehicle: Vehicle) -> LaneGroundTruth:
        """Exact lane-relative state of ``vehicle`` from the track geometry (``Track.frenet``): its lane is the
        one containing its CG (the nearest lane when off the road)."""
        track = self.track
        row = self._X[vehicle.index]
        s_arr, d_arr = track.frenet(np.array([[row[X], row[Y]]]))
        s, d = float(s_arr[0]), float(d_arr[0])
        lane = int(track.lane_at(s, d))
        if lane < 0:  # off the host's lanes: the nearest lane that exists here
            present = track.present_lanes(s) or list(range(track.n_lanes))
            lane = int(min(present, key=lambda g: abs(float(track.lane_d(g, s)) - d)))
        dc = float(track.lane_d(lane, s))
        # the lane centre's own direction (lanes of varying width or offset are not parallel to the centerline)
        d1 = float(track.lane_d(lane, s, 1)) if hasattr(track, "legs") else 0.0
        k = float(track.curvature(s))
        lane_heading = float(track.heading(s)) + math.atan2(d1, 1.0 - k * dc)
        return LaneGroundTruth(
            s_m=s,
            lane=lane,
            offset_m=d - dc,
            heading_rad=float(wrap_angle(row[YAW] - lane_heading)),
            curvature_1pm=float(track.lane_curvature(lane, s)),
            lane_width_m=float(track.lane_width(lane, s)),
        )

    def state_array(self) -> np.ndarray:
        """(N, 7) copy of all car states, columns ``sim.vehicle.STATE_COLUMNS`` (index = vehicle id)."""
        return self._X.copy()

    def speeds(self) -> np.ndarray:
        """Longitudinal speed of every car [m/s] (index = vehicle id)."""
        return self._X[:, VX].copy()

    def steering(self) -> np.ndarray:
        """Actual road-wheel angle of every car [rad]."""
        return self._X[:, STEER].copy()
