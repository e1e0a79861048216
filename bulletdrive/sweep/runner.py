"""``bulletdrive sweep``: run every run of a sweep spec (in this process, or as Ray tasks), keep each
finished run's result as ``OUT/runs/<id>.json`` the moment it arrives (so an interrupted sweep resumes with
the runs still missing), then write the results table (:mod:`bulletdrive.sweep.table`)."""
from __future__ import annotations

import logging
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.io import write_json
from bulletdrive.sweep.spec import SweepSpec, load_spec

log = logging.getLogger(__name__)

RUNS_DIR = "runs"


def execute_run(run: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run in this process and return its record: ``run`` (the parameters), ``status``
    (``ok``, or ``error`` with ``error`` holding the one-line reason), ``metrics`` and ``wall_s`` [s].
    A drive that ends early (left the road) is an ``ok`` run with ``completed: false``. This is the Ray task
    too (it imports only what the run needs)."""
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"run": run, "status": "ok", "metrics": {}, "error": ""}
    try:
        if run["kind"] == "drive":
            from bulletdrive.drive.runner import run_drive

            rec["metrics"] = run_drive(
                model=run["model"], track=run["track"], agents=run["agents"], laps=run["laps"],
                distance_m=run["distance_m"], controller=run["controller"], seed=run["seed"],
                camera_hz=run["camera_hz"], perception_latency_s=run["perception_latency_s"],
                renderer=run["renderer"], runtime=run["runtime"],
                perception_config=run["perception_config"] or None, scene=run.get("scene", "plain"),
                progress=False)
        else:
            from bulletdrive.perception.evaluate import run_eval

            rec["metrics"] = run_eval(model=run["model"], data=run["data"], runtime=run["runtime"],
                                      config=run["perception_config"] or None, limit=run["limit"] or None,
                                      progress=False, print_table=False)
    except (BadInput, WorkFailed) as e:
        rec.update(status="error", error=f"{type(e).__name__}: {' '.join(str(e).split())}")
    except Exception as e:  # a crash in one run must not take the sweep down; its reason is kept
        last = traceback.extract_tb(e.__traceback__)[-1]
        rec.update(status="error", error=f"{type(e).__name__}: {' '.join(str(e).split())} "
                                         f"({Path(last.filename).name}:{last.lineno})")
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def check_runs(spec: SweepSpec) -> None:
    """Check what every run refers to (tracks, controllers, models, datasets) before anything runs, so a
    typo is exit 2 now rather than an error record hours later."""
    from bulletdrive.control import load_preset
    from bulletdrive.track import load_track

    runs = spec.runs()
    for track in sorted({r["track"] for r in runs if r["kind"] == "drive"}):
        try:
            load_track(track)
        except (BadInput, FileNotFoundError, ValueError) as e:
            raise BadInput(f"drive.tracks: {' '.join(str(e).split())}") from None
    for c in sorted({r["controller"] for r in runs if r["kind"] == "drive"}):
        try:
            load_preset(c)
        except BadInput as e:
            raise BadInput(f"drive.controllers: {e}") from None
    for m in sorted({r["model"] for r in runs}):
        if m not in ("oracle", "exact") and not Path(m).is_file():
            from bulletdrive.models.registry import list_models

            if m not in list_models():
                raise BadInput(f"models: {m!r} is neither oracle, exact, a model ({', '.join(list_models())}) "
                               f"nor an existing checkpoint file")
    for scene in sorted({r["scene"] for r in runs if "scene" in r}):
        from bulletdrive.scene import load_scene

        try:
            load_scene(scene)
        except BadInput as e:
            raise BadInput(f"drive.scenes: {e}") from None
    for r in runs:
        if r["kind"] == "eval" and not Path(r["data"]).is_dir():
            raise BadInput(f"eval.data: {r['data']}: no such dataset folder")
        if r["perception_config"] and not Path(r["perception_config"]).is_file():
            raise BadInput(f"{r['kind']}.perception_config: {r['perception_config']}: no such file")


def load_done(out: Path, runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Records of the runs already finished under ``out`` (same parameters, status ok)."""
    import json

    done = {}
    for r in runs:
        p = out / RUNS_DIR / f"{r['id']}.json"
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(rec, dict) and rec.get("status") == "ok" and rec.get("run") == r:
            done[r["id"]] = rec
    return done


def run_sweep(spec: str | Path | SweepSpec, out: str | Path | None = None, backend: str = "local",
              address: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Run the sweep ``spec`` into ``out`` (default ``runs/sweeps/<name>``); returns the results table
    (as in ``results.json``). Runs already finished in ``out`` are not redone. Raises BadInput for a bad
    spec or folder before anything is written; KeyboardInterrupt after an interrupt (finished runs kept)."""
    from bulletdrive.cluster import check_backend
    from bulletdrive.concurrency import locked_output
    from bulletdrive.sweep.table import write_table

    check_backend(backend, address)
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    check_runs(spec)
    out = Path(out) if out is not None else Path("runs") / "sweeps" / spec.name
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "sweep.json").is_file():
        raise BadInput(f"--out {out}: folder is not empty and holds no bulletdrive sweep; choose another")
    runs = spec.runs()
    t0 = time.perf_counter()
    with locked_output(out, "sweep"):
        done = load_done(out, runs)
        todo = [r for r in runs if r["id"] not in done]
        write_json(out / "sweep.json", {"name": spec.name, "runs": len(runs), "backend": backend})
        log.info("sweep %s: %d runs (%d already done), backend %s", spec.name, len(runs), len(done), backend)
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(done), unit="run", desc=f"sweep {spec.name}",
                   disable=not progress, file=sys.stderr, dynamic_ncols=True)
        try:
            for rec in _results(todo, backend, address):
                write_json(out / RUNS_DIR / f"{rec['run']['id']}.json", rec)
                done[rec["run"]["id"]] = rec
                if rec["status"] != "ok":
                    log.warning("sweep: run %s failed: %s", rec["run"]["id"], rec["error"])
                bar.update(1)
        finally:
            bar.close()
        records = [{**done[r["id"]], "run": r} for r in runs]  # the spec's key order, not the files' sorted one
        table = write_table(spec, records, out,
                            wall_s=time.perf_counter() - t0, new_runs=len(todo), backend=backend)
    return table


def _results(todo: list[dict[str, Any]], backend: str, address: str | None):
    if backend == "local":
        for r in todo:
            yield execute_run(r)
        return
    from bulletdrive.cluster import ray_map

    for _, rec in ray_map(execute_run, [(r,) for r in todo], address=address):
        yield rec
