"""Segmentation evaluation (paper Table 2): pixel accuracy, precision, recall and F1 at 0.5, scored at the
camera's own resolution against the dataset's exact labels; and the ``eval-seg`` command's function."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from bulletdrive.errors import BadInput
from bulletdrive.io import write_json
from bulletdrive.models.frames import LaneFrames, checked_frame, open_lane_data
from bulletdrive.models.metrics import SegmentationCounts
from bulletdrive.models.segmenter import Runtime, Segmenter, load_segmenter

# The paper's Table 2, TORCS test set (the simulator rows).
PAPER_TABLE2_TORCS = {"unet": {"accuracy": 0.995, "precision": 0.933, "recall": 0.911, "f1": 0.921},
                      "dsunet": {"accuracy": 0.990, "precision": 0.902, "recall": 0.833, "f1": 0.858}}


def evaluate(segmenter: Segmenter, sources: Sequence[tuple[LaneFrames, Sequence[int], str]],
             batch: int = 8, threshold: float = 0.5, progress: bool = True) -> SegmentationCounts:
    """Confusion counts of ``segmenter`` over the listed frames ((dataset, indices, name) triples)."""
    counts = SegmentationCounts(threshold=threshold)
    total = sum(len(idx) for _, idx, _ in sources)
    with tqdm(total=total, desc="evaluating", unit="frame", disable=not progress, leave=False) as bar:
        for ds, idx, name in sources:
            idx = list(idx)
            for k in range(0, len(idx), batch):
                frames = [checked_frame(ds, int(i), f"{name}: ") for i in idx[k:k + batch]]
                probs = segmenter.predict_batch([f[0] for f in frames])
                for prob, (_, mask) in zip(probs, frames):
                    counts.update(prob, mask)
                bar.update(len(frames))
    return counts


def table2(rows: dict[str, dict]) -> str:
    """Rows of the paper's Table 2 layout: model, accuracy, precision, recall, F1."""
    lines = [f"{'':18s} {'Accuracy':>9s} {'Precision':>9s} {'Recall':>9s} {'F1 score':>9s}"]
    for name, m in rows.items():
        lines.append(f"{name:18s} " + " ".join(f"{m[k]:9.3f}" if m.get(k) is not None and np.isfinite(m[k])
                                               else f"{'n/a':>9s}" for k in ("accuracy", "precision",
                                                                              "recall", "f1")))
    return "\n".join(lines)


def run_eval_seg(model: str, data: str | Path | Sequence[str | Path], out: str | Path | None = None,
                 runtime: Runtime = "torch", max_frames: int | None = None, batch: int = 8,
                 threshold: float = 0.5, progress: bool = True, logit_offset: float | None = None) -> dict:
    """Evaluate ``model`` (shipped name or checkpoint path) on one or more dataset folders.

    Returns (and writes to ``out/metrics.json`` when ``out`` is given) the design §14 keys ``model``,
    ``frames``, ``accuracy``, ``precision``, ``recall``, ``f1`` plus ``data``, ``runtime``, ``threshold``,
    the raw counts, ``resolution`` and ``seconds``."""
    dirs = [data] if isinstance(data, (str, Path)) else list(data)
    if not dirs:
        raise BadInput("--data: at least one dataset folder is needed")
    if max_frames is not None and max_frames <= 0:
        raise BadInput(f"--max-frames: expected a positive count, got {max_frames}")
    datasets = [(open_lane_data(d), str(d)) for d in dirs]
    seg = load_segmenter(model, runtime=runtime, logit_offset=logit_offset)
    sources = []
    left = max_frames
    for ds, name in datasets:
        n = len(ds) if left is None else min(len(ds), left)
        if n > 0:
            sources.append((ds, range(n), name))
        if left is not None:
            left -= n
    t0 = time.perf_counter()
    counts = evaluate(seg, sources, batch=batch, threshold=threshold, progress=progress)
    rgb0 = datasets[0][0].image(0)
    res = counts.as_dict()
    res.update(model=str(model), architecture=seg.name, data=[str(d) for d in dirs], runtime=runtime,
               logit_offset=seg.logit_offset,
               resolution=[int(rgb0.shape[1]), int(rgb0.shape[0])], seconds=time.perf_counter() - t0)
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise BadInput(f"--out {out}: expected a folder, got a file")
        write_json(out / "metrics.json", res)
    return res
