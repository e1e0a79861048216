"""Make a sim log without a drive: write a collected dataset's frames and ground truth as a bulletdrive MCAP
(``bulletdrive replay --record-dataset DIR --out log.mcap``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bulletdrive.errors import BadInput
from bulletdrive.replay.record import McapRecorder
from bulletdrive.types import LaneGroundTruth, VehicleState


def _times(frames: list[dict[str, Any]], rate_hz: float) -> list[float]:
    """Frame times [s]: the dataset's ``t`` when strictly increasing, else ``index / rate_hz``."""
    ts = [f.get("t") for f in frames]
    if all(isinstance(t, (int, float)) and math.isfinite(t) for t in ts) and all(
        b > a for a, b in zip(ts, ts[1:])
    ):
        return [float(t) for t in ts]
    return [i / rate_hz for i in range(len(frames))]


def _state(frame: dict[str, Any], t: float) -> VehicleState | None:
    T = frame.get("T_world_vehicle")
    pose = frame.get("pose")
    if T is not None:
        T = np.asarray(T, float).reshape(4, 4)
        x, y, yaw = T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])
    elif isinstance(pose, dict) and {"x", "y", "yaw"} <= set(pose):
        x, y, yaw = pose["x"], pose["y"], pose["yaw"]
    elif isinstance(pose, (list, tuple)) and len(pose) >= 4:  # Track.pose layout x, y, z, heading
        x, y, yaw = pose[0], pose[1], pose[3]
    else:
        return None
    return VehicleState(
        x=float(x),
        y=float(y),
        yaw=float(yaw),
        vx=float(frame.get("speed_mps", 0.0) or 0.0),
        steer=float(frame.get("steer_rad", 0.0) or 0.0),
        t=t,
    )


def _ground_truth(frame: dict[str, Any]) -> LaneGroundTruth | None:
    need = ("offset_m", "heading_rad", "curvature_1pm")
    if not all(isinstance(frame.get(k), (int, float)) for k in need):
        return None
    return LaneGroundTruth(
        s_m=float(frame.get("s", math.nan)),
        lane=int(frame.get("lane", -1)),
        offset_m=float(frame["offset_m"]),
        heading_rad=float(frame["heading_rad"]),
        curvature_1pm=float(frame["curvature_1pm"]),
        lane_width_m=float(frame.get("lane_width_m", math.nan)),
    )


def record_dataset(
    dataset: Any,
    out_mcap: str | Path,
    image_format: str = "jpeg",
    jpeg_quality: int = 95,
    rate_hz: float = 10.0,
    limit: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the frames of ``dataset`` (a folder for ``open_dataset`` or a LaneDataset) to ``out_mcap``.

    Per frame: the image (JPEG/PNG), CameraInfo (first frame), odometry (when the frame has a pose), speed and
    steering, and the LaneGroundTruth. Returns a small summary (frames, path, bytes)."""
    if isinstance(dataset, (str, Path)):
        from bulletdrive.data.dataset import open_dataset

        dataset = open_dataset(dataset)
    if dataset.camera is None:
        raise BadInput(
            f"{getattr(dataset, 'root', 'dataset')}: the dataset has no camera model "
            "(a TuSimple folder); record needs a bulletdrive dataset"
        )
    n = len(dataset) if limit is None else min(limit, len(dataset))
    if n == 0:
        raise BadInput(f"{getattr(dataset, 'root', 'dataset')}: no frames to record")
    frames = dataset.frames[:n]
    times = _times(frames, rate_hz)
    with McapRecorder(out_mcap, dataset.camera, image_format=image_format, jpeg_quality=jpeg_quality) as rec:
        rec.write_camera_info(times[0])
        for i in tqdm(range(n), desc="record", unit="frame", disable=not progress, leave=False):
            f, t = frames[i], times[i]
            rec.write_image(t, dataset.image(i))
            st = _state(f, t)
            if st is not None:
                rec.write_odometry(t, st)
            if "speed_mps" in f and "steer_rad" in f:
                rec.write_vehicle(t, float(f["speed_mps"]), float(f["steer_rad"]))
            gt = _ground_truth(f)
            if gt is not None:
                rec.write_ground_truth(t, gt)
    path = Path(out_mcap)
    return {"frames": n, "path": str(path), "bytes": path.stat().st_size, "image_format": image_format}
