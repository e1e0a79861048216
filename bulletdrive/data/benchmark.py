"""Timing of rendering and collection on a real track scene (docs/benchmarks.md, ``bulletdrive bench``).

``python -m bulletdrive.data.benchmark [--renderers tiny,egl] [--sizes 640x480,320x240] [--frames N]`` prints
JSON: ``render_ms`` (median ms per labelled render, keys like ``tiny_640x480``) and, with ``--collect``,
``collect_fps`` (labelled frames per second of a ``run_collect`` with the given workers).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def bench_render(
    track: str = "train-1",
    kinds: tuple[str, ...] = ("tiny", "egl"),
    sizes: tuple[tuple[int, int], ...] = ((640, 480),),
    n: int = 10,
    agents: int = 6,
    seed: int = 0,
    scene: str = "plain",
) -> dict[str, dict[str, float]]:
    """Median/min wall time [ms] of ``Renderer.render`` (RGB + segmentation, what collect needs; and RGB only,
    what a drive with a CNN needs) and of ``make_labels`` on a track scene with agents, per renderer and size.
    Renderers that cannot load are reported as null. A scene other than plain (:mod:`bulletdrive.scene`)
    keys its figures ``<kind>_<W>x<H>_<scene>``, renders with the depth buffer the scene's effects need and
    adds ``effects_ms_median`` (its image effects alone) and ``rgb_scene_ms_median`` (RGB-only render +
    effects: what a drive on that scene spends per frame)."""
    from bulletdrive.scene import load_scene
    from bulletdrive.scene.session import SceneUnit
    from bulletdrive.sim.camera import Camera
    from bulletdrive.sim.labels import make_labels
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track

    tr = load_track(track)
    profile = load_scene(scene)
    suffix = "" if profile.is_plain else f"_{profile.name}"
    out: dict[str, dict[str, float]] = {}
    for kind in kinds:
        su = SceneUnit.for_drive(profile, seed, tr, Camera())
        try:
            world = World(su.track_for(tr), su.world_config(WorldConfig(renderer=kind, n_agents=agents,
                                                                        seed=seed)))
        except Exception:  # noqa: BLE001 - an unavailable back end is reported, not fatal
            for w, h in sizes:
                out[f"{kind}_{w}x{h}{suffix}"] = {"render_ms_median": float("nan")}
            continue
        with world:
            host = world.spawn_host(0.3 * tr.length_m, tr.default_lane, 0.0, 15.0)
            world.spawn_agents(agents, rng=np.random.default_rng(seed))
            su.dress(world)
            world.step(50)
            depth = su.needs_depth()
            for w, h in sizes:
                cam = Camera().scaled(w, h)
                r = Renderer(world, cam, kind, lighting=su.drive_lighting())
                T = host.pose_matrix()
                r.render(T, depth=depth)
                rt, lt, ct, ft = [], [], [], []
                for _ in range(n):
                    t0 = time.perf_counter()
                    res = r.render(T, depth=depth)
                    t1 = time.perf_counter()
                    make_labels(world, host, cam, res.seg)
                    t2 = time.perf_counter()
                    rgb = r.render(T, segmentation=False, depth=depth)
                    t3 = time.perf_counter()
                    su.finish(rgb, world, host, cam, T, su.draw_fx())
                    ft.append(time.perf_counter() - t3)
                    ct.append(t3 - t2)
                    lt.append(t2 - t1)
                    rt.append(t1 - t0)
                out[f"{kind}_{w}x{h}{suffix}"] = {
                    "render_ms_median": 1e3 * statistics.median(rt),
                    "render_ms_min": 1e3 * min(rt),
                    "rgb_only_ms_median": 1e3 * statistics.median(ct),
                    "labels_ms_median": 1e3 * statistics.median(lt),
                }
                if suffix:
                    out[f"{kind}_{w}x{h}{suffix}"].update({
                        "effects_ms_median": 1e3 * statistics.median(ft),
                        "rgb_scene_ms_median": 1e3 * statistics.median([a + b for a, b in zip(ct, ft)])})
    return out


def bench_collect(
    frames: int = 120,
    workers: int = 2,
    tracks: str = "train-1,train-2,train-3,train-4,train-5,train-6",
    resolution: tuple[int, int] = (640, 480),
    image_format: str = "png",
    renderer: str = "tiny",
    out: Path | None = None,
    scene: str = "plain",
) -> dict[str, Any]:
    """Labelled frames per second of a fresh ``run_collect`` (world creation and file writing included) on
    the ``scene`` profile."""
    from bulletdrive.data.collect import run_collect

    tmp = Path(tempfile.mkdtemp(prefix="bulletdrive-bench-")) if out is None else Path(out)
    try:
        t0 = time.perf_counter()
        run_collect(
            tracks=tracks,
            frames=frames,
            out=tmp / "ds",
            workers=workers,
            renderer=renderer,
            resolution=resolution,
            image_format=image_format,
            progress=False,
            contact_sheet=False,
            scene=scene,
        )
        elapsed = time.perf_counter() - t0
    finally:
        if out is None:
            shutil.rmtree(tmp, ignore_errors=True)
    return {
        "frames": frames,
        "workers": workers,
        "elapsed_s": elapsed,
        "collect_fps": frames / elapsed,
        "resolution": f"{resolution[0]}x{resolution[1]}",
        "image_format": image_format,
        "renderer": renderer,
        "scene": scene,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--renderers", default="tiny,egl")
    ap.add_argument("--sizes", default="640x480,320x240")
    ap.add_argument("--renders", type=int, default=10, help="renders per renderer and size")
    ap.add_argument("--collect", action="store_true", help="also time a run_collect")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--image-format", default="png")
    args = ap.parse_args(argv)
    sizes = tuple(tuple(int(v) for v in s.split("x")) for s in args.sizes.split(","))
    result: dict[str, Any] = {
        "render_ms": bench_render(kinds=tuple(args.renderers.split(",")), sizes=sizes, n=args.renders)
    }
    if args.collect:
        result["collect"] = bench_collect(
            frames=args.frames, workers=args.workers, image_format=args.image_format
        )
    print(json.dumps(result, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
