"""Error types. :class:`BadInput` is a user mistake: the CLI prints its message on one line and exits 2."""
from __future__ import annotations


class BadInput(Exception):
    """A user mistake (bad flag, missing file, corrupt input). The message is one line that names the file or
    field and what was expected; the CLI prints it without a traceback and exits with code 2."""


class WorkFailed(Exception):
    """A failure during work that is not the user's fault; the CLI exits with code 1."""
