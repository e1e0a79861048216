"""Controllers: the LateralController interface, CasADi MPC, pure pursuit, Stanley, longitudinal control.

``make_controller("mpc", params)`` builds a lateral controller from a preset (``controllers/<name>.toml`` or a
path); ``make_longitudinal`` the longitudinal one of the same preset. Public API imported lazily on first use
(no casadi/scipy on ``import bulletdrive.control``)."""
from __future__ import annotations

import importlib
from typing import Any

_API = {
    **dict.fromkeys(("ControllerPreset", "LateralController", "controller_types", "load_preset", "make_controller",
                     "make_longitudinal", "register_controller"), "base"),
    "LongitudinalConfig": "longitudinal", "LongitudinalController": "longitudinal",
    "MPCConfig": "mpc", "MPCController": "mpc",
    "LocalPath": "path_hold", "PathHoldConfig": "path_hold", "PathTracker": "path_hold",
    "PurePursuitConfig": "pure_pursuit", "PurePursuitController": "pure_pursuit",
    "StanleyConfig": "stanley", "StanleyController": "stanley",
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(f"bulletdrive.control.{_API[name]}"), name)
    raise AttributeError(f"module 'bulletdrive.control' has no attribute {name!r}")
