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
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.control import load_preset, make_controller, make_longitudinal
from bulletdrive.drive.metrics import DriveLog
from bulletdrive.errors import BadInput
from bulletdrive.perception.memory import odometry_between
from bulletdrive.sim.agents import lane_occupancy, nearest_in_lanes, signed_gap_s
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate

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


def _lead_vehicle(world: Any, host: Any, lane: int) -> tuple[float | None, float | None]:
    """Bumper-to-bumper gap [m] and speed [m/s] of the nearest car ahead that occupies the host's lane (or a
    lane the host body overlaps) — the host's "radar"."""
    if len(world.vehicles) < 2:
        return None, None
    track = world.track
    s_all, d_all = world.lane_coordinates()
    half_w = np.array([0.5 * v.params.width_m for v in world.vehicles])
    occ = lane_occupancy(d_all, half_w, track, 0.2)
    i = host.index
    uses = occ[i].copy()
    uses[lane] = True
    mask = occ[:, uses].any(axis=1)
    mask[i] = False
    ds = signed_gap_s(s_all, track.length_m, track.closed)[i:i + 1]
    lead, dist = nearest_in_lanes(ds, mask[None, :], ahead=True)
    j = int(lead[0])
    if j < 0:
        return None, None
    k = float(track.curvature(float(s_all[i])))
    gap = float(dist[0]) * (1.0 - k * float(d_all[i])) \
        - 0.5 * (host.params.length_m + world.vehicles[j].params.length_m)
    return gap, float(world.speeds()[j])


def run_drive_loop(model: str = "dsunet", setup: DriveSetup = DriveSetup(), progress: bool = True,
                   video: str | Path | None = None, record: str | Path | None = None) -> DriveResult:
    """Run the closed loop and return its metrics and log (no files written except ``video``/``record``)."""
    from bulletdrive.perception import make_perception
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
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
    distance = setup.distance_m if setup.distance_m is not None else setup.laps * track.length_m
    if not (distance > 0 and math.isfinite(distance)):
        raise BadInput(f"--laps/--distance: expected a positive distance, got {distance}")
    camera = Camera().scaled(setup.width, setup.height)
    perception = make_perception(model, camera, _perception_config(setup.perception_config),
                                 runtime=setup.runtime)
    oracle = model == "oracle"
    lane = track.n_lanes // 2 if setup.lane is None else int(setup.lane)
    if not 0 <= lane < track.n_lanes:
        raise BadInput(f"lane {lane}: {track.name} has lanes 0..{track.n_lanes - 1}")

    from bulletdrive.scene import load_scene
    from bulletdrive.scene.session import SceneUnit

    scene = SceneUnit.for_drive(load_scene(setup.scene), setup.seed, track, camera)
    wcfg = scene.world_config(WorldConfig(n_agents=setup.agents, seed=setup.seed, renderer=setup.renderer))
    wall0 = time.perf_counter()
    with World(scene.track_for(track), wcfg) as world:
        host = world.spawn_host(setup.start_s_m, lane, speed_mps=setup.start_speed_mps)
        if setup.agents:
            world.spawn_agents(setup.agents, rng=np.random.default_rng([setup.seed, 1]))
        scene.dress(world)
        renderer = Renderer(world, camera, setup.renderer, lighting=scene.drive_lighting())
        lat = make_controller(preset, host.params)
        lon = make_longitudinal(preset, host.params)
        dt = world.config.dt_s
        ctrl_every = max(1, int(round(1.0 / (preset.rate_hz * dt))))
        cam_every = max(1, int(round(1.0 / (setup.camera_hz * dt))))
        dt_ctrl = ctrl_every * dt
        lane_c = track.lane_center_d(lane)
        half_lane = 0.5 * track.lane_width_m
        half_car = 0.5 * host.params.width_m
        dlog = DriveLog(lane_width_m=track.lane_width_m, car_half_width_m=half_car)
        recorder = _open_recorder(record, camera) if record else None
        writer = _VideoWriter(video, camera) if video else None
        queue: deque[_Queued] = deque()
        odo = _Odometry()
        path: PathEstimate | None = None
        s_prev = float(world.lane_coordinates()[0][host.index])
        driven = 0.0
        still_since: float | None = None
        end_reason = "distance reached"
        bar = _progress(distance, progress)
        frame = 0
        k = 0
        try:
            while True:
                t = world.t
                if k % cam_every == 0:
                    t_r = time.perf_counter()
                    T = host.pose_matrix()
                    res = renderer.render(T, segmentation=oracle,  # only the oracle's labels need it
                                          depth=scene.needs_depth())
                    res = scene.finish(res, world, host, camera, T, scene.draw_fx())
                    render_ms = 1e3 * (time.perf_counter() - t_r)
                    rgb = res.rgb
                    blank = any(a <= t < b for a, b in setup.blank_camera)
                    if oracle:  # the oracle needs the label mask; CNN models only the ground truth
                        labels = make_labels(world, host, camera, res.seg)
                        gt = labels.gt
                        mask = labels.mask
                    else:
                        gt = world.ground_truth(host)
                        mask = None
                    if blank:
                        rgb = np.zeros_like(rgb)
                        mask = np.zeros_like(mask) if mask is not None else None
                    est = perception.process(rgb, t=t, gt_mask=mask if oracle else None,
                                             odometry=odo.update(t, host.state))
                    dlog.add_frame(t, gt, est, render_ms, blank)
                    queue.append(_Queued(t + setup.perception_latency_s, est, frame))
                    if recorder is not None:
                        _record_frame(recorder, t, rgb, gt, est, frame)
                    if writer is not None:
                        writer.write(rgb, perception.last_prob, est)
                    frame += 1
                while queue and queue[0].ready_t <= t + 1e-9:
                    path = queue.popleft().estimate
                if k % ctrl_every == 0:
                    st = host.state
                    t_c = time.perf_counter()
                    steer, rec = lat.update(st, path, dt_ctrl)
                    gap, lead_v = _lead_vehicle(world, host, lane)
                    accel = lon.update(st, path, gap, lead_v, dt_ctrl)
                    ctrl_ms = 1e3 * (time.perf_counter() - t_c)
                    host.command(steer, accel)
                    s_all, d_all = world.lane_coordinates()
                    s_now, d_now = float(s_all[host.index]), float(d_all[host.index])
                    ds = s_now - s_prev
                    if track.closed:
                        ds = (ds + 0.5 * track.length_m) % track.length_m - 0.5 * track.length_m
                    driven += ds
                    s_prev = s_now
                    bar.update(max(0.0, min(driven, distance) - bar.n))
                    dlog.add_step(t, st, d_now - lane_c, s_now, steer, accel, rec, lon.last_record, ctrl_ms,
                                  gap, float(track.curvature_at(s_now, lane_c)))
                    if recorder is not None:
                        recorder.write_odometry(t, st)
                        recorder.write_vehicle(t, st.speed, st.steer)
                    if driven >= distance:
                        break
                    if abs(d_now) > track.road_half_width_m + 1.0:
                        end_reason = "left the road"
                        break
                    if st.vx < 0.1:
                        still_since = t if still_since is None else still_since
                        if t - still_since > setup.max_standstill_s:
                            end_reason = "stood still"
                            break
                    else:
                        still_since = None
                world.step(1)
                k += 1
        except BaseException:
            if recorder is not None:
                recorder.abort()
            if writer is not None:
                writer.abort()
            raise
        finally:
            bar.close()
            renderer.close()
        wall = time.perf_counter() - wall0
        if recorder is not None:
            recorder.close()
        if writer is not None:
            writer.close()
        host_id = host.id
        collisions = [(ct, a, b) for ct, a, b in world.contact_events if host_id in (a, b)]
        lane_changes = int(world.lane_changes)
        sim_t = world.t
    metrics = dlog.summary(half_lane)
    metrics.update(
        model=str(model), track=track.name, controller=preset.type, controller_preset=str(setup.controller),
        agents=setup.agents, seed=setup.seed, laps=distance / track.length_m, distance_target_m=distance,
        distance_m=driven, completed=bool(driven >= distance), end_reason=end_reason,
        collisions=len(collisions), agent_lane_changes=lane_changes, sim_time_s=sim_t, wall_time_s=wall,
        realtime_factor=sim_t / wall if wall > 0 else math.nan, camera_hz=setup.camera_hz,
        control_hz=1.0 / dt_ctrl, perception_latency_s=setup.perception_latency_s,
        renderer=renderer.kind, runtime=setup.runtime if not oracle else "",
        mpc_fallbacks=int(getattr(lat, "fallbacks", 0)),
        path_rejected=int(lat.tracker.rejected))
    metrics["mean_speed_kph"] = 3.6 * driven / sim_t if sim_t > 0 else 0.0
    return DriveResult(metrics=metrics, log=dlog, extra={"collisions": collisions, "track": track,
                                                         "lane": lane})


def _perception_config(cfg: Any) -> Any:
    if cfg is None or not isinstance(cfg, (str, Path)):
        return cfg
    from bulletdrive.perception import load_perception_config

    return load_perception_config(cfg)


def _progress(total: float, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=round(total), unit="m", desc="drive", disable=not enabled, dynamic_ncols=True,
                mininterval=1.0,
                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} m [{elapsed}<{remaining}]")


def _open_recorder(path: str | Path, camera: Camera) -> Any:
    try:
        from bulletdrive.replay.record import McapRecorder
    except ImportError as e:  # the replay subsystem is not part of this build
        raise BadInput(f"--record: MCAP recording is not available ({e})") from None
    return McapRecorder(path, camera)


def _record_frame(rec: Any, t: float, rgb: np.ndarray, gt: Any, est: PathEstimate, frame: int) -> None:
    if frame % 50 == 0:
        rec.write_camera_info(t)
    rec.write_image(t, rgb)
    rec.write_ground_truth(t, gt)
    rec.write_estimate(t, est)


class _VideoWriter:
    """The paper's Fig. 2 panels per perception frame into an MP4 (written to a temp name, then renamed)."""

    def __init__(self, path: str | Path, camera: Camera, fps: float = 10.0, scale: float = 0.5) -> None:
        import cv2

        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".avi"):
            raise BadInput(f"--video {self.path}: expected a .mp4 or .avi file name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.camera = camera
        self.size = (int(2 * camera.width * scale) // 2 * 2, int(2 * camera.height * scale) // 2 * 2)
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        fourcc = cv2.VideoWriter_fourcc(*("mp4v" if self.path.suffix.lower() == ".mp4" else "MJPG"))
        self._w = cv2.VideoWriter(str(self.tmp), fourcc, fps, self.size)
        if not self._w.isOpened():
            raise BadInput(f"--video {self.path}: OpenCV cannot write this file")

    def write(self, rgb: np.ndarray, prob: np.ndarray | None, est: PathEstimate) -> None:
        import cv2

        from bulletdrive.perception import render_panels

        img = render_panels(rgb, prob, est, self.camera)
        img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        self._w.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        self._w.release()
        self.tmp.replace(self.path)

    def abort(self) -> None:
        self._w.release()
        self.tmp.unlink(missing_ok=True)


def run_drive(model: str = "dsunet", track: str = "track7", agents: int = 6, laps: float = 1.0,
              distance_m: float | None = None, controller: str = "mpc", seed: int = 0,
              report: str | Path | None = None, video: str | Path | None = None,
              record: str | Path | None = None, camera_hz: float = 10.0, renderer: str = "auto",
              progress: bool = True, perception_config: Any = None, perception_latency_s: float = 0.05,
              lane: int | None = None, start_s_m: float = 0.0, blank_camera: tuple = (),
              runtime: str = "fast", command: str = "", scene: Any = "plain") -> dict[str, Any]:
    """Drive ``distance_m`` (default ``laps`` laps) of ``track`` with ``model`` perception and ``controller``
    among ``agents`` agents; returns the metrics dict (design §14 keys). With ``report`` a folder gets
    metrics.json, per-frame/per-step CSVs, the Fig. 4 plot, the trajectory map and report.md; ``video``
    writes the Fig. 2 panels as an MP4; ``record`` an MCAP log (bulletdrive.replay.record.McapRecorder)."""
    if report is not None:
        rp = Path(report)
        if rp.exists() and not rp.is_dir():
            raise BadInput(f"--report {rp}: exists and is not a folder")
    for flag, target in (("--video", video), ("--record", record)):
        if target is not None and Path(target).is_dir():
            raise BadInput(f"{flag} {target}: is a folder, expected a file name")
    if record is not None and Path(record).suffix.lower() != ".mcap":
        raise BadInput(f"--record {record}: expected a .mcap file name")
    if renderer not in ("auto", "egl", "tiny"):
        raise BadInput(f"--renderer: expected auto, egl or tiny, got {renderer!r}")
    setup = DriveSetup(track=str(track), agents=int(agents), distance_m=distance_m, laps=float(laps),
                       controller=str(controller), seed=int(seed), camera_hz=float(camera_hz),
                       perception_latency_s=float(perception_latency_s), renderer=renderer,
                       start_s_m=float(start_s_m), lane=lane,
                       blank_camera=tuple((float(a), float(b)) for a, b in blank_camera),
                       perception_config=perception_config, runtime=runtime, scene=scene)
    result = run_drive_loop(model, setup, progress=progress, video=video, record=record)
    if video is not None:
        result.metrics["video"] = str(video)
    if record is not None:
        result.metrics["record"] = str(record)
    if report is not None:
        from bulletdrive.drive.report import write_report

        write_report(result, Path(report), command=command)
    return result.metrics
