"""Checking an HTML report in a real headless browser (Debian chromium + chromedriver via selenium): the page
opens from disk without console errors, every image renders, the video element has a duration; a screenshot
is kept. Shared by the drive and replay report tests (``pytestmark`` skips them without a browser)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run")

pytestmark = pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="no Chromium browser / chromedriver on this machine (CI installs the Debian packages chromium and "
    "chromium-driver in .ci/run); the HTML report test needs a real browser",
)


@pytest.fixture
def browser(tmp_path, monkeypatch):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    monkeypatch.setenv("SE_AVOID_STATS", "true")
    opts = Options()
    opts.binary_location = CHROMIUM
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    opts.add_argument("--window-size=1400,1800")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(DRIVER), options=opts)
    try:
        yield drv
    finally:
        drv.quit()


def check_page(drv, page: Path, screenshot: Path, expect_video: bool = True) -> dict:
    from selenium.webdriver.support.ui import WebDriverWait

    drv.get(page.resolve().as_uri())
    WebDriverWait(drv, 30).until(lambda d: d.execute_script("return document.readyState") == "complete")
    images = drv.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])")
    assert images and all(ok and w > 0 for _, ok, w in images), images
    duration = None
    if expect_video:
        WebDriverWait(drv, 30).until(lambda d: d.execute_script(
            "const v = document.querySelector('video'); return v !== null && (v.readyState >= 1 || v.error)"))
        err = drv.execute_script("const e = document.querySelector('video').error; return e && e.code")
        assert not err, f"the browser cannot play the video (MediaError {err})"
        duration = drv.execute_script("return document.querySelector('video').duration")
        assert duration and duration > 0
    logs = [e for e in drv.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert not logs, logs
    drv.save_screenshot(str(screenshot))
    assert screenshot.stat().st_size > 1000
    return {"images": images, "duration": duration}


