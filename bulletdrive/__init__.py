"""bulletdrive: a headless PyBullet camera-in-the-loop lane-keeping simulator, the CNN-PP lane perception
(UNet / DSUNet + path prediction) it evaluates, a CasADi MPC lateral controller, and MCAP replay."""
from __future__ import annotations

__version__ = "0.1.0"

from bulletdrive.env import install as _install_gymnasium_env

_install_gymnasium_env()  # registers bulletdrive/LaneKeeping-v0 now or when Gymnasium is imported (light)
