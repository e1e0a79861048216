#!/usr/bin/env python
"""Speed of the Gymnasium environment bulletdrive/LaneKeeping-v0: reset time and steps per second (one step =
one camera period, 0.1 s simulated) per observation mode, with a simple lane-keeping policy; also per CPU
second of this process (what does not depend on what else the machine runs).

    python scripts/bench_env.py [--steps 100] [--agents 2] [--size 160x120] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np

import bulletdrive  # noqa: F401 - registers the environment

MODES = {"exact": {}, "camera": {"observation": "camera"},
         "estimate-oracle": {"observation": "estimate", "perception": "oracle"},
         "estimate-dsunet": {"observation": "estimate", "perception": "dsunet"}}


def _policy(obs: dict[str, np.ndarray], exact: tuple[float, float, float]) -> np.ndarray:
    offset, heading, curvature = exact
    return np.array([np.arctan(2.7 * curvature) - 0.15 * offset - 0.8 * heading], np.float32)


def measure(mode: str, steps: int, agents: int, width: int, height: int) -> dict[str, float]:
    env = gym.make("bulletdrive/LaneKeeping-v0", agents=agents, width=width, height=height, **MODES[mode])
    env.reset(seed=0)  # the first reset pays the imports and the model load
    w0, c0 = time.perf_counter(), time.process_time()
    obs, info = env.reset(seed=1)
    reset_s = time.perf_counter() - w0
    w1, c1 = time.perf_counter(), time.process_time()
    loop = env.unwrapped._loop
    for _ in range(steps):
        gt = loop.world.ground_truth(loop.host)  # the policy drives on the exact state in every mode
        d = gt.offset_m + loop.track.lane_center_d(gt.lane) - loop.lane_center_d
        obs, _, terminated, truncated, info = env.step(_policy(obs, (d, gt.heading_rad, gt.curvature_1pm)))
        if terminated or truncated:
            raise SystemExit(f"{mode}: the episode ended after {info['t_s']:.1f} s ({info['end_reason']})")
    wall, cpu = time.perf_counter() - w1, time.process_time() - c1
    env.close()
    return {"reset_s": reset_s, "steps_per_s": steps / wall, "steps_per_cpu_s": steps / cpu,
            "realtime_factor": 0.1 * steps / wall, "reset_cpu_s": c1 - c0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--size", default="160x120", help="camera WxH [px]")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    out = {m: measure(m, args.steps, args.agents, width, height) for m in args.modes.split(",")}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for m, r in out.items():
            print(f"{m:16s} reset {r['reset_s']:.2f} s  {r['steps_per_s']:.1f} steps/s  "
                  f"{r['steps_per_cpu_s']:.1f} steps/CPU-s  real-time x{r['realtime_factor']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
