"""Closed loop: the drive runner, its metrics and reports.

``run_drive(model="dsunet", track="track7", agents=6, laps=1.0, ...) -> metrics dict`` (design §14 keys);
``bulletdrive drive`` on the command line."""
from __future__ import annotations


def run_drive(*args, **kwargs):  # noqa: ANN002, ANN003 - thin lazy re-export (keeps `import` light)
    """See :func:`bulletdrive.drive.runner.run_drive`."""
    from bulletdrive.drive.runner import run_drive as _run

    return _run(*args, **kwargs)


__all__ = ["run_drive"]
