"""``bulletdrive bench``: structure and keys of the results (design §14), the CLI's outputs and its bad-input
errors. Timings are never asserted against thresholds (the machine is shared); only that they were measured
(finite, positive) and are consistent with each other (fps = 1000 / ms)."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from bulletdrive.bench import QUICK, SECTIONS, BenchPlan, format_table, run_bench
from bulletdrive.cli import main

# A plan small enough for a unit test: tiny network input, one runtime pair, few repetitions.
TINY = BenchPlan(render_n=1, renderers=("tiny",), sizes=((80, 60),), cnn_models=("dsunet", "unet"),
                 cnn_runtimes=(("torch-fused", "onnxruntime"), ("onnxruntime",)), cnn_min_iter=2,
                 cnn_max_iter=2, cnn_budget_s=0.0, cnn_input=(32, 64), collect_frames=2, collect_workers=1,
                 collect_tracks="train-1", pp_frames=2, pp_repeat=1, mpc_seconds=0.4, drive_distance_m=4.0,
                 drive_model="oracle", drive_agents=0)


def _positive(v: object) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


def test_cnn_and_mpc_sections_keys_and_consistency(tmp_path):
    r = run_bench(sections=("cnn", "mpc"), plan=TINY, out=tmp_path / "b", progress=False)
    assert r["errors"] == {}
    assert set(r["cnn_fps"]) == {"dsunet_torch_fused", "dsunet_onnxruntime", "unet_onnxruntime"}
    for k, fps in r["cnn_fps"].items():
        assert _positive(fps)
        assert fps == pytest.approx(1e3 / r["cnn_ms"][k])
        assert r["cnn_detail"][k]["runs"] == 2
        assert _positive(r["cnn_cpu_ms"][k])  # process CPU time of the call (all its threads)
    assert r["cnn_input"] == "32x64"
    assert r["cnn_params"] == {"dsunet": 6_013_121, "unet": 31_043_586}
    assert r["cnn_unet_to_dsunet_params"] == pytest.approx(31_043_586 / 6_013_121)
    assert r["cnn_dsunet_speedup_vs_unet"]["onnxruntime"] == pytest.approx(
        r["cnn_ms"]["unet_onnxruntime"] / r["cnn_ms"]["dsunet_onnxruntime"])
    assert set(r["cnn_weights"]) == {"dsunet", "unet"}
    assert all(w.startswith(("shipped", "freshly initialised")) for w in r["cnn_weights"].values())
    assert _positive(r["cnn_prepost_ms"]["preprocess_640x480"])
    assert _positive(r["mpc_ms_median"]) and r["mpc_detail"]["fallbacks"] == 0
    assert r["mpc_detail"]["solves"] == 20  # 0.4 s at 50 Hz
    # sections not run stay present with null values (stable keys)
    assert r["pp_ms_median"] is None and r["drive_realtime_factor"] is None and r["render_ms"] == {}
    assert r["collect_fps_realistic"] is None and r["drive_realtime_factor_realistic"] is None
    assert len(r["load_average_start"]) == 3 and len(r["load_average_end"]) == 3
    assert r["machine"]["cpu_count"] >= 1 and "gpu" in r["machine"]
    saved = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert saved["cnn_fps"] == pytest.approx(r["cnn_fps"])
    table = (tmp_path / "b" / "bench.txt").read_text()
    assert "cnn dsunet_onnxruntime" in table and "MPC solve" in table


def test_a_failing_runtime_is_reported_not_fatal():
    plan = replace(TINY, cnn_models=("dsunet",), cnn_runtimes=(("onnxruntime", "torch-bogus"),))
    r = run_bench(sections=("cnn",), plan=plan, progress=False)
    assert _positive(r["cnn_fps"]["dsunet_onnxruntime"])
    assert r["cnn_fps"]["dsunet_torch_bogus"] is None
    assert "torch-bogus" in r["cnn_errors"]["dsunet_torch_bogus"]
    assert "error in dsunet_torch_bogus" in format_table(r)


def test_cli_section_reports_user_time():
    r = run_bench(sections=("cli",), plan=replace(TINY, cli_runs=1), progress=False)
    assert r["errors"] == {}
    assert _positive(r["cli_help_user_s"]) and r["cli_detail"]["runs"] == 1
    assert _positive(r["cli_detail"]["python_startup_user_s"])
    assert "bulletdrive --help, user CPU" in format_table(r)


@pytest.mark.slow
def test_all_sections_give_every_design_key(tmp_path):
    r = run_bench(plan=TINY, out=tmp_path, progress=False)
    assert r["errors"] == {}
    assert r["sections"] == list(SECTIONS)
    for key in ("machine", "cli_help_user_s", "render_ms", "cnn_fps", "pp_ms_median", "mpc_ms_median", "drive_realtime_factor",
                "collect_fps", "load_average_start", "load_average_end"):
        assert r[key] is not None, key
    assert set(r["render_ms"]) == {"tiny_80x60"} and _positive(r["render_ms"]["tiny_80x60"])
    assert set(r["render_rgb_ms"]) == {"tiny_80x60"} and _positive(r["render_rgb_ms"]["tiny_80x60"])
    assert "render tiny_80x60, RGB only" in format_table(r)
    assert r["render_egl_shadow_pass"] is None  # no EGL render in this plan
    assert _positive(r["pp_ms_median"]) and r["pp_detail"]["frames"] == 2
    assert _positive(r["collect_fps"]) and r["collect_detail"]["frames"] == 2
    d = r["drive_detail"]
    assert _positive(r["drive_realtime_factor"])
    assert r["drive_realtime_factor"] == pytest.approx(d["sim_time_s"] / d["wall_time_s"])
    assert d["model"] == "oracle" and d["frames"] >= 1 and d["camera_hz"] == 10.0 and d["scene"] == "plain"
    # the realistic scene's collection and drive, same sections
    assert _positive(r["collect_fps_realistic"]) and r["collect_detail_realistic"]["scene"] == "realistic"
    assert r["collect_detail"]["scene"] == "plain"
    dr = r["drive_detail_realistic"]
    assert dr["scene"] == "realistic" and dr["frames"] >= 1
    assert r["drive_realtime_factor_realistic"] == pytest.approx(dr["sim_time_s"] / dr["wall_time_s"])
    table = format_table(r)
    assert table.count("same, realistic scene") == 2 and "n/a" not in table.split("drive real-time")[1]
    assert (tmp_path / "metrics.json").is_file()


def test_cli_json_to_file_and_stdout(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--sections", "mpc", "--json", str(out), "--quiet"]) == 0
    r = json.loads(out.read_text())
    assert _positive(r["mpc_ms_median"]) and r["quick"] is False
    assert capsys.readouterr().out == ""
    assert main(["bench", "--quick", "--sections", "mpc", "--json"]) == 0
    cap = capsys.readouterr()
    r = json.loads(cap.out)
    assert r["quick"] is True and r["mpc_detail"]["solves"] == round(QUICK.mpc_seconds / 0.02)
    assert "MPC solve" in cap.err  # the table goes to stderr when the JSON goes to stdout


@pytest.mark.parametrize("argv, message", [
    (["--sections", "cnn,warp"], "--sections: unknown warp"),
    (["--threads", "0"], "--threads"),
    (["--drive-runtime", "cuda-magic"], "--drive-runtime"),
])
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "b"
    assert main(["bench", "--out", str(out), "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_json_into_a_folder_is_bad_input(tmp_path, capsys):
    assert main(["bench", "--sections", "mpc", "--json", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
