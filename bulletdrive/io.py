"""Small file helpers shared by every writer: atomic outputs (temporary name, fsync, rename, fsync of the
folder), output-folder checks, JSON output and JSON input with a nesting cap."""
from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput

MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays/objects accepted in any JSON input (track.json, label files, camera files,
checkpoint metadata, log metadata) [levels]."""

PARTIAL_SUFFIX = ".partial"
"""Suffix of the data files of a run that ended early (``frames.csv.partial``); its ``metrics.json`` says
``complete: false``."""


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (the rename) to disk; a no-op where folders cannot be opened (Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class AtomicOutput:
    """One atomic output file: ``tmp`` is a temporary path in the target's folder for the caller (or a library:
    torch.save, cv2.VideoWriter, a zip writer) to write; :meth:`commit` fsyncs it, gives it normal permissions
    (0666 less the umask, or ``mode``), renames it over ``path`` and fsyncs the folder, so a reader never sees
    a truncated file even after a crash or power loss; :meth:`discard` removes it and leaves ``path`` as it
    was. As a context manager it yields ``tmp`` and commits on a normal exit, discards on an exception (see
    :func:`atomic_output`); writers that open in one call and finish in another keep the object."""

    def __init__(self, path: str | Path, suffix: str = ".tmp", mode: int | None = None) -> None:
        self.path = Path(path)
        self.mode = mode
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=suffix, dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(name)

    def commit(self) -> Path:
        _fsync_path(self.tmp)
        os.chmod(self.tmp, (0o666 & ~_umask()) if self.mode is None else self.mode)  # mkstemp creates 0600
        os.replace(self.tmp, self.path)
        _fsync_dir(self.path.parent)
        return self.path

    def discard(self) -> None:
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.discard()
                raise
        else:
            self.discard()


class CloseOrAbort:
    """Mixin of a writer whose ``close()`` finishes its output and whose ``abort()`` removes it: as a context
    manager it closes on a normal exit and aborts on an exception, so no half-written file is left."""

    def __enter__(self) -> Any:
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def atomic_output(path: str | Path, suffix: str = ".tmp", mode: int | None = None) -> AtomicOutput:
    """``with atomic_output(path) as tmp: write(tmp)``: ``path`` appears whole (fsynced, renamed, folder
    fsynced) when the block ends normally and is left as it was on an exception. ``suffix`` ends the temporary
    name (``.tmp.mp4`` for writers that pick the format from the extension). The one way bulletdrive writes a
    file (:class:`AtomicOutput`)."""
    return AtomicOutput(path, suffix, mode)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through :func:`atomic_output`, so a reader never sees a truncated file,
    even if the process is killed mid-write."""
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    """Atomically write ``obj`` as pretty, key-sorted JSON (stable bytes for the same content)."""
    atomic_write_text(path, dumps_json(obj) + "\n")


def dumps_json(obj: Any) -> str:
    """Key-sorted JSON with NaN/inf written as null (standard JSON has no NaN)."""
    return json.dumps(_clean(obj), indent=2, sort_keys=True, allow_nan=False, default=_default)


# ---------------------------------------------------------------------------------------------- JSON input
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)


def json_depth(text: str | bytes) -> int:
    """Deepest nesting of ``[``/``{`` in JSON text (brackets inside strings do not count) [levels]."""
    import numpy as np

    raw = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    b = np.frombuffer(_STRING.sub(b'""', raw), dtype=np.uint8)
    step = np.isin(b, (ord("["), ord("{"))).astype(np.int32) - np.isin(b, (ord("]"), ord("}"))).astype(np.int32)
    return int(np.cumsum(step).max(initial=0)) if len(step) else 0


def loads_json(text: str | bytes, where: str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse JSON text from ``where`` (a file name, a flag, a metadata key) strictly: nesting deeper than
    ``max_depth``, invalid UTF-8, NaN/Infinity literals and malformed JSON are one-line :class:`BadInput`
    errors naming ``where``."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise BadInput(f"{where}: not valid UTF-8 (byte {e.start})") from None
    depth = json_depth(text)
    if depth > max_depth:
        raise BadInput(f"{where}: JSON nested {depth} levels deep (at most {max_depth} are accepted)")

    def no_constant(name: str) -> Any:
        raise ValueError(f"{name} is not a JSON number")

    try:
        return json.loads(text, parse_constant=no_constant)
    except json.JSONDecodeError as e:
        raise BadInput(f"{where}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except (ValueError, RecursionError) as e:
        raise BadInput(f"{where}: not valid JSON ({' '.join(str(e).split())})") from None


def read_json(path: str | Path, where: str | None = None) -> Any:
    """Read and parse a JSON file with :func:`loads_json`; a missing file or a folder is :class:`BadInput`."""
    p = Path(path)
    name = where or str(p)
    if p.is_dir():
        raise BadInput(f"{name}: is a folder, expected a JSON file")
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise BadInput(f"{name}: no such file") from None
    except OSError as e:
        raise BadInput(f"{name}: cannot be read ({e.strerror or e})") from None
    return loads_json(data, name)


# ---------------------------------------------------------------------------------------------- outputs
_SYSTEM_ROOTS = ("/proc", "/sys")


def read_json_or_none(path: str | Path) -> Any:
    """The JSON value in the file ``path``, or None when it is missing, unreadable or not JSON (a state or
    metadata file that is then rebuilt or ignored)."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def check_output_path(path: str | Path, flag: str = "--out", folder: bool | None = True) -> Path:
    """Refuse an output path that cannot be written, before any work is done: a folder output (``folder``
    True; False: a file output; None: either) that is an existing file (or a file output that is a folder),
    a path under a file, under /proc or /sys, or in a folder where no file
    can be created (checked by creating and removing a probe file, since permissions alone do not stop
    root). Creates nothing that stays. Returns the path; raises :class:`BadInput` naming ``flag``."""
    p = Path(path)
    ap = Path(os.path.abspath(p))
    if any(str(ap) == r or str(ap).startswith(r + "/") for r in _SYSTEM_ROOTS):
        raise BadInput(f"{flag} {p}: is under {ap.parts[0]}{ap.parts[1]}, a system folder; give a folder "
                       f"of your own")
    if ap.exists() and folder is not None:
        if folder and not ap.is_dir():
            raise BadInput(f"{flag} {p}: exists and is a file, expected a folder")
        if not folder and ap.is_dir():
            raise BadInput(f"{flag} {p}: is a folder, expected a file name")
    anc = ap if (folder is not False and ap.is_dir()) else ap.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise BadInput(f"{flag} {p}: {anc} is a file, so nothing can be written under it")
    try:
        fd, probe = tempfile.mkstemp(prefix=".bulletdrive-probe-", dir=anc)
    except OSError as e:
        raise BadInput(f"{flag} {p}: {anc} is not writable ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def partial_name(path: str | Path) -> Path:
    """``frames.csv`` -> ``frames.csv.partial``: the name of a data file of a run that ended early."""
    p = Path(path)
    return p.with_name(p.name + PARTIAL_SUFFIX)


def remove_stale(paths: list[Path]) -> None:
    """Remove files an earlier run left where this (failed) run would have written, so that no file claiming
    to be whole remains; missing files are fine."""
    for p in paths:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError):
            p.unlink()


def write_incomplete(folder: str | Path, error: BaseException | str, stale: list[str],
                     info: dict[str, Any] | None = None) -> Path:
    """After a run into ``folder`` failed: write ``metrics.json`` saying ``complete: false`` with the reason
    (``error``: the exception or a sentence) and what is known (``info``), and remove the files named in
    ``stale`` that an earlier run left there, so that no file claiming to be whole remains. Returns the
    metrics path."""
    from bulletdrive.errors import one_line

    folder = Path(folder)
    reason = error if isinstance(error, str) else f"{type(error).__name__}: {one_line(error)}"
    remove_stale([folder / n for n in stale])
    path = folder / "metrics.json"
    write_json(path, {**(info or {}), "complete": False, "error": reason})
    return path


def _clean(o: Any) -> Any:
    import math

    import numpy as np

    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
