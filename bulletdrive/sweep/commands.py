"""CLI: ``bulletdrive sweep SPEC.toml`` (thin: parses arguments and calls :func:`run_sweep`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from bulletdrive.cli_options import add_json, add_quiet

DESCRIPTION = """\
Run a grid of closed-loop drives ([drive]: tracks x seeds x models x controllers x scene options) and/or
static CNN-PP evaluations ([eval]: datasets x models) from a TOML spec (docs/formats.md, "Sweep spec"), in
this process or as Ray tasks, and write one results table into --out: results.csv (a row per run),
results.json and summary.md (mean +- standard deviation per cell, the worst run). Resumable: rerun the same
command after an interruption and only the missing runs are run. Exit code 0 when every run finished,
1 when a run failed (its reason is in the table), 2 on a bad spec."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("sweep", help="a resumable grid of drives / evaluations with one results table",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="sweep spec (see sweeps/ for examples)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="results folder (default: runs/sweeps/<spec name>)")
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="local: one run after another in this process; ray: one Ray task per run")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (host:6379, or auto for the cluster this machine joined); "
                        "default: a new local Ray instance")
    add_json(p, help="print results.json's cells on stdout")
    add_quiet(p, help="no progress bar and no summary")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from bulletdrive.io import dumps_json
    from bulletdrive.sweep.runner import run_sweep
    from bulletdrive.sweep.spec import load_spec

    spec = load_spec(args.spec)
    out = args.out if args.out is not None else Path("runs") / "sweeps" / spec.name
    table = run_sweep(spec, out=out, backend=args.backend, address=args.address, progress=not args.quiet)
    if args.json:
        print(dumps_json({k: v for k, v in table.items() if k != "records"}))
    elif not args.quiet:
        print((out / "summary.md").read_text())
    print(f"sweep {spec.name}: {table['ok']} of {table['runs']} runs ok -> {out}", file=sys.stderr)
    return 0 if table["failed"] == 0 else 1
