"""Gymnasium environment ``bulletdrive/LaneKeeping-v0``: the closed loop of ``drive`` (one
:class:`~bulletdrive.drive.runner.ClosedLoop`), stepped one camera period at a time by an agent's steering.

Registration is light: importing ``bulletdrive`` registers the id at once when Gymnasium is already imported,
and otherwise the moment it is (a one-shot import hook), so neither ``import bulletdrive`` nor ``bulletdrive
--help`` pays for Gymnasium (or numpy, torch, PyBullet). Both ``gymnasium.make("bulletdrive:bulletdrive/
LaneKeeping-v0")`` and ``import bulletdrive; gymnasium.make("bulletdrive/LaneKeeping-v0")`` work."""
from __future__ import annotations

import importlib.abc
import importlib.util
import logging
import sys
from typing import Any

ENV_ID = "bulletdrive/LaneKeeping-v0"
ENTRY_POINT = "bulletdrive.env.lane_keeping:LaneKeepingEnv"

log = logging.getLogger(__name__)


def register_envs() -> None:
    """Register ``bulletdrive/LaneKeeping-v0`` with Gymnasium (idempotent; imports Gymnasium)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)


class _RegisterWhenImported(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when ``gymnasium`` is first imported it wraps that module's loader so that
    :func:`register_envs` runs right after Gymnasium has loaded, and leaves ``sys.meta_path``."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_register(module: Any) -> None:
            exec_module(module)
            try:
                register_envs()
            except Exception as e:  # noqa: BLE001 - never break the user's `import gymnasium`
                log.warning("could not register %s with Gymnasium: %s", ENV_ID, e)

        spec.loader.exec_module = exec_and_register  # this module's loader object only
        return spec


def install() -> None:
    """Register now when Gymnasium is imported, else when it is (called by ``import bulletdrive``)."""
    if "gymnasium" in sys.modules:
        try:
            register_envs()
        except Exception as e:  # noqa: BLE001 - a broken Gymnasium must not break `import bulletdrive`
            log.warning("could not register %s with Gymnasium: %s", ENV_ID, e)
    elif not any(isinstance(f, _RegisterWhenImported) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterWhenImported())


def __getattr__(name: str) -> Any:  # LaneKeepingEnv imports Gymnasium and numpy: load on first use
    if name == "LaneKeepingEnv":
        from bulletdrive.env.lane_keeping import LaneKeepingEnv

        return LaneKeepingEnv
    if name in ("LaneKeepingConfig", "EnvConfigError"):
        from bulletdrive.env import config

        return getattr(config, name)
    raise AttributeError(name)


__all__ = ["ENV_ID", "EnvConfigError", "LaneKeepingConfig", "LaneKeepingEnv", "install", "register_envs"]
