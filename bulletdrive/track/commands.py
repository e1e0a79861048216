"""``bulletdrive track generate | import | list | show``: make a track folder (procedural or from an OpenDRIVE
file), list the presets, draw a track map."""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bulletdrive.cli_options import add_json, add_quiet
from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_bytes, check_output_path
from bulletdrive.track.presets import list_presets, load_track, preset_path

if TYPE_CHECKING:  # numpy/scipy: imported in the functions that build tracks
    from bulletdrive.track.geometry import Track


def _summary(track: Track) -> dict[str, Any]:
    return {"name": track.name, "length_m": round(track.length_m, 3), "lanes": track.n_lanes,
            "lane_width_m": track.lane_width_m, "min_radius_m": track.spec.min_radius_m,
            "max_abs_curvature_1pm": track.max_abs_curvature, "closed": track.closed,
            "closure_error_m": track.closure_error_m() if track.closed else None}


# ------------------------------------------------------------------ generate
def run_generate(out: str | Path, preset: str | None = None, seed: int = 0, length_m: float | None = None,
                 lanes: int | None = None, lane_width_m: float = 3.5, min_radius_m: float = 60.0,
                 max_radius_m: float = 0.0, curviness: float = 0.6, elevation_m: float = 0.0,
                 banking_rad: float = 0.0, closed: bool = True, name: str = "", meshes: bool = True) -> dict[str, Any]:
    """Write ``out/track.json`` (and ``out/meshes/*.obj|mtl|png`` unless ``meshes=False``) for a preset or a
    new spec. Everything is built in a temporary folder first, so bad input or a failure writes nothing."""
    from bulletdrive.track.generator import generate_track
    from bulletdrive.track.geometry import Track
    from bulletdrive.track.spec import TrackSpec

    t0 = time.perf_counter()
    check_output_path(out, "--out", folder=True)
    if preset is not None:
        if length_m is not None or lanes is not None:
            raise BadInput("track generate: --preset takes no --length/--lanes (the preset fixes them)")
        track = Track.load(preset_path(preset))
    else:
        if length_m is None or lanes is None:
            raise BadInput("track generate: give --preset NAME, or --length M and --lanes K (and --seed N)")
        spec = TrackSpec(seed=seed, length_m=length_m, lanes=lanes, lane_width_m=lane_width_m,
                         min_radius_m=min_radius_m, max_radius_m=max_radius_m, curviness=curviness,
                         elevation_m=elevation_m, banking_rad=banking_rad, closed=closed, name=name)
        track = generate_track(spec)
    gen_s = time.perf_counter() - t0
    _write_folder(track, Path(out), meshes)
    result = _summary(track)
    result.update({"out": str(out), "generation_s": round(gen_s, 4), "total_s": round(time.perf_counter() - t0, 4),
                   "meshes": meshes})
    return result


def _write_folder(track: Track, out: Path, meshes: bool) -> None:
    """track.json (+ meshes/) into ``out``, built in a temporary folder first so a failure writes nothing."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        track.save(tmp / "track.json")
        if meshes:
            from bulletdrive.track.mesh import write_meshes

            write_meshes(track, tmp / "meshes")
        if not out.exists():
            os.rename(tmp, out)
        else:  # merge into the existing folder, file by file (each move is atomic)
            for src in sorted(tmp.rglob("*")):
                if src.is_file():
                    dst = out / src.relative_to(tmp)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(src, dst)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


# ------------------------------------------------------------------ import
def run_import(xodr: str | Path, out: str | Path | None, route: str | None = None, min_radius_m: float = 50.0,
               name: str = "", meshes: bool = True) -> dict[str, Any]:
    """Import an OpenDRIVE file: the explicit ``route`` (comma-separated road ids) or, without one, the --auto
    route (longest, closed first, no road tighter than ``min_radius_m``). Writes ``out/track.json`` (+ meshes)
    unless ``out`` is None; bad input raises BadInput and writes nothing."""
    from bulletdrive.track.road import road_from_xodr

    t0 = time.perf_counter()
    if out is not None:
        check_output_path(out, "--out", folder=True)
    xodr = Path(xodr)
    if xodr.suffix.lower() != ".xodr":
        raise BadInput(f"{xodr}: expected an OpenDRIVE .xodr file")
    track = road_from_xodr(xodr, route=route, min_radius_m=min_radius_m, name=name)
    import_s = time.perf_counter() - t0
    if out is not None:
        _write_folder(track, Path(out), meshes)
    result = _summary(track)
    result.update({"out": None if out is None else str(out), "import_s": round(import_s, 4),
                   "total_s": round(time.perf_counter() - t0, 4), "meshes": meshes and out is not None,
                   "route": [f"{lg.road}{'+' if lg.sign > 0 else '-'}" for lg in track.legs],
                   "ignored": list(track.od.ignored)})
    return result


def _import(args: argparse.Namespace) -> int:
    if args.route is not None and args.auto:
        raise BadInput("track import: give --route ROAD_IDS or --auto, not both")
    res = run_import(args.xodr, args.out, route=args.route, min_radius_m=args.min_radius, name=args.name,
                     meshes=not args.no_meshes)
    return _print_result(args, res, f"{res['name']}: {res['length_m']:.1f} m, {len(res['route'])} roads "
                         f"({'closed' if res['closed'] else 'open'}), {res['lanes']} lanes -> {res['out']}")


def _generate(args: argparse.Namespace) -> int:
    res = run_generate(out=args.out, preset=args.preset, seed=args.seed, length_m=args.length, lanes=args.lanes,
                       lane_width_m=args.lane_width, min_radius_m=args.min_radius, max_radius_m=args.max_radius,
                       curviness=args.curviness, elevation_m=args.elevation,
                       banking_rad=math.radians(args.banking_deg), closed=not args.open, name=args.name,
                       meshes=not args.no_meshes)
    return _print_result(args, res, f"{res['name']}: {res['length_m']:.1f} m, {res['lanes']} lanes x "
                         f"{res['lane_width_m']} m, max |kappa| {res['max_abs_curvature_1pm']:.5f} 1/m -> {res['out']}")


def _print_result(args: argparse.Namespace, res: dict[str, Any], line: str) -> int:
    """``res`` as key-sorted JSON on stdout with ``--json``, else ``line`` on stderr unless ``--quiet``; 0."""
    if args.json:
        print(json.dumps(res, sort_keys=True))
    elif not args.quiet:
        print(line, file=sys.stderr)
    return 0


# ------------------------------------------------------------------ list
def run_list() -> list[dict[str, Any]]:
    """One summary dict per shipped preset (name, length, lanes, width, min radius, max |kappa|)."""
    return [_summary(load_track(n)) for n in list_presets()]


def _list(args: argparse.Namespace) -> int:
    rows = run_list()
    if args.json:
        print(json.dumps(rows, sort_keys=True))
        return 0
    print(f"{'name':<10} {'length [m]':>10} {'lanes':>5} {'width [m]':>9} {'min radius [m]':>14} "
          f"{'max |kappa| [1/m]':>17}")
    for r in rows:
        print(f"{r['name']:<10} {r['length_m']:>10.1f} {r['lanes']:>5d} {r['lane_width_m']:>9.2f} "
              f"{r['min_radius_m']:>14.1f} {r['max_abs_curvature_1pm']:>17.5f}")
    return 0


# ------------------------------------------------------------------ show
def run_show(track: str | Path, out: str | Path, dpi: int = 120) -> Path:
    """Draw ``track`` (preset name or path) to a PNG: road, lane lines, start line and the centerline coloured
    by curvature, with curvature against s beside it."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise BadInput(f"{out}: --out must end in .png")
    check_output_path(out, "--out", folder=False)
    if not 20 <= dpi <= 600:
        raise BadInput(f"--dpi: expected 20-600, got {dpi}")
    tr = load_track(track)
    import matplotlib.colors
    import numpy as np
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    s = np.arange(0.0, tr.length_m + 1.0, 1.0)
    s[-1] = tr.length_m
    fig = Figure(figsize=(14, 6), dpi=dpi)
    ax_map, ax_k = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    lo, hi = tr.host_edges_d(s)
    left, right = tr.pose(s, hi)[:, :2], tr.pose(s, lo)[:, :2]
    ax_map.fill(np.concatenate([left[:, 0], right[::-1, 0]]), np.concatenate([left[:, 1], right[::-1, 1]]),
                color="0.35", lw=0, zorder=1)
    for j in tr.line_ids:  # imported roads: shoulders and the opposite carriageway too (NaN where absent)
        pts = tr.line_polyline(j, step_m=1.0)
        col = "y" if any(pc.colour == "yellow" for pc in tr.mark_pieces(j)) else "w"
        host = 0 <= j <= tr.n_lanes
        ax_map.plot(pts[:, 0], pts[:, 1], color=col if host else "0.7", lw=0.6 if host else 0.4,
                    ls=(0, (1, 3)) if tr.is_dashed(j) else "-", zorder=2)
    c = tr.pose(s)[:, :2]
    k = np.asarray(tr.curvature(s))
    kmax = max(tr.max_abs_curvature, 1e-9)
    lc = LineCollection(np.stack([c[:-1], c[1:]], axis=1), cmap="coolwarm", norm=matplotlib.colors.Normalize(-kmax, kmax),
                        lw=1.6, zorder=3)
    lc.set_array(0.5 * (k[1:] + k[:-1]))
    ax_map.add_collection(lc)
    fig.colorbar(lc, ax=ax_map, label="curvature [1/m] (> 0 left)", shrink=0.8)
    e0, e1 = tr.host_edges_d(0.0)
    a, b = tr.pose(0.0, float(e0) - 2), tr.pose(0.0, float(e1) + 2)
    ax_map.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=2.5, zorder=4, label="start (s = 0)")
    p0 = tr.pose(0.0)
    arrow = 0.04 * float(np.ptp(c[:, 0]))
    ax_map.annotate("", xy=(p0[0] + arrow * math.cos(p0[3]), p0[1] + arrow * math.sin(p0[3])), xytext=(p0[0], p0[1]),
                    arrowprops=dict(arrowstyle="->", color="k", lw=1.5), zorder=5)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.legend(loc="upper right", fontsize=8)
    ax_map.set_title(f"{tr.name}: {tr.length_m:.0f} m, {tr.n_lanes} lanes x {tr.lane_width_m} m")
    ax_k.plot(s, k, color="C0", lw=1.0)
    for sign in (1, -1):
        ax_k.axhline(sign / tr.spec.min_radius_m, color="C3", ls="--", lw=0.8)
    ax_k.axhline(0.0, color="0.6", lw=0.5)
    ax_k.set_xlim(0, tr.length_m)
    ax_k.set_xlabel("s [m]")
    ax_k.set_ylabel("curvature [1/m]")
    ax_k.set_title(f"curvature (dashed: +-1/min radius = {1 / tr.spec.min_radius_m:.4f} 1/m)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(out, buf.getvalue())
    return out


def _show(args: argparse.Namespace) -> int:
    path = run_show(args.track, args.out, dpi=args.dpi)
    if not args.quiet:
        print(f"wrote {path}", file=sys.stderr)
    return 0


# ------------------------------------------------------------------ parser
def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``track generate|import|list|show`` to the bulletdrive command line."""
    p = subparsers.add_parser("track", help="generate, import, list and draw tracks",
                              description="Tracks: generate a procedural track folder, import an OpenDRIVE road, "
                              "list presets, draw a map.")
    sub = p.add_subparsers(dest="track_command", metavar="SUBCOMMAND", required=True)

    g = sub.add_parser("generate", help="write track.json + meshes for a preset or a new random track",
                       description="Write OUT/track.json and OUT/meshes/ (OBJ + PNG) for a preset or for a "
                       "track generated from a seed and a spec. Bad input exits 2 and writes nothing.")
    src = g.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="NAME", help=f"a shipped preset ({', '.join(list_presets())})")
    src.add_argument("--seed", type=int, default=0, help="random seed of a new track (default 0)")
    g.add_argument("--length", type=float, metavar="M", help="centerline length [m]")
    g.add_argument("--lanes", type=int, metavar="K", help="number of lanes (1-5)")
    g.add_argument("--lane-width", type=float, default=3.5, metavar="W", help="lane width [m] (default 3.5)")
    g.add_argument("--min-radius", type=float, default=60.0, metavar="R", help="smallest turn radius [m] (default 60)")
    g.add_argument("--max-radius", type=float, default=0.0, metavar="R",
                   help="largest corner radius [m] (default: max(4 R_min, R_min + 200))")
    g.add_argument("--curviness", type=float, default=0.6, help="fraction of the length in corners, 0.2-0.9")
    g.add_argument("--elevation", type=float, default=0.0, metavar="M", help="height of the hills [m] (default 0)")
    g.add_argument("--banking-deg", type=float, default=0.0, help="road roll at the tightest corner [deg]")
    g.add_argument("--open", action="store_true", help="an open road instead of a closed loop")
    g.add_argument("--name", default="", help="track name stored in track.json")
    g.add_argument("--no-meshes", action="store_true", help="write track.json only")
    g.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_json(g, help="print a JSON summary on stdout")
    add_quiet(g, help="no summary line")
    g.set_defaults(func=_generate)

    im = sub.add_parser("import", help="import an OpenDRIVE (.xodr) road as a track folder",
                        description="Read an ASAM OpenDRIVE file, chain roads into a route (--route ROAD_IDS, or "
                        "--auto: the longest route along driving lanes, closed loops first, no road tighter than "
                        "--min-radius) and write OUT/track.json + OUT/meshes/. Unsupported elements are reported "
                        "once and ignored; bad input exits 2 and writes nothing.")
    im.add_argument("xodr", metavar="FILE.xodr", help="OpenDRIVE file")
    rt = im.add_mutually_exclusive_group()
    rt.add_argument("--route", metavar="ROAD_IDS", help="comma-separated road ids in driving order")
    rt.add_argument("--auto", action="store_true", help="find the route automatically (the default)")
    im.add_argument("--min-radius", type=float, default=50.0, metavar="R",
                    help="--auto: smallest reference-line radius a road may have [m] (default 50)")
    im.add_argument("--name", default="", help="track name (default: the file name)")
    im.add_argument("--no-meshes", action="store_true", help="write track.json only")
    im.add_argument("--out", required=True, metavar="DIR", help="output folder")
    im.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    im.add_argument("--quiet", action="store_true", help="no summary line")
    im.set_defaults(func=_import)

    ls = sub.add_parser("list", help="list the shipped track presets",
                        description="Table of the shipped presets: name, length, lanes, width, min radius.")
    add_json(ls, help="print JSON on stdout instead of a table")
    ls.set_defaults(func=_list)

    sh = sub.add_parser("show", help="draw a track map (PNG)",
                        description="Draw road, lane lines, start line and the centerline coloured by curvature, "
                        "with curvature against arc length beside it.")
    sh.add_argument("track", metavar="TRACK", help="preset name, track folder / track.json, or an .xodr file")
    sh.add_argument("--out", required=True, metavar="PNG", help="output image (.png)")
    sh.add_argument("--dpi", type=int, default=120, help="resolution (default 120)")
    add_quiet(sh, help="no confirmation line")
    sh.set_defaults(func=_show)
