"""bulletdrive: a headless PyBullet camera-in-the-loop lane-keeping simulator, the CNN-PP lane perception
(UNet / DSUNet + path prediction) it evaluates, a CasADi MPC lateral controller, and MCAP replay."""
from __future__ import annotations

__version__ = "0.1.0"
