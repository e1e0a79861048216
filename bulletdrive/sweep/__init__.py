"""Sweeps: grids of closed-loop drives and static evaluations, run locally or on Ray, resumable, summarised
in one results table (``bulletdrive sweep SPEC.toml``)."""
from __future__ import annotations

__all__ = ["load_spec", "run_sweep"]


def __getattr__(name: str):  # lazy: keep ``import bulletdrive`` light
    if name == "run_sweep":
        from bulletdrive.sweep.runner import run_sweep

        return run_sweep
    if name == "load_spec":
        from bulletdrive.sweep.spec import load_spec

        return load_spec
    raise AttributeError(name)
