"""A recorded sim run replays to the same per-frame estimates as the live run (JPEG included), and replay's
error against the recorded ground truth matches the live run's own figure.

The frames are drawn through the camera model (a flat road with the ground-truth lane lines), the
perception is the real CNN-PP pipeline (:class:`bulletdrive.perception.pipeline.Perception`) with a cheap
brightness segmenter in place of the CNN: live on the raw frames, in replay on the decoded JPEGs."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from bulletdrive.perception.evaluate import frame_odometry
from bulletdrive.perception.memory import odometry_between
from bulletdrive.perception.pipeline import Perception
from bulletdrive.replay.record import McapRecorder
from bulletdrive.replay.replay import run_replay
from bulletdrive.sim.camera import Camera
from bulletdrive.types import VehicleState

from .conftest import ThresholdSegmenter


def _mae(est, gt) -> float:
    e, g = np.asarray(est, float), np.asarray(gt, float)
    ok = np.isfinite(e) & np.isfinite(g)
    return float(np.mean(np.abs(e[ok] - g[ok])))


@pytest.mark.parametrize("image_format", ["jpeg", "png"])
def test_recorded_run_replays_to_live_estimates(tmp_path, make_road, gt_sequence, image_format) -> None:
    cam = Camera()
    live = Perception(cam, ThresholdSegmenter(cam))
    gts = gt_sequence(16)
    live_off, live_k = [], []
    log = tmp_path / "run.mcap"
    with McapRecorder(log, cam, image_format=image_format, jpeg_quality=95) as rec:
        rec.write_camera_info(0.0)
        for i, g in enumerate(gts):
            t = 0.1 * i
            rgb = make_road(cam, g.offset_m, g.heading_rad, g.curvature_1pm, seed=i)
            # the motion of the logged poses below (2 m per frame), as replay reads it from /vehicle/odometry
            est = live.process(rgb, t=t, odometry=odometry_between(t - 0.1, 2.0 * (i - 1), 0, 0, t, 2.0 * i, 0, 0)
                               if i else None)
            live_off.append(est.offset_m if est.offset_available else math.nan)
            live_k.append(est.curvature_1pm if est.curvature_available else math.nan)
            rec.write_image(t, rgb)
            rec.write_ground_truth(t, g)
            rec.write_vehicle(t, 20.0, 0.0)
            rec.write_odometry(t, VehicleState(x=2.0 * i, vx=20.0, t=t))
            rec.write_estimate(t, est)
    assert np.isfinite(live_off).sum() >= 12  # the pipeline really measured something

    out = tmp_path / "replay"
    m = run_replay(
        log,
        out=out,
        controller=None,
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)),
    )
    assert m["profile"] == "bulletdrive" and m["camera_source"] == "log metadata bulletdrive.camera"
    assert m["frames"] == 16 and m["ground_truth"] and m["complete"]
    assert m["odometry_topic"] == "/vehicle/odometry" and m["odometry_frames"] == 15
    design_keys = {
        "model",
        "track",
        "frames",
        "mae_offset_m",
        "mae_curvature_1pm",
        "avail_offset_pct",
        "avail_curvature_pct",
        "mae_offset_roi_m",
        "avail_offset_roi_pct",
    }
    assert design_keys <= set(m) and all(m[k] is not None for k in design_keys - {"track"})
    with open(out / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    rep_off = [float(r["offset_m"]) if r["offset_available"] == "True" else math.nan for r in rows]
    rep_k = [float(r["curvature_1pm"]) if r["curvature_available"] == "True" else math.nan for r in rows]
    assert [float(r["gt_offset_m"]) for r in rows] == [g.offset_m for g in gts]
    assert np.array_equal(np.isfinite(rep_off), np.isfinite(live_off))
    assert _mae(rep_off, live_off) <= 0.01
    assert _mae(rep_k, live_k) <= 5e-4
    # replay's figure against the recorded ground truth = the live run's own dMAE-style figure
    assert m["mae_offset_m"] == pytest.approx(_mae(live_off, [g.offset_m for g in gts]), abs=0.01)
    assert m["mae_curvature_1pm"] == pytest.approx(_mae(live_k, [g.curvature_1pm for g in gts]), abs=5e-4)
    # the same comparison made by replay itself against the estimates the live run recorded in the log
    assert m["recorded_estimate_topic"] == "/perception/estimate"
    assert m["recorded_offset_diff_mae_m"] == pytest.approx(_mae(rep_off, live_off), abs=1e-12)
    assert m["recorded_curvature_diff_mae_1pm"] == pytest.approx(_mae(rep_k, live_k), abs=1e-12)
    assert m["recorded_mae_offset_m"] == pytest.approx(_mae(live_off, [g.offset_m for g in gts]), abs=1e-12)
    if image_format == "png":  # lossless: identical frames, identical estimates
        np.testing.assert_allclose(rep_off, live_off, atol=1e-9)

    # the annotated log carries one overlay and one estimate per frame, equal to the CSV
    with open(out / "annotated.mcap", "rb") as f:
        counts: dict[str, int] = {}
        from mcap_ros2.decoder import DecoderFactory

        est_off = []
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, d in reader.iter_decoded_messages(log_time_order=True):
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            if ch.topic == "/replay/estimate":
                est_off.append(d.offset_m)
    assert counts == {
        "/replay/camera_info": 1,
        "/replay/overlay/compressed": 16,
        "/replay/estimate": 16,
        "/replay/ground_truth": 16,
        "/replay/annotations": 16,
        "/replay/lines": 16,
        "/tf_static": 1,
        "/tf": 16,
    }
    np.testing.assert_allclose(
        est_off, [float(r["offset_m"]) if r["offset_m"] else math.nan for r in rows], equal_nan=True
    )


@pytest.mark.slow
def test_rendered_sim_dataset_recorded_and_replayed(tmp_path) -> None:
    """Frames rendered by the simulator (PyBullet TinyRenderer, `collect`) -> `record_dataset` (JPEG) ->
    replay: per-frame estimates match the live pipeline on the raw frames, and replay's error against the
    recorded ground truth matches the live figure."""
    from bulletdrive.data.collect import run_collect
    from bulletdrive.data.dataset import open_dataset

    data = run_collect(
        "highway",
        24,
        tmp_path / "ds",
        renderer="tiny",
        agents=0,
        progress=False,
        contact_sheet=False,
        frames_per_unit=24,
        frame_interval_s=0.1,
    )
    ds = open_dataset(data)
    live = Perception(ds.camera, ThresholdSegmenter(ds.camera))
    live_off, live_k = [], []
    for i in range(len(ds)):
        odo = frame_odometry(ds.frames[i - 1], ds.frames[i]) if i else None  # what replay gets from the logged poses
        est = live.process(ds.image(i), t=ds.frames[i]["t"], odometry=odo)
        live_off.append(est.offset_m if est.offset_available else math.nan)
        live_k.append(est.curvature_1pm if est.curvature_available else math.nan)
    log = tmp_path / "sim.mcap"
    from bulletdrive.cli import main

    assert main(["replay", "--record-dataset", str(data), "--out", str(log), "--quiet"]) == 0  # JPEG default
    m = run_replay(
        log,
        out=tmp_path / "rep",
        controller="mpc",
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)),
    )
    assert m["camera_source"] == "log metadata bulletdrive.camera" and m["ground_truth"]
    with open(tmp_path / "rep" / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    rep_off = [float(r["offset_m"]) if r["offset_available"] == "True" else math.nan for r in rows]
    rep_k = [float(r["curvature_1pm"]) if r["curvature_available"] == "True" else math.nan for r in rows]
    both = np.isfinite(live_off) & np.isfinite(rep_off)
    assert both.sum() >= 16 and (np.isfinite(live_off) != np.isfinite(rep_off)).sum() <= 2
    assert _mae(rep_off, live_off) <= 0.01 and _mae(rep_k, live_k) <= 5e-4
    gt_off = [f["offset_m"] for f in ds.frames]
    gt_k = [f["curvature_1pm"] for f in ds.frames]
    assert m["mae_offset_m"] == pytest.approx(_mae(live_off, gt_off), abs=0.01)
    assert m["mae_curvature_1pm"] == pytest.approx(_mae(live_k, gt_k), abs=5e-4)
    assert m["speed"]["count"] == 24 and m["steering"]["count"] == 24
    assert m["steer_cmd_frames"] >= 16 and m["steer_cmd_mae_rad"] is not None


@pytest.mark.slow
def test_drive_record_replays_with_the_drives_own_figures(tmp_path) -> None:
    """`run_drive(record=...)` -> replay: replay reads the drive's recorded estimates and ground truth and
    gets exactly the drive's own dMAE-style figures; it re-runs perception on every recorded frame and the
    MPC on every estimate, against the logged speed and steering."""
    from bulletdrive.drive import run_drive

    log = tmp_path / "drive.mcap"
    d = run_drive(
        model="oracle",
        track="highway",
        agents=0,
        distance_m=40,
        record=str(log),
        renderer="tiny",
        progress=False,
    )
    m = run_replay(
        log,
        out=tmp_path / "rep",
        progress=False,
        perception_factory=lambda c: Perception(c, ThresholdSegmenter(c)),
    )
    assert m["profile"] == "bulletdrive" and m["complete"] and m["frames"] == d["frames"]
    assert m["recorded_estimate_topic"] == "/perception/estimate"
    assert m["recorded_mae_offset_m"] == pytest.approx(d["mae_offset_m"], abs=1e-9)
    assert m["recorded_mae_curvature_1pm"] == pytest.approx(d["mae_curvature_1pm"], abs=1e-9)
    assert m["ground_truth"] and m["mae_offset_m"] is not None
    assert m["speed"]["mean"] == pytest.approx(d["mean_speed_kph"] / 3.6, rel=0.05)
    assert m["steer_cmd_frames"] >= d["frames"] // 2
