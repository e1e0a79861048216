"""Concurrency guards: an exclusive lock on an output folder, so two runs (two collections, two sweeps)
never write into one, and worker processes that die with their parent.

The lock is ``flock(LOCK_EX | LOCK_NB)`` on the folder itself (no lock file), held for the life of the run:
the kernel releases it when the process ends, however it ends (``kill -9`` included), so a stale lock
cannot exist. The descriptor is not inherited by child processes. A second run finds the folder locked and
is refused with :class:`~bulletdrive.errors.BadInput` (exit 2) before it writes anything; a folder the
winner created and left empty after its own refusal is removed again.
"""
from __future__ import annotations

import contextlib
import errno
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from bulletdrive.errors import BadInput


@contextlib.contextmanager
def locked_output(out: str | Path, what: str) -> Iterator[Path]:
    """Create ``out`` if needed and hold an exclusive lock on it for the ``with`` block. ``what`` names the
    kind of run in the message ("collection", "sweep"). A BadInput raised inside the block after the
    folder was created here, with the folder still empty, removes the folder (nothing half-written)."""
    import fcntl

    out = Path(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise BadInput(f"--out {out}: exists and is not a folder") from None
    except OSError as e:
        raise BadInput(f"--out {out}: cannot create the folder ({e.strerror})") from None
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise BadInput(f"--out {out}: another {what} is writing to this folder right now; wait for it "
                               "or choose another folder") from None
            raise
        try:
            yield out
        except BadInput:
            if created:
                with contextlib.suppress(OSError):
                    out.rmdir()  # only succeeds when nothing was written
            raise
    finally:
        os.close(fd)  # releases the lock


#: How often the parent watch of :func:`die_with_parent` looks [s].
PARENT_POLL_S = 0.5


def die_with_parent() -> None:
    """Make this (worker) process end when its parent does, even on ``kill -9`` of the parent, which runs no
    clean-up: on Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``); on
    every system a daemon thread also watches the parent's pid and exits when the process is re-parented.
    The parent is the multiprocessing parent where there is one (so a parent already dead is noticed)."""
    import multiprocessing

    mp_parent = multiprocessing.parent_process()
    parent = mp_parent.pid if mp_parent is not None and mp_parent.pid else os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
