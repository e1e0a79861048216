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

import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bulletdrive.errors import BadInput, WorkFailed, one_line
from bulletdrive.io import PARTIAL_SUFFIX, check_output_path, partial_name, remove_stale, write_json
from bulletdrive.perception.memory import odometry_between
from bulletdrive.replay import labels as tl
from bulletdrive.replay.images import ImageDecodeError, decode_compressed, decode_raw
from bulletdrive.replay.metrics import line_residuals, replay_metrics, write_csv, write_report
from bulletdrive.replay.overlay import draw_overlay
from bulletdrive.replay.profile import ReplayProfile, load_profile, match_profile
from bulletdrive.replay.reader import (
    LogFault,
    McapLog,
    camera_metadata,
    image_kind,
    make_decoder,
)
from bulletdrive.replay.record import McapRecorder, Topics
from bulletdrive.replay.sidedata import SideData
from bulletdrive.replay.sources import open_log
from bulletdrive.sim.camera import Camera, CameraMount
from bulletdrive.types import PathEstimate, VehicleParams, VehicleState

logger = logging.getLogger(__name__)
ANNOTATED_TOPICS = Topics(
    image="/replay/overlay/compressed",
    camera_info="/replay/camera_info",
    annotations="/replay/annotations",
    estimate="/replay/estimate",
    estimate_lines="/replay/lines",
    ground_truth="/replay/ground_truth",
)


def _resolve_camera(
    camera: Camera | None, prof: ReplayProfile, mlog: McapLog, aux: SideData, width: int, height: int,
    height_m: float | None = None, pitch_deg: float | None = None,
) -> tuple[Camera, str]:
    """Camera model for frames of ``width`` x ``height`` and where it came from (mount overridden by
    ``height_m`` / ``pitch_deg`` where given). A camera that is degenerate (zero, negative or non-finite
    intrinsics, a malformed matrix) or that cannot see the ground is :class:`BadInput` naming its source."""
    where = ["the camera model"]
    try:
        cam, src = _camera_source(camera, prof, mlog, aux, width, height, where)
        where[0] = src
        if height_m is not None or pitch_deg is not None:
            mt = cam.mount
            cam = cam.with_mount(replace(
                mt,
                z_m=mt.z_m if height_m is None else float(height_m),
                pitch_rad=mt.pitch_rad if pitch_deg is None else math.radians(pitch_deg),
            ))
            src += " + mount flags"
            where[0] = src
        cam.check_ground_view()
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError,
            np.linalg.LinAlgError) as e:
        what = f"missing field {e}" if isinstance(e, KeyError) else one_line(e)
        raise BadInput(f"{mlog.path}: camera from {where[0]}: {what}") from None
    return cam, src


def _camera_source(
    camera: Camera | None, prof: ReplayProfile, mlog: McapLog, aux: SideData, width: int, height: int,
    where: list[str],
) -> tuple[Camera, str]:
    """(camera, source); ``where[0]`` names the source being read (for an error message)."""
    base_mount = CameraMount()
    if camera is not None:
        cam, src = camera, "argument"
    elif prof.camera.width > 0:
        src = where[0] = f"profile {prof.name}"
        cam = prof.camera.camera(base_mount)
    elif (md := camera_metadata(mlog)) is not None:
        src = where[0] = "log metadata bulletdrive.camera"
        cam = Camera.from_dict(md)
        if prof.camera.has_mount:
            cam, src = (
                cam.with_mount(prof.camera.mount(cam.mount)),
                src + f" + mount from profile {prof.name}",
            )
    elif aux.camera_info is not None and _int(aux.camera_info.get("width", 0)) > 0:
        from bulletdrive.cameras import camera_from_camera_info

        ci = aux.camera_info
        where[0] = f"CameraInfo {aux.info_topic}"
        K = np.asarray(ci["k"], float)
        if K.size != 9:
            raise ValueError(f"k: expected 9 numbers, got {K.size}")
        _int(ci["height"])
        cam = camera_from_camera_info(  # K and distortion (plumb_bob / rational_polynomial), validated
            ci, mount=prof.camera.mount(base_mount), where=f"{mlog.path}: camera from CameraInfo {aux.info_topic}: "
        )
        src = f"CameraInfo {aux.info_topic}" + (
            f" + mount from profile {prof.name}" if prof.camera.has_mount else " + default mount"
        )
    else:
        cam = Camera(mount=prof.camera.mount(base_mount)).scaled(width, height)
        src = "default camera (no calibration in the log or profile)"
        logger.warning(
            "replay: no camera calibration found; assuming the default 60 deg vertical field of view"
        )
    if (cam.width, cam.height) != (width, height):
        cam = cam.scaled(width, height)
        src += f" scaled to {width}x{height}"
    return cam, src


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"expected an integer, got {v!r}")
    return int(v)


def _decode_frame(kind: str, msg: dict[str, Any], video: Any = None) -> np.ndarray:
    if kind == "video":
        if str(msg.get("format", "")).lower() not in ("h264", "h265", "hevc", "av1", "vp9"):
            raise ImageDecodeError(f"unsupported CompressedVideo format {msg.get('format')!r}")
        try:
            rgb = video.decode(bytes(msg["data"]))
        except ValueError as e:
            raise ImageDecodeError(str(e)) from None
        if rgb is None:
            raise ImageDecodeError("no picture yet (the video waits for a keyframe)")
        return rgb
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
    runtime: str = "fast",
    camera: Camera | None = None,
    annotate: bool = True,
    progress: bool = True,
    perception_factory: Callable[[Camera], Any] | None = None,
    vehicle_params: VehicleParams | None = None,
    camera_height_m: float | None = None,
    camera_pitch_deg: float | None = None,
    odometry: bool = True,
    speed_mps: float | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Replay ``log`` (MCAP, ROS 1 .bag, ROS 2 bag folder or video file, :func:`open_log`) through the perception of ``model``; returns the metrics dict (design §14 keys).

    With ``odometry`` (default) and a nav_msgs/Odometry topic in the log, the vehicle's motion between frames
    (from the logged poses, as :func:`~bulletdrive.perception.memory.odometry_between` makes it in a live
    drive) feeds the perception's line memory, so a drive's recording replays through the same pipeline.

    ``perception_factory(camera)`` replaces ``make_perception(model, camera, runtime=runtime)`` (tests, custom
    pipelines). ``out``: folder for metrics.json, frames.csv and annotated.mcap (None: nothing written).
    ``controller``: a preset for ``make_controller`` compared with the logged steering (None: off).
    ``camera_height_m`` / ``camera_pitch_deg`` override the mount of whatever camera model was resolved.
    ``speed_mps`` (video files): a constant speed [m/s] standing in for odometry. With ``out`` and
    ``annotate`` the overlay frames also go to ``overlay.mp4`` (H.264); ``report.md`` / ``report.html``
    (metrics, label-free figures, Fig. 4, the video; ``command`` shown) and ``fig4.png`` are written.
    """
    out_dir = _checked_arguments(model, perception_factory, out, camera_height_m, camera_pitch_deg)
    mlog = open_log(log, speed_mps=speed_mps)
    if profile:
        prof = load_profile(profile)
    else:
        prof = match_profile(set(mlog.topics)) or ReplayProfile(name="")
    where = "--camera-topic" if camera_topic else f"profile {prof.name} camera_topic"
    cam_ch = _choose_camera_channel(mlog, camera_topic or prof.camera_topic or None, prof, where)
    replay = _Replay(
        mlog, prof, cam_ch, model=model, labels=labels, out_dir=out_dir, controller=controller,
        runtime=runtime, camera=camera, annotate=annotate, perception_factory=perception_factory,
        vehicle_params=vehicle_params, mount_override=(camera_height_m, camera_pitch_deg),
        odometry=odometry, command=command,
    )
    return replay.run(progress)


def _checked_arguments(
    model: str, perception_factory: Callable[[Camera], Any] | None, out: str | Path | None,
    camera_height_m: float | None, camera_pitch_deg: float | None,
) -> Path | None:
    """The output folder (None without ``out``), after rejecting what no log could make valid: the oracle
    model and mount overrides that are not finite, above 100 m or outside (-90, 90) deg
    (:class:`BadInput`)."""
    if perception_factory is None and str(model) == "oracle":
        raise BadInput(
            "--model oracle: a log has no ground-truth lane masks to feed the oracle; use a CNN "
            "(dsunet, unet or a checkpoint)"
        )
    out_dir = check_output_path(out, "--out") if out is not None else None
    for name, v in (("--camera-height-m", camera_height_m), ("--camera-pitch-deg", camera_pitch_deg)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise BadInput(f"{name}: expected a finite number, got {v!r}")
    if camera_height_m is not None and not 0 < camera_height_m <= 100:
        raise BadInput(
            f"--camera-height-m: expected a height above the ground up to 100 m, got {camera_height_m}"
        )
    if camera_pitch_deg is not None and not -90 < camera_pitch_deg < 90:
        raise BadInput(f"--camera-pitch-deg: expected a pitch in (-90, 90) deg, got {camera_pitch_deg}")
    return out_dir


class _Replay:
    """One replay of one camera channel: the per-frame loop (:meth:`run`), the state it carries from frame to
    frame (perception, controller, previous pose and time, recorder) and the outputs written at the end, whole
    or ``*.partial`` (:meth:`_finish`)."""

    def __init__(
        self, mlog: McapLog, prof: ReplayProfile, cam_ch: Any, *, model: str, labels: str | Path | None,
        out_dir: Path | None, controller: str | None, runtime: str, camera: Camera | None, annotate: bool,
        perception_factory: Callable[[Camera], Any] | None, vehicle_params: VehicleParams | None,
        mount_override: tuple[float | None, float | None], odometry: bool, command: str,
    ) -> None:
        self.mlog, self.prof, self.cam_ch = mlog, prof, cam_ch
        self.model, self.out_dir, self.controller, self.runtime = model, out_dir, controller, runtime
        self.camera, self.annotate, self.perception_factory = camera, annotate, perception_factory
        self.vehicle_params, self.mount_override = vehicle_params, mount_override
        self.odometry, self.command = odometry, command
        self.kind = image_kind(cam_ch)
        self.decode = make_decoder(cam_ch)
        self.video: Any = None
        if self.kind == "video":
            from bulletdrive.video import H264Decoder

            self.video = H264Decoder({"h265": "hevc"}.get(_video_format(mlog, cam_ch, self.decode), "h264"))
        self.aux = SideData(mlog, prof)
        self.label_frames = tl.load_labels(labels) if labels else None
        self.tol_ns = int(prof.gt_tolerance_s * 1e9)
        self.rows: list[dict[str, Any]] = []
        self.estimates: list[PathEstimate] = []
        self.skipped: list[str] = []
        self.fault: str | None = self.aux.fault
        self.error: BaseException | None = None
        self.metrics: dict[str, Any] = {}
        self.perception: Any = None
        self.cam: Camera | None = None
        self.cam_src = ""
        self.mask_row: int | None = None
        self.recorder: McapRecorder | None = None
        self.overlay_video: Any = None
        self.ctrl: Any = None
        self.ctrl_note: str | None = None
        self.prev_t: float | None = None
        self.prev_pose: tuple[float, tuple[float, float, float]] | None = None

    def run(self, progress: bool) -> dict[str, Any]:
        """Process every frame, write the outputs (also when a frame raised) and return the metrics; a fault
        in the log is :class:`WorkFailed` (frames before it kept) or :class:`BadInput` (none processed)."""
        wall0 = time.perf_counter()
        bar = tqdm(total=self.cam_ch.count or None, desc="replay", unit="frame", disable=not progress,
                   leave=False)
        try:
            self._loop(bar)
        except KeyboardInterrupt:
            self.fault = "interrupted"
            raise
        except Exception as e:  # noqa: BLE001 - recorded as why the outputs are incomplete, then re-raised
            self.error = e
            kind_of = "" if isinstance(e, BadInput) else "internal error "
            self.fault = f"{kind_of}at frame {self._seen()}: {type(e).__name__}: {one_line(e)}"
            raise
        else:
            got = self._seen()
            if self.fault is None and got < self.cam_ch.count:
                self.fault = (
                    f"log is corrupt: only {got} of the {self.cam_ch.count} messages its index lists on "
                    f"{self.cam_ch.topic} could be read"
                )
        finally:
            bar.close()
            self._finish(time.perf_counter() - wall0)
        self._raise_for_fault()
        return self.metrics

    def _seen(self) -> int:
        """Camera messages read so far (processed or skipped)."""
        return len(self.rows) + len(self.skipped)

    def _skip(self, why: str) -> None:
        self.skipped.append(f"frame {self._seen()}: {why}")

    def _loop(self, bar: Any) -> None:
        """Read, decode and process the camera messages in log-time order until the end or a fault."""
        it = self.mlog.messages([self.cam_ch.topic])
        while True:
            t_read = time.perf_counter()
            try:
                _, t_ns, data = next(it)
            except StopIteration:
                return
            except LogFault as e:
                self.fault = str(e)
                return
            try:
                rgb = _decode_frame(self.kind, self.decode(data), self.video)
            except ImageDecodeError as e:
                if str(e).startswith("unsupported"):
                    self.fault = f"{self.cam_ch.topic}: {e}"
                    if not self.rows:
                        raise BadInput(f"{self.mlog.path}: {self.fault}; {self.mlog.contents()}") from None
                    return
                self._skip(str(e))
                continue
            except Exception as e:  # noqa: BLE001 - a corrupt payload skips that frame
                self._skip(f"{type(e).__name__}: {e}")
                continue
            t1 = time.perf_counter()
            if self.perception is None:
                self._start(rgb, t_ns)
            elif (rgb.shape[1], rgb.shape[0]) != (self.cam.width, self.cam.height):
                self._skip(
                    f"size {rgb.shape[1]}x{rgb.shape[0]} differs "
                    f"from the first frame's {self.cam.width}x{self.cam.height}"
                )
                continue
            self._frame(t_ns, rgb, t_read, t1)
            bar.update(1)

    def _start(self, rgb: np.ndarray, t_ns: int) -> None:
        """On the first decoded frame: the camera model for its size, the perception, the hood mask, the
        controller (when the log has speed) and the recorders (with ``out`` and ``annotate``)."""
        cam, self.cam_src = _resolve_camera(self.camera, self.prof, self.mlog, self.aux, rgb.shape[1],
                                            rgb.shape[0], *self.mount_override)
        self.cam = cam
        self.perception = _make_perception(self.perception_factory, self.model, cam, self.runtime, self.prof)
        self.mask_row = _mask_rows(self.prof, cam.height)
        if self.controller and self.aux.series.get("speed") is not None:
            params = self.vehicle_params or VehicleParams()
            self.ctrl, self.ctrl_note = _make_controller(self.controller, params)
        if self.out_dir is not None and self.annotate:
            self.recorder = McapRecorder(
                self.out_dir / "annotated.mcap", cam, topics=ANNOTATED_TOPICS, jpeg_quality=85
            )
            self.recorder.write_camera_info(t_ns * 1e-9)
            self.overlay_video = _overlay_sink(self.out_dir, self.cam_ch)

    def _frame(self, t_ns: int, rgb: np.ndarray, t_read: float, t1: float) -> None:
        """Perceive one decoded frame (hood masked in place), compare, record and append its row."""
        t_s = t_ns * 1e-9
        if self.mask_row is not None:
            rgb[self.mask_row:] = 0
        odo, pose = self._odometry(t_ns, t_s)
        est = self.perception.process(rgb, t=t_s, odometry=odo)
        t2 = time.perf_counter()
        gt = self.aux.ground_truth(t_ns)
        series, tol_ns = self.aux.series, self.tol_ns
        speed = series["speed"].at(t_ns, tol_ns) if "speed" in series else math.nan
        steer = series["steering"].at(t_ns, tol_ns) if "steering" in series else math.nan
        steer_cmd = self._steer_command(est, speed, steer, t_s)
        if self.recorder is not None:
            self._record(t_s, rgb, est, pose, gt[4])
        t3 = time.perf_counter()
        tm = est.timings_ms or {}
        self.rows.append(
            {
                "index": len(self.rows),
                "log_time_ns": t_ns,
                "t_s": t_s,
                **est.summary(),
                "gt_offset_m": gt[0],
                "gt_heading_rad": gt[1],
                "gt_curvature_1pm": gt[2],
                "gt_lane": gt[3],
                "odometry": odo is not None,
                "speed_mps": speed,
                "steer_rad": steer,
                "steer_cmd_rad": steer_cmd,
                "label_roi_px": math.nan,
                "label_path_px": math.nan,
                "rec_offset_m": series["rec_offset"].nearest(t_ns, tol_ns)
                if "rec_offset" in series
                else math.nan,
                "rec_curvature_1pm": series["rec_curvature"].nearest(t_ns, tol_ns)
                if "rec_curvature" in series
                else math.nan,
                "decode_ms": 1e3 * (t1 - t_read),
                "cnn_ms": float(tm.get("cnn", math.nan)),
                "pp_ms": float(tm.get("pp", math.nan)),
                "perception_ms": 1e3 * (t2 - t1),
                "write_ms": 1e3 * (t3 - t2),
                "lines_observed": int(getattr(est, "lines_observed", 0)),
                **dict(zip(("fit_residual_left_m", "fit_residual_right_m"), line_residuals(est))),
            }
        )
        if self.label_frames:  # kept only for the label comparison (estimates carry point arrays)
            self.estimates.append(est)

    def _odometry(self, t_ns: int, t_s: float) -> tuple[Any, tuple[float, float, float] | None]:
        """(motion since the previous frame or None, the logged pose or None); None, None without odometry."""
        if not self.odometry:
            return None, None
        odo = None
        pose = self.aux.pose(t_ns)
        if pose is not None and self.prev_pose is not None:
            odo = odometry_between(self.prev_pose[0], *self.prev_pose[1], t_s, *pose)
        self.prev_pose = (t_s, pose) if pose is not None else None
        return odo, pose

    def _steer_command(self, est: PathEstimate, speed: float, steer: float, t_s: float) -> float:
        """The controller's steering [rad] for ``est`` at the logged speed (NaN when off, invalid or without
        speed); a controller that raises is stopped and noted."""
        steer_cmd = math.nan
        if self.ctrl is not None and est.valid and math.isfinite(speed):
            dt = 0.1 if self.prev_t is None else max(1e-3, t_s - self.prev_t)
            state = VehicleState(vx=speed, steer=steer if math.isfinite(steer) else 0.0, t=t_s)
            try:
                steer_cmd = float(self.ctrl.update(state, est, dt)[0])
            except Exception as e:  # noqa: BLE001 - the comparison is optional; report and stop it
                self.ctrl, self.ctrl_note = None, f"controller failed: {type(e).__name__}: {e}"
        self.prev_t = t_s
        return steer_cmd

    def _record(self, t_s: float, rgb: np.ndarray, est: PathEstimate, pose: Any, gt_rec: Any) -> None:
        """The annotated MCAP's tf, overlay image, estimate and ground truth, and the overlay video frame."""
        recorder = self.recorder
        if pose is not None:
            recorder.write_tf(t_s, *pose)
        overlay = draw_overlay(rgb, est, self.cam, gt_rec)
        recorder.write_image(t_s, overlay)
        if self.overlay_video is not None:
            self.overlay_video.write(overlay)
        recorder.write_estimate(t_s, est)
        if gt_rec is not None:
            recorder.write_ground_truth(t_s, gt_rec)

    def _finish(self, wall: float) -> None:
        """Metrics and outputs from the frames processed (``wall`` [s] the loop's time): written when there
        are rows, no ``out`` or a crash; otherwise the recorders are aborted (nothing half-written)."""
        crashed = self.error is not None and not isinstance(self.error, BadInput)
        recorder, overlay_video = self.recorder, self.overlay_video
        if not (self.rows or self.out_dir is None or crashed):
            if recorder is not None:
                recorder.abort()
            if overlay_video is not None:
                overlay_video.abort()
            return
        label_summary = None
        if self.label_frames:
            label_summary = _apply_labels(self.label_frames, self.rows, self.estimates, self.cam)
        self.metrics = replay_metrics(
            self.mlog, self.prof, self.model, self.cam_ch, self.cam_src, self.aux, self.rows, wall,
            self.fault, self.skipped, label_summary, self.ctrl_note, self.controller,
        )
        if self.out_dir is not None:
            _write_outputs(self.out_dir, self.metrics, self.rows, recorder, overlay_video, self.command)
            return
        if recorder is not None:
            recorder.close()
        if overlay_video is not None:
            overlay_video.abort() if overlay_video.frames == 0 else overlay_video.close()

    def _raise_for_fault(self) -> None:
        """A fault in the log is :class:`WorkFailed` naming what was kept (:class:`BadInput` when no frame was
        processed); a log without a decodable frame is :class:`BadInput`."""
        mlog, rows = self.mlog, self.rows
        if self.fault and self.fault != "interrupted":
            if not rows:
                raise BadInput(
                    f"{mlog.path}: {self.fault}; no frame was processed before it; {mlog.contents()}"
                )
            if self.out_dir is not None:
                kept = (
                    f"; the {len(rows)} frames before it were written to {self.out_dir} (metrics.json "
                    f"complete=false, frames.csv{PARTIAL_SUFFIX})"
                )
            else:
                kept = f"; {len(rows)} frames were processed before it"
            raise WorkFailed(f"{mlog.path}: {self.fault}{kept}; {mlog.contents()}")
        if not rows:
            raise BadInput(
                f"{mlog.path}: no decodable frame on {self.cam_ch.topic} "
                f"({'; '.join(self.skipped[:2]) or 'empty'}); {mlog.contents()}"
            )


def _write_outputs(out_dir: Path, metrics: dict[str, Any], rows: list[dict[str, Any]],
                   recorder: McapRecorder | None, overlay_video: Any, command: str) -> None:
    """frames.csv, annotated.mcap, overlay.mp4, the report (fig4.png, report.md, report.html) and, last,
    metrics.json. When the metrics say ``complete: false`` the data files are named ``*.partial``, no report is
    written, and whole-looking files an earlier run left are removed (and vice versa)."""
    names = [out_dir / "frames.csv", out_dir / "annotated.mcap", out_dir / "overlay.mp4"]
    complete = bool(metrics.get("complete"))
    final = {p.name: (p if complete else partial_name(p)) for p in names}
    if recorder is not None:
        recorder.path = final["annotated.mcap"]  # close() renames its temporary file to .path
        recorder.close()
    video_path = None
    if overlay_video is not None:
        if overlay_video.frames == 0:
            overlay_video.abort()
        else:
            video_path = overlay_video.close(final["overlay.mp4"])
    write_csv(final["frames.csv"], rows)
    remove_stale([partial_name(p) if complete else p for p in names])
    if complete:
        write_report(out_dir, metrics, rows, command, video_path)
    else:
        remove_stale([out_dir / n for n in REPORT_FILES])
    write_json(out_dir / "metrics.json", metrics)


REPORT_FILES = ("fig4.png", "report.md", "report.html")
"""The report files of a complete replay (not written for an incomplete one)."""


def _overlay_sink(out_dir: Path, ch: Any) -> Any:
    """H.264 writer of the overlay frames at the camera topic's mean frame rate (10 Hz if unknown)."""
    from bulletdrive.video import VideoSink

    fps = 10.0
    if ch.count > 1 and ch.start_ns is not None and ch.end_ns is not None and ch.end_ns > ch.start_ns:
        fps = min(120.0, max(1.0, (ch.count - 1) / ((ch.end_ns - ch.start_ns) * 1e-9)))
    return VideoSink(out_dir / "overlay.mp4", fps=fps, flag="replay overlay")


def _video_format(mlog: Any, ch: Any, decode: Callable[[bytes], dict[str, Any]]) -> str:
    """The ``format`` of the first CompressedVideo message of ``ch`` ("h264" when unreadable)."""
    try:
        for _, _, data in mlog.messages([ch.topic]):
            return str(decode(data).get("format", "h264")).lower()
    except Exception:  # noqa: BLE001 - the frame loop reports a damaged log
        pass
    return "h264"


def _make_perception(
    factory: Callable[[Camera], Any] | None, model: str, cam: Camera, runtime: str, prof: ReplayProfile
) -> Any:
    if factory is not None:
        return factory(cam)
    from bulletdrive.perception import make_perception

    config = None
    if prof.perception:
        from bulletdrive.config import from_dict
        from bulletdrive.perception.config import PerceptionConfig

        config = from_dict(PerceptionConfig, prof.perception, where=f"profile {prof.name} [perception]")
    return make_perception(model, cam, config=config, runtime=runtime)


def _mask_rows(prof: ReplayProfile, height: int) -> int | None:
    """First blacked-out row for images ``height`` tall (the profile's hood mask), or None."""
    if prof.mask_below_px <= 0:
        return None
    ref = prof.camera.height if prof.camera.height > 0 else height
    return max(0, min(height, int(round(prof.mask_below_px * height / ref))))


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
