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

import contextlib
import json
import logging
import math
import multiprocessing as mp
import numbers
import queue
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from bulletdrive.data.dataset import DATASET_JSON, FORMAT_NAME, FORMAT_VERSION, FRAMES_JSONL, dumps_frame
from bulletdrive.data.units import (
    STATE_DIR,
    CollectConfig,
    Stopped,
    WorkUnit,
    load_manifest,
    load_tracks,
    plan_units,
    run_unit,
    track_digest,
    unit_files,
    worker_init,
    worker_ready,
    worker_run,
    write_unit,
)
from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.io import atomic_write_text, dumps_json, write_json
from bulletdrive.concurrency import locked_output
from bulletdrive.sim.camera import Camera
from bulletdrive.sim.labels import LANE_ID_LEGEND, default_h_samples

__all__ = [
    "CollectConfig",
    "WorkUnit",
    "check_disk_space",
    "dataset_meta",
    "estimate_bytes",
    "make_config",
    "parse_resolution",
    "plan_units",
    "resolve_renderer",
    "run_collect",
    "run_unit",
]

log = logging.getLogger(__name__)

FORMATS = ("native", "tusimple")
IMAGE_FORMATS = ("png", "jpg")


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
        raise BadInput(
            f"{out}: not enough disk space: about {need / 1e6:.0f} MB needed, {free / 1e6:.0f} MB free"
        )


def resolve_renderer(kind: str, pool: _Pool | None = None) -> str:
    """The back end ``kind`` resolves to in this environment: as the ``pool``'s workers prepared their
    clients, else probed in a client of this process (then kept for a unit run here)."""
    from bulletdrive.sim.render import RENDERER_KINDS, RendererUnavailable, connect_client, disconnect_client

    if kind not in RENDERER_KINDS:
        raise BadInput(f"--renderer: expected one of {', '.join(RENDERER_KINDS)}, got {kind!r}")
    if kind == "tiny":
        return "tiny"
    if pool is not None:
        resolved = pool.renderer()
        if resolved.startswith("error: "):
            raise BadInput(f"--renderer egl: {resolved[7:]}")
        return resolved
    try:
        client, resolved = connect_client(kind)
    except RendererUnavailable as e:
        raise BadInput(f"--renderer egl: {e}") from None
    disconnect_client(client, resolved, keep=True)
    return resolved


def _check_agents_fit(tracks: list[Any], agents: int) -> None:
    """Spawn the host and ``agents`` agents on each track in a scenery-free world (cheap), so that a number
    the track cannot hold is a BadInput before anything is written."""
    from bulletdrive.sim.world import World, WorldConfig

    for tr in tracks:
        with World(tr, WorldConfig(renderer="tiny", scenery=False, n_agents=agents)) as w:
            w.spawn_host(0.0, 0)
            try:
                w.spawn_agents(agents)
            except (ValueError, BadInput) as e:
                raise BadInput(f"--agents {agents}: {e}") from None


def _identity(cfg: CollectConfig, tracks: list[Any], renderer: str) -> dict[str, Any]:
    return {
        "config": cfg.to_dict(),
        "renderer": renderer,
        "track_digests": {n: track_digest(t) for n, t in zip(cfg.tracks, tracks)},
    }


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
        raise BadInput(
            f"--out {out}: folder is not empty and holds no bulletdrive collection; choose another"
        )


# ---------------------------------------------------------------------------------------------- the run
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
        if self.stop and signum == signal.SIGINT:  # a second Ctrl-C: stop right away
            raise KeyboardInterrupt
        self.stop = True
        self.signum = signum

    def __enter__(self) -> _StopFlag:
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handler)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def run_collect(
    tracks: list[str] | tuple[str, ...] | str,
    frames: int,
    out: str | Path,
    workers: int = 1,
    seed: int = 0,
    renderer: str = "auto",
    resolution: tuple[int, int] | str = (640, 480),
    agents: int = 6,
    format: str = "native",
    progress: bool = True,
    image_format: str = "png",
    frames_per_unit: int = 50,
    frame_interval_s: float = 0.2,
    split: str = "train",
    contact_sheet: bool = True,
    randomize: bool = True,
    camera: str | Path | None = None,
    backend: str = "local",
    address: str | None = None,
    scene: Any = "plain",
) -> Path:
    """Collect ``frames`` labelled frames from ``tracks`` into ``out`` (resumable; see module docstring).

    ``camera``: a camera preset name or camera file (intrinsics, distortion, mount); ``resolution`` None then
    means the camera's own size. ``backend="local"`` runs the units in this process (``workers=1``) or on
    ``workers`` processes; ``backend="ray"`` runs each unit as a Ray task (on the cluster at ``address``, else
    a local Ray) that returns the unit's files, which this process writes: the same bytes as a local run.
    ``scene``: a preset name (plain, realistic), a TOML scene profile path or a SceneProfile
    (:mod:`bulletdrive.scene`); ``randomize=False`` turns its domain randomisation off.

    Returns the output folder. Raises BadInput for user mistakes before writing anything (another run
    holding ``out`` included), KeyboardInterrupt after a clean stop on SIGINT/SIGTERM (rerun the same call
    to finish)."""
    t0 = time.perf_counter()
    from bulletdrive.cluster import check_backend

    check_backend(backend, address)
    if int(workers) < 1:
        raise BadInput(f"--workers: expected a positive number, got {workers}")
    cfg = make_config(tracks, frames, seed, renderer, resolution, agents, format, image_format,
                      frames_per_unit, frame_interval_s, split, randomize, camera, scene)
    n_workers = min(int(workers), len(plan_units(cfg))) if backend == "local" else 1
    # the workers start now: their start-up (imports, EGL) runs beside the checks below
    with _worker_pool(n_workers, renderer) as pool:
        track_objs = load_tracks(cfg.tracks)
        _check_agents_fit(track_objs, cfg.agents)
        kind = resolve_renderer(renderer, pool)
        out = Path(out)
        identity = _identity(cfg, track_objs, kind)
        with locked_output(out, "collection"):
            _check_output(out, identity)
            units = plan_units(cfg)
            done = {u.index: recs for u in units if (recs := load_manifest(out, u)) is not None}
            remaining = [u for u in units if u.index not in done]
            check_disk_space(out, estimate_bytes(cfg) * sum(u.n_frames for u in remaining) // cfg.frames)
            write_json(out / STATE_DIR / "identity.json", identity)
            _clean_temp_files(out)
            n_done = sum(len(r) for r in done.values())
            where = f"{workers} worker(s)" if backend == "local" else f"Ray ({address or 'local'})"
            log.info("collect: %d frames in %d units (%d already done), renderer %s, %s",
                     cfg.frames, len(units), n_done, kind, where)
            _run_units(cfg, remaining, out, kind, pool, backend, address, progress, n_done, done)
            records = [r for u in units for r in done[u.index]]
            _write_dataset(cfg, track_objs, kind, records, out, contact_sheet)
            elapsed = time.perf_counter() - t0
            produced = cfg.frames - n_done
            run_info = {
                "frames": cfg.frames,
                "produced": produced,
                "elapsed_s": elapsed,
                "workers": workers,
                "backend": backend,
                "fps": produced / elapsed if elapsed > 0 else math.nan,
                "renderer": kind,
            }
            write_json(out / STATE_DIR / "last_run.json", run_info)
        log.info("collect: %d frames in %s (%.1f new frames/s)", cfg.frames, out, run_info["fps"])
        return out


def make_config(
    tracks: list[str] | tuple[str, ...] | str,
    frames: int,
    seed: int = 0,
    renderer: str = "auto",
    resolution: tuple[int, int] | str | None = (640, 480),
    agents: int = 6,
    format: str = "native",
    image_format: str = "png",
    frames_per_unit: int = 50,
    frame_interval_s: float = 0.2,
    split: str = "train",
    randomize: bool = True,
    camera: str | Path | None = None,
    scene: Any = "plain",
) -> CollectConfig:
    """The :class:`CollectConfig` of :func:`run_collect`'s arguments; BadInput (naming the flag) for a value
    that cannot make a dataset."""
    if isinstance(tracks, str):
        tracks = [t.strip() for t in tracks.split(",") if t.strip()]
    tracks = tuple(tracks)
    if not tracks:
        raise BadInput("--tracks: expected a comma-separated list of track presets or paths")
    for flag, v, lo in (("--frames", frames, 1), ("--frames-per-unit", frames_per_unit, 1), ("--agents", agents, 0)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
            raise BadInput(f"{flag}: expected {'a positive number' if lo else '0 or more'}, got {v}")
    if not (isinstance(frame_interval_s, numbers.Real) and math.isfinite(frame_interval_s) and frame_interval_s > 0):
        raise BadInput(f"--interval: expected a positive number of seconds, got {frame_interval_s}")
    if format not in FORMATS:
        raise BadInput(f"--format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if image_format not in IMAGE_FORMATS:
        raise BadInput(f"--image-format: expected one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
    cam_table = None
    if camera is not None:
        from bulletdrive.cameras import camera_table, load_camera

        cam = load_camera(camera)
        cam_table = camera_table(cam)
        if resolution is None:
            resolution = (cam.width, cam.height)
    w, h = parse_resolution(resolution if resolution is not None else (640, 480))
    from bulletdrive.scene import load_scene

    profile = load_scene(scene)
    return CollectConfig(
        camera=cam_table,
        tracks=tracks,
        frames=int(frames),
        seed=int(seed),
        renderer=renderer,
        width=w,
        height=h,
        agents=int(agents),
        format=format,
        image_format=image_format,
        frames_per_unit=int(frames_per_unit),
        frame_interval_s=float(frame_interval_s),
        split=split,
        scene=profile if randomize else profile.without_randomization(),
    )


class _Pool:
    """Collect worker processes (spawned) and the queue their frame ticks arrive on."""

    def __init__(self, n: int, renderer: str) -> None:
        ctx = mp.get_context("spawn")
        self.progress = ctx.Queue()
        self.executor = ProcessPoolExecutor(n, mp_context=ctx, initializer=worker_init,
                                            initargs=(self.progress, renderer))
        # the executor spawns a process per task waiting: start them all now
        self._ready = [self.executor.submit(worker_ready) for _ in range(n)]

    def renderer(self) -> str:
        """What the workers' renderer resolved to (``worker_ready``; waits for the first worker)."""
        done, _ = wait(self._ready, return_when=FIRST_COMPLETED)
        try:
            return next(iter(done)).result()
        except BrokenProcessPool as e:
            raise WorkFailed(f"a collect worker died while starting ({e})") from e

    def close(self, abort: bool) -> None:
        """Shut the workers down (idempotent); ``abort``: kill them first (a stop signal or a failure)."""
        if self.executor is None:
            return
        if abort:
            for proc in mp.active_children():
                proc.terminate()
            self.executor.shutdown(wait=False, cancel_futures=True)
        else:
            self.executor.shutdown(wait=True)
        self.executor = None
        self.progress.close()


@contextlib.contextmanager
def _worker_pool(n: int, renderer: str) -> Iterator[_Pool | None]:
    """``n`` > 1 collect workers for the block (None for a run in this process); killed when it raises."""
    if n <= 1:
        yield None
        return
    pool = _Pool(n, renderer)
    abort = True
    try:
        yield pool
        abort = False
    finally:
        pool.close(abort)


def _run_units(
    cfg: CollectConfig,
    remaining: list[WorkUnit],
    out: Path,
    kind: str,
    pool: _Pool | None,
    backend: str,
    address: str | None,
    progress: bool,
    n_done: int,
    done: dict[int, list[dict[str, Any]]],
) -> None:
    """Run the ``remaining`` units (in this process, on a worker pool or on Ray) under a progress bar;
    their records join ``done``. A stop signal ends the run with KeyboardInterrupt (finished units stay)."""
    from tqdm import tqdm

    bar = tqdm(total=cfg.frames, initial=n_done, unit="frame", desc="collect", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        with _StopFlag() as flag:
            if backend == "ray":
                _run_ray(cfg, remaining, out, kind, address, flag, bar, done)
            elif pool is None or len(remaining) <= 1:
                _run_serial(cfg, remaining, out, kind, flag, bar, done)
            else:
                _run_pool(cfg, remaining, out, kind, pool, flag, bar, done)
            if flag.stop:
                log.warning(
                    "collect: stopped by signal %s; %d of %d frames kept, rerun the same command to finish",
                    flag.signum,
                    sum(len(r) for r in done.values()),
                    cfg.frames,
                )
                raise KeyboardInterrupt
    finally:
        bar.close()


def _run_serial(
    cfg: CollectConfig,
    remaining: list[WorkUnit],
    out: Path,
    kind: str,
    flag: _StopFlag,
    bar: Any,
    done: dict[int, list[dict[str, Any]]],
) -> None:
    for u in remaining:
        try:
            done[u.index] = run_unit(cfg, u, out, kind, should_stop=lambda: flag.stop, on_frame=lambda: bar.update(1))
        except Stopped:
            return
        except (BadInput, WorkFailed, KeyboardInterrupt):
            raise
        except Exception as e:  # report which unit failed, as the worker pool does
            raise WorkFailed(f"unit {u.index} ({u.track}): {type(e).__name__}: {e}") from e


def _run_ray(
    cfg: CollectConfig,
    remaining: list[WorkUnit],
    out: Path,
    kind: str,
    address: str | None,
    flag: _StopFlag,
    bar: Any,
    done: dict[int, list[dict[str, Any]]],
) -> None:
    """Each unit as a Ray task returning its records and files; this process writes them (the workers need
    no access to ``out``)."""
    from bulletdrive.cluster import ray_map

    results = ray_map(unit_files, [(cfg.to_dict(), u, kind) for u in remaining], address=address,
                      should_stop=lambda: flag.stop)
    try:
        for i, (records, files) in results:
            unit = remaining[i]
            write_unit(out, unit, records, files)
            done[unit.index] = records
            bar.update(unit.n_frames)
    except (BadInput, WorkFailed, KeyboardInterrupt):
        raise
    except Exception as e:  # a task raised (Ray wraps it) or a worker died
        cause = getattr(e, "cause", None) or e
        raise WorkFailed(f"a Ray collect task failed: {type(cause).__name__}: {' '.join(str(cause).split())[:300]}") \
            from e
    finally:
        results.close()


def _write_dataset(
    cfg: CollectConfig, track_objs: list[Any], kind: str, records: list[dict[str, Any]], out: Path,
    contact_sheet: bool,
) -> None:
    """The dataset-level files, assembled from the units' records: frames.jsonl, label_data.json (TuSimple),
    dataset.json and the contact sheet."""
    atomic_write_text(out / FRAMES_JSONL, "".join(dumps_frame(r) + "\n" for r in records))
    if cfg.format == "tusimple":
        from bulletdrive.data.tusimple import label_data_text

        atomic_write_text(out / "label_data.json", label_data_text(records))
    write_json(out / DATASET_JSON, dataset_meta(cfg, track_objs, kind, records))
    if contact_sheet:
        from bulletdrive.data.contact import write_contact_sheet

        write_contact_sheet(out, out / "contact_sheet.png")


def _run_pool(
    cfg: CollectConfig,
    remaining: list[WorkUnit],
    out: Path,
    kind: str,
    pool: _Pool,
    flag: _StopFlag,
    bar: Any,
    done: dict[int, list[dict[str, Any]]],
) -> None:
    """Run ``remaining`` units on the ``pool``'s processes. A worker that raises or dies (a crash in the
    simulator) stops the run with WorkFailed; a stop signal ends it; either way the workers are killed
    before the output is unlocked (finished units stay)."""
    futures = {pool.executor.submit(worker_run, (cfg.to_dict(), u, str(out), kind)): u for u in remaining}
    pending = set(futures)
    try:
        while pending and not flag.stop:
            finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            _drain(pool.progress, bar)
            for fut in finished:
                unit = futures[fut]
                try:
                    fut.result()
                except BadInput:
                    raise
                except BrokenProcessPool as e:
                    raise WorkFailed(f"unit {unit.index} ({unit.track}): a collect worker died ({e})") from e
                except Exception as e:  # the worker raised: report it, stop the others
                    raise WorkFailed(f"unit {unit.index} ({unit.track}): {type(e).__name__}: {e}") from e
                recs = load_manifest(out, unit)
                if recs is None:
                    raise WorkFailed(f"unit {unit.index}: manifest missing after the worker finished")
                done[unit.index] = recs
    finally:
        _drain(pool.progress, bar)
        if pending:
            pool.close(abort=True)


def _drain(progress: Any, bar: Any) -> None:
    while True:
        try:
            bar.update(progress.get_nowait())
        except (queue.Empty, OSError, ValueError):
            return


def dataset_meta(
    cfg: CollectConfig, tracks: list[Any], renderer: str, records: list[dict[str, Any]]
) -> dict[str, Any]:
    """The dataset.json object (design §7)."""
    camera = cfg.base_camera()
    splits: dict[str, int] = {}
    for r in records:
        splits[r["split"]] = splits.get(r["split"], 0) + 1
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "camera": camera.to_dict(),
        "renderer": renderer,
        "tracks": [
            {
                "name": n,
                "digest": track_digest(t),
                "spec": t.spec.to_dict(),
                "length_m": t.length_m,
                "lanes": t.n_lanes,
                "lane_width_m": t.lane_width_m,
            }
            for n, t in zip(cfg.tracks, tracks)
        ],
        "seed": cfg.seed,
        "config": cfg.to_dict(),
        "frames": len(records),
        "split": splits,
        "h_samples": default_h_samples(camera),
        "image_format": cfg.image_format,
        "format_variant": cfg.format,
        "label_legend": {
            "mask": {"0": "background", "1": "ego-lane lines (ego-left and ego-right)"},
            "lanes": {str(k): v for k, v in LANE_ID_LEGEND.items()},
            "tusimple": "x [px] per h_samples row, -2 where the line is not visible",
        },
        "files": {
            "frames": FRAMES_JSONL,
            "images": "images/NNNNNN." + cfg.image_format
            if cfg.format == "native"
            else "clips/TRACK/UUUU/NNNNNN." + cfg.image_format,
            "masks": "masks/NNNNNN.png (0/255)",
            "lanes": "lanes/NNNNNN.png (line ids)",
        },
    }
