"""``bulletdrive collect``: drive a host car among agents on track presets, render the ego camera and write
exactly labelled frames (design §7, docs/formats.md).

Determinism and resumability come from fixed work units: the N frames are split over the tracks and then
into units of at most ``frames_per_unit`` consecutive frames, each unit with its own seed derived from
(seed, unit index) and its own fresh World. A unit writes its image/mask/lanes files atomically, then a
manifest ``.collect/units/UUUU.json`` holding its frame records; ``frames.jsonl`` and ``dataset.json`` are
assembled from the manifests at the end. So any number of workers gives the same bytes, an interrupted run
(SIGINT/SIGTERM: workers stop, finished units stay) resumes by redoing only units without a manifest, and
no file is ever seen half written.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import multiprocessing as mp
import os
import queue
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bulletdrive.data.dataset import (DATASET_JSON, FORMAT_NAME, FORMAT_VERSION, FRAMES_JSONL, dumps_frame,
                                      encode_image)
from bulletdrive.data.randomize import DomainRandomization, FrameRandomization, UnitRandomization
from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.io import atomic_write_bytes, atomic_write_text, dumps_json, write_json
from bulletdrive.sim.camera import Camera
from bulletdrive.sim.labels import LANE_ID_LEGEND, default_h_samples

log = logging.getLogger(__name__)

STATE_DIR = ".collect"
FORMATS = ("native", "tusimple")
IMAGE_FORMATS = ("png", "jpg")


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
    randomization: DomainRandomization = DomainRandomization()

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["tracks"] = list(self.tracks)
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


# ---------------------------------------------------------------------------------------------- validation
def parse_resolution(text: str | tuple[int, int]) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); BadInput unless WxH with 32 <= W, H <= 4096."""
    if isinstance(text, tuple):
        w, h = text
    else:
        parts = str(text).lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise BadInput(f"--resolution: expected WIDTHxHEIGHT such as 640x480, got {text!r}")
        w, h = int(parts[0]), int(parts[1])
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise BadInput(f"--resolution: width and height must be 32-4096 px, got {w}x{h}")
    return int(w), int(h)


def _load_tracks(names: tuple[str, ...]) -> list[Any]:
    from bulletdrive.track import load_track

    tracks = []
    for n in names:
        try:
            tracks.append(load_track(n))
        except BadInput as e:
            raise BadInput(f"--tracks: {e}") from None
    return tracks


def _track_digest(track: Any) -> str:
    return hashlib.sha256(track.dumps().encode()).hexdigest()[:16]


def estimate_bytes(cfg: CollectConfig) -> int:
    """Upper estimate of the output size [bytes]: images at ~0.75 B/px/channel (png) or 0.15 (jpg), two
    label PNGs at ~0.05 B/px, ~2 KB of JSON per frame."""
    px = cfg.width * cfg.height
    per_image = px * 3 * (0.75 if cfg.image_format == "png" else 0.15)
    return int(cfg.frames * (per_image + 2 * 0.05 * px + 2048) + 1_000_000)


def check_disk_space(out: Path, need: int) -> None:
    probe = out
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < need:
        raise BadInput(f"{out}: not enough disk space: about {need / 1e6:.0f} MB needed, "
                       f"{free / 1e6:.0f} MB free")


def resolve_renderer(kind: str) -> str:
    """The back end ``kind`` resolves to in this environment (probed in a throwaway client)."""
    import pybullet as p

    from bulletdrive.sim.render import RENDERER_KINDS, RendererUnavailable, prepare_client, release_client

    if kind not in RENDERER_KINDS:
        raise BadInput(f"--renderer: expected one of {', '.join(RENDERER_KINDS)}, got {kind!r}")
    if kind == "tiny":
        return "tiny"
    client = p.connect(p.DIRECT)
    try:
        return prepare_client(client, kind)
    except RendererUnavailable as e:
        raise BadInput(f"--renderer egl: {e}") from None
    finally:
        release_client(client)
        p.disconnect(client)


def _identity(cfg: CollectConfig, tracks: list[Any], renderer: str) -> dict[str, Any]:
    return {"config": cfg.to_dict(), "renderer": renderer,
            "track_digests": {n: _track_digest(t) for n, t in zip(cfg.tracks, tracks)}}


def _check_output(out: Path, identity: dict[str, Any]) -> None:
    """Refuse an output folder that holds anything but an (unfinished or finished) run of the same config."""
    if not out.exists():
        return
    if not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a folder")
    state = out / STATE_DIR / "identity.json"
    if state.is_file():
        try:
            old = json.loads(state.read_text())
        except (OSError, json.JSONDecodeError):
            old = None
        if old != json.loads(dumps_json(identity)):
            raise BadInput(f"--out {out}: holds a different dataset (other config); choose another folder")
        return
    if any(out.iterdir()):
        raise BadInput(f"--out {out}: folder is not empty and holds no bulletdrive collection; choose another")


# ---------------------------------------------------------------------------------------------- one unit
class _Stopped(Exception):
    pass


_WORKER_PROGRESS: Any = None
_TRACK_CACHE: dict[str, Any] = {}


def _file_names(cfg: CollectConfig, unit: WorkUnit, fid: int) -> dict[str, str]:
    ext = cfg.image_format
    if cfg.format == "tusimple":
        track = Path(unit.track).name.replace(".json", "")
        image = f"clips/{track}/{unit.chunk:04d}/{fid:06d}.{ext}"
    else:
        image = f"images/{fid:06d}.{ext}"
    return {"image": image, "mask": f"masks/{fid:06d}.png", "lanes": f"lanes/{fid:06d}.png"}


def run_unit(cfg: CollectConfig, unit: WorkUnit, out: Path, renderer: str,
             should_stop: Callable[[], bool] = lambda: False, on_frame: Callable[[], None] = lambda: None
             ) -> list[dict[str, Any]]:
    """Drive, render, label and write the frames of one unit; returns their records (also written to the
    unit manifest)."""
    from bulletdrive.data.drive_plan import HostManoeuvres
    from bulletdrive.sim.labels import ground_truth_record, make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig

    try:
        from bulletdrive.sim.world import GroundTruthDriver  # type: ignore[attr-defined]
    except ImportError:
        from bulletdrive.sim.driver import GroundTruthDriver

    track = _TRACK_CACHE.get(unit.track)
    if track is None:
        track = _TRACK_CACHE[unit.track] = _load_tracks((unit.track,))[0]
    ss = unit_seed(cfg.seed, unit)
    world_ss, agent_ss, drive_ss, dr_ss = ss.spawn(4)
    rng = np.random.default_rng(drive_ss)
    nominal = Camera().scaled(cfg.width, cfg.height)
    h_samples = default_h_samples(nominal)
    dr = cfg.randomization
    unit_dr = dr.draw_unit(np.random.default_rng(dr_ss.spawn(1)[0]), track)
    frame_rng = np.random.default_rng(dr_ss.spawn(2)[1])

    wc_kwargs: dict[str, Any] = {"n_agents": cfg.agents, "seed": int(world_ss.generate_state(1)[0])}
    if "renderer" in {f.name for f in dataclasses.fields(WorldConfig)}:
        wc_kwargs["renderer"] = renderer
    elif renderer == "egl":
        raise WorkFailed("this World cannot load the EGL plugin before its bodies (WorldConfig.renderer)")
    records: list[dict[str, Any]] = []
    with World(unit_dr.track_for(track), WorldConfig(**wc_kwargs)) as world:
        unit_dr.apply(world)
        plan = HostManoeuvres(track, rng, cfg.frame_interval_s * unit.n_frames + cfg.warmup_s)
        host = world.spawn_host(plan.s0_m, plan.lane0, offset_m=plan.offset0_m, speed_mps=plan.speed0_mps)
        if cfg.agents > 0:
            world.spawn_agents(cfg.agents, rng=np.random.default_rng(agent_ss))
        driver = GroundTruthDriver(track, host.params, target_speed_mps=plan.target_speed_mps)
        driver.set_lane(plan.lane0)
        driver.set_offset(plan.offset0_m)
        renderer_obj = Renderer(world, nominal, renderer)
        dt = float(world.config.dt_s) if hasattr(world, "config") else 0.01
        steps_per_frame = max(1, int(round(cfg.frame_interval_s / dt)))
        warmup_steps = int(round(cfg.warmup_s / dt))

        control_every = max(1, int(round(cfg.control_period_s / dt)))

        def advance(n: int) -> None:
            for _ in range(n):
                if world_step[0] % control_every == 0:
                    plan.apply(world.t, driver)
                    steer, accel = driver.update(world, host, dt * control_every)
                    host.command(steer + plan.steer_bias(world.t), accel)
                world.step(1)
                world_step[0] += 1

        world_step = [0]

        advance(warmup_steps)
        for k in range(unit.n_frames):
            if k:
                advance(steps_per_frame)
            if should_stop():
                raise _Stopped()
            fr: FrameRandomization = dr.draw_frame(frame_rng, nominal)
            cam = fr.camera
            T = host.pose_matrix()
            res = renderer_obj.render(T, camera=cam, lighting=fr.lighting)
            labels = make_labels(world, host, cam, res.seg, h_samples=h_samples)
            fid = unit.first_id + k
            files = _file_names(cfg, unit, fid)
            ext = "." + cfg.image_format
            atomic_write_bytes(out / files["image"], encode_image(res.rgb, ext))
            atomic_write_bytes(out / files["mask"], encode_image(labels.mask * np.uint8(255), ".png"))
            atomic_write_bytes(out / files["lanes"], encode_image(labels.lanes, ".png"))
            rec = ground_truth_record(labels.gt, host)
            rec.update({
                "id": fid, "track": unit.track, "split": cfg.split, "unit": unit.index, "files": files,
                "tusimple": {"lanes": labels.tusimple_lanes, "h_samples": labels.h_samples,
                             "ids": labels.tusimple_ids},
                "camera_mount": dataclasses.asdict(cam.mount),
                "randomization": {**unit_dr.to_dict(), **fr.to_dict()},
                "manoeuvre": plan.state(world.t),
                "agents_visible": int(sum(1 for v in world.agents if (res.seg == v.body_id).any())),
            })
            records.append(json.loads(dumps_json(rec)))
            on_frame()
        renderer_obj.close()
    write_json(out / STATE_DIR / "units" / f"{unit.index:05d}.json", records)
    return records


def _worker_init(progress: Any) -> None:
    global _WORKER_PROGRESS
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _WORKER_PROGRESS = progress


def _worker_run(args: tuple[dict[str, Any], WorkUnit, str, str]) -> int:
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
    d["randomization"] = DomainRandomization(**d["randomization"])
    return CollectConfig(**d)


# ---------------------------------------------------------------------------------------------- the run
def _load_manifest(out: Path, unit: WorkUnit) -> list[dict[str, Any]] | None:
    path = out / STATE_DIR / "units" / f"{unit.index:05d}.json"
    if not path.is_file():
        return None
    try:
        recs = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    ids = [r.get("id") for r in recs]
    if ids != list(range(unit.first_id, unit.first_id + unit.n_frames)):
        return None
    if not all((out / f).is_file() for r in recs for f in r["files"].values()):
        return None
    return recs


def _clean_temp_files(out: Path) -> None:
    for sub in out.rglob(".*.tmp"):
        try:
            sub.unlink()
        except OSError:
            pass


class _StopFlag:
    """SIGINT/SIGTERM set the flag instead of killing the run (restored on exit)."""

    def __init__(self) -> None:
        self.stop = False
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, _frame: Any) -> None:
        self.stop = True
        self.signum = signum

    def __enter__(self) -> "_StopFlag":
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handler)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def run_collect(tracks: list[str] | tuple[str, ...] | str, frames: int, out: str | Path, workers: int = 1,
                seed: int = 0, renderer: str = "auto", resolution: tuple[int, int] | str = (640, 480),
                agents: int = 6, format: str = "native", progress: bool = True, image_format: str = "png",
                frames_per_unit: int = 50, frame_interval_s: float = 0.2, split: str = "train",
                contact_sheet: bool = True) -> Path:
    """Collect ``frames`` labelled frames from ``tracks`` into ``out`` (resumable; see module docstring).

    Returns the output folder. Raises BadInput for user mistakes before writing anything, KeyboardInterrupt
    after a clean stop on SIGINT/SIGTERM (rerun the same call to finish)."""
    from bulletdrive.data.contact import write_contact_sheet

    t0 = time.perf_counter()
    if isinstance(tracks, str):
        tracks = [t.strip() for t in tracks.split(",") if t.strip()]
    tracks = tuple(tracks)
    if not tracks:
        raise BadInput("--tracks: expected a comma-separated list of track presets or paths")
    if int(frames) < 1:
        raise BadInput(f"--frames: expected a positive number, got {frames}")
    if int(workers) < 1:
        raise BadInput(f"--workers: expected a positive number, got {workers}")
    if int(agents) < 0:
        raise BadInput(f"--agents: expected 0 or more, got {agents}")
    if format not in FORMATS:
        raise BadInput(f"--format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if image_format not in IMAGE_FORMATS:
        raise BadInput(f"--image-format: expected one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
    w, h = parse_resolution(resolution)
    cfg = CollectConfig(tracks=tracks, frames=int(frames), seed=int(seed), renderer=renderer, width=w, height=h,
                        agents=int(agents), format=format, image_format=image_format,
                        frames_per_unit=int(frames_per_unit), frame_interval_s=float(frame_interval_s),
                        split=split)
    track_objs = _load_tracks(tracks)
    kind = resolve_renderer(renderer)
    out = Path(out)
    identity = _identity(cfg, track_objs, kind)
    _check_output(out, identity)
    units = plan_units(cfg)
    done = {u.index: recs for u in units if (recs := _load_manifest(out, u)) is not None} if out.exists() else {}
    remaining = [u for u in units if u.index not in done]
    check_disk_space(out, estimate_bytes(cfg) * sum(u.n_frames for u in remaining) // cfg.frames)

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / STATE_DIR / "identity.json", identity)
    _clean_temp_files(out)
    n_done = sum(len(r) for r in done.values())
    log.info("collect: %d frames in %d units (%d already done), renderer %s, %d worker(s)", cfg.frames,
             len(units), n_done, kind, workers)
    from tqdm import tqdm

    bar = tqdm(total=cfg.frames, initial=n_done, unit="frame", desc="collect", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        with _StopFlag() as flag:
            if workers == 1 or len(remaining) <= 1:
                for u in remaining:
                    try:
                        done[u.index] = run_unit(cfg, u, out, kind, should_stop=lambda: flag.stop,
                                                 on_frame=lambda: bar.update(1))
                    except _Stopped:
                        break
                    except (BadInput, WorkFailed, KeyboardInterrupt):
                        raise
                    except Exception as e:  # report which unit failed, as the worker pool does
                        raise WorkFailed(f"unit {u.index} ({u.track}): {type(e).__name__}: {e}") from e
            else:
                _run_pool(cfg, remaining, out, kind, min(workers, len(remaining)), flag, bar, done)
            if flag.stop:
                log.warning("collect: stopped by signal %s; %d of %d frames kept, rerun the same command to "
                            "finish", flag.signum, sum(len(r) for r in done.values()), cfg.frames)
                raise KeyboardInterrupt
    finally:
        bar.close()

    records = [r for u in units for r in done[u.index]]
    atomic_write_text(out / FRAMES_JSONL, "".join(dumps_frame(r) + "\n" for r in records))
    if cfg.format == "tusimple":
        from bulletdrive.data.tusimple import label_data_text

        atomic_write_text(out / "label_data.json", label_data_text(records))
    meta = dataset_meta(cfg, track_objs, kind, records)
    write_json(out / DATASET_JSON, meta)
    if contact_sheet:
        write_contact_sheet(out, out / "contact_sheet.png")
    elapsed = time.perf_counter() - t0
    produced = cfg.frames - n_done
    run_info = {"frames": cfg.frames, "produced": produced, "elapsed_s": elapsed, "workers": workers,
                "fps": produced / elapsed if elapsed > 0 else math.nan, "renderer": kind}
    write_json(out / STATE_DIR / "last_run.json", run_info)
    log.info("collect: %d frames in %s (%.1f new frames/s)", cfg.frames, out, run_info["fps"])
    return out


def _run_pool(cfg: CollectConfig, remaining: list[WorkUnit], out: Path, kind: str, workers: int,
              flag: _StopFlag, bar: Any, done: dict[int, list[dict[str, Any]]]) -> None:
    ctx = mp.get_context("spawn")
    progress = ctx.Queue()
    pool = ctx.Pool(workers, initializer=_worker_init, initargs=(progress,))
    unit_by_index = {u.index: u for u in remaining}
    try:
        it = pool.imap_unordered(_worker_run, [(cfg.to_dict(), u, str(out), kind) for u in remaining])
        finished = 0
        while finished < len(remaining):
            try:
                idx = it.next(timeout=0.1)
            except mp.TimeoutError:
                idx = None
            except Exception as e:  # a worker failed: stop the others and report
                pool.terminate()
                raise WorkFailed(f"collect worker failed: {type(e).__name__}: {e}") from e
            while True:
                try:
                    bar.update(progress.get_nowait())
                except queue.Empty:
                    break
            if idx is not None:
                recs = _load_manifest(out, unit_by_index[idx])
                if recs is None:
                    raise WorkFailed(f"unit {idx}: manifest missing after the worker finished")
                done[idx] = recs
                finished += 1
            if flag.stop:
                pool.terminate()
                break
        else:
            pool.close()
    finally:
        pool.terminate()
        pool.join()
        progress.close()


def dataset_meta(cfg: CollectConfig, tracks: list[Any], renderer: str, records: list[dict[str, Any]]
                 ) -> dict[str, Any]:
    """The dataset.json object (design §7)."""
    camera = Camera().scaled(cfg.width, cfg.height)
    splits: dict[str, int] = {}
    for r in records:
        splits[r["split"]] = splits.get(r["split"], 0) + 1
    return {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "camera": camera.to_dict(), "renderer": renderer,
        "tracks": [{"name": n, "digest": _track_digest(t), "spec": t.spec.to_dict(), "length_m": t.length_m,
                    "lanes": t.n_lanes, "lane_width_m": t.lane_width_m} for n, t in zip(cfg.tracks, tracks)],
        "seed": cfg.seed, "config": cfg.to_dict(), "frames": len(records), "split": splits,
        "h_samples": default_h_samples(camera), "image_format": cfg.image_format, "format_variant": cfg.format,
        "label_legend": {"mask": {"0": "background", "1": "ego-lane lines (ego-left and ego-right)"},
                         "lanes": {str(k): v for k, v in LANE_ID_LEGEND.items()},
                         "tusimple": "x [px] per h_samples row, -2 where the line is not visible"},
        "files": {"frames": FRAMES_JSONL, "images": "images/NNNNNN." + cfg.image_format
                  if cfg.format == "native" else "clips/TRACK/UUUU/NNNNNN." + cfg.image_format,
                  "masks": "masks/NNNNNN.png (0/255)", "lanes": "lanes/NNNNNN.png (line ids)"},
    }
