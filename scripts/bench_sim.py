#!/usr/bin/env python
"""Simulation speed without rendering: fixed steps per second of a World with N agents (default 6), with and
without a host driven by the ground-truth driver at 20 Hz, and the real-time factor (simulated s / wall s; also
per CPU second of this process, which does not depend on what else the machine runs).

    python scripts/bench_sim.py [--track track7] [--agents 6] [--seconds 120] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from bulletdrive.sim.driver import GroundTruthDriver
from bulletdrive.sim.world import World, WorldConfig
from bulletdrive.track import load_track


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def bench(track_name: str, agents: int, seconds: float, host: bool, seed: int = 0) -> dict:
    """Steps/s and real-time factor of ``seconds`` simulated seconds (after a 5 s warm-up)."""
    track = load_track(track_name)
    with World(track, WorldConfig(seed=seed, n_agents=agents, renderer="tiny")) as w:
        h = w.spawn_host(0.0, min(1, track.n_lanes - 1)) if host else None
        w.spawn_agents(agents)
        driver = GroundTruthDriver(track, h.params) if h is not None else None
        per = round(0.05 / w.config.dt_s)  # host control at 20 Hz

        def run(n_blocks: int) -> None:
            for _ in range(n_blocks):
                if driver is not None:
                    h.command(*driver.update(w, h, 0.05))
                w.step(per)

        run(round(5.0 / 0.05))
        n_blocks = round(seconds / 0.05)
        t0, c0 = time.perf_counter(), time.process_time()
        run(n_blocks)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        steps = n_blocks * per
        return {
            "track": track_name,
            "agents": agents,
            "host_driver": host,
            "dt_s": w.config.dt_s,
            "sim_s": steps * w.config.dt_s,
            "wall_s": wall,
            "steps_per_s": steps / wall,
            "realtime_factor": steps * w.config.dt_s / wall,
            "cpu_s": cpu,
            "realtime_factor_cpu": steps * w.config.dt_s / cpu,
            "load_avg_1min": os.getloadavg()[0],
            "lane_changes": w.lane_changes,
            "contacts": len(w.contact_events),
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="track7")
    ap.add_argument("--agents", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per measurement")
    ap.add_argument("--json", action="store_true", help="print JSON on stdout")
    a = ap.parse_args(argv)
    results = {
        "machine": machine(),
        "agents_only": bench(a.track, a.agents, a.seconds, host=False),
        "with_host_driver": bench(a.track, a.agents, a.seconds, host=True),
    }
    if a.json:
        print(json.dumps(results, indent=2))
    else:
        print(results["machine"], file=sys.stderr)
        for k in ("agents_only", "with_host_driver"):
            r = results[k]
            print(
                f"{k:18s} {r['steps_per_s']:9.0f} steps/s  {r['realtime_factor']:6.1f}x real time "
                f"({r['realtime_factor_cpu']:.1f}x per CPU second; {r['agents']} agents, dt {r['dt_s']} s, "
                f"{r['sim_s']:.0f} s simulated in {r['wall_s']:.1f} s, load average {r['load_avg_1min']:.1f})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
