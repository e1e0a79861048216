"""Controllers: the LateralController interface, CasADi MPC, pure pursuit, Stanley, longitudinal control.

``make_controller("mpc", params)`` builds a lateral controller from a preset (``controllers/<name>.toml`` or a
path); ``make_longitudinal`` the longitudinal one of the same preset."""
from __future__ import annotations

from bulletdrive.control.base import (ControllerPreset, LateralController, controller_types, load_preset,
                                      make_controller, make_longitudinal, register_controller)
from bulletdrive.control.longitudinal import LongitudinalConfig, LongitudinalController
from bulletdrive.control.mpc import MPCConfig, MPCController
from bulletdrive.control.path_hold import LocalPath, PathHoldConfig, PathTracker
from bulletdrive.control.pure_pursuit import PurePursuitConfig, PurePursuitController
from bulletdrive.control.stanley import StanleyConfig, StanleyController

__all__ = ["ControllerPreset", "LateralController", "LocalPath", "LongitudinalConfig",
           "LongitudinalController",
           "MPCConfig", "MPCController", "PathHoldConfig", "PathTracker", "PurePursuitConfig",
           "PurePursuitController", "StanleyConfig", "StanleyController", "controller_types", "load_preset",
           "make_controller", "make_longitudinal", "register_controller"]
