"""Replay's report.html (metrics, label-free figures, Fig. 4, the command, overlay.mp4) opens from disk in
headless Chromium without console errors; images render; the video has a duration."""

from __future__ import annotations

import pytest

from browser_check import browser, check_page, pytestmark  # noqa: F401 - fixture and skip marker


def test_replay_report_html_in_chromium(tmp_path, browser, make_road, gt_sequence) -> None:
    from bulletdrive.replay.record import McapRecorder
    from bulletdrive.replay.replay import run_replay
    from bulletdrive.sim.camera import Camera
    from .conftest import FakePerception

    cam = Camera(width=160, height=120)
    with McapRecorder(tmp_path / "in.mcap", cam, image_format="png") as rec:
        for i, g in enumerate(gt_sequence(12)):
            rec.write_image(0.1 * i, make_road(cam, g.offset_m, g.heading_rad, g.curvature_1pm, seed=i))
            rec.write_ground_truth(0.1 * i, g)
    run_replay(tmp_path / "in.mcap", out=tmp_path / "out", perception_factory=FakePerception, controller=None,
               progress=False, command="bulletdrive replay in.mcap")
    out = tmp_path / "out"
    assert (out / "report.md").is_file() and (out / "overlay.mp4").is_file()
    html = (out / "report.html").read_text()
    assert "lane width median [m]" in html and 'src="overlay.mp4"' in html
    got = check_page(browser, out / "report.html", tmp_path / "replay_report.png")
    assert got["duration"] == pytest.approx(1.2, abs=0.15)
