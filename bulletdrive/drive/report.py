"""Drive reports: metrics.json (design §14 keys), per-frame and per-step CSV logs, the paper's Fig. 4 (κ and Δ
per frame, ground truth red, estimate blue, 11-frame averaging), a map of the driven trajectory coloured by
the true lateral error, and report.md tying them together. metrics.json is written last, so a folder with it
is a complete report."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.drive.metrics import moving_average
from bulletdrive.io import atomic_write_bytes, atomic_write_text, write_json

#: Rows of the terminal/markdown table: (key, label, format, scale).
TABLE = [
    ("model", "model", "{}", None), ("track", "track", "{}", None), ("controller", "controller", "{}", None),
    ("completed", "completed", "{}", None), ("distance_m", "distance [m]", "{:.0f}", 1.0),
    ("mean_speed_kph", "mean speed [km/h]", "{:.1f}", 1.0),
    ("lateral_error_rms_m", "lateral error RMS [cm]", "{:.2f}", 100.0),
    ("lateral_error_max_m", "lateral error max [cm]", "{:.2f}", 100.0),
    ("lateral_error_max_s_m", "lateral error max at s [m]", "{:.0f}", 1.0),
    ("lateral_error_max_t_s", "lateral error max at t [s]", "{:.1f}", 1.0),
    ("lane_departures", "lane departures", "{}", None), ("collisions", "collisions", "{}", None),
    ("mae_offset_m", "dMAE Δ [cm]", "{:.2f}", 100.0),
    ("offset_error_max_m", "worst frame's Δ error [cm]", "{:.2f}", 100.0),
    ("offset_error_max_s_m", "worst frame at s [m]", "{:.0f}", 1.0),
    ("offset_error_max_t_s", "worst frame at t [s]", "{:.1f}", 1.0),
    ("mae_curvature_1pm", "dMAE κ [1/m]", "{:.5f}", 1.0),
    ("avail_offset_pct", "Avail Δ [%]", "{:.1f}", 1.0), ("avail_curvature_pct", "Avail κ [%]", "{:.1f}", 1.0),
    ("mae_offset_roi_m", "dMAE Δ RoI (paper) [cm]", "{:.2f}", 100.0),
    ("avail_offset_roi_pct", "Avail Δ RoI (paper) [%]", "{:.1f}", 1.0),
    ("mae_offset_tracked_m", "MAE Δ of the tracked path [cm]", "{:.2f}", 100.0),
    ("mae_curvature_tracked_1pm", "MAE κ of the tracked path [1/m]", "{:.5f}", 1.0),
    ("perception_dropouts", "perception dropouts", "{}", None),
    ("path_held_s", "path held [s]", "{:.1f}", 1.0),
    ("perception_ms_median", "perception [ms] (median)", "{:.1f}", 1.0),
    ("render_ms_median", "render [ms] (median)", "{:.1f}", 1.0),
    ("mpc_solve_ms_median", "MPC solve [ms] (median)", "{:.3f}", 1.0),
    ("control_ms_median", "control step [ms] (median)", "{:.3f}", 1.0),
    ("realtime_factor", "real-time factor", "{:.2f}", 1.0), ("wall_time_s", "wall time [s]", "{:.0f}", 1.0),
]


def metric_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, formatted value) for the table rows present in ``m``."""
    rows = []
    for key, label, fmt, scale in TABLE:
        if key not in m:
            continue
        v = m[key]
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            s = "n/a"
        elif scale is not None:
            s = fmt.format(float(v) * scale)
        else:
            s = fmt.format(v)
        rows.append((label, s))
    return rows


def format_table(m: dict[str, Any]) -> str:
    """The metrics as an aligned two-column text table (for the terminal)."""
    rows = metric_rows(m)
    w = max(len(r[0]) for r in rows) if rows else 0
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def _csv(columns: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    keys = list(columns)
    wr.writerow(keys)
    n = len(next(iter(columns.values()))) if columns else 0
    for i in range(n):
        row = []
        for k in keys:
            v = columns[k][i]
            if isinstance(v, (float, np.floating)):
                row.append("" if not math.isfinite(float(v)) else f"{float(v):.6g}")
            else:
                row.append(str(v))
        wr.writerow(row)
    return buf.getvalue()


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def fig4_png(frames: dict[str, np.ndarray], title: str, average: int = 11) -> bytes:
    """The paper's Fig. 4: κ and Δ per frame, ground truth red, estimate blue (dotted: 11-frame average)."""
    from matplotlib.figure import Figure  # an Agg-rendered figure: no pyplot, no process-wide backend

    n = np.arange(len(frames["t"]))
    fig = Figure(figsize=(10, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, gt_key, est_key, ok_key, label in (
            (axes[0], "gt_curvature", "curvature", "curvature_available", "κ [1/m]"),
            (axes[1], "gt_offset", "offset", "offset_available", "Δ [m]")):
        est = np.where(frames[ok_key].astype(bool), frames[est_key].astype(float), np.nan)
        ax.plot(n, frames[gt_key].astype(float), color="red", lw=1.2, label="ground truth")
        ax.plot(n, est, color="tab:blue", lw=0.5, alpha=0.35, label="estimate (per frame)")
        ax.plot(n, moving_average(est, average), color="blue", lw=1.2, ls=":",
                label=f"estimate ({average}-frame average)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("frame")
    axes[0].set_title(title)
    fig.tight_layout()
    return _png(fig)


def trajectory_png(steps: dict[str, np.ndarray], track: Any, lane: int, title: str) -> bytes:
    """Map of the driven trajectory coloured by the true lateral error to the lane centre."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 8))
    ax = fig.subplots()
    for j in range(track.n_lanes + 1):
        pl = track.line_polyline(j, step_m=2.0)
        ax.plot(pl[:, 0], pl[:, 1], color="0.75", lw=0.5)
    e = 100.0 * steps["lat_err"].astype(float)
    lim = max(1.0, float(np.nanpercentile(np.abs(e), 99))) if e.size else 1.0
    sc = ax.scatter(steps["x"], steps["y"], c=e, cmap="coolwarm", vmin=-lim, vmax=lim, s=2)
    fig.colorbar(sc, ax=ax, shrink=0.8, label=f"lateral error to the lane-{lane} centre [cm] (left +)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    fig.tight_layout()
    return _png(fig)


REPORT_FILES = ["frames.csv", "steps.csv", "fig4.png", "trajectory.png", "report.md", "metrics.json"]
"""Files :func:`write_report` writes into the report folder."""


def write_report(result: Any, out: Path, command: str = "") -> None:
    """Write the report folder for a :class:`~bulletdrive.drive.runner.DriveResult`."""
    out.mkdir(parents=True, exist_ok=True)
    m = result.metrics
    frames = result.log.arrays("frames")
    steps = result.log.arrays("steps")
    title = f"{m.get('model')} on {m.get('track')} ({m.get('controller')}, {m.get('agents')} agents)"
    atomic_write_text(out / "frames.csv", _csv(frames))
    atomic_write_text(out / "steps.csv", _csv(steps))
    if len(frames["t"]):
        atomic_write_bytes(out / "fig4.png", fig4_png(frames, title))
    if len(steps["t"]):
        atomic_write_bytes(out / "trajectory.png",
                           trajectory_png(steps, result.extra["track"], result.extra["lane"], title))
    lines = [f"# Drive report: {title}", ""]
    if command:
        lines += ["Command:", "", f"    {command}", ""]
    lines += ["| metric | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in metric_rows(m)]
    lines += ["", f"End: {m.get('end_reason', '')}. Lateral offset estimate used by the controller: "
              f"`{m.get('offset_source', '')}`; the paper's RoI method is reported beside it. "
              "dMAE/Avail are measured at every camera frame against the exact ground truth of the "
              "same instant; the lateral error is the host's true distance to its lane centre at every "
              "control step.", ""]
    if len(frames["t"]):
        lines += ["## Fig. 4: curvature κ and lateral offset Δ per frame", "",
                  "Ground truth red, estimate blue (dotted: the paper's 11-frame average).", "",
                  "![Fig. 4](fig4.png)", ""]
    if len(steps["t"]):
        lines += ["## Trajectory coloured by the true lateral error", "", "![trajectory](trajectory.png)", ""]
    if m.get("video"):
        lines += ["## Video", "", f"Fig. 2 panels per frame: `{m['video']}`", ""]
    lines += ["Files: `metrics.json` (design §14 keys), `frames.csv` (per camera frame), `steps.csv` "
              "(per control step).", ""]
    atomic_write_text(out / "report.md", "\n".join(lines))
    write_html_report(out, f"Drive report: {title}", command, metric_rows(m),
                      [("Fig. 4: curvature κ and lateral offset Δ per frame", "fig4.png"),
                       ("Trajectory coloured by the true lateral error", "trajectory.png")],
                      m.get("video"), f"End: {m.get('end_reason', '')}.")
    write_json(out / "metrics.json", m)


def html_page(title: str, command: str, rows: list[tuple[str, str]], figures: list[tuple[str, str]],
              video: str | None = None, notes: str = "") -> str:
    """One self-contained HTML page (inline CSS, no script, no network): the command, the metrics table,
    the figures and the video, all by relative links so the folder opens from disk in any browser."""
    from html import escape

    parts = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>{escape(title)}</title>",
        "<style>body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;padding:0 1em}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
        "td:last-child{text-align:right;font-variant-numeric:tabular-nums}"
        "img,video{max-width:100%;border:1px solid #ddd}pre{background:#f4f4f4;padding:.5em;overflow-x:auto}"
        ".cols{display:flex;gap:1.5em;flex-wrap:wrap;align-items:flex-start}.cols>div{flex:1 1 480px}</style>",
        "</head>", "<body>", f"<h1>{escape(title)}</h1>",
    ]
    if command:
        parts += ["<h2>Command</h2>", f"<pre>{escape(command)}</pre>"]
    parts += ['<div class="cols">', "<div>", "<h2>Metrics</h2>", "<table>",
              "<tr><th>metric</th><th>value</th></tr>"]
    parts += [f"<tr><td>{escape(a)}</td><td>{escape(b)}</td></tr>" for a, b in rows]
    parts += ["</table>"]
    if notes:
        parts += [f"<p>{escape(notes)}</p>"]
    parts += ["</div>"]
    if video:
        parts += ["<div>", "<h2>Video</h2>",
                  f'<video controls muted preload="metadata" src="{escape(video)}"></video>',
                  f'<p><a href="{escape(video)}">{escape(video)}</a></p>', "</div>"]
    parts += ["</div>"]
    for caption, src in figures:
        parts += [f"<h2>{escape(caption)}</h2>", f'<img src="{escape(src)}" alt="{escape(caption)}">']
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def relative_link(target: str | Path, folder: Path) -> str:
    """``target`` as a URL path relative to ``folder`` (what a page in ``folder`` links to)."""
    import os
    from urllib.parse import quote

    rel = os.path.relpath(Path(target).resolve(), Path(folder).resolve())
    return quote(Path(rel).as_posix())


def write_html_report(out: Path, title: str, command: str, rows: list[tuple[str, str]],
                      figures: list[tuple[str, str]], video: str | Path | None = None, notes: str = "") -> Path:
    """Write ``report.html`` into ``out`` (figures: (caption, file name in ``out``) of files that exist)."""
    figs = [(c, f) for c, f in figures if (out / f).is_file()]
    link = relative_link(video, out) if video is not None and Path(video).is_file() else None
    atomic_write_text(out / "report.html", html_page(title, command, rows, figs, link, notes))
    return out / "report.html"
