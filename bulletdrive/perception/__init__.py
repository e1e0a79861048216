"""CNN-PP perception (design §9): lane probability -> lateral offset (RoI centroids), path prediction (DBSCAN,
inverse perspective mapping, parallel quadratics by RLS, curvature, Kalman) -> :class:`PathEstimate`."""
from __future__ import annotations

from bulletdrive.perception.config import PerceptionConfig, load_perception_config
from bulletdrive.perception.pipeline import OracleSegmenter, Perception, Segmenter, make_perception
from bulletdrive.types import PathEstimate

__all__ = [
    "OracleSegmenter",
    "PathEstimate",
    "Perception",
    "PerceptionConfig",
    "Segmenter",
    "load_perception_config",
    "make_perception",
    "render_panels",
    "run_calibrate",
    "run_eval",
]


def __getattr__(name: str):  # heavy helpers (cv2 drawing, matplotlib) load on first use
    if name == "render_panels":
        from bulletdrive.perception.render import render_panels
        return render_panels
    if name in ("run_eval", "run_calibrate"):
        from bulletdrive.perception import evaluate
        return getattr(evaluate, name)
    raise AttributeError(name)
