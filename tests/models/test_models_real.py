"""Smoke test on real TuSimple frames (../shared/data/real/tusimple_0601): train a few steps, evaluate."""
from __future__ import annotations

import json

from bulletdrive.cli import main


def test_train_and_eval_on_tusimple(real_data, tmp_path, capsys):
    data = real_data / "tusimple_0601"
    out = tmp_path / "ts.safetensors"
    rc = main(["train", "--model", "dsunet", "--data", str(data), "--val", str(data), "--input", "32x64",
               "--crop-top", "0.3", "--max-steps", "2", "--batch", "2", "--precision", "fp32", "--out", str(out),
               "--threads", "1", "--quiet", "--json"])  # 1 thread: one core per xdist worker
    assert rc == 0, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 6 and summary["steps"] == 2 and summary["val_frames"] == 6
    rc = main(["eval-seg", "--model", str(out), "--data", str(data), "--out", str(tmp_path / "ev"), "--json",
               "--quiet"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["frames"] == 6 and res["resolution"] == [1280, 720]
    assert 0.0 <= res["accuracy"] <= 1.0 and res["tp"] + res["fn"] > 6 * 1000  # lane pixels were scored
