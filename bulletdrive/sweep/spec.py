"""Sweep specifications: a TOML file with a ``[drive]`` grid of closed-loop drives and/or an ``[eval]`` grid of
static CNN-PP evaluations, strictly validated (unknown keys, wrong types and impossible values are one-line
:class:`~bulletdrive.errors.BadInput` errors) and expanded into a fixed, ordered list of runs.

Every run is a plain dict of the parameters that determine its result; its id is readable and ends in a
digest of those parameters, so an unchanged run keeps its id (and its finished result) when the grid grows.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bulletdrive.config import from_dict, load_toml
from bulletdrive.errors import BadInput

#: Metrics summarised per cell when a spec names none (keys of ``run_drive`` / ``run_eval``).
DRIVE_METRICS = ("lateral_error_rms_m", "lateral_error_max_m", "mae_offset_m", "mae_curvature_1pm",
                 "avail_offset_pct", "completed", "lane_departures", "collisions", "realtime_factor")
EVAL_METRICS = ("mae_offset_m", "mae_curvature_1pm", "avail_offset_pct", "avail_curvature_pct",
                "mae_heading_rad")

#: The list-valued keys of ``[drive]`` whose product is its runs.
_DRIVE_AXES = ("tracks", "seeds", "models", "controllers", "agents", "camera_hz", "perception_latency_s", "scenes")

#: Ceiling on the number of runs one spec may expand to (a typo such as seeds 0..10^6 is refused at once).
MAX_RUNS = 100_000


@dataclass(frozen=True)
class DriveGrid:
    """Closed-loop drives: every combination of the list-valued keys (``bulletdrive drive`` parameters)."""

    tracks: tuple[str, ...] = ("track7",)
    seeds: tuple[int, ...] = (0,)
    models: tuple[str, ...] = ("dsunet",)
    controllers: tuple[str, ...] = ("mpc",)
    agents: tuple[int, ...] = (6,)
    """Scene option: agent cars."""
    camera_hz: tuple[float, ...] = (10.0,)
    """Scene option: camera and perception rate [Hz]."""
    perception_latency_s: tuple[float, ...] = (0.05,)
    """Scene option: image-to-controller latency [s]."""
    scenes: tuple[str, ...] = ("plain",)
    """Scene profiles (``drive --scene``: plain, realistic or a profile TOML)."""
    laps: float = 1.0
    """Laps per run (ignored when distance_m is set)."""
    distance_m: float | None = None
    """Distance per run along the centerline [m]."""
    renderer: str = "auto"
    runtime: str = "fast"
    """Segmenter runtime of the CNN models."""
    perception_config: str = ""
    """Perception TOML for every run ("" = the defaults)."""
    worst_by: str = "lateral_error_max_m"
    """Metric whose largest value marks a cell's worst run."""
    metrics: tuple[str, ...] = DRIVE_METRICS
    """Metrics summarised per cell (mean ± standard deviation over the cell's runs)."""

    def __post_init__(self) -> None:
        _nonempty(self, _DRIVE_AXES + ("metrics",))
        if any(a < 0 for a in self.agents):
            raise ValueError(f"agents: expected 0 or more, got {list(self.agents)}")
        for name in ("camera_hz",):
            if not all(math.isfinite(v) and v > 0 for v in getattr(self, name)):
                raise ValueError(f"{name}: expected positive numbers, got {list(getattr(self, name))}")
        if not all(math.isfinite(v) and v >= 0 for v in self.perception_latency_s):
            raise ValueError(f"perception_latency_s: expected numbers >= 0, got "
                           f"{list(self.perception_latency_s)}")
        if not (math.isfinite(self.laps) and self.laps > 0):
            raise ValueError(f"laps: expected a positive number, got {self.laps}")
        if self.distance_m is not None and not (math.isfinite(self.distance_m) and self.distance_m > 0):
            raise ValueError(f"distance_m: expected a positive number of metres, got {self.distance_m}")
        if self.renderer not in ("auto", "egl", "tiny"):
            raise ValueError(f"renderer: expected auto, egl or tiny, got {self.renderer!r}")


@dataclass(frozen=True)
class EvalGrid:
    """Static CNN-PP evaluations (``bulletdrive eval``): every model on every recorded dataset folder."""

    data: tuple[str, ...] = ()
    """Dataset folders (relative paths are taken from the spec file's folder)."""
    models: tuple[str, ...] = ("dsunet",)
    runtime: str = "torch"
    perception_config: str = ""
    limit: int = 0
    """Evaluate at most this many frames per dataset (0 = all)."""
    worst_by: str = "mae_offset_m"
    metrics: tuple[str, ...] = EVAL_METRICS

    def __post_init__(self) -> None:
        _nonempty(self, ("data", "models", "metrics"))
        if self.limit < 0:
            raise ValueError(f"limit: expected 0 (all frames) or more, got {self.limit}")


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file: its name, the grids it holds and the folder its relative paths start from."""

    name: str
    drive: DriveGrid | None
    eval: EvalGrid | None
    base: Path

    def runs(self) -> list[dict[str, Any]]:
        """The runs of the spec in a fixed order (drives first), each a dict with ``id`` and parameters."""
        runs: list[dict[str, Any]] = []
        g = self.drive
        if g is not None:
            for track, model, controller, agents, hz, lat, scene, seed in itertools.product(
                    g.tracks, g.models, g.controllers, g.agents, g.camera_hz, g.perception_latency_s, g.scenes,
                    g.seeds):
                run = {
                    "kind": "drive", "track": self._path_or_name(track), "model": self._path_or_name(model),
                    "controller": self._path_or_name(controller), "agents": int(agents),
                    "camera_hz": float(hz), "perception_latency_s": float(lat), "seed": int(seed),
                    "laps": float(g.laps), "distance_m": g.distance_m, "renderer": g.renderer,
                    "runtime": g.runtime, "perception_config": self._path_or_name(g.perception_config)}
                if scene != "plain":  # plain runs keep the ids (and finished results) they had before scenes
                    run["scene"] = self._path_or_name(scene)
                runs.append(_with_id(run))
        e = self.eval
        if e is not None:
            for data, model in itertools.product(e.data, e.models):
                runs.append(_with_id({
                    "kind": "eval", "data": str(self._resolve(data)), "model": self._path_or_name(model),
                    "runtime": e.runtime, "perception_config": self._path_or_name(e.perception_config),
                    "limit": int(e.limit)}))
        return runs

    def grid(self, kind: str) -> DriveGrid | EvalGrid:
        g = self.drive if kind == "drive" else self.eval
        assert g is not None
        return g

    def _resolve(self, p: str) -> Path:
        q = Path(p).expanduser()
        return q if q.is_absolute() else self.base / q

    def _path_or_name(self, v: str) -> str:
        """A preset name stays a name; something that looks like a file (has a suffix or a slash) is
        resolved against the spec's folder."""
        if not v or ("/" not in v and not Path(v).suffix):
            return v
        return str(self._resolve(v))


def cell_key(run: dict[str, Any]) -> tuple:
    """The parameters that make a run's cell: everything but its id and seed."""
    return tuple((k, json.dumps(v)) for k, v in sorted(run.items()) if k not in ("id", "seed"))


def _with_id(run: dict[str, Any]) -> dict[str, Any]:
    digest = hashlib.sha256(json.dumps(run, sort_keys=True).encode()).hexdigest()[:10]
    if run["kind"] == "drive":
        parts = ["drive", run["model"], run["track"], run["controller"], f"a{run['agents']}",
                 *([run["scene"]] if "scene" in run else []), f"s{run['seed']}"]
    else:
        parts = ["eval", run["model"], run["data"]]
    label = "-".join(re.sub(r"[^A-Za-z0-9_.]+", "_", Path(p).stem if "/" in p else p) for p in parts)
    return {"id": f"{label}-{digest}", **run}


def _nonempty(obj: Any, names: tuple[str, ...]) -> None:
    for n in names:
        if len(getattr(obj, n)) == 0:
            raise ValueError(f"{n}: expected a non-empty list")
        if len(set(getattr(obj, n))) != len(getattr(obj, n)):
            raise ValueError(f"{n}: holds the same value twice: {list(getattr(obj, n))}")


def parse_seeds(value: Any, where: str) -> Any:
    """``seeds = "0..19"`` (inclusive range) or a list of integers."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*", value)
        if not m or int(m.group(2)) < int(m.group(1)):
            raise BadInput(f"{where}: expected a list of integers or a range such as \"0..19\", got {value!r}")
        return list(range(int(m.group(1)), int(m.group(2)) + 1))
    return value


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (see docs/formats.md, "Sweep spec")."""
    p = Path(path)
    if p.is_dir():
        raise BadInput(f"{p}: is a folder, expected a sweep .toml file")
    data = load_toml(p)
    return spec_from_dict(data, str(p), p.resolve().parent)


def spec_from_dict(data: dict[str, Any], where: str = "sweep", base: Path | None = None) -> SweepSpec:
    data = dict(data)
    allowed = {"name", "drive", "eval"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise BadInput(f"{where}: unknown key {unknown[0]!r} (valid keys: {', '.join(sorted(allowed))})")
    name = data.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise BadInput(f"{where}:name: expected a non-empty string")
    grids: dict[str, Any] = {}
    for key, cls in (("drive", DriveGrid), ("eval", EvalGrid)):
        if key not in data:
            grids[key] = None
            continue
        section = data[key]
        if isinstance(section, dict) and "seeds" in section:
            section = {**section, "seeds": parse_seeds(section["seeds"], f"{where}:{key}.seeds")}
        grids[key] = from_dict(cls, section, f"{where}:{key}")
        known = set(DRIVE_METRICS if key == "drive" else EVAL_METRICS)
        g = grids[key]
        if g.worst_by not in known | set(g.metrics):
            raise BadInput(f"{where}:{key}.worst_by: {g.worst_by!r} is not among the metrics "
                           f"({', '.join(sorted(known | set(g.metrics)))})")
    if grids["drive"] is None and grids["eval"] is None:
        raise BadInput(f"{where}: holds neither a [drive] nor an [eval] table: nothing to run")
    spec = SweepSpec(name=name, drive=grids["drive"], eval=grids["eval"], base=base or Path.cwd())
    n = _count(spec)
    if n > MAX_RUNS:
        raise BadInput(f"{where}: expands to {n} runs, more than the {MAX_RUNS} a sweep may hold")
    return spec


def _count(spec: SweepSpec) -> int:
    n = 0
    if spec.drive is not None:
        g = spec.drive
        n += math.prod(len(getattr(g, name)) for name in _DRIVE_AXES)
    if spec.eval is not None:
        n += len(spec.eval.data) * len(spec.eval.models)
    return n
