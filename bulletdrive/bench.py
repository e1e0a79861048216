"""``bulletdrive bench``: every speed figure of design §13 measured on this machine in one run, so that the
ratios between them hold (same load, same minute).

Figures (medians; design §14 keys first):

- ``render_ms``: one labelled render (RGB + segmentation) per renderer and resolution, keys ``egl_640x480``,
  ``tiny_320x240``, ... on a track scene with 6 agents (:func:`bulletdrive.data.benchmark.bench_render`);
  ``render_rgb_ms``: the same without the segmentation pass (what a drive with a CNN renders). The realistic
  scene (:mod:`bulletdrive.scene`) adds ``egl_640x480_realistic`` to both (its render with the depth buffer)
  and ``render_scene_rgb_ms.egl_640x480_realistic``: RGB render + the scene's image effects.
- ``cnn_fps`` / ``cnn_ms``: network latency per model and runtime at the shipped input size (network call
  only; pre/post-processing apart in ``cnn_prepost_ms``), keys ``dsunet_torch``, ``dsunet_onnxruntime``,
  ``unet_openvino_bf16``, ...; shipped weights where present, else freshly initialised weights of the same
  architecture (``cnn_weights`` says which; latency does not depend on the weight values).
- ``pp_ms_median``: path prediction per frame, CNN excluded, on the ground-truth masks of the frames the
  collection figure just wrote (:func:`bulletdrive.perception.benchmark.run_benchmark`).
- ``mpc_ms_median``: MPC solve (:func:`bulletdrive.control.benchmark.measure_mpc`).
- ``drive_realtime_factor``: simulated / wall seconds of a short closed-loop ``drive`` (camera 10 Hz, 6 agents)
  with DSUNet (shipped weights) on the ``fast`` runtime, or oracle perception without shipped weights.
- ``collect_fps``: labelled frames/s of a fresh 2-worker ``collect`` (:func:`bulletdrive.data.benchmark.bench_collect`).
- ``collect_fps_realistic`` / ``drive_realtime_factor_realistic``: the same two on the ``realistic`` scene
  profile (same section, right after the plain figure, so the ratio holds; ``BenchPlan.realistic``).

Plus ``machine``, ``load_average_start``/``load_average_end`` (the machine may be shared), per-section
details and ``errors`` (a section that fails is reported as null with its error, the others still run).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bulletdrive.cli_options import add_quiet, add_runtime
from bulletdrive.errors import BadInput

SECTIONS: tuple[str, ...] = ("cli", "render", "cnn", "collect", "pp", "mpc", "drive")
"""Benchmark sections in run order (``pp`` uses the frames ``collect`` wrote)."""
MODELS: tuple[str, ...] = ("dsunet", "unet")
CNN_RUNTIMES: tuple[str, ...] = ("torch", "torch-fused", "torch-bf16", "onnxruntime", "onnxruntime-nospin",
                                 "openvino", "openvino-bf16", "openvino-int8")
"""Runtimes timed per model (``fast`` is an alias of one of them; see :func:`bulletdrive.models.fast.fast_backend`)."""


@dataclass(frozen=True)
class BenchPlan:
    """How much of each measurement to do (``full`` < 5 min, ``quick`` < 1 min on the 2-core machine)."""

    cli_runs: int = 5
    """Runs of ``bulletdrive --help`` (and of a bare interpreter) whose median user CPU time is reported."""
    render_n: int = 10
    """Renders per renderer and resolution (after one warm-up)."""
    renderers: tuple[str, ...] = ("egl", "tiny")
    sizes: tuple[tuple[int, int], ...] = ((640, 480), (320, 240))
    cnn_models: tuple[str, ...] = MODELS
    cnn_runtimes: tuple[tuple[str, ...], ...] = (CNN_RUNTIMES, CNN_RUNTIMES)
    """Runtimes per entry of ``cnn_models``."""
    cnn_min_iter: int = 3
    cnn_max_iter: int = 40
    cnn_budget_s: float = 3.0
    """Timed runs per model and runtime: at least ``cnn_min_iter``, then until ``cnn_budget_s`` [s] is spent."""
    cnn_input: tuple[int, int] | None = None
    """Network input (h, w) [px]; None: the shipped checkpoint's (else the default transform's, 128x256)."""
    threads: int = 2
    """Intra-op threads of every CNN runtime."""
    collect_frames: int = 60
    collect_workers: int = 2
    collect_tracks: str = "train-1,train-2,train-3,train-4,train-5,train-6"
    pp_frames: int = 60
    pp_repeat: int = 3
    mpc_seconds: float = 20.0
    """Simulated seconds of the MPC benchmark (50 Hz control)."""
    drive_distance_m: float = 150.0
    drive_model: str = "dsunet"
    """``dsunet``/``unet`` (shipped weights; falls back to ``oracle`` without them), ``oracle`` or a path."""
    drive_runtime: str = "fast"
    drive_agents: int = 6
    realistic: bool = True
    """Also time ``collect`` and ``drive`` on the ``realistic`` scene (``*_realistic`` keys)."""


FULL = BenchPlan()
QUICK = BenchPlan(cli_runs=3, render_n=3, cnn_min_iter=3, cnn_max_iter=10, cnn_budget_s=0.5,
                  cnn_runtimes=(("torch", "onnxruntime", "openvino-bf16", "openvino-int8"), ("openvino-bf16",)),
                  collect_frames=12, collect_workers=2, pp_frames=12, pp_repeat=2, mpc_seconds=4.0,
                  drive_distance_m=25.0)


def machine_info() -> dict[str, Any]:
    """CPU model, core counts, library versions and the GPU (or why there is none)."""
    import platform

    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    info: dict[str, Any] = {"cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version(),
                            "platform": platform.platform()}
    with contextlib.suppress(AttributeError):
        info["cpus_usable"] = len(os.sched_getaffinity(0))
    for mod in ("torch", "onnxruntime", "openvino", "pybullet", "casadi"):
        try:
            info[mod] = getattr(__import__(mod), "__version__", "?")
        except ImportError:
            info[mod] = None
    info["gpu"] = _gpu()
    return info


def _gpu() -> dict[str, Any]:
    try:
        import torch
    except ImportError:
        return {"available": False, "reason": "torch not installed"}
    if torch.cuda.is_available():
        return {"available": True, "name": torch.cuda.get_device_name(0)}
    why = "torch is a CPU-only build" if torch.version.cuda is None else "no CUDA device visible"
    return {"available": False, "reason": why}


def load_average() -> list[float] | None:
    """1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):
        return None


# -- CNN --------------------------------------------------------------------------------------------------
def _model_for_bench(name: str, input_hw: tuple[int, int] | None) -> tuple[Any, dict, str]:
    """(model, metadata, weights description): the shipped checkpoint where present, else a freshly
    initialised model of the same architecture with the default input transform."""
    import torch

    from bulletdrive.models.checkpoint import load_checkpoint
    from bulletdrive.models.registry import create_model, model_info
    from bulletdrive.models.transform import InputTransform
    from bulletdrive.resources import resource_dir

    ckpt = resource_dir("models") / f"{name}.safetensors"
    if ckpt.is_file():
        model, meta = load_checkpoint(ckpt)
        weights = f"shipped ({ckpt.name})"
    else:
        torch.manual_seed(0)
        model = create_model(name).eval()
        meta = {"architecture": name, "output": model_info(name).output, "transform": InputTransform().to_dict()}
        weights = "freshly initialised (no shipped weights)"
    if input_hw is not None:
        meta = dict(meta, transform=dict(meta["transform"], height=int(input_hw[0]), width=int(input_hw[1])))
    return model, meta, weights


def _time_calls(fn: Any, min_iter: int, max_iter: int, budget_s: float, warmup: int = 1) -> list[float]:
    """Wall times [ms] of repeated ``fn()`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times: list[float] = []
    t_start = time.perf_counter()
    while len(times) < max_iter and (len(times) < min_iter or time.perf_counter() - t_start < budget_s):
        t0 = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return times


def _round_robin(calls: dict[str, Any], min_iter: int, max_iter: int, budget_s: float,
                 errors: dict[str, str]) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Wall and process-CPU times [ms] of the ``calls``, one call of each per round; a call leaves the rounds
    once it has ``min_iter`` runs and has used ``budget_s`` [s], or ``max_iter`` runs. Failures go to
    ``errors``."""
    wall: dict[str, list[float]] = {k: [] for k in calls}
    cpu: dict[str, list[float]] = {k: [] for k in calls}
    active = list(calls)
    while active:
        for key in list(active):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                calls[key]()
            except Exception as e:  # noqa: BLE001
                errors[key] = _one_line(e)
                active.remove(key)
                continue
            wall[key].append(1e3 * (time.perf_counter() - t0))
            cpu[key].append(1e3 * (time.process_time() - c0))
            n, used = len(wall[key]), 1e-3 * sum(wall[key])
            if n >= max_iter or (n >= min_iter and used >= budget_s):
                active.remove(key)
    return wall, cpu


def _time_prepost(tr: Any, rng: Any) -> dict[str, float]:
    """Median time [ms] of the input transform's pre- and post-processing of one 640x480 frame."""
    from statistics import median

    import numpy as np

    rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    small = np.zeros((tr.height, tr.width), np.float32)
    return {"preprocess_640x480": median(_time_calls(functools.partial(tr.preprocess, rgb), 5, 20, 0.2)),
            "postprocess_640x480": median(
                _time_calls(functools.partial(tr.postprocess, small, (480, 640)), 5, 20, 0.2))}


def bench_cnn(plan: BenchPlan) -> dict[str, Any]:
    """Latency of each model on each runtime at the shipped input size, one image per call. All sessions are
    built first, then timed round-robin (one call of each per round), so that a change of the machine's load
    during the run hits every model and runtime alike and the ratios between them hold."""
    from statistics import median

    import numpy as np
    import torch

    from bulletdrive.models.complexity import count_params
    from bulletdrive.models.fast import fast_backend
    from bulletdrive.models.segmenter import Segmenter
    from bulletdrive.models.transform import InputTransform

    torch.set_num_threads(plan.threads)
    ms: dict[str, float | None] = {}
    detail: dict[str, Any] = {}
    weights: dict[str, str] = {}
    params: dict[str, int] = {}
    errors: dict[str, str] = {}
    prepost: dict[str, float] = {}
    rng = np.random.default_rng(0)
    gpu = torch.cuda.is_available()
    input_size = None
    backends: dict[str, str] = {}
    calls: dict[str, Any] = {}
    for name, runtimes in zip(plan.cnn_models, plan.cnn_runtimes):
        model, meta, weights[name] = _model_for_bench(name, plan.cnn_input)
        params[name] = count_params(model)
        tr = InputTransform.from_dict(meta["transform"])
        input_size = f"{tr.height}x{tr.width}"
        x = rng.standard_normal((1, 3, tr.height, tr.width)).astype(np.float32)
        backends[name] = fast_backend(model, (tr.height, tr.width), float(meta.get("logit_offset", 0.0)))
        for rt in runtimes + (("torch-cuda",) if gpu else ()):
            key = f"{name}_{rt.replace('-', '_')}"
            try:
                t0 = time.perf_counter()
                if rt == "torch-cuda":
                    seg = Segmenter(model.to("cuda"), meta, "torch")

                    def call(seg: Segmenter = seg, x: np.ndarray = x) -> None:
                        seg.predict_small(x)
                        torch.cuda.synchronize()
                else:
                    seg = Segmenter(model.to("cpu"), meta, rt, threads=plan.threads)
                    call = functools.partial(seg.predict_small, x)
                call()  # warm-up
                detail[key] = {"build_s": time.perf_counter() - t0}
                calls[key] = call
            except Exception as e:  # noqa: BLE001 - one runtime failing must not hide the others
                ms[key] = None
                errors[key] = _one_line(e)
        if name == plan.cnn_models[0]:
            prepost = _time_prepost(tr, rng)
    wall, cpu = _round_robin(calls, plan.cnn_min_iter, plan.cnn_max_iter, plan.cnn_budget_s, errors)
    for key in calls:
        if key in errors:
            ms[key] = None
            continue
        ms[key] = median(wall[key])
        detail[key].update(ms_median=ms[key], ms_min=min(wall[key]), runs=len(wall[key]),
                           cpu_ms_median=median(cpu[key]))
    fps = {k: (1e3 / v if v else None) for k, v in ms.items()}
    speedup = {}
    for rt in CNN_RUNTIMES + ("torch-cuda",):
        k = rt.replace("-", "_")
        a, b = ms.get(f"dsunet_{k}"), ms.get(f"unet_{k}")
        if a and b:
            speedup[k] = b / a
    cpu_ms = {k: detail[k].get("cpu_ms_median") for k in ms if k in detail}
    out: dict[str, Any] = {"cnn_fps": fps, "cnn_ms": ms, "cnn_cpu_ms": cpu_ms, "cnn_detail": detail, "cnn_weights": weights,
                           "cnn_params": params, "cnn_input": input_size, "cnn_threads": plan.threads,
                           "cnn_prepost_ms": prepost, "cnn_fast_backend": backends,
                           "cnn_dsunet_speedup_vs_unet": speedup}
    if "dsunet" in params and "unet" in params:
        out["cnn_unet_to_dsunet_params"] = params["unet"] / params["dsunet"]
    if errors:
        out["cnn_errors"] = errors
    return out


# -- the other sections -------------------------------------------------------------------------------------
def _child_user_s(argv: list[str]) -> float:
    """User CPU time [s] of one child process running ``argv`` (``RUSAGE_CHILDREN`` before and after)."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   cwd=Path(__file__).resolve().parent.parent)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - before


def bench_cli_section(plan: BenchPlan) -> dict[str, Any]:
    """Median user CPU time [s] of ``python -m bulletdrive --help`` and, for scale, of ``python -c pass`` (user
    time, not wall: on a loaded machine wall time mostly measures waiting for a core)."""
    from statistics import median

    help_s = [_child_user_s([sys.executable, "-m", "bulletdrive", "--help"]) for _ in range(plan.cli_runs)]
    bare_s = [_child_user_s([sys.executable, "-c", "pass"]) for _ in range(plan.cli_runs)]
    return {"cli_help_user_s": median(help_s),
            "cli_detail": {"runs": plan.cli_runs, "help_user_s": help_s,
                           "python_startup_user_s": median(bare_s)}}


def bench_render_section(plan: BenchPlan) -> dict[str, Any]:
    from bulletdrive.data.benchmark import bench_render
    from bulletdrive.sim.render import egl_shadow_pass

    detail = bench_render(kinds=plan.renderers, sizes=plan.sizes, n=plan.render_n)
    if "egl" in plan.renderers and (640, 480) in plan.sizes:  # the realistic scene, same section, same minute
        detail.update(bench_render(kinds=("egl",), sizes=((640, 480),), n=plan.render_n, scene="realistic"))
    return {"render_ms": {k: v.get("render_ms_median") for k, v in detail.items()},
            "render_rgb_ms": {k: v.get("rgb_only_ms_median") for k, v in detail.items()},
            "render_scene_rgb_ms": {k: v["rgb_scene_ms_median"] for k, v in detail.items()
                                    if "rgb_scene_ms_median" in v}, "render_detail": detail,
            "render_egl_shadow_pass": egl_shadow_pass() if "egl" in plan.renderers else None}


def _scenes(plan: BenchPlan) -> list[tuple[str, str]]:
    """(scene profile, result-key suffix) pairs of the collect and drive sections."""
    return [("plain", ""), ("realistic", "_realistic")] if plan.realistic else [("plain", "")]


def bench_collect_section(plan: BenchPlan, work: Path) -> dict[str, Any]:
    from bulletdrive.data.benchmark import bench_collect

    out: dict[str, Any] = {}
    for scene, suffix in _scenes(plan):
        r = bench_collect(frames=plan.collect_frames, workers=plan.collect_workers, tracks=plan.collect_tracks,
                          resolution=(640, 480), image_format="png", renderer="egl",
                          out=work if scene == "plain" else work / scene, scene=scene)
        out.update({f"collect_fps{suffix}": r["collect_fps"], f"collect_detail{suffix}": r})
    return out


def bench_pp_section(plan: BenchPlan, work: Path) -> dict[str, Any]:
    from bulletdrive.perception.benchmark import run_benchmark

    data = work / "ds"
    if not (data / "dataset.json").is_file():
        raise RuntimeError("no frames to time PP on (the collect section did not run or failed)")
    r = run_benchmark(str(data), "oracle", frames=plan.pp_frames, repeat=plan.pp_repeat)
    return {"pp_ms_median": r["pp_ms_median"], "pp_detail": r}


def bench_mpc_section(plan: BenchPlan) -> dict[str, Any]:
    from bulletdrive.control.benchmark import measure_mpc

    r = measure_mpc("mpc", seconds=plan.mpc_seconds)
    return {"mpc_ms_median": r.get("mpc_ms_median"), "mpc_detail": r}


def bench_drive_section(plan: BenchPlan) -> dict[str, Any]:
    import torch

    from bulletdrive.drive.runner import DriveSetup, run_drive_loop
    from bulletdrive.resources import resource_dir

    model, runtime = plan.drive_model, plan.drive_runtime
    note = ""
    if model in MODELS and not (resource_dir("models") / f"{model}.safetensors").is_file():
        note = f"no shipped {model} weights: oracle perception instead"
        model = "oracle"
    torch.set_num_threads(plan.threads)
    keys = ("realtime_factor", "sim_time_s", "wall_time_s", "frames", "distance_m", "completed", "renderer",
            "render_ms_median", "cnn_ms_median", "pp_ms_median", "perception_ms_median", "control_ms_median",
            "mpc_solve_ms_median", "camera_hz", "control_hz")
    out: dict[str, Any] = {}
    for scene, suffix in _scenes(plan):
        setup = DriveSetup(track="track7", agents=plan.drive_agents, distance_m=plan.drive_distance_m,
                           camera_hz=10.0, renderer="auto", runtime=runtime, scene=scene)
        m = run_drive_loop(model, setup, progress=False).metrics
        frames = int(m.get("frames") or 0)
        detail = {k: m.get(k) for k in keys}
        detail.update(model=model, runtime=runtime if model != "oracle" else None, note=note, scene=scene)
        if frames:
            detail["wall_ms_per_frame"] = 1e3 * float(m["wall_time_s"]) / frames
        out.update({f"drive_realtime_factor{suffix}": m["realtime_factor"], f"drive_detail{suffix}": detail})
    return out


# -- the run ------------------------------------------------------------------------------------------------
def run_bench(quick: bool = False, out: str | Path | None = None, sections: tuple[str, ...] = SECTIONS,
              plan: BenchPlan | None = None, progress: bool = True) -> dict[str, Any]:
    """Run the chosen benchmark ``sections`` (all by default) with ``plan`` (default :data:`QUICK` or
    :data:`FULL`) and return the results dict (design §14 ``bench`` keys); with ``out`` also write
    ``out/metrics.json`` and ``out/bench.txt`` (the table)."""
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        raise BadInput(f"--sections: unknown {', '.join(unknown)}; expected some of {', '.join(SECTIONS)}")
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise BadInput(f"--out {out}: exists and is not a folder")
    plan = plan or (QUICK if quick else FULL)
    from tqdm import tqdm

    result: dict[str, Any] = {
        "machine": machine_info(), "load_average_start": load_average(), "quick": bool(quick),
        "sections": list(sections), "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cli_help_user_s": None, "render_ms": {}, "render_rgb_ms": {}, "cnn_fps": {}, "pp_ms_median": None, "mpc_ms_median": None,
        "drive_realtime_factor": None, "collect_fps": None, "drive_realtime_factor_realistic": None,
        "collect_fps_realistic": None, "errors": {}, "section_s": {},
        "load_average_per_section": {},
    }
    t_all = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="bulletdrive-bench-"))
    try:
        order = [s for s in SECTIONS if s in sections]
        for name in tqdm(order, desc="bench", unit="section", disable=not progress, file=sys.stderr):
            result["load_average_per_section"][name] = load_average()
            t0 = time.perf_counter()
            try:
                result.update(_run_section(name, plan, work))
            except BadInput:
                raise
            except Exception as e:  # noqa: BLE001 - report the failing section, keep measuring the rest
                result["errors"][name] = _one_line(e)
            result["section_s"][name] = time.perf_counter() - t0
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result["total_s"] = time.perf_counter() - t_all
    result["load_average_end"] = load_average()
    if out is not None:
        from bulletdrive.io import atomic_write_text, write_json

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "metrics.json", result)
        atomic_write_text(out / "bench.txt", format_table(result) + "\n")
    return result


def _run_section(name: str, plan: BenchPlan, work: Path) -> dict[str, Any]:
    if name == "cli":
        return bench_cli_section(plan)
    if name == "render":
        return bench_render_section(plan)
    if name == "cnn":
        return bench_cnn(plan)
    if name == "collect":
        return bench_collect_section(plan, work)
    if name == "pp":
        return bench_pp_section(plan, work)
    if name == "mpc":
        return bench_mpc_section(plan)
    return bench_drive_section(plan)


def _fmt(v: Any, unit: str = "", digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{digits}f}{unit}"


def format_table(r: dict[str, Any]) -> str:
    """The human-readable summary of a :func:`run_bench` result."""
    m = r.get("machine", {})
    lines = [(f"machine: {m.get('cpu')}, {m.get('cpu_count')} cores; load average "
              f"{r.get('load_average_start')} -> {r.get('load_average_end')}; {_fmt(r.get('total_s'), ' s')} in all"),
             f"{'figure':40s} {'value':>14s}"]
    lines.append(f"{'bulletdrive --help, user CPU (median)':40s} {_fmt(r.get('cli_help_user_s'), ' s', 3):>14s}")
    for k, v in sorted(r.get("render_ms", {}).items()):
        lines.append(f"{'render ' + k:40s} {_fmt(v, ' ms'):>14s}")
    for k, v in sorted(r.get("render_rgb_ms", {}).items()):
        lines.append(f"{'render ' + k + ', RGB only':40s} {_fmt(v, ' ms'):>14s}")
    if r.get("render_egl_shadow_pass") is not None:
        lines.append(f"{'  EGL shadow-map pass':40s} {'on' if r['render_egl_shadow_pass'] else 'off':>14s}")
    ms = r.get("cnn_ms", {})
    for k, v in r.get("cnn_fps", {}).items():
        lines.append(f"{'cnn ' + k:40s} {_fmt(v, ' fps'):>14s}  ({_fmt(ms.get(k), ' ms')})")
    for k, v in r.get("cnn_dsunet_speedup_vs_unet", {}).items():
        lines.append(f"{'dsunet speed-up over unet, ' + k:40s} {_fmt(v, 'x', 2):>14s}")
    if r.get("cnn_unet_to_dsunet_params"):
        lines.append(f"{'unet / dsunet parameters':40s} {_fmt(r['cnn_unet_to_dsunet_params'], 'x', 2):>14s}")
    lines.append(f"{'PP per frame (median)':40s} {_fmt(r.get('pp_ms_median'), ' ms', 2):>14s}")
    lines.append(f"{'MPC solve (median)':40s} {_fmt(r.get('mpc_ms_median'), ' ms', 3):>14s}")
    d = r.get("drive_detail", {})
    label = f"drive real-time factor ({d.get('model', '?')}" + (f", {d['runtime']})" if d.get("runtime") else ")")
    lines.append(f"{label:40s} {_fmt(r.get('drive_realtime_factor'), 'x', 2):>14s}")
    lines.append(f"{'  same, realistic scene':40s} {_fmt(r.get('drive_realtime_factor_realistic'), 'x', 2):>14s}")
    lines.append(f"{'collect (640x480 PNG, EGL)':40s} {_fmt(r.get('collect_fps'), ' fps'):>14s}")
    lines.append(f"{'  same, realistic scene':40s} {_fmt(r.get('collect_fps_realistic'), ' fps'):>14s}")
    gpu = m.get("gpu", {})
    if not gpu.get("available"):
        lines.append(f"GPU: not measured ({gpu.get('reason', 'none')})")
    for k, v in {**r.get("errors", {}), **r.get("cnn_errors", {})}.items():
        lines.append(f"error in {k}: {v}")
    return "\n".join(lines)


def _one_line(e: BaseException) -> str:
    s = " ".join(str(e).split())
    return f"{type(e).__name__}: {s[:300]}"


# -- CLI ----------------------------------------------------------------------------------------------------
DESCRIPTION = """\
Measure on this machine, in one run so that ratios hold: the user CPU time of `bulletdrive --help`, render time per renderer and resolution, CNN
latency/frames per second of unet and dsunet per runtime at the shipped input size, PP time, MPC solve
time, the closed-loop real-time factor of drive and collection frames/s. Prints a table; --json prints the
JSON (design §14 keys) on stdout or writes it to FILE; --out DIR writes DIR/metrics.json and DIR/bench.txt.
Full run < 5 min, --quick < 1 min on 2 cores."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("bench", help="measure render, CNN, PP, MPC, drive and collect speed",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="write the JSON to FILE (no FILE or '-': print it on stdout, the table on stderr)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions and runtimes (< 1 minute)")
    p.add_argument("--out", default=None, metavar="DIR", help="write metrics.json and bench.txt here")
    p.add_argument("--sections", default=",".join(SECTIONS),
                   help=f"comma-separated subset of {','.join(SECTIONS)} (default: all)")
    p.add_argument("--drive-model", default=None, help="drive perception: dsunet (default), unet, oracle, path")
    add_runtime(p, None, help="CNN runtime in the drive loop (default: fast)", flag="--drive-runtime")
    p.add_argument("--threads", type=int, default=None, help="intra-op threads of the CNN runtimes (default 2)")
    add_quiet(p, help="no progress bar and no table")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from bulletdrive.io import atomic_write_text, dumps_json

    sections = tuple(s.strip() for s in args.sections.split(",") if s.strip())
    plan = QUICK if args.quick else FULL
    if args.threads is not None:
        if args.threads < 1:
            raise BadInput(f"--threads: expected a positive count, got {args.threads}")
        plan = replace(plan, threads=args.threads)
    if args.drive_model:
        plan = replace(plan, drive_model=args.drive_model)
    if args.drive_runtime:
        from bulletdrive.models.segmenter import all_runtimes

        if args.drive_runtime not in all_runtimes():
            raise BadInput(f"--drive-runtime: expected one of {', '.join(all_runtimes())}")
        plan = replace(plan, drive_runtime=args.drive_runtime)
    if args.json not in (None, "-") and Path(args.json).is_dir():
        raise BadInput(f"--json {args.json}: is a folder, expected a file name")
    result = run_bench(quick=args.quick, out=args.out, sections=sections, plan=plan, progress=not args.quiet)
    if args.json == "-":
        print(dumps_json(result))
    elif args.json is not None:
        atomic_write_text(args.json, dumps_json(result) + "\n")
    if not args.quiet:
        print(format_table(result), file=sys.stderr if args.json == "-" else sys.stdout)
    return 0
