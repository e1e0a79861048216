"""The ``bulletdrive`` command line. Thin: each subsystem registers its subcommands, which parse arguments
and call plain keyword functions (``run_collect``, ``run_drive``, ...) that tests call directly.

A subsystem module exposes ``register(subparsers)``; each parser it adds sets ``func=handler`` where
``handler(args) -> int`` returns the exit code. Exit codes (docs/formats.md): :class:`~bulletdrive.errors.
BadInput` raised anywhere below becomes one line on stderr and exit code 2, :class:`~bulletdrive.errors.
WorkFailed` one line and 1, any other exception one line naming a crash log (the traceback, written outside
``--out``) and 3.

This module is also where process-wide settings belong (logging, torch's thread count through
``--threads`` flags of the subcommands); library functions leave them alone.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from bulletdrive import __version__
from bulletdrive.errors import (EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, BadInput,
                                WorkFailed, one_line, write_crash_log)

# Modules that contribute subcommands, in the order they appear in --help.
COMMAND_MODULES = (
    "bulletdrive.track.commands",
    "bulletdrive.data.commands",
    "bulletdrive.models.commands",
    "bulletdrive.models.adapt",
    "bulletdrive.perception.commands",
    "bulletdrive.drive.commands",
    "bulletdrive.replay.commands",
    "bulletdrive.sweep.commands",
    "bulletdrive.cameras.commands",
    "bulletdrive.bench",
)

EPILOG = """\
typical session:
  bulletdrive track list
  bulletdrive collect --tracks train-1,train-2 --frames 200 --out data/train
  bulletdrive train --model dsunet --data data/train --out runs/dsunet.safetensors
  bulletdrive eval --model dsunet --data data/track7
  bulletdrive drive --model dsunet --report runs/drive
  bulletdrive replay log.mcap --out runs/replay
  bulletdrive sweep sweeps/table3.toml
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bulletdrive",
        description="Headless camera-in-the-loop lane keeping: PyBullet tracks and agents, exactly labelled "
        "lane data, UNet/DSUNet + path prediction (CNN-PP), a CasADi MPC, and MCAP replay of real logs.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"bulletdrive {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # subsystem not present in this build
                continue
            raise
        module.register(sub)
    return parser


OUTPUT_FLAGS = ("out", "report", "video", "record")
"""Argument names that are output paths: every command's are checked before it runs (an output under a file,
under /proc or /sys, or in an unwritable folder is exit 2 before any work); commands check the kind (file or
folder) themselves."""


def _check_outputs(args: argparse.Namespace) -> None:
    from bulletdrive.io import check_output_path

    for name in OUTPUT_FLAGS:
        value = getattr(args, name, None)
        if isinstance(value, (str, os.PathLike)) and str(value):
            check_output_path(value, "--" + name, folder=None)


def main(argv: list[str] | None = None) -> int:
    """Run one command line; returns the exit code (0 done, 1 failed or ended early, 2 bad input, 3 internal
    error with a crash log, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        _check_outputs(args)
        return int(args.func(args) or 0)
    except BadInput as e:
        print(f"bulletdrive {args.command}: error: {one_line(e, 2000)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except WorkFailed as e:
        print(f"bulletdrive {args.command}: failed: {one_line(e, 2000)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"bulletdrive {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # noqa: BLE001 - an internal error: one line here, the traceback in a crash log
        log = write_crash_log(e, str(args.command), argv)
        where = f"traceback in {log}" if log is not None else "no crash log could be written"
        print(f"bulletdrive {args.command}: internal error: {type(e).__name__}: {one_line(e, 300)} ({where})",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
