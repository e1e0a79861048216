"""The results table of a sweep: ``results.csv`` (one row per run), ``results.json`` (runs, cells and
timing) and ``summary.md`` (one markdown table per grid: mean ± standard deviation of each metric per cell,
a cell being every run that differs only in its seed, and the cell's worst run). Formats: docs/formats.md."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from bulletdrive.io import atomic_write_text, write_json
from bulletdrive.sweep.spec import SweepSpec, cell_key

#: Run parameters that are not columns of a cell (they vary inside a cell or are the run's name).
_NOT_CELL = ("id", "seed")


def _value(v: Any) -> float | None:
    """A metric as a float (booleans as 0/1); None when missing or not finite."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def summarise_cells(spec: SweepSpec, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Group ``records`` into cells (same parameters but the seed), in the order of the runs."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for rec in records:
        groups.setdefault(cell_key(rec["run"]), []).append(rec)
    cells = []
    for recs in groups.values():
        run0 = recs[0]["run"]
        grid = spec.grid(run0["kind"])
        ok = [r for r in recs if r["status"] == "ok"]
        metrics = {}
        for m in grid.metrics:
            vals = [v for r in ok if (v := _value(r["metrics"].get(m))) is not None]
            metrics[m] = _stats(vals)
        worst = None
        scored = [(v, r) for r in ok if (v := _value(r["metrics"].get(grid.worst_by))) is not None]
        if scored:
            v, r = max(scored, key=lambda t: t[0])
            worst = {"id": r["run"]["id"], "seed": r["run"].get("seed"), "metric": grid.worst_by, "value": v}
        cells.append({
            "kind": run0["kind"],
            "params": {k: v for k, v in run0.items() if k not in _NOT_CELL},
            "runs": len(recs), "ok": len(ok),
            "seeds": [r["run"]["seed"] for r in recs if "seed" in r["run"]],
            "failed": [{"id": r["run"]["id"], "error": r["error"]} for r in recs if r["status"] != "ok"],
            "metrics": metrics, "worst": worst,
        })
    return cells


def _stats(vals: list[float]) -> dict[str, Any]:
    if not vals:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    n = len(vals)
    mean = sum(vals) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n > 1 else 0.0
    return {"n": n, "mean": mean, "std": std, "min": min(vals), "max": max(vals)}


def results_csv(records: list[dict[str, Any]]) -> str:
    """One row per run: its id, parameters, status, error, wall time and every scalar metric."""
    params: list[str] = []
    metrics: set[str] = set()
    for rec in records:
        params += [k for k in rec["run"] if k != "id" and k not in params]
        metrics |= {k for k, v in rec["metrics"].items() if isinstance(v, (bool, int, float, str)) or v is None}
    cols = ["id", *params, "status", "error", "wall_s", *sorted(metrics - set(params))]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for rec in records:
        row = {**rec["run"], **{k: v for k, v in rec["metrics"].items() if k not in rec["run"]},
               "status": rec["status"], "error": rec["error"], "wall_s": round(rec.get("wall_s", 0.0), 3)}
        w.writerow(["" if row.get(c) is None else _csv_value(row.get(c)) for c in cols])
    return buf.getvalue()


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return v


def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    if v == 0 or 1e-3 <= abs(v) < 1e5:
        return f"{v:.4g}"
    return f"{v:.3e}"


def summary_markdown(spec: SweepSpec, cells: list[dict[str, Any]], info: dict[str, Any]) -> str:
    """One table per grid: the parameters that vary between its cells, the run count, mean ± std of each
    metric, and the worst run."""
    lines = [f"# Sweep {spec.name}", "",
             f"{info['runs']} runs ({info['ok']} ok, {info['failed']} failed); {info['new_runs']} of them run now in "
             f"{info['wall_s']:.0f} s on the {info['backend']} backend"
             + (f" ({info['runs_per_hour']:.0f} runs/hour)" if info.get("runs_per_hour") else "") + ".", ""]
    for kind in ("drive", "eval"):
        kc = [c for c in cells if c["kind"] == kind]
        if not kc:
            continue
        grid = spec.grid(kind)
        keys = [k for k in kc[0]["params"] if k != "kind"]
        varying = [k for k in keys if len({json.dumps(c["params"][k]) for c in kc}) > 1]
        fixed = {k: kc[0]["params"][k] for k in keys if k not in varying}
        lines += [f"## {'Closed-loop drives' if kind == 'drive' else 'Static evaluations'}", "",
                  "Same in every cell: " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in fixed.items()) + ".",
                  "Each value: mean ± standard deviation over the cell's runs"
                  + (" (seeds)" if kind == "drive" else "") + f"; worst run by largest {grid.worst_by}.", ""]
        head = [*varying, "runs", *grid.metrics, f"worst run ({grid.worst_by})"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c in kc:
            vals = [str(Path(c["params"][k]).name if isinstance(c["params"][k], str) and "/" in c["params"][k]
                        else c["params"][k]) for k in varying]
            runs = f"{c['ok']}/{c['runs']}"
            ms = [f"{_fmt(s['mean'])} ± {_fmt(s['std'])}" if s["n"] else "—"
                  for s in (c["metrics"][m] for m in grid.metrics)]
            w = c["worst"]
            worst = "—" if w is None else (f"seed {w['seed']}: {_fmt(w['value'])}" if w["seed"] is not None
                                           else _fmt(w["value"]))
            lines.append("| " + " | ".join([*vals, runs, *ms, worst]) + " |")
        lines.append("")
        failed = [f for c in kc for f in c["failed"]]
        if failed:
            lines += ["Failed runs:", ""] + [f"- `{f['id']}`: {f['error']}" for f in failed] + [""]
    return "\n".join(lines)


def write_table(spec: SweepSpec, records: list[dict[str, Any]], out: Path, wall_s: float, new_runs: int,
                backend: str) -> dict[str, Any]:
    """Write results.csv, results.json and summary.md into ``out``; returns the results.json content."""
    cells = summarise_cells(spec, records)
    ok = sum(r["status"] == "ok" for r in records)
    run_wall = sum(r.get("wall_s", 0.0) for r in records)
    info = {"name": spec.name, "runs": len(records), "ok": ok, "failed": len(records) - ok,
            "new_runs": new_runs, "wall_s": wall_s, "backend": backend,
            "runs_per_hour": 3600.0 * new_runs / wall_s if new_runs and wall_s > 0 else None,
            "run_wall_s_total": run_wall}
    table = {**info, "cells": cells, "records": records}
    atomic_write_text(out / "results.csv", results_csv(records))
    write_json(out / "results.json", table)
    atomic_write_text(out / "summary.md", summary_markdown(spec, cells, info))
    return table
