"""Regenerate the shipped track presets in assets/tracks/NAME/track.json (rerunnable, deterministic).

    python scripts/make_track_presets.py            # all presets
    python scripts/make_track_presets.py track7     # just some

Meshes are not stored: they are built from track.json on first use (bulletdrive.track.mesh.mesh_cache_dir).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from bulletdrive.track import TrackSpec, generate_track

ROOT = Path(__file__).resolve().parents[1] / "assets" / "tracks"

PRESETS: dict[str, TrackSpec] = {
    # training tracks: varied curvature, lane counts and widths (like TORCS tracks 1-6 in the paper)
    "train-1": TrackSpec(seed=101, length_m=2100.0, lanes=3, lane_width_m=3.6, min_radius_m=90.0,
                         max_radius_m=200.0, curviness=0.75),
    "train-2": TrackSpec(seed=102, length_m=1600.0, lanes=2, lane_width_m=3.4, min_radius_m=60.0,
                         max_radius_m=200.0, curviness=0.7),
    "train-3": TrackSpec(seed=103, length_m=2800.0, lanes=4, lane_width_m=3.75, min_radius_m=150.0,
                         max_radius_m=600.0, curviness=0.6),
    "train-4": TrackSpec(seed=104, length_m=2400.0, lanes=3, lane_width_m=3.3, min_radius_m=70.0,
                         max_radius_m=250.0, curviness=0.75),
    "train-5": TrackSpec(seed=105, length_m=3000.0, lanes=2, lane_width_m=3.9, min_radius_m=120.0,
                         max_radius_m=250.0, curviness=0.75),
    "train-6": TrackSpec(seed=106, length_m=1900.0, lanes=4, lane_width_m=3.5, min_radius_m=80.0,
                         max_radius_m=300.0, curviness=0.65),
    # highway-like training tracks (what real highway cameras see: many lanes, radii of 400 m and more)
    "train-7": TrackSpec(seed=107, length_m=6000.0, lanes=5, lane_width_m=3.7, min_radius_m=500.0,
                         max_radius_m=1500.0, curviness=0.7),
    "train-8": TrackSpec(seed=108, length_m=4500.0, lanes=4, lane_width_m=3.6, min_radius_m=400.0,
                         max_radius_m=1000.0, curviness=0.75),
    # the test track: 3 lanes, 3919 m like the paper's Track 7, curvature up to 1/60 m
    "track7": TrackSpec(seed=3, length_m=3919.0, lanes=3, lane_width_m=3.6, min_radius_m=60.0,
                        max_radius_m=150.0, curviness=0.8),
    # gentle: 4 lanes, radii >= 600 m
    "highway": TrackSpec(seed=8, length_m=7000.0, lanes=4, lane_width_m=3.75, min_radius_m=600.0,
                         max_radius_m=1000.0, curviness=0.8),
}


def main(names: list[str]) -> int:
    for name in names or list(PRESETS):
        if name not in PRESETS:
            print(f"unknown preset {name!r} (known: {', '.join(PRESETS)})", file=sys.stderr)
            return 2
        t0 = time.perf_counter()
        track = generate_track(PRESETS[name].replace(name=name))
        path = track.save(ROOT / name / "track.json")
        print(f"{name}: {track.length_m:.1f} m, {track.n_lanes} lanes x {track.lane_width_m} m, "
              f"max|kappa| {track.max_abs_curvature:.5f} 1/m, closure {track.closure_error_m():.2e} m, "
              f"{time.perf_counter() - t0:.2f} s -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
