"""Pixel-level segmentation metrics of the paper's Table 2: accuracy, precision, recall, F1 at a threshold.

Counts accumulate over frames (micro average over all pixels of all frames), as a pixel-level evaluation
of a test set does."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bulletdrive.errors import BadInput


@dataclass
class SegmentationCounts:
    """Running confusion counts of lane (positive) vs background pixels."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    frames: int = 0
    threshold: float = field(default=0.5)

    def update(self, prob: np.ndarray, mask: np.ndarray) -> None:
        """Add one frame: ``prob`` (H, W) probabilities, ``mask`` (H, W) 0/1 labels of the same shape."""
        if prob.shape != mask.shape:
            raise BadInput(f"prediction shape {prob.shape} does not match label shape {mask.shape}")
        pred = prob >= self.threshold
        lab = mask.astype(bool)
        tp = int(np.count_nonzero(pred & lab))
        npred, nlab = int(np.count_nonzero(pred)), int(np.count_nonzero(lab))
        self.tp += tp
        self.fp += npred - tp
        self.fn += nlab - tp
        self.tn += lab.size - npred - nlab + tp
        self.frames += 1

    @property
    def accuracy(self) -> float:
        n = self.tp + self.fp + self.fn + self.tn
        return (self.tp + self.tn) / n if n else float("nan")

    @property
    def precision(self) -> float:
        d = self.tp + self.fp
        return self.tp / d if d else float("nan")

    @property
    def recall(self) -> float:
        d = self.tp + self.fn
        return self.tp / d if d else float("nan")

    @property
    def f1(self) -> float:
        d = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / d if d else float("nan")

    def as_dict(self) -> dict:
        """accuracy, precision, recall, f1 (NaN where undefined), frames and the raw counts."""
        return {"frames": self.frames, "accuracy": self.accuracy, "precision": self.precision,
                "recall": self.recall, "f1": self.f1, "threshold": self.threshold,
                "tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn}
