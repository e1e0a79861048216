"""Controllers: the LateralController interface, CasADi MPC, pure pursuit, Stanley, longitudinal control.

``make_controller("mpc", params)`` builds a lateral controller from a preset (``controllers/<name>.toml`` or a
path); ``make_longitudinal`` the longitudinal one of the same preset. Public API imported lazily on first use
(no casadi/scipy on ``import bulletdrive.control``)."""
from __future__ import annotations

from bulletdrive.lazy import lazy_getattr

_API = {
    **dict.fromkeys(("ControllerPreset", "GeometricController", "LateralController", "controller_types",
                     "load_preset", "make_controller", "make_longitudinal", "register_controller"), "base"),
    "LongitudinalConfig": "longitudinal", "LongitudinalController": "longitudinal",
    "MPCConfig": "mpc", "MPCController": "mpc",
    "LocalPath": "path_hold", "PathHoldConfig": "path_hold", "PathTracker": "path_hold",
    "PurePursuitConfig": "pure_pursuit", "PurePursuitController": "pure_pursuit",
    "StanleyConfig": "stanley", "StanleyController": "stanley",
}
__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
