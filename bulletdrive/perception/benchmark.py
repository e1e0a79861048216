"""PP (path prediction) time per frame, excluding the CNN: ``python -m bulletdrive.perception.benchmark``.

Probability maps come from a recorded dataset: its ground-truth masks (default) or, with ``--model``, a CNN's
outputs computed before timing starts. The maps are then fed through :meth:`Perception.process_probability`
in frame order with their time stamps and the recorded odometry (as ``bulletdrive eval`` does), ``--repeat``
times, and the per-frame wall and thread-CPU times are summarised.
"""
from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np

from bulletdrive.cli_options import add_json
from bulletdrive.io import dumps_json


def run_benchmark(data: str, model: str = "oracle", frames: int = 200, repeat: int = 3,
                  config: str | None = None) -> dict:
    from bulletdrive.data.dataset import open_dataset
    from bulletdrive.perception.evaluate import _camera, _config, frame_odometry
    from bulletdrive.perception.pipeline import Perception, make_perception

    ds = open_dataset(data)
    cam = _camera(ds)
    cfg = _config(config)
    n = min(frames, len(ds))
    if model == "oracle":
        probs = [ds.mask(i).astype(np.float32) for i in range(n)]
    else:
        seg = make_perception(model, cam, cfg).segmenter
        probs = [seg.predict(ds.image(i)) for i in range(n)]
    p = Perception(cam, None, cfg)
    stamps = [float(ds.frames[i].get("t", float("nan")) or float("nan")) for i in range(n)]
    odo = [None] + [frame_odometry(ds.frames[i - 1], ds.frames[i]) for i in range(1, n)]
    times, cpu, valid = [], [], 0
    for _ in range(repeat):
        p.reset()
        for k, prob in enumerate(probs):
            t0, c0 = time.perf_counter(), time.thread_time()
            est = p.process_probability(prob, stamps[k], odo[k])
            times.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (time.thread_time() - c0))
            valid += est.valid
    t = np.array(times)
    # Thread CPU time is what the work costs; wall time also counts waiting for a core on a busy machine.
    return {"pp_ms_median": float(np.median(t)), "pp_ms_p90": float(np.percentile(t, 90)),
            "pp_cpu_ms_median": float(np.median(cpu)), "load_average_1min": _load(),
            "pp_ms_max": float(t.max()), "frames": n, "repeat": repeat, "valid_pct": 100.0 * valid / len(t),
            "resolution": f"{cam.width}x{cam.height}", "model": model, "data": str(data),
            "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}"}


def _load() -> float:
    try:
        import os

        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="recorded dataset folder")
    ap.add_argument("--model", default="oracle", help="oracle (ground-truth masks) or a model for the maps")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--config", default=None, help="perception TOML")
    add_json(ap)
    a = ap.parse_args(argv)
    r = run_benchmark(a.data, a.model, a.frames, a.repeat, a.config)
    if a.json:
        print(dumps_json(r))
    else:
        print(f"PP {r['pp_ms_median']:.2f} ms median ({r['pp_cpu_ms_median']:.2f} ms CPU), "
              f"{r['pp_ms_p90']:.2f} ms p90 over {r['frames']}x{r['repeat']} "
              f"frames at {r['resolution']} ({r['valid_pct']:.1f}% valid)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
