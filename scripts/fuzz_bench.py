"""Fuzz benchmark: seeded mutations of a recorded log and of configs, tracks and checkpoints, each run through
``bulletdrive.cli.main()`` in-process, checked for: no traceback (exit 3 or an uncaught exception), no hang
(each case under ``--cap-s``, default 60 s, enforced with SIGALRM) and no output that claims to be complete
when it is not (exit 0: metrics ``complete: true``; exit 1: ``complete: false`` and only ``*.partial`` data
files; exit 2: nothing written).

    nice -n 10 python scripts/fuzz_bench.py --logs 1000 --others 500 --seed 0 --json runs/fuzz_bench.json

The log cases share one loaded tiny checkpoint (16x32 network input; their subject is the log), the
checkpoint cases load theirs. Log mutations (a bulletdrive recording: CameraInfo, 4 JPEG frames, speed/steering, ground truth, odometry;
1.7 KB chunks): random byte flips, truncation, zeroed ranges, duplicated and inserted slices. Other inputs
(in equal shares): controller presets (TOML, used by ``replay --controller``), perception configs (TOML,
``eval --config``), track.json (``track show``) and checkpoints (metadata values replaced or removed, bytes
flipped; ``replay --model``): values replaced by NaN, inf, -1, 0, 1e300, strings, lists, deep nesting, keys
dropped, characters flipped.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


class Hang(Exception):
    pass


def _alarm(signum, frame):  # noqa: ARG001
    raise Hang()


WEIRD = [math.nan, math.inf, -math.inf, -1, 0, 1e300, -1e300, "abc", [], {}, True, None, 2**63, 1e-300]


def mutate_log(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    kind = rng.choice(["flip", "flip", "truncate", "zero", "duplicate", "insert"])
    buf = bytearray(data)
    n = len(buf)
    if kind == "flip":
        for pos in rng.integers(0, n, int(rng.integers(1, 20))):
            buf[int(pos)] = int(rng.integers(0, 256))
    elif kind == "truncate":
        buf = buf[: int(rng.integers(1, n))]
    elif kind == "zero":
        a = int(rng.integers(0, n))
        buf[a : a + int(rng.integers(1, 400))] = bytes(min(n - a, 400))[: len(buf[a : a + 400])]
    elif kind == "duplicate":
        a = int(rng.integers(0, n))
        b = min(n, a + int(rng.integers(1, 2000)))
        buf = buf[:b] + buf[a:b] + buf[b:]
    else:
        a = int(rng.integers(0, n))
        buf = buf[:a] + rng.bytes(int(rng.integers(1, 200))) + buf[a:]
    return str(kind), bytes(buf)


def _mutate_value(obj, rng: np.random.Generator, depth: int = 0):
    """A copy of a JSON-like ``obj`` with one leaf replaced, removed or deeply nested."""
    if isinstance(obj, dict) and obj:
        keys = sorted(obj)
        k = keys[int(rng.integers(0, len(keys)))]
        out = dict(obj)
        r = rng.random()
        if r < 0.15:
            del out[k]
        elif r < 0.2:
            out[k] = json.loads("[" * 200 + "]" * 200) if rng.random() < 0.5 else "x"
        else:
            out[k] = _mutate_value(obj[k], rng, depth + 1)
        return out
    if isinstance(obj, list) and obj and rng.random() < 0.7:
        out = list(obj)
        i = int(rng.integers(0, len(out)))
        out[i] = _mutate_value(out[i], rng, depth + 1)
        return out
    return WEIRD[int(rng.integers(0, len(WEIRD)))]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    return "{}"


def mutate_toml(text: str, rng: np.random.Generator) -> str:
    lines = text.splitlines()
    idx = [i for i, ln in enumerate(lines) if "=" in ln and not ln.lstrip().startswith("#")]
    r = rng.random()
    if r < 0.1 and lines:
        i = int(rng.integers(0, len(lines)))
        lines[i] = lines[i][: int(rng.integers(0, len(lines[i]) + 1))] + chr(int(rng.integers(32, 127)))
    elif r < 0.15:
        lines.append("[" * int(rng.integers(1, 3)) + "x" + "]" * int(rng.integers(0, 3)))
    elif r < 0.2:
        return (text.encode() + rng.bytes(8)).decode("latin-1")
    elif idx:
        for i in rng.choice(idx, size=min(len(idx), int(rng.integers(1, 3))), replace=False):
            key = lines[int(i)].split("=", 1)[0]
            lines[int(i)] = f"{key}= {_toml_value(WEIRD[int(rng.integers(0, len(WEIRD)))])}"
    return "\n".join(lines) + "\n"


def build_inputs(d: Path) -> dict:
    """The recorded log, a tiny checkpoint, a small dataset and the originals the mutations start from."""
    import torch

    from bulletdrive.replay.record import McapRecorder
    from bulletdrive.sim.camera import CameraMount
    from bulletdrive.track.presets import preset_path
    from bulletdrive.types import LaneGroundTruth, VehicleState
    from tests.fuzz.corpus import CAM, Corpus, road, write_dataset

    torch.set_num_threads(1)
    c = Corpus(d / "base")
    log = d / "recorded.mcap"
    with McapRecorder(log, CAM, chunk_size=1700) as rec:
        rec.write_camera_info(0.0)
        for i in range(4):
            t = 0.1 * i
            rec.write_image(t, road(i))
            rec.write_vehicle(t, 15.0, 0.01)
            rec.write_ground_truth(t, LaneGroundTruth(s_m=1.5 * i, lane=1, offset_m=0.05, heading_rad=0.0,
                                                      curvature_1pm=0.001, lane_width_m=3.5))
            rec.write_odometry(t, VehicleState(x=1.5 * i, vx=15.0, t=t))
    del CameraMount
    ckpt = c.checkpoint("tiny.safetensors", meta={"transform": {"crop_top": 0.4, "crop_bottom": 1.0, "height": 16,
                                                                "width": 32, "mean": [0.5] * 3, "std": [0.25] * 3}})
    return {
        "log": log.read_bytes(),
        "ckpt": ckpt,
        "ckpt_bytes": ckpt.read_bytes(),
        "data": write_dataset(d / "data"),
        "preset": (REPO / "controllers" / "mpc.toml").read_text(),
        "perception": "history = 5\nthreshold = 0.5\nalpha = 0.6\nlane_width_m = 3.5\nmemory_frames = 8\n"
                      "x_max_m = 30.0\nroi_rows = [0.7, 0.716]\n",
        "track": json.loads(preset_path("track7").read_text()),
        "corpus": c,
    }


def check_honest(code: int, out: Path) -> str | None:
    """None when what ``out`` holds agrees with exit ``code``, else what is wrong."""
    files = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    metrics = None
    if "metrics.json" in files:
        metrics = json.loads((out / "metrics.json").read_text())
    if code == 0:
        if metrics is not None and metrics.get("complete") is not True:
            return f"exit 0 but metrics complete={metrics.get('complete')}"
        if any(f.endswith(".partial") for f in files):
            return "exit 0 with .partial files"
    elif code == 1:
        if metrics is None or metrics.get("complete") is not False:
            return "exit 1 without metrics complete=false"
        if any(f in ("frames.csv", "annotated.mcap") for f in files):
            return f"exit 1 with whole-named data files {files}"
    elif code == 2:
        if files:
            return f"exit 2 but wrote {files}"
    return None


def reuse_segmenter(path: str) -> None:
    """Load the tiny checkpoint once for the log cases (their subject is the log, not the checkpoint; the
    checkpoint cases load theirs every time)."""
    from bulletdrive.models import segmenter

    real = segmenter.load_segmenter
    cache: dict = {}

    def load(name_or_path, runtime="torch", threads=None, logit_offset=None):
        if str(name_or_path) != path:
            return real(name_or_path, runtime, threads, logit_offset)
        key = (runtime, threads, logit_offset)
        if key not in cache:
            cache[key] = real(name_or_path, runtime, threads, logit_offset)
        return cache[key]

    import bulletdrive.models

    segmenter.load_segmenter = load
    bulletdrive.models.load_segmenter = load


def run_case(argv: list[str], out: Path, cap_s: float) -> dict:
    from bulletdrive.cli import main

    err = io.StringIO()
    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, cap_s)
    res: dict = {}
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except Hang:
        code, res["hang"] = -1, True
    except SystemExit as e:  # argparse
        code = int(e.code or 0)
    except BaseException as e:  # noqa: BLE001 - an uncaught exception is a defect: count it
        code, res["uncaught"] = -2, f"{type(e).__name__}: {e}"[:300]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    res.update(code=code, wall_s=time.perf_counter() - t0)
    text = err.getvalue()
    if "Traceback" in text:
        res["traceback"] = True
    if code == 3:
        res["internal"] = text.strip().splitlines()[-1][:300] if text.strip() else ""
    if code >= 0:
        bad = check_honest(code, out)
        if bad:
            res["dishonest"] = bad
    return res


def summarise(results: list[dict], args: argparse.Namespace, t_all: float) -> dict:
    """The figures of the cases run so far (written every 50 cases, so a run cut short still reports)."""
    bad = [r for r in results if r.get("traceback") or r.get("hang") or r.get("uncaught") or r.get("dishonest")
           or r["code"] == 3]
    summary = {
        "cases": len(results),
        "log_mutations": args.logs,
        "other_mutations": args.others,
        "seed": args.seed,
        "exit_codes": {str(k): sum(1 for r in results if r["code"] == k) for k in sorted({r["code"] for r in results})},
        "by_kind": {k: {str(c): sum(1 for r in results if r["kind"] == k and r["code"] == c)
                        for c in sorted({r["code"] for r in results if r["kind"] == k})}
                    for k in ("log", "preset", "perception", "track", "ckpt")},
        "tracebacks": sum(1 for r in results if r.get("traceback") or r.get("uncaught") or r["code"] == 3),
        "hangs": sum(1 for r in results if r.get("hang")),
        "dishonest_outputs": sum(1 for r in results if r.get("dishonest")),
        "max_case_s": round(max(r["wall_s"] for r in results), 2),
        "median_case_s": round(float(np.median([r["wall_s"] for r in results])), 3),
        "total_s": round(time.perf_counter() - t_all, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "slowest": sorted(({k: r[k] for k in ("kind", "how", "code", "wall_s")} for r in results),
                          key=lambda r: -r["wall_s"])[:5],
        "load_average_end": os.getloadavg()[0],
        "failures": bad[:50],
    }
    return summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=1000, help="mutations of the recorded log")
    ap.add_argument("--others", type=int, default=500, help="mutations of presets, configs, tracks, checkpoints")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cap-s", type=float, default=60.0, help="a case running longer is a hang [s]")
    ap.add_argument("--json", metavar="FILE", help="write the summary (and every failing case) here")
    args = ap.parse_args()
    os.environ.setdefault("BULLETDRIVE_CRASH_DIR", tempfile.mkdtemp(prefix="fuzz-bench-crash-"))
    rng = np.random.default_rng(args.seed)
    results: list[dict] = []
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        base = build_inputs(d)
        ckpt = str(base["ckpt"])
        reuse_segmenter(ckpt)

        def replay(log: Path, out: Path, *extra: str) -> list[str]:
            return ["replay", str(log), "--model", ckpt, "--runtime", "torch", "--quiet", "--out", str(out),
                    "--controller", "none", *extra]

        # warm-up, not counted: the first run of each command imports torch, matplotlib, casadi (tens of seconds
        # on a loaded machine), which is not what the 60 s cap is about
        warm = d / "warm"
        warm.mkdir()
        (warm / "ok.mcap").write_bytes(base["log"])
        for argv in (replay(warm / "ok.mcap", warm / "o1"),
                     ["eval", "--model", "oracle", "--data", str(base["data"]), "--quiet", "--out", str(warm / "o2")],
                     ["track", "show", "track7", "--out", str(warm / "t.png")],
                     replay(warm / "ok.mcap", warm / "o3")[:-2] + ["--controller", "mpc"]):
            run_case(argv, warm / "x", 600.0)

        logs = [("log", i) for i in range(args.logs)]
        others = [(("preset", "perception", "track", "ckpt")[i % 4], i) for i in range(args.others)]
        # interleaved (2 log cases per other case at the default sizes), so a run cut short covers every kind
        order = sorted([((k + 0.5) / len(logs), c) for k, c in enumerate(logs)] +
                       [((k + 0.5) / len(others), c) for k, c in enumerate(others)], key=lambda t: t[0])
        cases = [c for _, c in order]
        for n, (kind, i) in enumerate(cases):
            case_dir = d / f"c{n}"
            case_dir.mkdir()
            out = case_dir / "out"
            if kind == "log":
                how, data = mutate_log(base["log"], rng)
                (case_dir / "m.mcap").write_bytes(data)
                argv = replay(case_dir / "m.mcap", out)
            elif kind == "preset":
                how = "toml"
                (case_dir / "p.toml").write_text(mutate_toml(base["preset"], rng), encoding="utf-8",
                                                 errors="surrogateescape")
                log = case_dir / "ok.mcap"
                log.write_bytes(base["log"])
                argv = replay(log, out)[:-2] + ["--controller", str(case_dir / "p.toml")]
            elif kind == "perception":
                how = "toml"
                (case_dir / "p.toml").write_text(mutate_toml(base["perception"], rng))
                argv = ["eval", "--model", "oracle", "--data", str(base["data"]), "--config",
                        str(case_dir / "p.toml"), "--quiet", "--out", str(out)]
            elif kind == "track":
                how = "json"
                t = _mutate_value(base["track"], rng)
                (case_dir / "track.json").write_text(json.dumps(t))
                argv = ["track", "show", str(case_dir / "track.json"), "--out", str(out / "t.png")]
            else:
                if rng.random() < 0.3:
                    how = "bytes"
                    data = bytearray(base["ckpt_bytes"])
                    for pos in rng.integers(0, len(data), int(rng.integers(1, 30))):
                        data[int(pos)] = int(rng.integers(0, 256))
                    (case_dir / "c.safetensors").write_bytes(bytes(data))
                else:
                    how = "metadata"
                    from safetensors import safe_open

                    with safe_open(ckpt, framework="pt") as f:
                        meta = json.loads(f.metadata()["bulletdrive"])
                    base["corpus"].root = case_dir
                    p = base["corpus"].checkpoint("c.safetensors", raw_meta=json.dumps(_mutate_value(meta, rng)))
                    p.rename(case_dir / "c.safetensors")
                log = case_dir / "ok.mcap"
                log.write_bytes(base["log"])
                argv = replay(log, out)[:2] + ["--model", str(case_dir / "c.safetensors")] + replay(log, out)[4:]
            r = run_case(argv, out, args.cap_s)
            r.update(kind=kind, how=how, case=n)
            results.append(r)
            if n % 50 == 0:
                print(f"{n}/{len(cases)} cases, {time.perf_counter() - t_all:.0f} s", file=sys.stderr, flush=True)
                if args.json:
                    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
                    Path(args.json).write_text(json.dumps({**summarise(results, args, t_all), "partial": True},
                                                          indent=2) + "\n")
            import shutil

            shutil.rmtree(case_dir, ignore_errors=True)
    summary = summarise(results, args, t_all)
    bad = summary["failures"]
    text = json.dumps(summary, indent=2)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
