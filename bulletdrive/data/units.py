"""Work units of a collection: the config that fixes a dataset's bytes, the split of its frames into units
with their own seeds, and the execution of one unit (fresh World, drive, render, label, write files, then
the unit manifest). Used by :mod:`bulletdrive.data.collect` in-process or in worker processes."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.data.dataset import encode_image
from bulletdrive.concurrency import die_with_parent
from bulletdrive.data.randomize import FrameRandomization
from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.io import atomic_write_bytes, dumps_json, read_json_or_none, write_json
from bulletdrive.scene.profile import SceneProfile
from bulletdrive.sim.camera import Camera
from bulletdrive.sim.labels import default_h_samples

STATE_DIR = ".collect"


@dataclass(frozen=True)
class CollectConfig:
    """Everything that determines the bytes of a collected dataset (the worker count does not)."""

    tracks: tuple[str, ...]
    """Track preset names or paths."""
    frames: int
    """Total number of frames."""
    seed: int = 0
    """Run seed; every random choice derives from it."""
    renderer: str = "auto"
    """Requested renderer (auto|egl|tiny); the resolved one is recorded in dataset.json."""
    width: int = 640
    """Image width [px]."""
    height: int = 480
    """Image height [px]."""
    agents: int = 6
    """Agent cars around the host."""
    format: str = "native"
    """native, or tusimple (images under clips/ and a TuSimple label_data.json as well)."""
    image_format: str = "png"
    """Image file type: png (lossless) or jpg (quality 95)."""
    frames_per_unit: int = 50
    """Frames per work unit (one fresh World each)."""
    frame_interval_s: float = 0.2
    """Simulated time between two frames [s]."""
    warmup_s: float = 1.5
    """Simulated time driven before a unit's first frame [s]."""
    split: str = "train"
    """Split name written into every frame."""
    control_period_s: float = 0.05
    """Period of the host's ground-truth driver (and manoeuvre/steering-pulse updates) [s]."""
    scene: SceneProfile = dataclasses.field(default_factory=SceneProfile)
    """The scene profile (``--scene``): scenery, light, camera effects and the per-unit/per-frame domain
    randomisation (``scene.randomization``; ``--no-randomize`` turns it off)."""
    camera: dict[str, Any] | None = None
    """Camera file table (``bulletdrive.cameras.camera_table``) of ``--camera``; None: the default camera."""

    def base_camera(self) -> Camera:
        """The nominal camera at the collection's resolution (``--camera`` scaled, or the default camera)."""
        if self.camera is None:
            return Camera().scaled(self.width, self.height)
        from bulletdrive.cameras import camera_from_table

        cam = camera_from_table(dict(self.camera), "collect --camera: ")
        return cam if (cam.width, cam.height) == (self.width, self.height) else cam.scaled(self.width, self.height)

    def __post_init__(self) -> None:
        """Refuse values that cannot make a dataset (so a library call fails at once, as the CLI does)."""
        for name in ("frames", "frames_per_unit", "width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise BadInput(f"{name}: expected a positive integer, got {v!r}")
        if isinstance(self.agents, bool) or not isinstance(self.agents, int) or self.agents < 0:
            raise BadInput(f"agents: expected an integer >= 0, got {self.agents!r}")
        for name in ("frame_interval_s", "control_period_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise BadInput(f"{name}: expected a positive number of seconds, got {v!r}")
        if not (isinstance(self.warmup_s, (int, float)) and math.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise BadInput(f"warmup_s: expected a number of seconds >= 0, got {self.warmup_s!r}")
        if not self.tracks:
            raise BadInput("tracks: expected at least one track")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["tracks"] = list(self.tracks)
        if d["camera"] is None:  # datasets collected with the default camera keep their identity
            del d["camera"]
        return d


@dataclass(frozen=True)
class WorkUnit:
    index: int
    track_index: int
    track: str
    first_id: int
    n_frames: int
    chunk: int
    """Index of this unit within its track."""


def plan_units(cfg: CollectConfig) -> list[WorkUnit]:
    """Split the frames evenly over the tracks, then into units of at most ``frames_per_unit``."""
    units: list[WorkUnit] = []
    n_tracks = len(cfg.tracks)
    next_id = 0
    for ti, name in enumerate(cfg.tracks):
        n = cfg.frames // n_tracks + (1 if ti < cfg.frames % n_tracks else 0)
        chunk = 0
        while n > 0:
            k = min(n, cfg.frames_per_unit)
            units.append(WorkUnit(len(units), ti, name, next_id, k, chunk))
            next_id += k
            n -= k
            chunk += 1
    return units


def unit_seed(seed: int, unit: WorkUnit) -> np.random.SeedSequence:
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(int(unit.track_index), int(unit.chunk)))


def load_tracks(names: tuple[str, ...]) -> list[Any]:
    from bulletdrive.track import load_track

    tracks = []
    for n in names:
        try:
            tracks.append(load_track(n))
        except BadInput as e:
            raise BadInput(f"--tracks: {e}") from None
    return tracks


def track_digest(track: Any) -> str:
    return hashlib.sha256(track.dumps().encode()).hexdigest()[:16]


class Stopped(Exception):
    pass


_WORKER_PROGRESS: Any = None
_WORKER_RENDERER = "tiny"
_TRACK_CACHE: dict[str, Any] = {}


def _file_names(cfg: CollectConfig, unit: WorkUnit, fid: int) -> dict[str, str]:
    ext = cfg.image_format
    if cfg.format == "tusimple":
        track = Path(unit.track).name.replace(".json", "")
        image = f"clips/{track}/{unit.chunk:04d}/{fid:06d}.{ext}"
    else:
        image = f"images/{fid:06d}.{ext}"
    return {"image": image, "mask": f"masks/{fid:06d}.png", "lanes": f"lanes/{fid:06d}.png"}


def run_unit(
    cfg: CollectConfig,
    unit: WorkUnit,
    out: Path,
    renderer: str,
    should_stop: Callable[[], bool] = lambda: False,
    on_frame: Callable[[], None] = lambda: None,
) -> list[dict[str, Any]]:
    """Drive, render, label and write the frames of one unit into ``out``; returns their records (also
    written to the unit manifest)."""
    records = produce_unit(cfg, unit, renderer, lambda rel, data: atomic_write_bytes(out / rel, data),
                           should_stop, on_frame)
    write_manifest(out, unit, records)
    return records


def unit_files(cfg_d: dict[str, Any], unit: WorkUnit, renderer: str) -> tuple[list[dict[str, Any]], dict[str, bytes]]:
    """One unit in memory: its records and its files (path relative to the dataset -> bytes), for a worker
    without the dataset's disk (the Ray task of ``collect --backend ray``); :func:`write_unit` writes them."""
    files: dict[str, bytes] = {}
    records = produce_unit(config_from_dict(cfg_d), unit, renderer, files.__setitem__)
    return records, files


def write_unit(out: Path, unit: WorkUnit, records: list[dict[str, Any]], files: dict[str, bytes]) -> None:
    """Write what :func:`unit_files` returned: the files atomically, then the unit manifest (last, so a unit
    with a manifest is complete)."""
    for rel, data in files.items():
        path = (out / rel).resolve()
        if not path.is_relative_to(out.resolve()):
            raise WorkFailed(f"unit {unit.index}: file name {rel!r} points outside the dataset")
        atomic_write_bytes(path, data)
    write_manifest(out, unit, records)


def write_manifest(out: Path, unit: WorkUnit, records: list[dict[str, Any]]) -> None:
    write_json(out / STATE_DIR / "units" / f"{unit.index:05d}.json", records)


def _emit_frame(cfg: CollectConfig, unit: WorkUnit, fid: int, emit: Callable[[str, bytes], None], world: Any,
                host: Any, res: Any, labels: Any, randomization: dict[str, Any], manoeuvre: Any,
                cam: Any) -> dict[str, Any]:
    """Hand frame ``fid``'s image, mask and lane-id image to ``emit`` and return its JSON-clean record."""
    from bulletdrive.sim.labels import ground_truth_record

    files = _file_names(cfg, unit, fid)
    ext = "." + cfg.image_format
    emit(files["image"], encode_image(res.rgb, ext))
    emit(files["mask"], encode_image(labels.mask * np.uint8(255), ".png"))
    emit(files["lanes"], encode_image(labels.lanes, ".png"))
    rec = ground_truth_record(labels.gt, host)
    rec.update(
        {
            "id": fid,
            "track": unit.track,
            "split": cfg.split,
            "unit": unit.index,
            "files": files,
            "tusimple": {
                "lanes": labels.tusimple_lanes,
                "h_samples": labels.h_samples,
                "ids": labels.tusimple_ids,
            },
            "camera_mount": dataclasses.asdict(cam.mount),
            "randomization": randomization,
            "manoeuvre": manoeuvre,
            "agents_visible": int(sum(1 for v in world.agents if (res.seg == v.body_id).any())),
        }
    )
    return json.loads(dumps_json(rec))


def produce_unit(
    cfg: CollectConfig,
    unit: WorkUnit,
    renderer: str,
    emit: Callable[[str, bytes], None],
    should_stop: Callable[[], bool] = lambda: False,
    on_frame: Callable[[], None] = lambda: None,
) -> list[dict[str, Any]]:
    """Drive, render and label the frames of one unit, handing each file to ``emit(relative path, bytes)``;
    returns the frame records."""
    from bulletdrive.scene.session import SceneUnit
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig

    track = _TRACK_CACHE.get(unit.track)
    if track is None:
        track = _TRACK_CACHE[unit.track] = load_tracks((unit.track,))[0]
    ss = unit_seed(cfg.seed, unit)
    world_ss, agent_ss, drive_ss, dr_ss = ss.spawn(4)
    rng = np.random.default_rng(drive_ss)
    nominal = cfg.base_camera()
    scene = SceneUnit.draw(cfg.scene, dr_ss, track, nominal)
    h_samples = default_h_samples(scene.camera)
    world_cfg = scene.world_config(
        WorldConfig(n_agents=cfg.agents, seed=int(world_ss.generate_state(1)[0]), renderer=renderer))
    records: list[dict[str, Any]] = []
    with World(scene.track_for(track), world_cfg, reuse_client=True) as world:
        if world.render_kind != renderer:
            raise WorkFailed(f"unit {unit.index}: renderer {renderer} unavailable in this worker")
        drive = _HostDrive(world, track, cfg, unit, rng, agent_ss, scene)
        host = drive.host
        renderer_obj = Renderer(world, nominal, renderer)
        steps_per_frame = max(1, round(cfg.frame_interval_s / drive.dt))
        drive.advance(round(cfg.warmup_s / drive.dt))
        for k in range(unit.n_frames):
            if k:
                drive.advance(steps_per_frame)
            if should_stop():
                raise Stopped()
            fr: FrameRandomization
            fr, fx = scene.draw_frame()
            cam = fr.camera
            T = host.pose_matrix()
            res = renderer_obj.render(T, camera=cam, lighting=fr.lighting, depth=scene.needs_depth())
            res = scene.finish(res, world, host, cam, T, fx)
            labels = make_labels(world, host, cam, res.seg, h_samples=h_samples)
            records.append(_emit_frame(cfg, unit, unit.first_id + k, emit, world, host, res, labels,
                                       {**scene.unit_dr.to_dict(), **fr.to_dict(), **scene.to_dict()},
                                       drive.plan.state(world.t), cam))
            on_frame()
        renderer_obj.close()
    return records


class _HostDrive:
    """A unit's host car in ``world``: spawned by its manoeuvre plan (with the agents and the scene's
    dressing), driven by the ground-truth driver updated every ``control_period_s``."""

    def __init__(self, world: Any, track: Any, cfg: CollectConfig, unit: WorkUnit, rng: np.random.Generator,
                 agent_ss: np.random.SeedSequence, scene: Any) -> None:
        from bulletdrive.data.drive_plan import HostManoeuvres
        from bulletdrive.sim.driver import GroundTruthDriver

        self.world = world
        self.plan = plan = HostManoeuvres(track, rng, cfg.frame_interval_s * unit.n_frames + cfg.warmup_s)
        self.host = world.spawn_host(plan.s0_m, plan.lane0, offset_m=plan.offset0_m, speed_mps=plan.speed0_mps)
        if cfg.agents > 0:
            world.spawn_agents(cfg.agents, rng=np.random.default_rng(agent_ss))
        scene.dress(world)
        self.driver = GroundTruthDriver(
            track,
            self.host.params,
            target_speed_mps=plan.target_speed_mps,
            lane=plan.lane0,
            offset_m=plan.offset0_m,
        )
        self.dt = float(world.config.dt_s)
        self.control_every = max(1, round(cfg.control_period_s / self.dt))
        self.steps = 0

    def advance(self, n: int) -> None:
        """``n`` physics steps; the plan and the driver act on every ``control_every``-th."""
        world, host, plan, driver = self.world, self.host, self.plan, self.driver
        for _ in range(n):
            if self.steps % self.control_every == 0:
                plan.apply(world.t, driver)
                steer, accel = driver.update(world, host, self.dt * self.control_every)
                host.command(steer + plan.steer_bias(world.t), accel)
            world.step(1)
            self.steps += 1


def worker_init(progress: Any, renderer: str = "auto") -> None:
    """Initialiser of a collect worker process: Ctrl-C is the parent's business, and the worker dies with
    its parent (:func:`die_with_parent`). It then does its start-up work while the parent still checks the
    run: the imports of :func:`produce_unit` and a PyBullet client prepared for ``renderer``, kept for the
    first unit's World (``reuse_client``)."""
    global _WORKER_PROGRESS, _WORKER_RENDERER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()
    _WORKER_PROGRESS = progress
    import bulletdrive.scene.session  # noqa: F401
    import bulletdrive.sim.labels  # noqa: F401
    import bulletdrive.sim.world  # noqa: F401
    import bulletdrive.track  # noqa: F401
    from bulletdrive.sim.render import RendererUnavailable, connect_client, disconnect_client

    try:
        client, kind = connect_client(renderer)
    except RendererUnavailable as e:
        _WORKER_RENDERER = f"error: {e}"
        return
    disconnect_client(client, kind, keep=True)
    _WORKER_RENDERER = kind


def worker_ready() -> str:
    """The task the parent submits once per worker so that all start at once: the renderer the worker's
    client resolved to ("egl", "tiny"), or "error: why" when it could not be prepared."""
    return _WORKER_RENDERER


def worker_run(args: tuple[dict[str, Any], WorkUnit, str, str]) -> int:
    cfg_d, unit, out, renderer = args
    cfg = config_from_dict(cfg_d)

    def tick() -> None:
        if _WORKER_PROGRESS is not None:
            _WORKER_PROGRESS.put(1)

    run_unit(cfg, unit, Path(out), renderer, on_frame=tick)
    return unit.index


def config_from_dict(d: dict[str, Any]) -> CollectConfig:
    d = dict(d)
    d["tracks"] = tuple(d["tracks"])
    d["scene"] = SceneProfile.from_dict(d["scene"])
    return CollectConfig(**d)


def load_manifest(out: Path, unit: WorkUnit) -> list[dict[str, Any]] | None:
    recs = read_json_or_none(out / STATE_DIR / "units" / f"{unit.index:05d}.json")
    if recs is None:
        return None
    ids = [r.get("id") for r in recs]
    if ids != list(range(unit.first_id, unit.first_id + unit.n_frames)):
        return None
    if not all((out / f).is_file() for r in recs for f in r["files"].values()):
        return None
    return recs
