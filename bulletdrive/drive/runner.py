"""The closed loop (design §11): the host drives itself with CNN-PP perception and a lateral + longitudinal
controller in the loop, among agents that change lanes.

Clocks (all simulated time, decoupled from wall time): physics at the world's fixed step (100 Hz); the camera
renders and perception runs every 1/camera_hz; its estimate reaches the controller ``perception_latency_s``
later (the controller compensates by odometry, using the estimate's image time); the controller runs at the
preset's ``rate_hz``. The loop ends when the distance is driven, when the host leaves the road, or when it has
stood still too long (for example after perception was lost for good).
"""
from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.control import load_preset, make_controller, make_longitudinal
from bulletdrive.drive.metrics import DriveLog
from bulletdrive.errors import BadInput
from bulletdrive.perception.memory import odometry_between
from bulletdrive.sim.camera import Camera
from bulletdrive.types import LaneGroundTruth, PathEstimate
from bulletdrive.video import PanelVideo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DriveSetup:
    """Everything :func:`run_drive` needs besides the model (all SI units)."""

    track: str = "track7"
    agents: int = 6
    distance_m: float | None = None
    """Distance to drive along the centerline [m]; None: ``laps`` × track length."""
    laps: float = 1.0
    controller: str = "mpc"
    seed: int = 0
    camera_hz: float = 10.0
    perception_latency_s: float = 0.05
    """Simulated time from image capture to the estimate reaching the controller [s]."""
    renderer: str = "auto"
    start_s_m: float = 0.0
    lane: int | None = None
    """Host lane (0 = rightmost); None: the middle lane."""
    start_speed_mps: float = 15.0
    blank_camera: tuple[tuple[float, float], ...] = ()
    """Simulated time intervals [t0, t1) in which the camera image is black (dropout injection) [s]."""
    max_standstill_s: float = 20.0
    """End the run (not completed) after standing still this long [s]."""
    width: int = 640
    height: int = 480
    perception_config: Any = None
    """A PerceptionConfig, a TOML path, or None for the perception defaults."""
    scene: Any = "plain"
    """Scene profile (``--scene``): plain, realistic or a TOML path (:mod:`bulletdrive.scene`); the camera
    stays the one perception is calibrated to, the light is drawn once per drive."""
    camera: str | None = None
    """Camera preset name or camera file (``--camera``); None: the default camera. It is scaled to ``width``
    at its own aspect ratio."""
    record_format: str = "jpeg"
    """Camera frames of ``record``: "jpeg", "png" (sensor_msgs CompressedImage) or "h264"
    (foxglove_msgs CompressedVideo, one Annex B frame per message)."""
    runtime: str = "fast"
    """Segmenter runtime (see ``bulletdrive.models.segmenter``: torch, onnxruntime, openvino, ..., fast).
    ``fast`` (OpenVINO int8 where available) is the default: on the 2-core CPU machine it runs DSUNet about
    5x faster than ONNX Runtime and 25x faster than PyTorch (docs/benchmarks.md)."""


@dataclass
class _Queued:
    ready_t: float
    estimate: PathEstimate
    frame: int


@dataclass
class DriveResult:
    """Metrics plus the per-frame/per-step log (for reports)."""

    metrics: dict[str, Any]
    log: DriveLog
    extra: dict[str, Any] = field(default_factory=dict)


class _Odometry:
    """(speed [m/s], yaw rate [rad/s], sideslip [rad]) of the CG since the previous camera frame, from the
    host's own poses: what the perception's line memory needs to move the last frames' line points into the
    current one."""

    def __init__(self) -> None:
        self._last: tuple[float, float, float, float] | None = None

    def update(self, t: float, st: Any) -> tuple[float, float, float] | None:
        last, self._last = self._last, (t, st.x, st.y, st.yaw)
        return None if last is None else odometry_between(*last, t, st.x, st.y, st.yaw)


@dataclass
class Frame:
    """What one camera period sensed: the frame index, the image time [s], the image (None when none was
    rendered: model "exact" without ``images``), the exact lane state, the estimate, and whether the camera
    was blanked (dropout injection)."""

    index: int
    t: float
    rgb: np.ndarray | None
    gt: LaneGroundTruth
    estimate: PathEstimate
    blank: bool


def drive_camera(setup: DriveSetup) -> Camera:
    """The host camera of a drive: ``setup.camera`` (preset/file) scaled to ``setup.width`` at its own aspect
    ratio, else the default camera at ``setup.width`` x ``setup.height``."""
    if not setup.camera:
        return Camera().scaled(setup.width, setup.height)
    from bulletdrive.cameras import load_camera

    cam = load_camera(setup.camera)
    h = max(2, int(round(setup.width * cam.height / cam.width / 2)) * 2)
    return cam if (cam.width, cam.height) == (setup.width, h) else cam.scaled(setup.width, h)


@dataclass
class ControlStep:
    """What the last control tick did (SI units)."""

    t: float
    """Time of the tick [s]."""
    steer_cmd: float
    """Commanded road-wheel angle [rad]."""
    accel_cmd: float
    """Commanded acceleration [m/s^2]."""
    lat_err_m: float
    """Lateral offset of the CG from the centre of the host's lane (left positive) [m]."""
    s_m: float
    """Centerline arc length of the CG [m]."""
    d_m: float
    """Lateral offset of the CG from the centerline [m]."""
    gap_m: float | None
    """Bumper gap to the car ahead in the host's lane(s) [m]; None: none."""


class ExactPerception:
    """Model ``"exact"``: the exact lane path from the track geometry (``PathEstimate.from_ground_truth``)
    in place of CNN-PP. It needs no image, so a loop with it renders none unless asked (a reference for
    controllers and the fast mode of the Gymnasium environment). A blanked camera gives an invalid
    estimate."""

    needs_image = False
    last_prob: np.ndarray | None = None

    def reset(self) -> None:
        """Nothing to forget (the :class:`~bulletdrive.perception.Perception` interface)."""

    def estimate(self, gt: LaneGroundTruth, t: float, blank: bool = False) -> PathEstimate:
        """The exact path seen from the host at time ``t`` [s]."""
        if blank:
            return PathEstimate(valid=False, reason="camera blank", t=t)
        return PathEstimate.from_ground_truth(gt.offset_m, gt.heading_rad, gt.curvature_1pm, gt.lane_width_m,
                                              t=t)


def make_drive_perception(model: str, camera: Camera, setup: DriveSetup) -> Any:
    """The perception of a closed loop: :class:`ExactPerception` for "exact", else CNN-PP for ``model`` with
    the setup's perception config and runtime."""
    if model == "exact":
        return ExactPerception()
    from bulletdrive.perception import make_perception

    return make_perception(model, camera, _perception_config(setup.perception_config), runtime=setup.runtime)


def _resolve(setup: DriveSetup) -> tuple[Any, Any, float, int]:
    """Check ``setup`` and load what it names: (track, controller preset, distance [m], host lane)."""
    from bulletdrive.track import load_track

    if setup.camera_hz <= 0 or not math.isfinite(setup.camera_hz):
        raise BadInput(f"--camera-hz: expected a positive number, got {setup.camera_hz}")
    if setup.agents < 0:
        raise BadInput(f"--agents: expected >= 0, got {setup.agents}")
    try:
        track = load_track(setup.track)
    except FileNotFoundError as e:
        raise BadInput(f"--track: {e}") from None
    preset = load_preset(setup.controller)
    if setup.distance_m is not None:
        distance = setup.distance_m
    elif track.closed:
        distance = setup.laps * track.length_m
    else:  # an open road is driven to its end (less a car length)
        distance = max(0.0, track.length_m - setup.start_s_m - 10.0)
    if not (distance > 0 and math.isfinite(distance)):
        raise BadInput(f"--laps/--distance: expected a positive distance, got {distance}")
    lane = track.default_lane if setup.lane is None else int(setup.lane)
    if not 0 <= lane < track.n_lanes:
        raise BadInput(f"lane {lane}: {track.name} has lanes 0..{track.n_lanes - 1}")
    return track, preset, float(distance), lane


class ClosedLoop:
    """The closed loop of ``drive`` as a steppable object: :meth:`tick` advances one physics step (the
    world's fixed step, 100 Hz); on the ticks where they are due it first takes a camera frame (render, label,
    perceive: :meth:`sense`), hands estimates whose latency has passed to the controller, and runs it. Both
    ``drive`` (:func:`run_drive_loop`) and the Gymnasium environment (:mod:`bulletdrive.env`) loop over it.

    ``perception``: a pipeline to reuse (it is reset; default: one made for ``model``); ``lateral``: False
    builds no lateral controller, then every :meth:`tick` must be given the steering; ``images``: render the
    camera image even when the perception needs none (model "exact"); ``video`` / ``record``: the Fig. 2 video
    and the MCAP log. ``hooks``: objects with any of ``start(loop)`` (before the first tick),
    ``before_tick(loop)`` (every tick, before sensing: scripted scenarios), ``image(loop, t, rgb, mask) ->
    (rgb, mask)`` (every camera frame, after the blank-camera injection: perception fault injection) and
    ``estimate(loop, t, estimate) -> estimate`` (every perception output: wrong-estimate injection).

    Use as a context manager; :meth:`finish` closes the outputs and returns the :class:`DriveResult`; leaving
    the context without it (or by an exception) removes the half-written outputs."""

    def __init__(self, model: str = "dsunet", setup: DriveSetup = DriveSetup(), *, perception: Any = None,
                 lateral: bool = True, images: bool = False, video: str | Path | None = None,
                 record: str | Path | None = None, hooks: Sequence[Any] = ()) -> None:
        from bulletdrive.sim.world import World, WorldConfig

        self.model, self.setup, self.hooks = str(model), setup, tuple(hooks)
        self.track, self.preset, self.distance_m, self.lane = _resolve(setup)
        self.camera = drive_camera(setup)
        if perception is None:
            perception = make_drive_perception(self.model, self.camera, setup)
        else:
            perception.reset()
        self.perception = perception
        self.oracle = self.model == "oracle"
        self.needs_rgb = bool(images or video is not None or record is not None
                              or getattr(perception, "needs_image", True))
        self._recorder: Any = None
        self._writer: PanelVideo | None = None
        self._open = True
        self._wall0 = time.perf_counter()
        from bulletdrive.scene import load_scene
        from bulletdrive.scene.session import SceneUnit

        self.scene = SceneUnit.for_drive(load_scene(setup.scene), setup.seed, self.track, self.camera)
        self.world = World(self.scene.track_for(self.track), self.scene.world_config(
            WorldConfig(n_agents=setup.agents, seed=setup.seed, renderer=setup.renderer)), reuse_client=True)
        try:
            self._spawn(lateral)
            self._open_sinks(video, record)
        except BaseException:
            self.close()
            raise
        self._init_state()
        for h in self.hooks:
            if hasattr(h, "start"):
                h.start(self)

    # ------------------------------------------------------------------ set-up
    def _spawn(self, lateral: bool) -> None:
        from bulletdrive.sim.render import Renderer

        setup, world = self.setup, self.world
        self.host = world.spawn_host(setup.start_s_m, self.lane, speed_mps=setup.start_speed_mps)
        if setup.agents:
            world.spawn_agents(setup.agents, rng=np.random.default_rng([setup.seed, 1]))
        self.scene.dress(world)
        self.renderer = Renderer(world, self.camera, setup.renderer, lighting=self.scene.drive_lighting())
        self.lat = make_controller(self.preset, self.host.params) if lateral else None
        self.lon = make_longitudinal(self.preset, self.host.params)
        dt = world.config.dt_s
        self.ctrl_every = max(1, int(round(1.0 / (self.preset.rate_hz * dt))))
        """Physics ticks per control tick."""
        self.cam_every = max(1, int(round(1.0 / (setup.camera_hz * dt))))
        """Physics ticks per camera frame."""
        self.dt_ctrl = self.ctrl_every * dt

    def _open_sinks(self, video: str | Path | None, record: str | Path | None) -> None:
        self._recorder = (_open_recorder(record, self.camera, self.track, self.setup.record_format,
                                         self.setup.camera_hz) if record else None)
        self._writer = PanelVideo(video, self.camera) if video else None

    def _init_state(self) -> None:
        track = self.track
        self.lane_center_d = float(track.lane_d(self.lane, self.setup.start_s_m))
        self.dlog = DriveLog(lane_width_m=track.lane_width_m, car_half_width_m=0.5 * self.host.params.width_m)
        self._queue: deque[_Queued] = deque()
        self._odo = _Odometry()
        self.path: PathEstimate | None = None
        """The estimate the controller uses now (the newest whose latency has passed)."""
        self._s_prev = float(self.world.lane_coordinates()[0][self.host.index])
        self.driven_m = 0.0
        """Distance driven along the centerline [m]."""
        self._still_since: float | None = None
        self.end_reason = ""
        """Why the run ended ("distance reached", "left the road", "stood still"); "" while it runs."""
        self.k = 0
        """Physics ticks done."""
        self.frame = 0
        """Camera frames taken."""
        self._sensed_k = -1
        self.last_frame: Frame | None = None
        self.last_control: ControlStep | None = None

    # ------------------------------------------------------------------ stepping
    @property
    def t(self) -> float:
        """Simulated time now [s]."""
        return self.world.t

    @property
    def done(self) -> bool:
        """The run has ended (distance driven, left the road or stood still)."""
        return bool(self.end_reason)

    def tick(self, steer: float | None = None, accel: float | None = None) -> bool:
        """One physics step. On a control tick the controller's steering [rad] / acceleration [m/s^2] are
        replaced by ``steer`` / ``accel`` when given. Returns False, without stepping, once the run has
        ended."""
        if self.done:
            return False
        for h in self.hooks:
            if hasattr(h, "before_tick"):
                h.before_tick(self)
        self.sense()
        t = self.world.t
        while self._queue and self._queue[0].ready_t <= t + 1e-9:
            self.path = self._queue.popleft().estimate
        if self.k % self.ctrl_every == 0:
            self._control(t, steer, accel)
            if self.done:
                return False
        self.world.step(1)
        self.k += 1
        return True

    def sense(self) -> Frame | None:
        """Take the camera frame of this tick if one is due and not yet taken (idempotent; :meth:`tick` calls
        it): render, label, inject, perceive, log, queue for the controller, record. Returns the newest
        frame."""
        if self.k % self.cam_every or self._sensed_k == self.k:
            return self.last_frame
        self._sensed_k = self.k
        t = self.world.t
        rgb, gt, mask, render_ms = self._capture()
        blank = any(a <= t < b for a, b in self.setup.blank_camera)
        if blank:
            rgb = np.zeros_like(rgb) if rgb is not None else None
            mask = np.zeros_like(mask) if mask is not None else None
        for h in self.hooks:
            if hasattr(h, "image"):
                rgb, mask = h.image(self, t, rgb, mask)
        est = self._perceive(t, rgb, gt, mask, blank)
        for h in self.hooks:
            if hasattr(h, "estimate"):
                est = h.estimate(self, t, est)
        self.dlog.add_frame(t, gt, est, render_ms, blank)
        self._queue.append(_Queued(t + self.setup.perception_latency_s, est, self.frame))
        if self._recorder is not None:
            _record_frame(self._recorder, t, rgb, gt, est, self.frame)
        if self._writer is not None:
            self._writer.write(rgb, self.perception.last_prob, est)
        self.last_frame = Frame(self.frame, t, rgb, gt, est, blank)
        self.frame += 1
        return self.last_frame

    def _capture(self) -> tuple[np.ndarray | None, LaneGroundTruth, np.ndarray | None, float]:
        """(image or None, exact lane state, label mask (oracle) or None, render time [ms])."""
        from bulletdrive.sim.labels import make_labels

        rgb = seg = None
        render_ms = math.nan
        if self.needs_rgb:
            t_r = time.perf_counter()
            # Only the oracle's labels need the segmentation buffer.
            T = self.host.pose_matrix()
            res = self.renderer.render(T, segmentation=self.oracle, depth=self.scene.needs_depth())
            res = self.scene.finish(res, self.world, self.host, self.camera, T, self.scene.draw_fx())
            render_ms = 1e3 * (time.perf_counter() - t_r)
            rgb, seg = res.rgb, res.seg
        if self.oracle:  # the oracle needs the label mask; the other models only the ground truth
            labels = make_labels(self.world, self.host, self.camera, seg)
            return rgb, labels.gt, labels.mask, render_ms
        return rgb, self.world.ground_truth(self.host), None, render_ms

    def _perceive(self, t: float, rgb: np.ndarray | None, gt: LaneGroundTruth, mask: np.ndarray | None,
                  blank: bool) -> PathEstimate:
        odometry = self._odo.update(t, self.host.state)
        if not getattr(self.perception, "needs_image", True):
            return self.perception.estimate(gt, t, blank)
        return self.perception.process(rgb, t=t, gt_mask=mask if self.oracle else None, odometry=odometry)

    def _control(self, t: float, steer: float | None, accel: float | None) -> None:
        """One control tick: steering and acceleration (the controllers' unless given), command, log, and the
        end conditions."""
        st = self.host.state
        t_c = time.perf_counter()
        rec: dict[str, Any] | None = None
        if steer is None:
            if self.lat is None:
                raise ValueError("this closed loop has no lateral controller: tick() needs the steering")
            steer, rec = self.lat.update(st, self.path, self.dt_ctrl)
        lead = self.world.lead_vehicle(self.host, self.lane)
        gap, lead_v = (None, None) if lead is None else (lead.gap_m, lead.speed_mps)
        if accel is None:
            accel = self.lon.update(st, self.path, gap, lead_v, self.dt_ctrl)
        if rec is None:
            rec = {"path_status": self.lon.last_record.get("path_status", "")}
        steer, accel = float(steer), float(accel)
        ctrl_ms = 1e3 * (time.perf_counter() - t_c)
        self.host.command(steer, accel)
        s_now, d_now = self._advance_distance()
        self.lane_center_d = float(self.track.lane_d(self.lane, s_now))  # lanes may vary along s
        lat_err = d_now - self.lane_center_d
        self.dlog.add_step(t, st, lat_err, s_now, steer, accel, rec, self.lon.last_record, ctrl_ms, gap,
                           float(self.track.lane_curvature(self.lane, s_now)))
        if self._recorder is not None:
            self._recorder.write_odometry(t, st)
            self._recorder.write_vehicle(t, st.speed, st.steer)
        self.last_control = ControlStep(t, steer, accel, lat_err, s_now, d_now, gap)
        self.end_reason = self._end_reason(t, st.vx, d_now)

    def _advance_distance(self) -> tuple[float, float]:
        """Add the centerline distance since the last control tick to ``driven_m``; returns (s, d) now [m]."""
        track = self.track
        s_all, d_all = self.world.lane_coordinates()
        s_now, d_now = float(s_all[self.host.index]), float(d_all[self.host.index])
        ds = s_now - self._s_prev
        if track.closed:
            ds = (ds + 0.5 * track.length_m) % track.length_m - 0.5 * track.length_m
        self.driven_m += ds
        self._s_prev = s_now
        return s_now, d_now

    def distance_now_m(self) -> float:
        """Distance driven along the centerline up to now [m] (``driven_m`` counts to the last control
        tick; the run ends at the first control tick where it reaches ``distance_m``)."""
        track = self.track
        ds = float(self.world.lane_coordinates()[0][self.host.index]) - self._s_prev
        if track.closed:
            ds = (ds + 0.5 * track.length_m) % track.length_m - 0.5 * track.length_m
        return self.driven_m + ds

    def _end_reason(self, t: float, vx: float, d_now: float) -> str:
        if self.driven_m >= self.distance_m:
            return "distance reached"
        if abs(d_now) > self.track.road_half_width_m + 1.0:
            return "left the road"
        if vx < 0.1:
            self._still_since = t if self._still_since is None else self._still_since
            if t - self._still_since > self.setup.max_standstill_s:
                return "stood still"
        else:
            self._still_since = None
        return ""

    # ------------------------------------------------------------------ results and life cycle
    def collisions(self) -> list[tuple[float, int, int]]:
        """(t [s], id a, id b) of every contact of the host so far."""
        host_id = self.host.id
        return [(ct, a, b) for ct, a, b in self.world.contact_events if host_id in (a, b)]

    def finish(self) -> DriveResult:
        """Close the outputs (video, MCAP) and the world; the metrics (design §14 keys) and the log."""
        self.renderer.close()
        wall = time.perf_counter() - self._wall0
        if self._recorder is not None:
            self._recorder.close()
        if self._writer is not None:
            self._writer.close()
        self._recorder = self._writer = None
        collisions = self.collisions()
        metrics = self._metrics(wall, len(collisions))
        self.close()
        return DriveResult(metrics=metrics, log=self.dlog,
                           extra={"collisions": collisions, "track": self.track, "lane": self.lane})

    def _metrics(self, wall: float, n_collisions: int) -> dict[str, Any]:
        setup, track, sim_t, driven = self.setup, self.track, self.world.t, self.driven_m
        lat = self.lat
        metrics = self.dlog.summary(0.5 * track.lane_width_m)
        metrics.update(
            model=self.model, track=track.name, controller=self.preset.type,
            controller_preset=str(setup.controller), agents=setup.agents, seed=setup.seed,
            laps=self.distance_m / track.length_m, distance_target_m=self.distance_m, distance_m=driven,
            completed=bool(driven >= self.distance_m), end_reason=self.end_reason or "stopped before the end",
            collisions=n_collisions, agent_lane_changes=int(self.world.lane_changes), sim_time_s=sim_t,
            wall_time_s=wall, realtime_factor=sim_t / wall if wall > 0 else math.nan,
            camera_hz=setup.camera_hz,
            control_hz=1.0 / self.dt_ctrl, perception_latency_s=setup.perception_latency_s,
            renderer=self.renderer.kind,
            runtime=setup.runtime if self.model not in ("oracle", "exact") else "",
            mpc_fallbacks=int(getattr(lat, "fallbacks", 0)),
            path_rejected=int((lat.tracker if lat is not None else self.lon.tracker).rejected),
            path_outliers=int((lat.tracker if lat is not None else self.lon.tracker).outliers))
        metrics["mean_speed_kph"] = 3.6 * driven / sim_t if sim_t > 0 else 0.0
        return metrics

    def close(self) -> None:
        """Release the world and the renderer; outputs that :meth:`finish` did not close are removed
        (idempotent)."""
        if not self._open:
            return
        self._open = False
        for sink in (self._recorder, self._writer):
            if sink is not None:
                sink.abort()
        self._recorder = self._writer = None
        if hasattr(self, "renderer"):
            self.renderer.close()
        self.world.close()

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_drive_loop(model: str = "dsunet", setup: DriveSetup = DriveSetup(), progress: bool = True,
                   video: str | Path | None = None, record: str | Path | None = None) -> DriveResult:
    """Run the closed loop to its end and return its metrics and log (no files written except ``video`` /
    ``record``)."""
    with ClosedLoop(model, setup, video=video, record=record) as loop:
        bar = _Progress(loop.distance_m, progress)
        try:
            while loop.tick():
                bar.advance(loop.driven_m)
            bar.advance(loop.driven_m)  # the last control tick ended the run
        finally:
            bar.close()
        return loop.finish()

def _perception_config(cfg: Any) -> Any:
    if cfg is None or not isinstance(cfg, (str, Path)):
        return cfg
    from bulletdrive.perception import load_perception_config

    return load_perception_config(cfg)


class _Progress:
    """The distance bar, counted in whole metres so that its count never passes its total (tqdm warns
    "clamping frac to range [0, 1]" when it does)."""

    def __init__(self, total_m: float, enabled: bool, file: Any = None) -> None:
        from tqdm import tqdm

        self.total_m = total_m
        self.total = max(1, math.ceil(total_m))
        self.n = 0
        self._bar = tqdm(total=self.total, unit="m", desc="drive", disable=not enabled, dynamic_ncols=True,
                         mininterval=1.0, file=file,
                         bar_format="{l_bar}{bar}| {n}/{total} m [{elapsed}<{remaining}]")

    def advance(self, driven_m: float) -> None:
        """Show ``driven_m`` [m] driven (the full bar once the total is reached)."""
        n = self.total if driven_m >= self.total_m else min(self.total, max(0, int(driven_m)))
        if n > self.n:
            self._bar.update(n - self.n)
            self.n = n

    def close(self) -> None:
        self._bar.close()


def _open_recorder(path: str | Path, camera: Camera, track: Any, image_format: str = "jpeg",
                   fps: float = 10.0) -> Any:
    try:
        from bulletdrive.replay.record import McapRecorder
    except ImportError as e:  # the replay subsystem is not part of this build
        raise BadInput(f"--record: MCAP recording is not available ({e})") from None
    rec = McapRecorder(path, camera, image_format=image_format, fps=fps)
    rec.write_lane_lines(0.0, track)
    return rec


def _record_frame(rec: Any, t: float, rgb: np.ndarray, gt: Any, est: PathEstimate, frame: int) -> None:
    if frame % 50 == 0:
        rec.write_camera_info(t)
    rec.write_image(t, rgb)
    rec.write_ground_truth(t, gt)
    rec.write_estimate(t, est)


def run_drive(model: str = "dsunet", track: str = "track7", agents: int = 6, laps: float = 1.0,
              distance_m: float | None = None, controller: str = "mpc", seed: int = 0,
              report: str | Path | None = None, video: str | Path | None = None,
              record: str | Path | None = None, camera_hz: float = 10.0, renderer: str = "auto",
              progress: bool = True, perception_config: Any = None, perception_latency_s: float = 0.05,
              lane: int | None = None, start_s_m: float = 0.0, blank_camera: tuple = (),
              runtime: str = "fast", command: str = "", camera: str | None = None,
              scene: Any = "plain", record_format: str = "jpeg") -> dict[str, Any]:
    """Drive ``distance_m`` (default ``laps`` laps) of ``track`` with ``model`` perception and ``controller``
    among ``agents`` agents; returns the metrics dict (design §14 keys). With ``report`` a folder gets
    metrics.json, per-frame/per-step CSVs, the Fig. 4 plot, the trajectory map and report.md; ``video``
    writes the Fig. 2 panels as an MP4; ``record`` an MCAP log (bulletdrive.replay.record.McapRecorder)."""
    if report is not None:
        from bulletdrive.io import check_output_path

        check_output_path(report, "--report", folder=True)
    for flag, target in (("--video", video), ("--record", record)):
        if target is not None and Path(target).is_dir():
            raise BadInput(f"{flag} {target}: is a folder, expected a file name")
    if record is not None and Path(record).suffix.lower() != ".mcap":
        raise BadInput(f"--record {record}: expected a .mcap file name")
    if renderer not in ("auto", "egl", "tiny"):
        raise BadInput(f"--renderer: expected auto, egl or tiny, got {renderer!r}")
    if record_format not in ("jpeg", "png", "h264"):
        raise BadInput(f"--record-format: expected jpeg, png or h264, got {record_format!r}")
    setup = DriveSetup(track=str(track), agents=int(agents), distance_m=distance_m, laps=float(laps),
                       controller=str(controller), seed=int(seed), camera_hz=float(camera_hz),
                       perception_latency_s=float(perception_latency_s), renderer=renderer,
                       start_s_m=float(start_s_m), lane=lane,
                       blank_camera=tuple((float(a), float(b)) for a, b in blank_camera),
                       perception_config=perception_config, runtime=runtime, camera=camera, scene=scene,
                       record_format=record_format)
    if camera is not None:
        drive_camera(setup)  # a bad --camera is a one-line error before anything runs
    try:
        result = run_drive_loop(model, setup, progress=progress, video=video, record=record)
    except BadInput:
        raise  # rejected before the drive started: nothing was written
    except Exception as e:
        if report is not None:  # honest outputs: the report folder says the drive did not complete
            from bulletdrive.drive.report import REPORT_FILES
            from bulletdrive.io import write_incomplete

            write_incomplete(report, e, REPORT_FILES, {"model": str(model), "track": str(track), "seed": int(seed),
                                                       "controller": str(controller), "completed": False})
        raise
    result.metrics["camera"] = str(camera) if camera is not None else "default"
    result.metrics["complete"] = bool(result.metrics.get("completed"))
    if not result.metrics["complete"]:
        result.metrics.setdefault("error", result.metrics.get("end_reason") or "the drive ended early")
    if video is not None:
        result.metrics["video"] = str(video)
    if record is not None:
        result.metrics["record"] = str(record)
    if report is not None:
        from bulletdrive.drive.report import write_report

        write_report(result, Path(report), command=command)
    return result.metrics
