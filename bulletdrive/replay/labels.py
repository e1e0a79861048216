"""Image-space lateral error of replayed estimates against TuSimple lane labels (``replay --labels``).

A TuSimple ``label_data.json`` holds one JSON object per line: ``lanes`` (x per ``h_samples`` row, -2 where a
lane has no point) and ``raw_file``. Labels are matched to the replayed camera frames by

1. ``log_time_ns`` (an integer key bulletdrive adds; nearest frame within 1 ms), else
2. ``frame_index`` (0-based index of the camera frame in log-time order), else
3. line order: the i-th label line is the i-th camera frame (TuSimple's own files carry only ``raw_file``).

For a matched frame, the ego lane lines of the label are the lanes nearest the image centre column (``cx``)
on either side at the RoI row; the label lane centre is their mean. Two errors are reported [px, positive
when the estimate lies right of the label]: the paper's RoI lane centre (mean of the RoI centroids) and the
fitted centre path projected into the image at the same row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.errors import BadInput, one_line
from bulletdrive.io import loads_json
from bulletdrive.sim.camera import Camera
from bulletdrive.types import PathEstimate

MATCH_TOLERANCE_NS = 1_000_000


@dataclass(frozen=True)
class LabelFrame:
    lanes: list[list[float]]
    h_samples: list[int]
    raw_file: str
    log_time_ns: int | None
    frame_index: int | None


def load_labels(path: str | Path) -> list[LabelFrame]:
    """Read TuSimple JSON lines; a missing or malformed file is a :class:`BadInput` naming the line."""
    p = Path(path)
    if not p.is_file():
        raise BadInput(f"--labels {p}: no such file")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"--labels {p}: not valid UTF-8 (byte {e.start})") from None
    out: list[LabelFrame] = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        where = f"--labels {p} line {i}"
        d = loads_json(line, where)
        try:
            if not isinstance(d, dict):
                raise TypeError(f"a JSON {type(d).__name__}, not an object")
            lanes = [[_finite(x, "lanes") for x in lane] for lane in d["lanes"]]
            h = [_integer(v, "h_samples") for v in d["h_samples"]]
            lt = _integer(d["log_time_ns"], "log_time_ns") if d.get("log_time_ns") is not None else None
            fi = _integer(d["frame_index"], "frame_index") if d.get("frame_index") is not None else None
        except (KeyError, TypeError, ValueError) as e:
            what = f"missing field {e}" if isinstance(e, KeyError) else one_line(e)
            raise BadInput(f"{where}: expected a TuSimple object with lanes and h_samples ({what})") from None
        if any(len(lane) != len(h) for lane in lanes):
            raise BadInput(f"{where}: every lane needs one x per h_samples row ({len(h)})")
        if lt is not None and not 0 <= lt < 2**63:
            raise BadInput(f"{where}: log_time_ns {lt} is outside 0 .. 2^63-1")
        out.append(LabelFrame(lanes, h, str(d.get("raw_file", "")), lt, fi))
    if not out:
        raise BadInput(f"--labels {p}: no label lines")
    return out


def _integer(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"{name}: expected an integer, got {v!r:.40}")
    return v


def _finite(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TypeError(f"{name}: expected finite numbers, got {v!r:.40}")
    return float(v)


def match_labels(labels: list[LabelFrame], frame_times_ns: list[int]) -> tuple[dict[int, LabelFrame], str]:
    """Map camera frame index -> label, and the rule used (``log_time_ns``, ``frame_index`` or ``order``)."""
    out: dict[int, LabelFrame] = {}
    if all(lb.log_time_ns is not None for lb in labels):
        times = np.asarray(frame_times_ns, dtype=np.int64)
        for lb in labels:
            if len(times):
                k = int(np.argmin(np.abs(times - lb.log_time_ns)))
                if abs(int(times[k]) - lb.log_time_ns) <= MATCH_TOLERANCE_NS:
                    out[k] = lb
        return out, "log_time_ns"
    if all(lb.frame_index is not None for lb in labels):
        return {
            lb.frame_index: lb for lb in labels if 0 <= lb.frame_index < len(frame_times_ns)
        }, "frame_index"
    return {i: lb for i, lb in enumerate(labels) if i < len(frame_times_ns)}, "order"


def _lane_x_at(lane: list[float], h: list[int], v: float) -> float:
    pts = [(r, x) for r, x in zip(h, lane) if x >= 0]
    if len(pts) < 2:
        return math.nan
    rows = np.array([p[0] for p in pts], float)
    xs = np.array([p[1] for p in pts], float)
    if v < rows.min() - 10 or v > rows.max() + 10:  # no extrapolation beyond one sample spacing
        return math.nan
    order = np.argsort(rows)
    return float(np.interp(v, rows[order], xs[order]))


def label_center_px(label: LabelFrame, v: float, u_center: float) -> float:
    """Column of the labelled ego-lane centre at image row ``v`` (NaN when a side has no line there)."""
    xs = [_lane_x_at(lane, label.h_samples, v) for lane in label.lanes]
    left = [x for x in xs if math.isfinite(x) and x < u_center]
    right = [x for x in xs if math.isfinite(x) and x >= u_center]
    if not left or not right:
        return math.nan
    return 0.5 * (max(left) + min(right))


def roi_row(est: PathEstimate, camera: Camera) -> float:
    """The RoI row the estimate used (middle of ``roi_rows_px``), else the default 0.7083 of the height."""
    r0, r1 = getattr(est, "roi_rows_px", (-1, -1))
    if r0 >= 0 and r1 >= r0:
        return 0.5 * (r0 + r1)
    return 340.0 / 480.0 * camera.height


def label_errors(est: PathEstimate, label: LabelFrame, camera: Camera) -> tuple[float, float]:
    """(RoI centre error, fitted-path error) [px] of one frame against its label; NaN where not available."""
    v = roi_row(est, camera)
    lab = label_center_px(label, v, camera.cx)
    if not math.isfinite(lab):
        return math.nan, math.nan
    xl, xr = getattr(est, "roi_centroids_px", (math.nan, math.nan))
    roi = 0.5 * (xl + xr) - lab if math.isfinite(xl) and math.isfinite(xr) else math.nan
    if not math.isfinite(roi) and math.isfinite(est.offset_roi_px):
        roi = (camera.cx - est.offset_roi_px) - lab
    fit = math.nan
    if all(math.isfinite(c) for c in est.center):
        ground = camera.pixel_to_ground(np.array([[lab, v]]))[0]
        if math.isfinite(ground[0]):
            y = float(est.center_y(ground[0]))
            uv, _ = camera.project_vehicle(np.array([[ground[0], y, 0.0]]))
            fit = float(uv[0, 0]) - lab
    return roi, fit


def summarize(errors: list[tuple[float, float]]) -> dict[str, Any]:
    roi = np.array([e[0] for e in errors], float)
    fit = np.array([e[1] for e in errors], float)

    def mae(a: np.ndarray) -> float | None:
        a = a[np.isfinite(a)]
        return float(np.mean(np.abs(a))) if len(a) else None

    return {
        "label_frames": len(errors),
        "label_offset_roi_px_mae": mae(roi),
        "label_offset_roi_px_frames": int(np.isfinite(roi).sum()),
        "label_path_px_mae": mae(fit),
        "label_path_px_frames": int(np.isfinite(fit).sum()),
    }
