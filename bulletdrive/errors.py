"""Error types and the exit codes they map to (docs/formats.md, "Exit codes").

==== =====================================================================================================
code meaning
==== =====================================================================================================
0    done
2    :class:`BadInput`: the input was rejected before any output was written (one line on stderr)
1    :class:`WorkFailed`: the run failed or ended early; its metrics say ``complete: false`` with the reason
     and partial files are named ``*.partial`` (or removed)
3    any other exception: an internal error; as 1, plus a crash log (the traceback) written outside ``--out``
     whose path the one-line message names
130  interrupted (Ctrl-C)
==== =====================================================================================================
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


class BadInput(Exception):
    """A user mistake (bad flag, missing file, corrupt input). The message is one line that names the file or
    field and what was expected; the CLI prints it without a traceback and exits with code 2."""


class WorkFailed(Exception):
    """A failure during work that is not the user's fault, or a run that ended early (the outputs it wrote
    say ``complete: false``); the CLI exits with code 1."""


def one_line(e: BaseException, limit: int = 300) -> str:
    """The message of ``e`` on one line (whitespace runs, newlines included, become one space), at most
    ``limit`` characters; the exception's type name when it has no message."""
    s = " ".join(str(e).split())
    if len(s) > limit:
        s = s[: limit - 3] + "..."
    return s or type(e).__name__


def crash_dir() -> Path:
    """Where crash logs go: ``$BULLETDRIVE_CRASH_DIR``, else ``$XDG_CACHE_HOME/bulletdrive/crash`` (default
    ``~/.cache/bulletdrive/crash``), else the system temporary folder; never inside a run's ``--out``."""
    env = os.environ.get("BULLETDRIVE_CRASH_DIR")
    if env:
        return Path(env)
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(cache) / "bulletdrive" / "crash"


def write_crash_log(exc: BaseException, command: str, argv: list[str] | None = None) -> Path | None:
    """Write the traceback of ``exc`` (plus the command line, time and versions) to a new file in
    :func:`crash_dir` (the temporary folder if that is not writable); its path, or None if neither is."""
    lines = [
        f"bulletdrive {command} crashed at {time.strftime('%Y-%m-%dT%H:%M:%S%z')}",
        f"argv: {sys.argv[:1] + list(argv if argv is not None else sys.argv[1:])}",
        f"python {sys.version.split()[0]} on {sys.platform}, pid {os.getpid()}",
        "",
        "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
    ]
    text = "\n".join(lines)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for folder in (crash_dir(), Path(tempfile.gettempdir()) / "bulletdrive-crash"):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f"{command or 'bulletdrive'}-{stamp}-", suffix=".log",
                                        dir=folder)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            return Path(name)
        except OSError:
            continue
    return None
