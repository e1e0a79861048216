"""`bulletdrive eval` / `calibrate` end to end on a small synthetic recording written in the bulletdrive
dataset format (masks and images from the test rasteriser, exact ground truth)."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.cli import main
from bulletdrive.perception import load_perception_config
from bulletdrive.perception.evaluate import moving_average, run_calibrate, run_eval
from bulletdrive.sim.camera import Camera

from .lane_raster import render_lane_mask

N = 24
KEYS = ("model", "track", "frames", "mae_offset_m", "mae_curvature_1pm", "avail_offset_pct", "avail_curvature_pct",
        "mae_offset_roi_m", "avail_offset_roi_pct")


def _write_dataset(root: Path, camera: Camera) -> list[dict]:
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    (root / "lanes").mkdir()
    frames = []
    for k in range(N):
        offset = 0.6 * math.sin(k / 5.0)
        kappa = 1 / 250 if k < N // 2 else -1 / 400
        mask = render_lane_mask(camera, kappa, offset, 0.0, dashed=(True, False), dash_phase_m=(2.0 * k) % 12)
        rgb = np.full((camera.height, camera.width, 3), 70, np.uint8)
        rgb[mask > 0] = 230
        files = {"image": f"images/{k:06d}.png", "mask": f"masks/{k:06d}.png", "lanes": f"lanes/{k:06d}.png"}
        cv2.imwrite(str(root / files["image"]), rgb)
        cv2.imwrite(str(root / files["mask"]), mask * 255)
        cv2.imwrite(str(root / files["lanes"]), mask)
        frames.append({"id": k, "track": "synthetic", "unit": 0, "split": "test", "t": 0.1 * k, "offset_m": offset,
                       "heading_rad": 0.0, "curvature_1pm": kappa, "lane_width_m": 3.5, "files": files})
    (root / "frames.jsonl").write_text("".join(json.dumps(f) + "\n" for f in frames))
    (root / "dataset.json").write_text(json.dumps({"format": "bulletdrive-lanes", "version": 1,
                                                   "camera": camera.to_dict(), "frames": N}))
    return frames


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synthetic")
    _write_dataset(root, Camera())
    return root


def test_eval_oracle_writes_everything(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "ev"
    m = run_eval("oracle", dataset, out=out, panels=tmp_path / "panels", video=tmp_path / "v.mp4",
                 progress=False, print_table=False)
    for k in KEYS:
        assert k in m
    assert m["model"] == "oracle" and m["track"] == "synthetic" and m["frames"] == N
    assert m["mae_offset_m"] < 0.03 and m["avail_offset_pct"] == 100.0
    assert m["avail_curvature_pct"] == 100.0
    assert 0 < m["avail_offset_roi_pct"] <= 100.0
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["frames"] == N and saved["mae_offset_m"] == pytest.approx(m["mae_offset_m"])
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert len(rows) == N and float(rows[3]["gt_offset_m"]) == pytest.approx(0.6 * math.sin(0.6), abs=1e-5)
    raw = np.array([float(r["curvature_raw_1pm"]) - float(r["gt_curvature_1pm"]) for r in rows])
    kal = np.array([float(r["curvature_1pm"]) - float(r["gt_curvature_1pm"]) for r in rows])
    assert np.abs(raw).mean() < 5e-4  # each frame's measurement
    assert np.abs(kal[: N // 2]).mean() < 5e-4  # filtered, while κ is constant
    # After the κ step the filter (R/Q = 100: gain ~0.1 per frame) lags by ~10 frames, as the paper's does.
    assert abs(kal[N // 2]) > 3e-3 and abs(kal[-1]) < abs(kal[N // 2]) / 2
    assert m["mae_curvature_1pm"] == pytest.approx(np.abs(kal).mean(), rel=1e-3)
    assert (out / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert load_perception_config(out / "config.toml").alpha == 0.6
    pngs = sorted((tmp_path / "panels").glob("*.png"))
    assert len(pngs) == N and cv2.imread(str(pngs[0])).shape == (960, 1280, 3)
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == N
    assert not list(tmp_path.glob(".v.*"))  # the temporary video name is gone
    from bulletdrive.video import probe

    assert (probe(tmp_path / "v.mp4")["codec"], probe(tmp_path / "v.mp4")["pix_fmt"]) == ("h264", "yuv420p")
    html = (out / "report.html").read_text()  # one page: metrics, Fig. 4, the video by relative link
    assert 'src="fig4.png"' in html and 'src="../v.mp4"' in html and "dMAE Δ [cm]" in html


def test_eval_cli_json_and_bad_input(dataset: Path, tmp_path: Path, capsys) -> None:
    assert main(["eval", "--model", "oracle", "--data", str(dataset), "--out", str(tmp_path / "o"), "--json",
                 "--quiet", "--limit", "8"]) == 0
    captured = capsys.readouterr()
    m = json.loads(captured.out)
    assert m["frames"] == 8 and "sMAE" in captured.err
    assert main(["eval", "--model", "oracle", "--data", str(tmp_path / "missing"), "--quiet"]) == 2
    assert "missing" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("alfa = 1\n")
    assert main(["eval", "--model", "oracle", "--data", str(dataset), "--config", str(bad), "--quiet",
                 "--out", str(tmp_path / "never")]) == 2
    assert not (tmp_path / "never").exists()


def test_calibrate_fits_alpha_and_beta(dataset: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cal.toml"
    r = run_calibrate(dataset, out, progress=False)
    # Heading 0: the metric RoI estimate is the offset at the RoI plus the curvature term, so α ≈ 1; β ≈ 1.
    assert r["alpha"] == pytest.approx(1.0, abs=0.1) and r["beta"] == pytest.approx(1.0, abs=0.1)
    assert r["mae_offset_roi_m_after"] < r["mae_offset_roi_m_before"]
    cfg = load_perception_config(out)
    assert cfg.alpha == pytest.approx(r["alpha"]) and cfg.beta == pytest.approx(r["beta"])
    assert main(["calibrate", "--data", str(dataset), "--out", str(tmp_path / "c2.toml"), "--no-beta", "--json",
                 "--quiet"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["beta"] == 1.0 and load_perception_config(tmp_path / "c2.toml").beta == 1.0


def test_moving_average_ignores_nan() -> None:
    x = np.array([1.0, np.nan, 3.0, 5.0])
    np.testing.assert_allclose(moving_average(x, 3), [1.0, 2.0, 4.0, 4.0])
    assert np.isnan(moving_average(np.array([np.nan, np.nan]), 11)).all()


def test_eval_with_a_cnn_checkpoint(dataset: Path, tmp_path: Path) -> None:
    """The same command with a network: the CNN time is measured apart from PP (random weights here)."""
    torch = pytest.importorskip("torch")
    from bulletdrive.models.checkpoint import save_checkpoint
    from bulletdrive.models.registry import create_model

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "net.safetensors", create_model("dsunet").eval(), {"architecture": "dsunet"})
    m = run_eval(str(ckpt), dataset, out=tmp_path / "cnn", limit=3, progress=False, print_table=False)
    assert m["model"] == "net" and m["frames"] == 3 and m["runtime"] == "torch"
    assert m["cnn_ms_median"] > 0 and m["pp_ms_median"] > 0
    rows = list(csv.DictReader((tmp_path / "cnn" / "frames.csv").open()))
    assert len(rows) == 3 and all(float(r["cnn_ms"]) > 0 for r in rows)
