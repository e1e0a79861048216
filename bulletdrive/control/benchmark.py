"""MPC timing benchmark: closed-loop lane keeping on the single-track model (a 1 m step on a straight, then a
60 m radius circle at 70 km/h), timing every solve. ``python -m bulletdrive.control.benchmark [--json]``;
``bulletdrive bench`` can call :func:`measure_mpc` for its ``mpc_ms_median``."""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from bulletdrive.cli_options import add_json
from bulletdrive.control.base import make_controller
from bulletdrive.io import dumps_json
from bulletdrive.sim.vehicle import step_state
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState


def measure_mpc(controller: str = "mpc", seconds: float = 20.0, dt: float = 0.02) -> dict[str, float]:
    """Median/p90/max of the MPC solve time (model lookup + QP data + solver) and of the whole ``update``
    [ms] over ``seconds`` of simulated driving at control step ``dt`` [s]."""
    p = VehicleParams()
    ctrl = make_controller(controller, p)
    solve, total = [], []
    for scene in ("step", "circle"):
        ctrl.reset()
        st = VehicleState(y=1.0 if scene == "step" else 0.0, vx=19.4)
        R = 60.0
        for _ in range(int(seconds / 2 / dt)):
            if scene == "step":
                d, psi, k = st.y, st.yaw, 0.0
            else:
                tang = math.atan2(st.y - R, st.x) + math.pi / 2
                d = R - math.hypot(st.x, st.y - R)
                psi, k = math.atan2(math.sin(st.yaw - tang), math.cos(st.yaw - tang)), 1.0 / R
            path = PathEstimate.from_ground_truth(d, psi, k, t=st.t)
            t0 = time.perf_counter()
            u, rec = ctrl.update(st, path, dt)
            total.append((time.perf_counter() - t0) * 1e3)
            if "solve_ms" in rec:
                solve.append(rec["solve_ms"])
            st = step_state(st, u, 0.0, p, dt)
    out = {"update_ms_median": float(np.median(total)), "update_ms_p90": float(np.percentile(total, 90))}
    if solve:
        out.update(mpc_ms_median=float(np.median(solve)), mpc_ms_p90=float(np.percentile(solve, 90)),
                   mpc_ms_max=float(np.max(solve)), solves=len(solve),
                   fallbacks=int(getattr(ctrl, "fallbacks", 0)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Time the lateral controller (default: the MPC preset).")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--seconds", type=float, default=20.0)
    add_json(ap)
    args = ap.parse_args(argv)
    res = measure_mpc(args.controller, args.seconds)
    if args.json:
        print(dumps_json(res))
    else:
        for k, v in res.items():
            print(f"{k:>18}: {v:.4f}" if isinstance(v, float) else f"{k:>18}: {v}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
