"""Replay an MCAP log through the CNN-PP perception (``bulletdrive replay LOG.mcap``), design §12.

Finds the camera topic by schema (or ``camera_topic`` / the profile), builds the camera model (argument,
profile, the log's ``bulletdrive.camera`` metadata, its CameraInfo, or the default camera scaled to the
image), runs one :class:`~bulletdrive.perception.Perception` on every frame in log-time order, matches ground
truth (bulletdrive's LaneGroundTruth topic or a profile mapping), vehicle speed/steering and TuSimple labels
to the frames, optionally runs the lateral controller on each estimate, and writes ``metrics.json`` (design
§14 keys, null where the log has no ground truth), ``frames.csv`` and ``annotated.mcap``.

A damaged log (truncated, corrupt chunk) is processed up to the fault; the outputs are written from the
frames before it with ``complete: false``, and :class:`BadInput` is raised after (CLI exit 2).
"""

from __future__ import annotations

import csv
import io
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_text, write_json
from bulletdrive.replay import labels as tl
from bulletdrive.replay.images import ImageDecodeError, decode_compressed, decode_raw
from bulletdrive.replay.overlay import draw_overlay
from bulletdrive.replay.profile import ReplayProfile, Signal, load_profile, match_profile
from bulletdrive.replay.reader import (
    LogFault,
    McapLog,
    camera_metadata,
    image_kind,
    make_decoder,
)
from bulletdrive.replay.record import McapRecorder, Topics
from bulletdrive.sim.camera import Camera, CameraMount
from bulletdrive.types import LaneGroundTruth, PathEstimate, VehicleParams, VehicleState

log = logging.getLogger(__name__)
GT_SCHEMA = "bulletdrive_msgs/msg/LaneGroundTruth"
ESTIMATE_SCHEMA = "bulletdrive_msgs/msg/PathEstimate"
CAMERA_INFO_SCHEMA = "sensor_msgs/msg/CameraInfo"
ANNOTATED_TOPICS = Topics(
    image="/replay/overlay/compressed",
    camera_info="/replay/camera_info",
    estimate="/replay/estimate",
    ground_truth="/replay/ground_truth",
)
CSV_COLUMNS = (
    "index",
    "log_time_ns",
    "t_s",
    "valid",
    "reason",
    "offset_m",
    "offset_source",
    "offset_roi_m",
    "offset_roi_px",
    "offset_fit_m",
    "heading_rad",
    "curvature_1pm",
    "curvature_raw_1pm",
    "lane_width_m",
    "offset_available",
    "curvature_available",
    "gt_offset_m",
    "gt_heading_rad",
    "gt_curvature_1pm",
    "gt_lane",
    "speed_mps",
    "steer_rad",
    "steer_cmd_rad",
    "label_roi_px",
    "label_path_px",
    "rec_offset_m",
    "rec_curvature_1pm",
    "decode_ms",
    "cnn_ms",
    "pp_ms",
    "perception_ms",
    "write_ms",
)


@dataclass
class Series:
    """A scalar signal of the log: sorted times [ns] and values [SI]."""

    topic: str
    t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def at(self, t_ns: int, tol_ns: int) -> float:
        """Linear interpolation at ``t_ns`` inside the data; nearest sample within ``tol_ns`` at the ends."""
        if not len(self.t_ns):
            return math.nan
        k = int(np.searchsorted(self.t_ns, t_ns))
        if 0 < k < len(self.t_ns) and self.t_ns[k] - self.t_ns[k - 1] <= 2 * tol_ns:
            t0, t1 = self.t_ns[k - 1], self.t_ns[k]
            w = 0.0 if t1 == t0 else (t_ns - t0) / (t1 - t0)
            return float(self.values[k - 1] * (1 - w) + self.values[k] * w)
        j = min(max(k, 0), len(self.t_ns) - 1)
        cand = [i for i in (j - 1, j) if 0 <= i < len(self.t_ns)]
        i = min(cand, key=lambda i: abs(int(self.t_ns[i]) - t_ns))
        return float(self.values[i]) if abs(int(self.t_ns[i]) - t_ns) <= tol_ns else math.nan

    def nearest(self, t_ns: int, tol_ns: int) -> float:
        """The sample nearest to ``t_ns`` if within ``tol_ns`` (no interpolation), else NaN."""
        if not len(self.t_ns):
            return math.nan
        k = int(np.clip(np.searchsorted(self.t_ns, t_ns), 0, len(self.t_ns) - 1))
        i = min(
            (j for j in (k - 1, k) if 0 <= j < len(self.t_ns)), key=lambda j: abs(int(self.t_ns[j]) - t_ns)
        )
        return float(self.values[i]) if abs(int(self.t_ns[i]) - t_ns) <= tol_ns else math.nan

    def stats(self) -> dict[str, Any]:
        v = self.values
        return {
            "topic": self.topic,
            "count": len(v),
            "mean": float(np.mean(v)) if len(v) else None,
            "min": float(np.min(v)) if len(v) else None,
            "max": float(np.max(v)) if len(v) else None,
            "start_ns": int(self.t_ns[0]) if len(v) else None,
            "end_ns": int(self.t_ns[-1]) if len(v) else None,
        }


def _mae(a: list[float], b: list[float]) -> float | None:
    x, y = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(x) & np.isfinite(y)
    return float(np.mean(np.abs(x[ok] - y[ok]))) if ok.any() else None


def _pct(flags: list[bool]) -> float | None:
    return 100.0 * float(np.mean(flags)) if flags else None


def _median(v: list[float]) -> float | None:
    a = np.asarray([x for x in v if math.isfinite(x)], float)
    return float(np.median(a)) if len(a) else None


class _Aux:
    """Ground truth, vehicle signals and CameraInfo read from the log before the frames."""

    def __init__(self, mlog: McapLog, prof: ReplayProfile) -> None:
        self.prof = prof
        topics = mlog.topics
        self.gt_topic = (
            prof.ground_truth_topic
            if prof.ground_truth_topic in topics
            else next((c.topic for c in mlog.channels.values() if c.schema_name == GT_SCHEMA), "")
        )
        self.info_topic = (
            prof.camera_info_topic
            if prof.camera_info_topic in topics
            else next((c.topic for c in mlog.channels.values() if c.schema_name == CAMERA_INFO_SCHEMA), "")
        )
        self.estimate_topic = next(
            (c.topic for c in mlog.channels.values() if c.schema_name == ESTIMATE_SCHEMA and c.count), ""
        )
        self.signals: dict[str, Signal] = {
            k: s
            for k, s in (
                ("speed", prof.speed),
                ("steering", prof.steering),
                ("gt_offset", prof.gt_offset),
                ("gt_curvature", prof.gt_curvature),
            )
            if s.topic and s.topic in topics
        }
        self.missing = [
            f"{k} {s.topic}"
            for k, s in (
                ("speed", prof.speed),
                ("steering", prof.steering),
                ("gt_offset", prof.gt_offset),
                ("gt_curvature", prof.gt_curvature),
            )
            if s.topic and s.topic not in topics
        ]
        self.series: dict[str, Series] = {}
        self.gt: list[tuple[int, LaneGroundTruth]] = []
        self.camera_info: dict[str, Any] | None = None
        self.fault: str | None = None
        self._read(mlog)

    def _read(self, mlog: McapLog) -> None:
        wanted = {s.topic for s in self.signals.values()} | {
            t for t in (self.gt_topic, self.info_topic, self.estimate_topic) if t
        }
        if not wanted:
            return
        decoders = {}
        for c in mlog.channels.values():
            if c.topic in wanted:
                try:
                    decoders[c.topic] = make_decoder(c)
                except BadInput as e:  # an unreadable side topic is reported, not fatal
                    self.missing.append(f"{c.topic} (unreadable: {e})")
                    wanted.discard(c.topic)
        if not wanted:
            return
        raw: dict[str, tuple[list[int], list[float]]] = {k: ([], []) for k in self.signals}
        if self.estimate_topic:
            raw["rec_offset"], raw["rec_curvature"] = ([], []), ([], [])
        try:
            for ch, t_ns, data in mlog.messages(wanted):
                try:
                    msg = decoders[ch.topic](data)
                except Exception:  # noqa: BLE001 - a corrupt side message is skipped, frames matter
                    continue
                if ch.topic == self.info_topic and self.camera_info is None:
                    self.camera_info = msg
                if ch.topic == self.gt_topic:
                    self.gt.append(
                        (
                            t_ns,
                            LaneGroundTruth(
                                s_m=msg["s_m"],
                                lane=msg["lane"],
                                offset_m=msg["offset_m"],
                                heading_rad=msg["heading_rad"],
                                curvature_1pm=msg["curvature_1pm"],
                                lane_width_m=msg["lane_width_m"],
                            ),
                        )
                    )
                if ch.topic == self.estimate_topic:
                    raw["rec_offset"][0].append(t_ns)
                    raw["rec_offset"][1].append(msg["offset_m"] if msg["offset_available"] else math.nan)
                    raw["rec_curvature"][0].append(t_ns)
                    raw["rec_curvature"][1].append(
                        msg["curvature_1pm"] if msg["curvature_available"] else math.nan
                    )
                for k, s in self.signals.items():
                    if ch.topic == s.topic:
                        raw[k][0].append(t_ns)
                        raw[k][1].append(s.read(msg))
        except LogFault as e:
            self.fault = str(e)
        for k, (ts, vs) in raw.items():
            order = np.argsort(np.asarray(ts, np.int64), kind="stable")
            topic = self.signals[k].topic if k in self.signals else self.estimate_topic
            self.series[k] = Series(topic, np.asarray(ts, np.int64)[order], np.asarray(vs, float)[order])
        self.gt.sort(key=lambda g: g[0])
        self._gt_t = np.asarray([g[0] for g in self.gt], np.int64)

    def ground_truth(self, t_ns: int) -> tuple[float, float, float, int | None, LaneGroundTruth | None]:
        """(Δ, ψ, κ, lane, record) matched to a frame at ``t_ns`` (NaN where there is none)."""
        tol = int(self.prof.gt_tolerance_s * 1e9)
        if len(self.gt):
            k = int(np.clip(np.searchsorted(self._gt_t, t_ns), 0, len(self.gt) - 1))
            best = min(
                (i for i in (k - 1, k) if 0 <= i < len(self.gt)), key=lambda i: abs(self._gt_t[i] - t_ns)
            )
            if abs(int(self._gt_t[best]) - t_ns) <= tol:
                g = self.gt[best][1]
                return g.offset_m, g.heading_rad, g.curvature_1pm, g.lane, g
        off = self.series["gt_offset"].at(t_ns, tol) if "gt_offset" in self.series else math.nan
        cur = self.series["gt_curvature"].at(t_ns, tol) if "gt_curvature" in self.series else math.nan
        return off, math.nan, cur, None, None

    @property
    def has_ground_truth(self) -> bool:
        return bool(self.gt) or any(
            k in self.series and len(self.series[k].t_ns) for k in ("gt_offset", "gt_curvature")
        )

    def ground_truth_source(self) -> str | None:
        if self.gt:
            return f"{self.gt_topic} ({GT_SCHEMA})"
        found = [self.series[k].topic for k in ("gt_offset", "gt_curvature") if k in self.series]
        return f"profile {self.prof.name}: {', '.join(found)}" if found else None


def _resolve_camera(
    camera: Camera | None, prof: ReplayProfile, mlog: McapLog, aux: _Aux, width: int, height: int
) -> tuple[Camera, str]:
    """Camera model for frames of ``width`` x ``height`` and where it came from."""
    base_mount = CameraMount()
    if camera is not None:
        cam, src = camera, "argument"
    elif prof.camera.width > 0:
        cam, src = prof.camera.camera(base_mount), f"profile {prof.name}"
    elif (md := camera_metadata(mlog)) is not None:
        cam, src = Camera.from_dict(md), "log metadata bulletdrive.camera"
        if prof.camera.has_mount:
            cam, src = (
                cam.with_mount(prof.camera.mount(cam.mount)),
                src + f" + mount from profile {prof.name}",
            )
    elif aux.camera_info is not None and int(aux.camera_info.get("width", 0)) > 0:
        ci = aux.camera_info
        K = np.asarray(ci["k"], float).reshape(3, 3)
        cam = Camera.from_intrinsics(
            K, int(ci["width"]), int(ci["height"]), mount=prof.camera.mount(base_mount)
        )
        src = f"CameraInfo {aux.info_topic}" + (
            f" + mount from profile {prof.name}" if prof.camera.has_mount else " + default mount"
        )
    else:
        cam = Camera(mount=prof.camera.mount(base_mount)).scaled(width, height)
        src = "default camera (no calibration in the log or profile)"
        log.warning("replay: no camera calibration found; assuming the default 60 deg vertical field of view")
    if (cam.width, cam.height) != (width, height):
        cam = cam.scaled(width, height)
        src += f" scaled to {width}x{height}"
    return cam, src


def _decode_frame(kind: str, msg: dict[str, Any]) -> np.ndarray:
    if kind == "compressed":
        return decode_compressed(bytes(msg["data"]), str(msg.get("format", "")))
    return decode_raw(
        bytes(msg["data"]),
        int(msg["width"]),
        int(msg["height"]),
        str(msg["encoding"]),
        int(msg.get("step", 0)),
        bool(msg.get("is_bigendian", 0)),
    )


def _choose_camera_channel(mlog: McapLog, topic: str | None, prof: ReplayProfile, where: str):
    topics = mlog.topics
    if topic:
        if topic not in topics:
            raise BadInput(f"{where} {topic}: no such topic in {mlog.path}; {mlog.contents()}")
        ch = topics[topic]
        if image_kind(ch) is None:
            raise BadInput(
                f"{where} {topic}: schema {ch.schema_name!r} is not an image (expected "
                f"sensor_msgs/msg/CompressedImage, sensor_msgs/msg/Image, foxglove.CompressedImage or "
                f"foxglove.RawImage); {mlog.contents()}"
            )
        return ch
    cands = [c for c in mlog.channels.values() if image_kind(c) is not None and c.count > 0]
    if not cands:
        raise BadInput(
            f"{mlog.path}: no camera image topic (expected a sensor_msgs/msg/CompressedImage, "
            f"sensor_msgs/msg/Image, foxglove.CompressedImage or foxglove.RawImage channel); "
            f"{mlog.contents()}"
        )
    return min(cands, key=lambda c: (-c.count, c.topic))


def run_replay(
    log: str | Path,
    model: str = "dsunet",
    camera_topic: str | None = None,
    profile: str | None = None,
    labels: str | Path | None = None,
    out: str | Path | None = None,
    controller: str | None = "mpc",
    runtime: str = "torch",
    camera: Camera | None = None,
    annotate: bool = True,
    progress: bool = True,
    perception_factory: Callable[[Camera], Any] | None = None,
    vehicle_params: VehicleParams | None = None,
    camera_height_m: float | None = None,
    camera_pitch_deg: float | None = None,
) -> dict[str, Any]:
    """Replay ``log`` through the perception of ``model``; returns the metrics dict (design §14 keys).

    ``perception_factory(camera)`` replaces ``make_perception(model, camera, runtime=runtime)`` (tests, custom
    pipelines). ``out``: folder for metrics.json, frames.csv and annotated.mcap (None: nothing written).
    ``controller``: a preset for ``make_controller`` compared with the logged steering (None: off).
    ``camera_height_m`` / ``camera_pitch_deg`` override the mount of whatever camera model was resolved.
    """
    if perception_factory is None and str(model) == "oracle":
        raise BadInput(
            "--model oracle: a log has no ground-truth lane masks to feed the oracle; use a CNN "
            "(dsunet, unet or a checkpoint)"
        )
    mlog = McapLog(log)
    if profile:
        prof = load_profile(profile)
    else:
        prof = match_profile(set(mlog.topics)) or ReplayProfile(name="")
    where = "--camera-topic" if camera_topic else f"profile {prof.name} camera_topic"
    cam_ch = _choose_camera_channel(mlog, camera_topic or prof.camera_topic or None, prof, where)
    kind = image_kind(cam_ch)
    decode = make_decoder(cam_ch)
    aux = _Aux(mlog, prof)
    label_frames = tl.load_labels(labels) if labels else None
    out_dir = Path(out) if out is not None else None

    rows: list[dict[str, Any]] = []
    estimates: list[PathEstimate] = []
    perception = None
    cam: Camera | None = None
    cam_src = ""
    recorder: McapRecorder | None = None
    ctrl, ctrl_note, prev_t = None, None, None
    fault: str | None = aux.fault
    skipped: list[str] = []
    tol_ns = int(prof.gt_tolerance_s * 1e9)
    wall0 = time.perf_counter()
    bar = tqdm(total=cam_ch.count or None, desc="replay", unit="frame", disable=not progress, leave=False)
    it = mlog.messages([cam_ch.topic])
    try:
        while True:
            t_read = time.perf_counter()
            try:
                _, t_ns, data = next(it)
            except StopIteration:
                break
            except LogFault as e:
                fault = str(e)
                break
            try:
                msg = decode(data)
                rgb = _decode_frame(kind, msg)
            except ImageDecodeError as e:
                if str(e).startswith("unsupported"):
                    fault = f"{cam_ch.topic}: {e}"
                    if not rows:
                        raise BadInput(f"{mlog.path}: {fault}; {mlog.contents()}") from None
                    break
                skipped.append(f"frame {len(rows) + len(skipped)}: {e}")
                continue
            except Exception as e:  # noqa: BLE001 - a corrupt payload skips that frame
                skipped.append(f"frame {len(rows) + len(skipped)}: {type(e).__name__}: {e}")
                continue
            t1 = time.perf_counter()
            if perception is None:
                cam, cam_src = _resolve_camera(camera, prof, mlog, aux, rgb.shape[1], rgb.shape[0])
                if camera_height_m is not None or camera_pitch_deg is not None:
                    mt = cam.mount
                    cam = cam.with_mount(
                        replace(
                            mt,
                            z_m=mt.z_m if camera_height_m is None else float(camera_height_m),
                            pitch_rad=mt.pitch_rad
                            if camera_pitch_deg is None
                            else math.radians(camera_pitch_deg),
                        )
                    )
                    cam_src += " + mount flags"
                perception = _make_perception(perception_factory, model, cam, runtime)
                if controller and aux.series.get("speed") is not None:
                    ctrl, ctrl_note = _make_controller(controller, vehicle_params or VehicleParams())
                if out_dir is not None and annotate:
                    recorder = McapRecorder(
                        out_dir / "annotated.mcap", cam, topics=ANNOTATED_TOPICS, jpeg_quality=85
                    )
                    recorder.write_camera_info(t_ns * 1e-9)
            elif (rgb.shape[1], rgb.shape[0]) != (cam.width, cam.height):
                skipped.append(
                    f"frame {len(rows) + len(skipped)}: size {rgb.shape[1]}x{rgb.shape[0]} differs "
                    f"from the first frame's {cam.width}x{cam.height}"
                )
                continue
            t_s = t_ns * 1e-9
            est = perception.process(rgb, t=t_s)
            t2 = time.perf_counter()
            gt_off, gt_psi, gt_k, gt_lane, gt_rec = aux.ground_truth(t_ns)
            speed = aux.series["speed"].at(t_ns, tol_ns) if "speed" in aux.series else math.nan
            steer = aux.series["steering"].at(t_ns, tol_ns) if "steering" in aux.series else math.nan
            steer_cmd = math.nan
            if ctrl is not None and est.valid and math.isfinite(speed):
                dt = 0.1 if prev_t is None else max(1e-3, t_s - prev_t)
                state = VehicleState(vx=speed, steer=steer if math.isfinite(steer) else 0.0, t=t_s)
                try:
                    steer_cmd = float(ctrl.update(state, est, dt)[0])
                except Exception as e:  # noqa: BLE001 - the comparison is optional; report and stop it
                    ctrl, ctrl_note = None, f"controller failed: {type(e).__name__}: {e}"
            prev_t = t_s
            if recorder is not None:
                recorder.write_image(t_s, draw_overlay(rgb, est, cam, gt_rec))
                recorder.write_estimate(t_s, est)
                if gt_rec is not None:
                    recorder.write_ground_truth(t_s, gt_rec)
            t3 = time.perf_counter()
            tm = est.timings_ms or {}
            rows.append(
                {
                    "index": len(rows),
                    "log_time_ns": t_ns,
                    "t_s": t_s,
                    "valid": bool(est.valid),
                    "reason": est.reason,
                    "offset_m": est.offset_m,
                    "offset_source": est.offset_source,
                    "offset_roi_m": est.offset_roi_m,
                    "offset_roi_px": est.offset_roi_px,
                    "offset_fit_m": est.offset_fit_m,
                    "heading_rad": est.heading_rad,
                    "curvature_1pm": est.curvature_1pm,
                    "curvature_raw_1pm": est.curvature_raw_1pm,
                    "lane_width_m": est.lane_width_m,
                    "offset_available": bool(est.offset_available),
                    "curvature_available": bool(est.curvature_available),
                    "gt_offset_m": gt_off,
                    "gt_heading_rad": gt_psi,
                    "gt_curvature_1pm": gt_k,
                    "gt_lane": gt_lane,
                    "speed_mps": speed,
                    "steer_rad": steer,
                    "steer_cmd_rad": steer_cmd,
                    "label_roi_px": math.nan,
                    "label_path_px": math.nan,
                    "rec_offset_m": aux.series["rec_offset"].nearest(t_ns, tol_ns)
                    if "rec_offset" in aux.series
                    else math.nan,
                    "rec_curvature_1pm": aux.series["rec_curvature"].nearest(t_ns, tol_ns)
                    if "rec_curvature" in aux.series
                    else math.nan,
                    "decode_ms": 1e3 * (t1 - t_read),
                    "cnn_ms": float(tm.get("cnn", math.nan)),
                    "pp_ms": float(tm.get("pp", math.nan)),
                    "perception_ms": 1e3 * (t2 - t1),
                    "write_ms": 1e3 * (t3 - t2),
                }
            )
            if label_frames:  # kept only for the label comparison (estimates carry point arrays)
                estimates.append(est)
            bar.update(1)
    except KeyboardInterrupt:
        fault = "interrupted"
        raise
    else:
        got = len(rows) + len(skipped)
        if fault is None and got < cam_ch.count:
            fault = (
                f"log is corrupt: only {got} of the {cam_ch.count} messages its index lists on "
                f"{cam_ch.topic} could be read"
            )
    finally:
        bar.close()
        wall = time.perf_counter() - wall0
        if rows or out_dir is None:
            label_summary = _apply_labels(label_frames, rows, estimates, cam) if label_frames else None
            metrics = _metrics(
                mlog,
                prof,
                model,
                cam_ch,
                cam_src,
                aux,
                rows,
                wall,
                fault,
                skipped,
                label_summary,
                ctrl_note,
                controller,
            )
            if recorder is not None:
                recorder.close()
            if out_dir is not None:
                _write_csv(out_dir / "frames.csv", rows)
                write_json(out_dir / "metrics.json", metrics)
        elif recorder is not None:
            recorder.abort()
    if fault and fault != "interrupted":
        if not rows:
            kept = "; no frame was processed before it"
        elif out_dir is not None:
            kept = (
                f"; the {len(rows)} frames before it were written to {out_dir} (metrics.json complete=false)"
            )
        else:
            kept = f"; {len(rows)} frames were processed before it"
        raise BadInput(f"{mlog.path}: {fault}{kept}; {mlog.contents()}")
    if not rows:
        raise BadInput(
            f"{mlog.path}: no decodable frame on {cam_ch.topic} ({'; '.join(skipped[:2]) or 'empty'});"
            f" {mlog.contents()}"
        )
    return metrics


def _make_perception(factory: Callable[[Camera], Any] | None, model: str, cam: Camera, runtime: str) -> Any:
    if factory is not None:
        return factory(cam)
    from bulletdrive.perception import make_perception

    return make_perception(model, cam, runtime=runtime)


def _make_controller(name: str, params: VehicleParams) -> tuple[Any, str | None]:
    try:
        from bulletdrive.control import make_controller
    except ImportError as e:
        return None, f"controller unavailable ({e})"
    ctrl = make_controller(name, params)
    ctrl.reset()
    return ctrl, None


def _apply_labels(
    label_frames: list[tl.LabelFrame],
    rows: list[dict[str, Any]],
    estimates: list[PathEstimate],
    cam: Camera | None,
) -> dict[str, Any]:
    matched, rule = tl.match_labels(label_frames, [r["log_time_ns"] for r in rows])
    errors = []
    for k, lb in sorted(matched.items()):
        roi, fit = tl.label_errors(estimates[k], lb, cam)
        rows[k]["label_roi_px"], rows[k]["label_path_px"] = roi, fit
        errors.append((roi, fit))
    out = tl.summarize(errors)
    out.update(
        label_matching=rule, labels=len(label_frames), labels_unmatched=len(label_frames) - len(matched)
    )
    return out


def _metrics(
    mlog: McapLog,
    prof: ReplayProfile,
    model: str,
    cam_ch,
    cam_src: str,
    aux: _Aux,
    rows: list[dict[str, Any]],
    wall: float,
    fault: str | None,
    skipped: list[str],
    label_summary: dict[str, Any] | None,
    ctrl_note: str | None,
    controller: str | None,
) -> dict[str, Any]:
    def col(k: str) -> list[float]:
        return [float(r[k]) if r[k] is not None else math.nan for r in rows]

    has_gt = aux.has_ground_truth
    est_off = [r["offset_m"] if r["offset_available"] else math.nan for r in rows]
    est_k = [r["curvature_1pm"] if r["curvature_available"] else math.nan for r in rows]
    cnn = [x for x in col("cnn_ms") if math.isfinite(x)]
    cnn_total = sum(cnn) if cnn else sum(col("perception_ms"))
    overhead = sum(col("decode_ms")) + sum(col("write_ms"))
    m: dict[str, Any] = {
        "model": model,
        "track": None,
        "log": str(mlog.path),
        "frames": len(rows),
        "complete": fault is None,
        "error": fault,
        "frames_skipped": len(skipped),
        "skipped": skipped[:10],
        "profile": prof.name or None,
        "camera_topic": cam_ch.topic,
        "camera_schema": cam_ch.schema_name,
        "camera_encoding": cam_ch.message_encoding,
        "camera_source": cam_src,
        "ground_truth": has_gt,
        "ground_truth_source": aux.ground_truth_source(),
        "ground_truth_note": None
        if has_gt
        else "no ground truth in this log: estimates, Avail and timing only",
        "mae_offset_m": _mae(est_off, col("gt_offset_m")) if has_gt else None,
        "mae_curvature_1pm": _mae(est_k, col("gt_curvature_1pm")) if has_gt else None,
        "mae_offset_roi_m": _mae(col("offset_roi_m"), col("gt_offset_m")) if has_gt else None,
        "mae_heading_rad": _mae(col("heading_rad"), col("gt_heading_rad")) if has_gt else None,
        "recorded_estimate_topic": aux.estimate_topic or None,
        "recorded_offset_diff_mae_m": _mae(est_off, col("rec_offset_m")) if aux.estimate_topic else None,
        "recorded_curvature_diff_mae_1pm": _mae(est_k, col("rec_curvature_1pm"))
        if aux.estimate_topic
        else None,
        "recorded_mae_offset_m": _mae(col("rec_offset_m"), col("gt_offset_m"))
        if aux.estimate_topic and has_gt
        else None,
        "recorded_mae_curvature_1pm": _mae(col("rec_curvature_1pm"), col("gt_curvature_1pm"))
        if aux.estimate_topic and has_gt
        else None,
        "avail_offset_pct": _pct([bool(r["offset_available"]) for r in rows]),
        "avail_curvature_pct": _pct([bool(r["curvature_available"]) for r in rows]),
        "avail_offset_roi_pct": _pct([math.isfinite(r["offset_roi_m"]) for r in rows]),
        "offset_source": next((r["offset_source"] for r in rows if r["offset_source"]), None),
        "offset_m_mean": _nanmean(est_off),
        "curvature_1pm_mean": _nanmean(est_k),
        "speed": {**aux.series["speed"].stats(), "unit": "m/s"} if "speed" in aux.series else None,
        "steering": {**aux.series["steering"].stats(), "unit": "rad (road wheel, positive left)"}
        if "steering" in aux.series
        else None,
        "vehicle_topics_missing": aux.missing,
        "controller": controller if controller else None,
        "steer_cmd_frames": int(np.isfinite(col("steer_cmd_rad")).sum()) if rows else 0,
        "steer_cmd_mae_rad": _mae(col("steer_cmd_rad"), col("steer_rad")),
        "controller_note": _controller_note(ctrl_note, controller, aux, rows),
        "replay_fps": len(rows) / wall if wall > 0 and rows else None,
        "wall_s": wall,
        "decode_ms_median": _median(col("decode_ms")),
        "cnn_ms_median": _median(col("cnn_ms")),
        "pp_ms_median": _median(col("pp_ms")),
        "perception_ms_median": _median(col("perception_ms")),
        "write_ms_median": _median(col("write_ms")),
        "overhead_pct_of_cnn": 100.0 * overhead / cnn_total if cnn_total > 0 else None,
    }
    if label_summary is not None:
        m.update(label_summary)
    return m


def _controller_note(
    note: str | None, controller: str | None, aux: _Aux, rows: list[dict[str, Any]]
) -> str | None:
    if note:
        return note
    if not controller:
        return "controller comparison off"
    if "steering" not in aux.series:
        return "no logged steering to compare with"
    if "speed" not in aux.series:
        return "no logged speed: the controller needs it"
    if not any(math.isfinite(r["steer_cmd_rad"]) for r in rows):
        return "no frame had a valid estimate and a logged speed to run the controller on"
    return None


def _nanmean(v: list[float]) -> float | None:
    a = np.asarray(v, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else None


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {
                k: (
                    ""
                    if isinstance(r[k], float) and not math.isfinite(r[k])
                    else (repr(r[k]) if isinstance(r[k], float) else ("" if r[k] is None else r[k]))
                )
                for k in CSV_COLUMNS
            }
        )
    atomic_write_text(path, buf.getvalue())
