"""The track specification: what a user asks the generator for (length, lanes, widths, curvature bound, paint).

A :class:`TrackSpec` is a frozen value; building one validates it and raises
:class:`~bulletdrive.errors.BadInput` (naming the field) for anything the generator cannot honour, such as
a minimum radius that cannot close a loop of the requested length.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from bulletdrive.errors import BadInput

MAX_LANES = 5
MAX_ELEVATION_M = 200.0
"""Largest peak-to-valley height of the hills [m]."""


@dataclass(frozen=True)
class TrackSpec:
    """Parameters of a procedurally generated track (SI units)."""

    seed: int = 0
    """Seed of the generator's random stream; same seed + same spec -> identical track."""
    length_m: float = 2000.0
    """Centerline length [m] (exact up to floating point)."""
    lanes: int = 3
    """Number of lanes across the road, 1-5."""
    lane_width_m: float = 3.5
    """Width of every lane [m]."""
    min_radius_m: float = 60.0
    """Smallest turn radius of the centerline [m]: |kappa| <= 1/min_radius_m everywhere."""
    closed: bool = True
    """A closed loop (True) or an open road from s=0 to s=length_m."""
    dash_m: float = 3.0
    """Length of one painted dash of a separator line [m]."""
    gap_m: float = 9.0
    """Gap between two dashes [m] (adjusted slightly so that a loop holds a whole number of periods)."""
    line_width_m: float = 0.15
    """Width of the painted lane lines [m]."""
    elevation_m: float = 0.0
    """Peak-to-valley height of the smooth hills along the track [m]; 0 = flat."""
    banking_rad: float = 0.0
    """Road roll at the tightest corner [rad] (banked into the turn, proportional to curvature); 0 = flat."""
    name: str = ""
    """Display name (presets use their folder name)."""
    max_radius_m: float = 0.0
    """Largest corner radius [m]; 0 picks a default of max(4 * min_radius_m, min_radius_m + 200)."""
    curviness: float = 0.6
    """Target fraction of the length spent in corners (clothoids + arcs), 0.2-0.9."""
    shoulder_m: float = 1.0
    """Paved shoulder beyond each edge line [m] (part of the road mesh, outside every lane)."""

    def __post_init__(self) -> None:
        self.validate()

    @property
    def road_half_width_m(self) -> float:
        """Distance from the centerline to each edge line [m]."""
        return 0.5 * self.lanes * self.lane_width_m

    @property
    def corner_radius_max_m(self) -> float:
        """Resolved largest corner radius [m]."""
        if self.max_radius_m > 0:
            return self.max_radius_m
        return max(4.0 * self.min_radius_m, self.min_radius_m + 200.0)

    def validate(self) -> None:
        """Raise :class:`BadInput` naming the first field that is out of range."""
        def need(ok: bool, field: str, what: str) -> None:
            if not ok:
                raise BadInput(f"track spec {field}: {what}")

        for f in ("length_m", "lane_width_m", "min_radius_m", "dash_m", "gap_m", "line_width_m",
                  "elevation_m", "banking_rad", "max_radius_m", "curviness", "shoulder_m"):
            v = getattr(self, f)
            need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), f,
                 f"expected a finite number, got {v!r}")
        need(isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0, "seed",
             f"expected a non-negative integer, got {self.seed!r}")
        need(isinstance(self.lanes, int) and not isinstance(self.lanes, bool) and 1 <= self.lanes <= MAX_LANES,
             "lanes", f"expected an integer from 1 to {MAX_LANES}, got {self.lanes!r}")
        need(self.lane_width_m > 0, "lane_width_m", f"expected a positive width, got {self.lane_width_m!r}")
        need(2.0 <= self.lane_width_m <= 6.0, "lane_width_m", f"expected 2-6 m, got {self.lane_width_m!r}")
        need(self.length_m > 0, "length_m", f"expected a positive length, got {self.length_m!r}")
        need(self.length_m <= 100_000, "length_m", f"expected at most 100 km, got {self.length_m!r}")
        need(self.min_radius_m > 0, "min_radius_m", f"expected a positive radius, got {self.min_radius_m!r}")
        need(self.shoulder_m >= 0, "shoulder_m", f"expected >= 0, got {self.shoulder_m!r}")
        edge = self.road_half_width_m + self.shoulder_m
        need(self.min_radius_m >= 2.0 * edge, "min_radius_m",
             f"expected >= {2.0 * edge:g} m (twice the road half width plus shoulder), got {self.min_radius_m:g}")
        need(self.max_radius_m == 0 or self.max_radius_m >= self.min_radius_m, "max_radius_m",
             f"expected 0 (auto) or >= min_radius_m ({self.min_radius_m:g}), got {self.max_radius_m:g}")
        if self.closed:
            need(self.length_m >= 2.0 * math.pi * self.min_radius_m * 1.05, "min_radius_m",
                 f"a closed loop with radius >= {self.min_radius_m:g} m needs length_m >= "
                 f"{2.0 * math.pi * self.min_radius_m * 1.05:.0f} m (2*pi*R plus transitions), got {self.length_m:g}")
        need(self.dash_m > 0, "dash_m", f"expected a positive length, got {self.dash_m!r}")
        need(self.gap_m > 0, "gap_m", f"expected a positive length, got {self.gap_m!r}")
        need(0 < self.line_width_m <= 0.25 * self.lane_width_m, "line_width_m",
             f"expected 0 < width <= lane_width/4, got {self.line_width_m!r}")
        need(0 <= self.elevation_m <= MAX_ELEVATION_M, "elevation_m",
             f"expected 0-{MAX_ELEVATION_M:g} m, got {self.elevation_m!r}")
        need(abs(self.banking_rad) <= 0.3, "banking_rad", f"expected |banking| <= 0.3 rad, got {self.banking_rad!r}")
        need(0.2 <= self.curviness <= 0.9, "curviness", f"expected 0.2-0.9, got {self.curviness!r}")
        need(isinstance(self.name, str), "name", f"expected a string, got {self.name!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every field (JSON-ready)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "spec") -> TrackSpec:
        """Build from a dict, strictly: unknown keys and wrong types raise BadInput naming ``where`` and the key;
        missing keys take their defaults (Track.from_json requires every key in a track.json)."""
        from bulletdrive.config import from_dict

        return from_dict(cls, data, where=where)

    def replace(self, **changes: Any) -> TrackSpec:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
