"""Scale figures for docs/benchmarks.md ("Scale"): collect frames/s with 2 worker processes vs Ray (a local
2-CPU Ray), sweep runs/hour (local vs Ray), DDP training steps/s (1 process vs 2). Not a test: prints one
JSON object with the load average around each figure.

    python scripts/bench_scale.py [--frames 120] [--sections collect,sweep,ddp] [--out bench_scale.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def bench_collect(tmp: Path, frames: int) -> dict:
    from bulletdrive.data.collect import run_collect

    kw = dict(tracks="train-1,train-2", frames=frames, resolution=(640, 480), agents=6, frames_per_unit=20,
              seed=0, progress=False)
    res = {}
    for name, extra in (("workers2", {"workers": 2}), ("ray", {"backend": "ray"})):
        load0 = _load()
        out = run_collect(out=tmp / f"collect_{name}", **kw, **extra)
        info = json.loads((out / ".collect" / "last_run.json").read_text())
        res[name] = {"fps": info["fps"], "elapsed_s": info["elapsed_s"], "load_start": load0, "load_end": _load()}
    a, b = (sorted(p.relative_to(tmp / f"collect_{n}") for p in (tmp / f"collect_{n}").rglob("*")
                   if p.is_file() and p.name != "last_run.json") for n in ("workers2", "ray"))
    res["same_files"] = a == b and all((tmp / "collect_workers2" / p).read_bytes() == (tmp / "collect_ray" / p).read_bytes()
                                       for p in a)
    res["ray_vs_workers2"] = res["ray"]["fps"] / res["workers2"]["fps"]
    return res


def bench_sweep(tmp: Path) -> dict:
    from bulletdrive.sweep.runner import run_sweep

    res = {}
    for backend in ("local", "ray"):
        load0 = _load()
        t = run_sweep(REPO / "sweeps" / "smoke.toml", out=tmp / f"sweep_{backend}", backend=backend, progress=False)
        res[backend] = {"runs": t["runs"], "wall_s": t["wall_s"], "runs_per_hour": t["runs_per_hour"],
                        "load_start": load0, "load_end": _load()}
    return res


def bench_ddp(tmp: Path, steps: int, input_hw: tuple[int, int], batch: int) -> dict:
    from bulletdrive.models.training import run_train
    from tests.models.conftest import write_dataset

    data = write_dataset(tmp / "ddp_data", 64, seed=0, h=240, w=320)
    res = {}
    for nproc in (1, 2):
        load0 = _load()
        t0 = time.perf_counter()
        r = run_train(model="dsunet", data=data, out=tmp / f"ddp{nproc}" / "m.safetensors", batch=batch,
                      epochs=100, max_steps=steps, input_hw=input_hw, precision="fp32", progress=False,
                      nproc=nproc, max_val_frames=4)
        wall = time.perf_counter() - t0
        res[f"nproc{nproc}"] = {"steps": r["steps"], "train_s": r["seconds"], "steps_per_s": r["steps"] / r["seconds"],
                                "wall_s_with_startup": wall, "load_start": load0, "load_end": _load()}
    res["speedup"] = res["nproc2"]["steps_per_s"] / res["nproc1"]["steps_per_s"]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--ddp-input", default="128x256", help="network input HxW of the DDP figure")
    ap.add_argument("--ddp-batch", type=int, default=8, help="batch of one step over all processes")
    ap.add_argument("--sections", default="collect,sweep,ddp")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    from bulletdrive.cluster import start_local_ray

    ray = start_local_ray(2, pythonpath=str(REPO))
    result = {"cpus": os.cpu_count(), "started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for s in args.sections.split(","):
            t0 = time.perf_counter()
            result[s] = {"collect": lambda: bench_collect(tmp, args.frames), "sweep": lambda: bench_sweep(tmp),
                         "ddp": lambda: bench_ddp(tmp, args.steps, tuple(int(v) for v in args.ddp_input.split("x")),
                                                  args.ddp_batch)}[s]()
            result[s]["section_s"] = time.perf_counter() - t0
            print(json.dumps({s: result[s]}), file=sys.stderr, flush=True)
    ray.shutdown()
    text = json.dumps(result, indent=2)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
