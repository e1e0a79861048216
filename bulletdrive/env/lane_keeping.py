"""``bulletdrive/LaneKeeping-v0``: lane keeping in the closed loop of ``drive`` as a Gymnasium environment.

One step applies the agent's steering (and, in the "steer_accel" action mode, acceleration) for ``step_s``
(default one camera period, 0.1 s at 10 Hz) of :class:`~bulletdrive.drive.runner.ClosedLoop` ticks: the very
step implementation of ``drive``, with the agent in place of the lateral controller (and of the longitudinal
one when it commands the acceleration). Keys, units and the reward are listed in docs/formats.md.

Reward per step: ``1 - (e / e_max)^2 - steer_rate_weight (Δδ / (δ̇_max Δt))^2
- jerk_weight (Δa / (2 m/s^3 Δt))^2`` with e the lateral offset of the CG from the centre of the host's lane
at the end of the step, e_max = lane width / 2 - car width / 2 (the body touches a line), Δδ and Δa the
change of the steering and acceleration commands over the step of length Δt, δ̇_max the actuator's rate
limit; ``-departure_penalty`` on a step that ends in a lane departure or a collision."""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bulletdrive.env.config import SPACE_FIELDS, EnvConfigError, LaneKeepingConfig, from_mapping
from bulletdrive.types import VehicleParams

JERK_REF_MPS3 = 2.0
"""Longitudinal jerk that costs ``jerk_weight`` per step [m/s^3]."""
LANE_KEYS = ("offset_m", "heading_rad", "curvature_1pm")
VEHICLE_KEYS = ("speed_mps", "lateral_speed_mps", "yaw_rate_radps", "steer_rad")
ESTIMATE_KEYS = ("valid", "offset_available", "offset_m", "heading_rad", "curvature_available",
                 "curvature_1pm")


def _box(low: list[float], high: list[float]) -> spaces.Box:
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


class LaneKeepingEnv(gym.Env):
    """Lane keeping with the simulator's closed loop (see the module docstring).

    ``config``: a :class:`LaneKeepingConfig` or a dict of its fields; keyword arguments override fields
    (``gymnasium.make("bulletdrive/LaneKeeping-v0", observation="camera", width=160, height=120)``).
    ``reset(options=...)`` takes a config or a dict of fields for this and the following episodes; fields
    that shape the spaces (observation, action, width, height) cannot change after ``make``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: LaneKeepingConfig | dict[str, Any] | None = None,
                 render_mode: str | None = None, **fields: Any) -> None:
        cfg = from_mapping(config)
        self.config = cfg.replace(**fields) if fields else cfg
        if render_mode not in (None, "rgb_array"):
            raise EnvConfigError("render_mode", f'expected None or "rgb_array", got {render_mode!r}')
        self.render_mode = render_mode
        self._check_world(self.config)
        self.params = VehicleParams()
        self.action_space = self._action_space()
        self.observation_space = self._observation_space()
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._step_s(self.config)}
        self._loop: Any = None
        self._perception: Any = None
        self._perception_key: tuple | None = None

    # ------------------------------------------------------------------ spaces
    def _action_space(self) -> spaces.Box:
        p = self.params
        if self.config.action == "steer":
            return _box([-p.steer_max_rad], [p.steer_max_rad])
        return _box([-p.steer_max_rad, -p.decel_max_mps2], [p.steer_max_rad, p.accel_max_mps2])

    def _observation_space(self) -> spaces.Dict:
        cfg, smax = self.config, self.params.steer_max_rad
        vehicle = _box([-10.0, -20.0, -5.0, -smax], [80.0, 20.0, 5.0, smax])
        if cfg.observation == "exact":
            lane = _box([-20.0, -math.pi, -1.0], [20.0, math.pi, 1.0])
            return spaces.Dict({"lane": lane, "vehicle": vehicle})
        if cfg.observation == "estimate":
            est = _box([0, 0, -20.0, -math.pi, 0, -1.0], [1, 1, 20.0, math.pi, 1, 1.0])
            return spaces.Dict({"estimate": est, "vehicle": vehicle})
        image = spaces.Box(0, 255, (cfg.height, cfg.width, 3), dtype=np.uint8)
        return spaces.Dict({"image": image, "vehicle": vehicle})

    # ------------------------------------------------------------------ configuration
    @staticmethod
    def _step_s(cfg: LaneKeepingConfig) -> float:
        return cfg.step_s if cfg.step_s is not None else 1.0 / cfg.camera_hz

    @staticmethod
    def _check_world(cfg: LaneKeepingConfig) -> None:
        """The fields that name files or presets: the track, the lane on it, the controller preset."""
        from bulletdrive.control import load_preset
        from bulletdrive.errors import BadInput
        from bulletdrive.track import load_track

        try:
            track = load_track(cfg.track)
        except (FileNotFoundError, BadInput) as e:
            raise EnvConfigError("track", str(e)) from None
        if cfg.lane is not None and cfg.lane >= track.n_lanes:
            raise EnvConfigError("lane", f"{track.name} has lanes 0..{track.n_lanes - 1}, got {cfg.lane}")
        try:
            load_preset(cfg.controller)
        except (FileNotFoundError, BadInput) as e:
            raise EnvConfigError("controller", str(e)) from None

    def _apply_options(self, options: dict[str, Any] | None) -> None:
        if not options:
            return
        if not isinstance(options, dict):
            raise EnvConfigError("config", f"reset options: expected a dict, got {type(options).__name__}")
        if "config" in options and len(options) > 1:
            raise EnvConfigError("config", "reset options: give either {'config': ...} or fields, not both")
        cfg = from_mapping(options.get("config", options), base=self.config)
        for name in SPACE_FIELDS:
            if getattr(cfg, name) != getattr(self.config, name):
                raise EnvConfigError(name, "shapes the observation/action space; make a new environment to "
                                           "change it")
        self._check_world(cfg)
        self.config = cfg

    def _setup(self, seed: int) -> Any:
        from bulletdrive.drive.runner import DriveSetup

        cfg = self.config
        images = cfg.observation == "camera" or cfg.perception != "exact" or self.render_mode is not None
        # Without any image the EGL plugin (about 1 s per world) is not worth loading.
        renderer = cfg.renderer if images else "tiny"
        return DriveSetup(track=cfg.track, agents=cfg.agents, distance_m=cfg.distance_m, laps=1.0,
                          controller=cfg.controller, seed=seed, camera_hz=cfg.camera_hz,
                          perception_latency_s=cfg.perception_latency_s, renderer=renderer,
                          start_s_m=cfg.start_s_m, lane=cfg.lane, start_speed_mps=cfg.start_speed_mps,
                          blank_camera=cfg.blank_camera, max_standstill_s=cfg.max_standstill_s,
                          width=cfg.width, height=cfg.height, perception_config=cfg.perception_config,
                          runtime=cfg.runtime)

    def _perception_for(self, setup: Any) -> Any:
        """The perception pipeline, made once and reused (reset) while its fields stay the same."""
        from bulletdrive.drive.runner import make_drive_perception
        from bulletdrive.sim.camera import Camera

        cfg = self.config
        key = (cfg.perception, cfg.runtime, cfg.perception_config, cfg.width, cfg.height)
        if key != self._perception_key:
            camera = Camera().scaled(cfg.width, cfg.height)
            self._perception = make_drive_perception(cfg.perception, camera, setup)
            self._perception_key = key
        return self._perception

    # ------------------------------------------------------------------ the Gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode. ``seed`` seeds the world exactly as ``drive --seed`` does (the same seed, the
        same agents and trajectory); without it the seed is drawn from the environment's generator."""
        from bulletdrive.drive.runner import ClosedLoop

        super().reset(seed=seed)
        self._apply_options(options)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self._close_loop()
        setup = self._setup(episode_seed)
        cfg = self.config
        self._loop = ClosedLoop(cfg.perception, setup, perception=self._perception_for(setup), lateral=False,
                                images=cfg.observation == "camera")
        loop = self._loop
        dt = loop.world.config.dt_s
        self._ticks = loop.cam_every if cfg.step_s is None else max(1, round(cfg.step_s / dt))
        self.metadata = {**self.metadata, "render_fps": 1.0 / (self._ticks * dt)}
        self._steps = 0
        self._prev_cmd: tuple[float, float] | None = None
        self._contacts = 0
        self._seed = episode_seed
        loop.sense()
        self._update_lane_state()
        return self._observation(), self._info(departed=False, collided=False)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one step of ``step_s``; ends early at a lane departure or a collision."""
        if self._loop is None:
            raise RuntimeError("call reset() before step()")
        steer, accel = self._decode(action)
        loop = self._loop
        departed = collided = False
        for _ in range(self._ticks):
            if not loop.tick(steer, accel):
                break
            departed, collided = self._departed(), self._collided()
            if departed or collided:
                break
        loop.sense()
        self._update_lane_state()
        self._steps += 1
        terminated = departed or collided or loop.end_reason == "left the road"
        # The loop itself would stop at its next control tick once the distance is reached: end this step.
        truncated = not terminated and (loop.done or loop.distance_now_m() >= loop.distance_m
                                        or (self.config.max_steps is not None
                                            and self._steps >= self.config.max_steps))
        reward = -self.config.departure_penalty if terminated else self._reward()
        return self._observation(), reward, terminated, truncated, self._info(departed, collided)

    def render(self) -> np.ndarray | None:
        """The ego camera image now (uint8 H x W x 3) in ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode != "rgb_array" or self._loop is None:
            return None
        loop = self._loop
        frame = loop.last_frame
        if frame is not None and frame.rgb is not None and frame.t == loop.t:
            return frame.rgb.copy()
        return np.ascontiguousarray(loop.renderer.render(loop.host.pose_matrix()).rgb).copy()

    def close(self) -> None:
        """Release the world (idempotent)."""
        self._close_loop()
        super().close()

    def _close_loop(self) -> None:
        if self._loop is not None:
            self._loop.close()
            self._loop = None

    # ------------------------------------------------------------------ step parts
    def _decode(self, action: Any) -> tuple[float, float | None]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected {self.action_space.shape[0]} finite numbers, got {action!r}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        return float(a[0]), (float(a[1]) if a.size > 1 else None)

    def _departed(self) -> bool:
        """The body crosses a line of the host's lane (as the ``lane_departures`` metric counts)."""
        c = self._loop.last_control
        track = self._loop.track
        return c is not None and abs(c.lat_err_m) + 0.5 * self.params.width_m > 0.5 * track.lane_width_m

    def _collided(self) -> bool:
        n = len(self._loop.collisions())
        new, self._contacts = n > self._contacts, n
        return new

    def _reward(self) -> float:
        cfg, loop, p = self.config, self._loop, self.params
        e_max = 0.5 * (loop.track.lane_width_m - p.width_m)
        e = self._lane[0]
        c = loop.last_control
        cmd = (c.steer_cmd, c.accel_cmd) if c is not None else (0.0, 0.0)
        prev, self._prev_cmd = self._prev_cmd or cmd, cmd
        dt = self._ticks * loop.world.config.dt_s
        steer_rate = (cmd[0] - prev[0]) / (p.steer_rate_max_radps * dt)
        jerk = (cmd[1] - prev[1]) / (JERK_REF_MPS3 * dt)
        comfort = cfg.steer_rate_weight * steer_rate**2 + cfg.jerk_weight * jerk**2
        return float(1.0 - (e / e_max) ** 2 - comfort)

    def _update_lane_state(self) -> None:
        """The exact lane state now: (offset of the CG from the centre of the host's lane [m], heading error
        [rad], lane curvature at the host [1/m]), from the track geometry (the camera frame's ground truth
        when one was taken now)."""
        loop = self._loop
        frame = loop.last_frame
        gt = frame.gt if frame is not None and frame.t == loop.t else loop.world.ground_truth(loop.host)
        track = loop.track
        d = gt.offset_m + track.lane_center_d(gt.lane)
        self._lane = (d - loop.lane_center_d, gt.heading_rad,
                      float(track.curvature_at(gt.s_m, loop.lane_center_d)))

    def _observation(self) -> dict[str, np.ndarray]:
        loop, space = self._loop, self.observation_space
        st = loop.host.state
        obs: dict[str, np.ndarray] = {"vehicle": np.array([st.vx, st.vy, st.yaw_rate, st.steer])}
        mode = self.config.observation
        if mode == "exact":
            obs["lane"] = np.array(self._lane)
        elif mode == "estimate":
            est = loop.last_frame.estimate
            vals = [est.valid, est.offset_available, est.offset_m, est.heading_rad, est.curvature_available,
                    est.curvature_1pm]
            obs["estimate"] = np.nan_to_num(np.array(vals, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        else:
            obs["image"] = np.ascontiguousarray(loop.last_frame.rgb, dtype=np.uint8).copy()
        for k, box in space.spaces.items():
            if box.dtype == np.float32:
                obs[k] = np.clip(obs[k], box.low, box.high).astype(np.float32)
        return {k: obs[k] for k in space.spaces}

    def _info(self, departed: bool, collided: bool) -> dict[str, Any]:
        loop = self._loop
        c = loop.last_control
        st = loop.host.state
        distance = loop.distance_now_m()
        end = loop.end_reason or ("distance reached" if distance >= loop.distance_m else "")
        return {"t_s": float(loop.t), "distance_m": float(distance), "seed": self._seed,
                "lateral_error_m": float(self._lane[0]), "x_m": float(st.x), "y_m": float(st.y),
                "yaw_rad": float(st.yaw), "speed_mps": float(st.vx),
                "steer_cmd_rad": float(c.steer_cmd) if c else 0.0,
                "accel_cmd_mps2": float(c.accel_cmd) if c else 0.0, "lane_departure": bool(departed),
                "collision": bool(collided), "end_reason": end, "frame": int(loop.frame)}
