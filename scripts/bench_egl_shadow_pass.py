"""Cost of the EGL plugin's shadow-map pass: RGB-only EGL renders of the bench's scene (train-1 at 0.3 of its
length, 6 agents; plain and realistic) and of an empty client, with ``Lighting(shadow=True)`` (the plugin's own
default, what every EGL frame did before ``render.egl_shadow_switch``) and ``shadow=False`` (what renders do
now), alternating blocks, median of N renders after 3 warm-up ones; plus the mean RGB change between the two.
Usage: python scripts/bench_egl_shadow_pass.py [--n 20] [--sizes 640x480,64x48]"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _time(r, T, light, n: int) -> tuple[float, np.ndarray]:
    for _ in range(3):
        rgb = r.render(T, segmentation=False, lighting=light).rgb
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        r.render(T, segmentation=False, lighting=light)
        ts.append(time.perf_counter() - t0)
    return 1000 * float(np.median(ts)), rgb


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--sizes", default="640x480,64x48")
    args = ap.parse_args()

    from bulletdrive.scene import load_scene
    from bulletdrive.scene.session import SceneUnit
    from bulletdrive.sim import render
    from bulletdrive.sim.camera import Camera
    from bulletdrive.sim.render import Lighting, Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track

    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]

    def compare(name: str, r: Renderer, T: np.ndarray, light: Lighting) -> None:
        on, off, diff = [], [], 0.0
        for _ in range(2):  # alternating blocks: on, off, on, off
            t_on, a = _time(r, T, dataclasses.replace(light, shadow=True), args.n)
            t_off, b = _time(r, T, dataclasses.replace(light, shadow=False), args.n)
            on.append(t_on)
            off.append(t_off)
            diff = float(np.abs(a.astype(int) - b).mean())
        print(f"{name:28s} pass on {np.median(on):6.1f} ms   off {np.median(off):6.1f} ms   "
              f"mean |RGB change| {diff:.3f} / 255")

    client, _ = render.connect_client("egl")
    try:
        for w, h in sizes:
            compare(f"empty client {w}x{h}", Renderer(client, Camera().scaled(w, h), "egl"), np.eye(4), Lighting())
    finally:
        render.disconnect_client(client, "egl")
    if render.egl_shadow_pass() is not False:
        print("the shadow switch was not found in this pybullet build: both columns draw the pass")
    tr = load_track("train-1")
    for scene in ("plain", "realistic"):
        su = SceneUnit.for_drive(load_scene(scene), 0, tr, Camera())
        with World(su.track_for(tr), su.world_config(WorldConfig(renderer="egl", n_agents=6, seed=0))) as world:
            host = world.spawn_host(0.3 * tr.length_m, tr.default_lane, 0.0, 15.0)
            world.spawn_agents(6, rng=np.random.default_rng(0))
            su.dress(world)
            world.step(50)
            for w, h in sizes:
                compare(f"{scene} {w}x{h}", Renderer(world, Camera().scaled(w, h), "egl"), host.pose_matrix(),
                        su.drive_lighting())


if __name__ == "__main__":
    main()
