"""Segmentation evaluation (paper Table 2): pixel accuracy, precision, recall and F1 at 0.5, scored at the
camera's own resolution against the dataset's exact labels; and the ``eval-seg`` command's function.

On real labelled frames (TuSimple and CULane folders: datasets with ``lane_points``) ``eval-seg`` also scores
the ego pair decoded from the probability map with the official TuSimple metric and the CULane metric
(:mod:`bulletdrive.models.lane_metrics`), and the pixel metrics a second time against the ego pair drawn at
the paint's projected width (0.15 m through ``--camera``, else 0.15/3.7 of the labelled lane width; >= 2 px).
``--contact-sheet`` writes a PNG of the predictions over the frames."""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable, Sequence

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
             batch: int = 8, threshold: float = 0.5, progress: bool = True,
             on_frame: Callable[[LaneFrames, int, np.ndarray, np.ndarray, np.ndarray], None] | None = None
             ) -> SegmentationCounts:
    """Confusion counts of ``segmenter`` over the listed frames ((dataset, indices, name) triples).
    ``on_frame(ds, i, rgb, prob, mask)`` is called for every scored frame."""
    counts = SegmentationCounts(threshold=threshold)
    total = sum(len(idx) for _, idx, _ in sources)
    with tqdm(total=total, desc="evaluating", unit="frame", disable=not progress, leave=False) as bar:
        for ds, idx, name in sources:
            idx = list(idx)
            for k in range(0, len(idx), batch):
                ids = [int(i) for i in idx[k:k + batch]]
                frames = [checked_frame(ds, i, f"{name}: ") for i in ids]
                probs = segmenter.predict_batch([f[0] for f in frames])
                for i, prob, (rgb, mask) in zip(ids, probs, frames):
                    counts.update(prob, mask)
                    if on_frame is not None:
                        on_frame(ds, i, rgb, prob, mask)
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


class RealFrameScorer:
    """Per-frame lane metrics on datasets with labelled lane points (TuSimple, CULane): the official TuSimple
    metric (TuSimple folders), the CULane metric and paint-width pixel counts, all on the ego pair; keeps
    thumbnails for the contact sheet."""

    def __init__(self, camera: Any | None = None, threshold: float = 0.5, sheet: bool = False,
                 thumb_width: int = 480, lane_threshold: float | None = None) -> None:
        from bulletdrive.models.lane_metrics import LANE_THRESHOLD, LaneScores

        self.camera = camera
        self.threshold = threshold
        """Pixel threshold of the pixel metrics (paint width) and of the contact sheet's red pixels."""
        self.lane_threshold = LANE_THRESHOLD if lane_threshold is None else lane_threshold
        """Pixel threshold of the ego-pair decoder (TuSimple and CULane metrics)."""
        self.scores = LaneScores()
        self.paint = SegmentationCounts(threshold=threshold)
        self.thumbs: list[np.ndarray] = []
        self.sheet = sheet
        self.thumb_width = thumb_width

    def camera_for(self, w: int, h: int) -> Any | None:
        cam = self.camera
        if cam is None:
            return None
        if (cam.width, cam.height) != (w, h):
            if abs(cam.width / cam.height - w / h) > 0.01:
                raise BadInput(f"--camera: a {cam.width}x{cam.height} camera cannot describe {w}x{h} frames "
                               f"(another aspect ratio)")
            cam = cam.scaled(w, h)
        return cam

    def __call__(self, ds: Any, i: int, rgb: np.ndarray, prob: np.ndarray, mask: np.ndarray) -> None:
        from bulletdrive.models.lane_metrics import (culane_frame, ego_pair_from_prob, rasterise_paint,
                                                     tusimple_bench)

        if not hasattr(ds, "lane_points"):
            return
        h, w = prob.shape
        pts, ids = ds.lane_points(i)
        ego = [pts[ids.index(k)] for k in (1, 2) if k in ids]
        pair = ego_pair_from_prob(prob, self.lane_threshold, camera=self.camera_for(w, h))
        rec: dict[str, Any] = {"frame": ds.frames[i].get("raw_file", i)}
        if getattr(ds, "kind", "") == "tusimple":
            f = ds.frames[i]
            gt = [f["lanes"][j] for k in (1, 2) for j, lid in enumerate(ids) if lid == k]
            acc, fp, fn = tusimple_bench(pair.at(f["h_samples"]), gt, f["h_samples"])
            self.scores.add_tusimple(acc, fp, fn)
            rec.update(tusimple_accuracy=acc, tusimple_fp=fp, tusimple_fn=fn)
        tp, fp, fn = culane_frame(pair.points(), ego, (h, w))
        self.scores.add_culane(tp, fp, fn)
        rec.update(culane_tp=tp, culane_fp=fp, culane_fn=fn)
        paint = rasterise_paint(ego, (h, w), self.camera_for(w, h))
        self.paint.update(prob, paint)
        self.scores.per_frame.append(rec)
        if self.sheet:
            self.thumbs.append(self._thumb(rgb, prob, ego, pair, str(rec["frame"]), rec))

    def _thumb(self, rgb: np.ndarray, prob: np.ndarray, ego: list[np.ndarray], pair: Any, name: str,
               rec: dict[str, Any]) -> np.ndarray:
        import cv2

        img = rgb.copy()
        hit = prob >= self.threshold
        img[hit] = (0.35 * img[hit] + 0.65 * np.array([255, 40, 40])).astype(np.uint8)  # prediction: red
        for lane in ego:  # label ego pair: green
            cv2.polylines(img, [np.round(lane).astype(np.int32).reshape(-1, 1, 2)], False, (40, 255, 40), 2)
        for lane in pair.points():  # decoded ego pair: yellow dots
            for x, y in lane[::12]:
                cv2.circle(img, (int(round(x)), int(round(y))), 3, (255, 230, 0), -1)
        s = self.thumb_width / img.shape[1]
        img = cv2.resize(img, (self.thumb_width, int(round(img.shape[0] * s))), interpolation=cv2.INTER_AREA)
        text = name[-38:]
        if "tusimple_accuracy" in rec:
            text += f"  acc {rec['tusimple_accuracy']:.2f}"
        text += f"  CULane TP {rec['culane_tp']} FP {rec['culane_fp']} FN {rec['culane_fn']}"
        cv2.rectangle(img, (0, 0), (img.shape[1], 18), (0, 0, 0), -1)
        cv2.putText(img, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
        return img

    def results(self) -> dict[str, Any]:
        res = self.scores.as_dict()
        res["paint_width"] = {**self.paint.as_dict(),
                              "rule": ("0.15 m on the ground through the camera" if self.camera is not None
                                       else "0.15/3.7 of the labelled lane width"), "min_px": 2}
        res["lane_threshold"] = self.lane_threshold
        res["per_frame"] = self.scores.per_frame
        return res

    def contact_sheet(self, columns: int = 3) -> np.ndarray:
        """The thumbnails in a grid (RGB uint8), frames in scoring order."""
        if not self.thumbs:
            raise BadInput("--contact-sheet: no frame with lane labels was scored")
        columns = max(1, min(columns, len(self.thumbs)))
        h = max(t.shape[0] for t in self.thumbs)
        w = self.thumb_width
        rows = math.ceil(len(self.thumbs) / columns)
        sheet = np.full((rows * (h + 4) + 4, columns * (w + 4) + 4, 3), 255, np.uint8)
        for k, t in enumerate(self.thumbs):
            r, c = divmod(k, columns)
            sheet[4 + r * (h + 4):4 + r * (h + 4) + t.shape[0], 4 + c * (w + 4):4 + c * (w + 4) + w] = t
        return sheet


def lanes_text(lanes: dict[str, Any]) -> str:
    """Text lines of the lane metrics of ``run_eval_seg``'s ``lanes``."""
    t, c = lanes["tusimple"], lanes["culane"]
    out = []
    if t["frames"]:
        out.append(f"TuSimple (ego pair, {t['frames']} frames): accuracy {t['accuracy']:.3f}  FP {t['fp']:.3f}  "
                   f"FN {t['fn']:.3f}")
    out.append(f"CULane (ego pair, {c['width_px']} px, IoU>{c['iou']}): F1 {c['f1']:.3f}  precision "
               f"{c['precision']:.3f}  recall {c['recall']:.3f}  (TP {c['tp']} FP {c['fp']} FN {c['fn']})")
    out.append(f"paint-width labels: {lanes['paint_width']['rule']}; ego-pair decoder at probability "
               f"{lanes['lane_threshold']}")
    return "\n".join(out)


def run_eval_seg(model: str, data: str | Path | Sequence[str | Path], out: str | Path | None = None,
                 runtime: Runtime = "torch", max_frames: int | None = None, batch: int = 8,
                 threshold: float = 0.5, progress: bool = True, logit_offset: float | None = None,
                 camera: str | Path | None = None, contact_sheet: str | Path | None = None,
                 lane_threshold: float | None = None) -> dict:
    """Evaluate ``model`` (shipped name or checkpoint path) on one or more dataset folders.

    Returns (and writes to ``out/metrics.json`` when ``out`` is given) the design §14 keys ``model``,
    ``frames``, ``accuracy``, ``precision``, ``recall``, ``f1`` plus ``data``, ``runtime``, ``threshold``,
    the raw counts, ``resolution`` and ``seconds``. On TuSimple/CULane folders also ``lanes``: the TuSimple
    metric (``tusimple``: accuracy, fp, fn), the CULane metric (``culane``: tp, fp, fn, precision, recall, f1)
    and the paint-width pixel metrics (``paint_width``), all on the ego pair; ``camera`` (preset name or camera
    file) sets the paint-width projection; ``contact_sheet`` writes a PNG of the predictions.
    ``threshold``: the pixel metrics'; ``lane_threshold``: the ego-pair decoder's (default
    ``lane_metrics.LANE_THRESHOLD``)."""
    dirs = [data] if isinstance(data, (str, Path)) else list(data)
    if not dirs:
        raise BadInput("--data: at least one dataset folder is needed")
    if max_frames is not None and max_frames <= 0:
        raise BadInput(f"--max-frames: expected a positive count, got {max_frames}")
    if lane_threshold is not None and not 0.0 < lane_threshold < 1.0:
        raise BadInput(f"--lane-threshold: expected a probability in (0, 1), got {lane_threshold}")
    if contact_sheet is not None and Path(contact_sheet).suffix.lower() != ".png":
        raise BadInput(f"--contact-sheet {contact_sheet}: expected a .png file name")
    cam = None
    if camera is not None:
        from bulletdrive.cameras import load_camera

        cam = load_camera(camera)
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
    real = RealFrameScorer(cam, threshold, sheet=contact_sheet is not None, lane_threshold=lane_threshold)
    counts = evaluate(seg, sources, batch=batch, threshold=threshold, progress=progress, on_frame=real)
    rgb0 = datasets[0][0].image(0)
    res = counts.as_dict()
    if real.scores.per_frame:
        res["lanes"] = real.results()
        res["camera"] = str(camera) if camera is not None else None
    if contact_sheet is not None:
        import cv2

        from bulletdrive.io import atomic_write_bytes

        ok, buf = cv2.imencode(".png", cv2.cvtColor(real.contact_sheet(), cv2.COLOR_RGB2BGR))
        if not ok:
            raise BadInput(f"--contact-sheet {contact_sheet}: PNG encoding failed")
        atomic_write_bytes(Path(contact_sheet), buf.tobytes())
        res["contact_sheet"] = str(contact_sheet)
    res.update(model=str(model), architecture=seg.name, data=[str(d) for d in dirs], runtime=runtime,
               logit_offset=seg.logit_offset,
               resolution=[int(rgb0.shape[1]), int(rgb0.shape[0])], seconds=time.perf_counter() - t0)
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise BadInput(f"--out {out}: expected a folder, got a file")
        write_json(out / "metrics.json", res)
    return res
