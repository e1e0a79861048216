"""The ``bulletdrive`` command line. Thin: each subsystem registers its subcommands, which parse arguments
and call plain keyword functions (``run_collect``, ``run_drive``, ...) that tests call directly.

A subsystem module exposes ``register(subparsers)``; each parser it adds sets ``func=handler`` where
``handler(args) -> int`` returns the exit code. :class:`~bulletdrive.errors.BadInput` raised anywhere below
becomes one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from bulletdrive import __version__
from bulletdrive.errors import BadInput, WorkFailed

# Modules that contribute subcommands, in the order they appear in --help.
COMMAND_MODULES = (
    "bulletdrive.track.commands",
    "bulletdrive.data.commands",
    "bulletdrive.models.commands",
    "bulletdrive.models.adapt",
    "bulletdrive.perception.commands",
    "bulletdrive.drive.commands",
    "bulletdrive.replay.commands",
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except BadInput as e:
        print(f"bulletdrive {args.command}: error: {e}", file=sys.stderr)
        return 2
    except WorkFailed as e:
        print(f"bulletdrive {args.command}: failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"bulletdrive {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
