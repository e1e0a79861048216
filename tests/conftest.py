"""Shared fixtures. Real data lives in ../shared/data/real beside the checkout; tests that need it skip with
a clear reason when it is absent (a user's fresh clone has no ../shared)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Under pytest-xdist (the README's command runs ``-n 2``) each worker process gets one intra-op thread, set
# before torch/OpenVINO/OpenCV start their pools (they read these at import): two workers with two threads each
# would oversubscribe the 2 cores the suite is budgeted for. An explicit setting in the environment wins.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENCV_FOR_THREADS_NUM"):
        os.environ.setdefault(_var, "1")

# Property-based tests (tests/fuzz): a derandomised profile, so every run (and CI) tries the same examples;
# HYPOTHESIS_PROFILE=dev explores new random examples.
settings.register_profile("ci", derandomize=True, max_examples=40, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]
SHARED_REAL = Path(os.environ.get("BULLETDRIVE_SHARED", REPO.parent / "shared")) / "data" / "real"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """For ``--dist loadgroup`` (pytest-xdist): the tests of a module that share one of its module-scoped
    fixtures run on one worker, so the fixture (a collection, a drive, a training run) is built once, not once
    per worker; the tests that start the session's local Ray instance (``ray_local``) run on one worker, so only
    one Ray instance with its 2 CPUs is up. Other tests are spread over the workers one by one. A test that has
    its own ``xdist_group`` mark keeps it. Without xdist the marks are inert."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        group = None
        for name in info.names_closure:
            defs = info.name2fixturedefs.get(name) or ()
            if name == "ray_local":
                group = "ray_local"
                break
            if defs and defs[-1].scope == "module":
                group = item.module.__name__ if item.module is not None else item.nodeid.split("::")[0]
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Path to ../shared/data/real (skips the test when absent)."""
    if not SHARED_REAL.is_dir():
        pytest.skip(f"real data not found at {SHARED_REAL} (set BULLETDRIVE_SHARED or check out ../shared)")
    return SHARED_REAL


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture
def ray_local():
    """A local Ray instance with 2 CPUs (its start-up takes several seconds): started by the first test that
    asks for it and kept for the tests right after it that ask too (under xdist the Ray tests are one group,
    run one after the other on one worker), shut down after the last of them (pytest_runtest_teardown below)
    rather than left idling, with its half-dozen service processes, until the session ends."""
    import ray

    from bulletdrive.cluster import start_local_ray

    if not ray.is_initialized():
        start_local_ray(2, pythonpath=str(REPO))
    yield ray


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """Shut the local Ray instance down after the last of consecutive tests that use ``ray_local``."""
    if "ray_local" in getattr(item, "fixturenames", ()) and (
            nextitem is None or "ray_local" not in getattr(nextitem, "fixturenames", ())):
        import sys

        ray = sys.modules.get("ray")
        if ray is not None and ray.is_initialized():
            ray.shutdown()
