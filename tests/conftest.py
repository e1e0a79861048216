"""Shared fixtures. Real data lives in ../shared/data/real beside the checkout; tests that need it skip with
a clear reason when it is absent (a user's fresh clone has no ../shared)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests (tests/fuzz): a derandomised profile, so every run (and CI) tries the same examples;
# HYPOTHESIS_PROFILE=dev explores new random examples.
settings.register_profile("ci", derandomize=True, max_examples=40, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]
SHARED_REAL = Path(os.environ.get("BULLETDRIVE_SHARED", REPO.parent / "shared")) / "data" / "real"


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Path to ../shared/data/real (skips the test when absent)."""
    if not SHARED_REAL.is_dir():
        pytest.skip(f"real data not found at {SHARED_REAL} (set BULLETDRIVE_SHARED or check out ../shared)")
    return SHARED_REAL


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance with 2 CPUs for the whole session (its start-up takes several seconds)."""
    import ray

    from bulletdrive.cluster import start_local_ray

    start_local_ray(2, pythonpath=str(REPO))
    yield ray
    ray.shutdown()
