"""CNN-PP perception (design §9): lane probability -> lateral offset (RoI centroids), path prediction (DBSCAN,
inverse perspective mapping, parallel quadratics by RLS, curvature, Kalman) -> :class:`PathEstimate`.

Public API (imported lazily on first use, so ``import bulletdrive.perception`` loads no scipy/sklearn)."""
from __future__ import annotations

from bulletdrive.lazy import lazy_getattr

_API = {
    "OracleSegmenter": "bulletdrive.perception.pipeline", "Perception": "bulletdrive.perception.pipeline",
    "Segmenter": "bulletdrive.perception.pipeline", "make_perception": "bulletdrive.perception.pipeline",
    "PathEstimate": "bulletdrive.types", "PerceptionConfig": "bulletdrive.perception.config",
    "load_perception_config": "bulletdrive.perception.config", "render_panels": "bulletdrive.perception.render",
    "run_calibrate": "bulletdrive.perception.evaluate", "run_eval": "bulletdrive.perception.evaluate",
}
__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
