"""Cost of lens distortion in rendering: EGL (or --renderer) renders of the same scene through the Udacity
camera preset at 640x360, pinhole vs distorted (pinhole render of Camera.render_camera() + remap), median of
N renders after 3 warm-up ones. Usage: python scripts/bench_distortion.py [--renderer egl] [--n 30]"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--renderer", default="egl")
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    from bulletdrive.cameras import load_camera
    from bulletdrive.sim.render import Renderer
    from bulletdrive.sim.world import World, WorldConfig
    from bulletdrive.track import load_track

    cam = load_camera("udacity", 640, 360)
    with World(load_track("track7"), WorldConfig(renderer=args.renderer, n_agents=4, seed=1)) as w:
        host = w.spawn_host(50.0, 1, speed_mps=0.0)
        w.spawn_agents(4, rng=np.random.default_rng(0))
        T = host.pose_matrix()
        r = Renderer(w, cam, args.renderer)
        out = {}
        for name, c in (("pinhole", cam.pinhole()), ("distorted", cam)):
            for seg in (True, False):
                for _ in range(3):
                    r.render(T, camera=c, segmentation=seg)
                ts = []
                for _ in range(args.n):
                    t0 = time.perf_counter()
                    r.render(T, camera=c, segmentation=seg)
                    ts.append(time.perf_counter() - t0)
                out[(name, seg)] = 1000 * float(np.median(ts))
        rc = cam.render_camera()
        print(f"renderer {r.kind}, camera udacity 640x360 (distorted renders {rc.width}x{rc.height} + remap)")
        for (name, seg), ms in out.items():
            print(f"  {name:9s} {'RGB+seg' if seg else 'RGB    '} {ms:6.1f} ms")


if __name__ == "__main__":
    main()
