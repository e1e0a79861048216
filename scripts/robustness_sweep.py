"""Robustness benchmark: the default drive job over many seeds, one JSON per run, and a summary table.

    python scripts/robustness_sweep.py --out runs/robustness --models dsunet,oracle --seeds 0-19

Each (model, seed) runs ``bulletdrive.drive.runner.run_drive`` in-process (DSUNet or the oracle, MPC,
track7, one lap, 6 agents unless told otherwise) with a report folder ``OUT/<model>_seed<NN>/`` (metrics.json,
frames.csv, steps.csv, plots); the per-run summary ``OUT/<model>_seed<NN>.json`` is written last (atomically),
so an interrupted sweep resumes where it stopped (finished runs are skipped; ``--force`` redoes them).
``OUT/summary.md`` and ``OUT/summary.csv`` hold the per-seed rows and, per model, mean, standard deviation and
worst of each figure; they are rewritten after every run. ``--table-only`` just rebuilds them.

The "worst frame" of a run is the camera frame with the largest |Δ_est − Δ_gt| and the control step with the
largest true lateral error, each with its simulated time [s] and arc length s [m].
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bulletdrive.io import atomic_write_text, write_json  # noqa: E402

COLUMNS = ("model", "seed", "completed", "departures", "collisions", "lat_rms_cm", "lat_max_cm", "dmae_cm",
           "avail_pct", "worst_lat_t_s", "worst_lat_s_m", "worst_dmae_cm", "worst_dmae_t_s", "worst_dmae_s_m",
           "path_outliers", "wall_s")
"""Per-run summary keys (units in the names)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-19"``, ``"1,5,1618"`` or a mix (``"0-4,1618"``) -> the list of seeds."""
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    if not out:
        raise SystemExit("--seeds: no seeds given")
    return out


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def _num(a: np.ndarray) -> np.ndarray:
    return np.array([float(x) if x not in ("", "None") else math.nan for x in a])


def worst_frames(report: Path) -> dict[str, float]:
    """Worst control step (true lateral error) and worst camera frame (|Δ_est − Δ_gt|) of a report folder."""
    steps, frames = _read_csv(report / "steps.csv"), _read_csv(report / "frames.csv")
    out = {"worst_lat_t_s": math.nan, "worst_lat_s_m": math.nan, "worst_dmae_cm": math.nan,
           "worst_dmae_t_s": math.nan, "worst_dmae_s_m": math.nan}
    if not steps:
        return out
    t_g, s_g, e = _num(steps["t"]), _num(steps["s"]), np.abs(_num(steps["lat_err"]))
    i = int(np.nanargmax(e))
    out.update(worst_lat_t_s=float(t_g[i]), worst_lat_s_m=float(s_g[i]))
    if frames:
        ok = np.array([str(v) == "True" for v in frames["offset_available"]])
        err = np.abs(_num(frames["offset"]) - _num(frames["gt_offset"]))
        err[~ok | ~np.isfinite(err)] = -1.0
        j = int(np.argmax(err))
        if err[j] >= 0:
            t_f = float(_num(frames["t"])[j])
            out.update(worst_dmae_cm=100.0 * float(err[j]), worst_dmae_t_s=t_f,
                       worst_dmae_s_m=float(np.interp(t_f, t_g, s_g)))
    return out


def run_one(model: str, seed: int, out: Path, args: argparse.Namespace) -> dict:
    """Drive one seed, write its report folder and summary JSON; the summary row."""
    from bulletdrive.drive.runner import run_drive

    rep = out / f"{model}_seed{seed:02d}"
    t0 = time.perf_counter()
    m = run_drive(model=model, track=args.track, agents=args.agents, laps=args.laps, distance_m=args.distance,
                  controller=args.controller, seed=seed, report=rep, progress=False, runtime=args.runtime,
                  command=f"bulletdrive drive --model {model} --seed {seed} --track {args.track} "
                          f"--agents {args.agents} --controller {args.controller}"
                          + (f" --distance {args.distance:g}" if args.distance else f" --laps {args.laps:g}"))
    row = {"model": model, "seed": seed, "completed": bool(m["completed"]),
           "departures": int(m.get("lane_departures", 0)), "collisions": int(m.get("collisions", 0)),
           "lat_rms_cm": 100.0 * float(m["lateral_error_rms_m"]),
           "lat_max_cm": 100.0 * float(m["lateral_error_max_m"]),
           "dmae_cm": 100.0 * float(m["mae_offset_m"]), "avail_pct": float(m["avail_offset_pct"]),
           "path_outliers": int(m.get("path_outliers", -1)), "wall_s": time.perf_counter() - t0}
    row.update(worst_frames(rep))
    write_json(out / f"{model}_seed{seed:02d}.json", {"summary": row, "metrics": m})
    return row


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.2f}"
    return str(v)


def write_tables(out: Path) -> str:
    """Rebuild OUT/summary.md and OUT/summary.csv from the per-run JSONs; the markdown text."""
    rows = []
    for p in sorted(out.glob("*_seed*.json")):
        try:
            rows.append(json.loads(p.read_text())["summary"])
        except (OSError, ValueError, KeyError):
            continue
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(COLUMNS)
    for r in rows:
        wr.writerow([r.get(c, "") for c in COLUMNS])
    atomic_write_text(out / "summary.csv", buf.getvalue())
    show = ("seed", "completed", "departures", "collisions", "lat_rms_cm", "lat_max_cm", "dmae_cm", "avail_pct",
            "worst_lat_s_m", "worst_dmae_cm", "worst_dmae_s_m")
    head = ("seed", "completed", "departures", "collisions", "lat. err. RMS [cm]", "lat. err. max [cm]",
            "dMAE Δ [cm]", "Avail Δ [%]", "worst step at s [m]", "worst frame error Δ [cm]", "worst frame at s [m]")
    lines: list[str] = []
    for model in sorted({r["model"] for r in rows}):
        rs = sorted((r for r in rows if r["model"] == model), key=lambda r: r["seed"])
        lines += [f"### {model} ({len(rs)} seeds)", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(_fmt(r.get(c)) for c in show) + " |" for r in rs]
        stats = []
        for name, fn in (("mean", np.mean), ("std", np.std), ("worst", None)):
            cells = []
            for c in show:
                if c in ("seed", "worst_lat_s_m", "worst_dmae_s_m"):
                    cells.append(f"**{name}**" if c == "seed" else "")
                    continue
                if c == "completed":
                    done = sum(bool(r[c]) for r in rs)
                    cells.append(f"{done}/{len(rs)}" if name == "mean" else "")
                    continue
                vals = np.array([float(r[c]) for r in rs], dtype=float)
                vals = vals[np.isfinite(vals)]
                if not len(vals):
                    cells.append("—")
                elif fn is None:
                    cells.append(_fmt(float(vals.min() if c == "avail_pct" else vals.max())))
                else:
                    cells.append(_fmt(float(fn(vals))))
            stats.append("| " + " | ".join(cells) + " |")
        lines += stats + [""]
    text = "\n".join(lines)
    atomic_write_text(out / "summary.md", text + "\n")
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder (created; resumable)")
    ap.add_argument("--models", default="dsunet,oracle", help="comma-separated models, run in this order")
    ap.add_argument("--seeds", default="0-19", help="seeds: 0-19, 1,5,1618 or a mix")
    ap.add_argument("--track", default="track7")
    ap.add_argument("--agents", type=int, default=6)
    ap.add_argument("--laps", type=float, default=1.0)
    ap.add_argument("--distance", type=float, default=None, help="distance instead of laps [m]")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--runtime", default="fast", help="segmenter runtime")
    ap.add_argument("--force", action="store_true", help="redo runs that already have a summary JSON")
    ap.add_argument("--table-only", action="store_true", help="only rebuild summary.md/summary.csv")
    args = ap.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    seeds = parse_seeds(args.seeds)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    for model in models if not args.table_only else []:
        for seed in seeds:
            done = out / f"{model}_seed{seed:02d}.json"
            if done.exists() and not args.force:
                continue
            row = run_one(model, seed, out, args)
            print(f"{model} seed {seed}: departures {row['departures']}, collisions {row['collisions']}, "
                  f"RMS {row['lat_rms_cm']:.2f} cm, max {row['lat_max_cm']:.2f} cm, dMAE {row['dmae_cm']:.2f} cm, "
                  f"Avail {row['avail_pct']:.1f} %, {row['wall_s']:.0f} s wall", flush=True)
            write_tables(out)
    print(write_tables(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
