"""``drive --report``: report.html (metrics, Fig. 4, trajectory, the command, the H.264 video by relative
link) opens from disk in headless Chromium without console errors; images render; the video has a duration."""

from __future__ import annotations

import pytest

from browser_check import browser, check_page, pytestmark  # noqa: F401 - fixture and skip marker


def test_drive_report_html_in_chromium(tmp_path, browser) -> None:
    from bulletdrive.drive.runner import run_drive

    out = tmp_path / "report"
    m = run_drive(model="oracle", agents=0, distance_m=15.0, report=out, video=tmp_path / "drive.mp4",
                  progress=False, command="bulletdrive drive --model oracle")
    page = out / "report.html"
    html = page.read_text()
    assert 'src="../drive.mp4"' in html and "bulletdrive drive --model oracle" in html
    got = check_page(browser, page, tmp_path / "drive_report.png")
    assert {src for src, _, _ in got["images"]} == {"fig4.png", "trajectory.png"}
    assert got["duration"] == pytest.approx(m["frames"] / 10.0, abs=0.15)
