"""Replay profiles: per log source, which topics hold the camera, the vehicle signals and the ground truth,
and the camera calibration when the log does not carry it. One TOML each in the top-level ``replay/`` folder
(``bulletdrive.toml``, ``comma2k19.toml``); ``--profile NAME|PATH`` picks one, otherwise the first shipped
profile whose ``match_topics`` are all in the log is used. Unknown keys are errors (strict loading)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bulletdrive.config import from_dict, load_toml
from bulletdrive.errors import BadInput
from bulletdrive.resources import list_named, resolve_named, resource_dir
from bulletdrive.sim.camera import Camera, CameraMount


@dataclass(frozen=True)
class Signal:
    """A scalar read from a topic: ``value = scale * msg[field] + bias`` (``field`` dotted for nesting)."""

    topic: str = ""
    """Topic name; empty: the signal is not in the log."""
    field: str = "data"
    """Dotted path of the value inside the decoded message (``data``, ``twist.twist.linear.x``)."""
    scale: float = 1.0
    """Factor to SI units and bulletdrive's sign convention."""
    bias: float = 0.0
    """Added after scaling [SI]."""

    def read(self, msg: dict[str, Any]) -> float:
        v: Any = msg
        for part in self.field.split("."):
            if not isinstance(v, dict) or part not in v:
                raise BadInput(f"{self.topic}: message has no field {self.field!r} (fields: {sorted(msg)})")
            v = v[part]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise BadInput(f"{self.topic}: field {self.field!r} holds a {type(v).__name__}, not a number")
        return self.scale * float(v) + self.bias


@dataclass(frozen=True)
class ProfileCamera:
    """Calibration of the log's camera. ``width == 0`` means: take it from the log (CameraInfo or
    bulletdrive metadata). Intrinsics in pixels at ``width`` x ``height``; mount in the vehicle frame."""

    width: int = 0
    height: int = 0
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    mount_x_m: float = math.nan
    """Camera forward of the CG [m]; NaN: the bulletdrive default mount."""
    mount_y_m: float = math.nan
    mount_z_m: float = math.nan
    """Camera height above the ground [m]."""
    pitch_deg: float = math.nan
    """Pitch, positive looking down [deg]."""
    yaw_deg: float = math.nan
    roll_deg: float = math.nan

    def mount(self, base: CameraMount) -> CameraMount:
        def pick(v: float, d: float) -> float:
            return d if math.isnan(v) else v

        return CameraMount(
            x_m=pick(self.mount_x_m, base.x_m),
            y_m=pick(self.mount_y_m, base.y_m),
            z_m=pick(self.mount_z_m, base.z_m),
            pitch_rad=pick(math.radians(self.pitch_deg), base.pitch_rad),
            yaw_rad=pick(math.radians(self.yaw_deg), base.yaw_rad),
            roll_rad=pick(math.radians(self.roll_deg), base.roll_rad),
        )

    @property
    def has_mount(self) -> bool:
        return not all(
            math.isnan(v)
            for v in (
                self.mount_x_m,
                self.mount_y_m,
                self.mount_z_m,
                self.pitch_deg,
                self.yaw_deg,
                self.roll_deg,
            )
        )

    def camera(self, base_mount: CameraMount) -> Camera | None:
        if self.width <= 0:
            return None
        K = [[self.fx, 0.0, self.cx], [0.0, self.fy or self.fx, self.cy], [0.0, 0.0, 1.0]]
        return Camera.from_intrinsics(K, self.width, self.height, mount=self.mount(base_mount))


@dataclass(frozen=True)
class ReplayProfile:
    """Layout of one log source."""

    name: str = ""
    description: str = ""
    match_topics: tuple[str, ...] = ()
    """A log containing all these topics is of this source (automatic profile choice)."""
    camera_topic: str = ""
    """Camera topic; empty: found by schema."""
    camera_info_topic: str = ""
    """CameraInfo topic; empty: the first sensor_msgs/msg/CameraInfo channel, if any."""
    camera: ProfileCamera = field(default_factory=ProfileCamera)
    speed: Signal = field(default_factory=Signal)
    """Vehicle speed [m/s]."""
    steering: Signal = field(default_factory=Signal)
    """Road-wheel steering angle [rad], positive left (a steering-wheel angle needs 1/steering ratio)."""
    ground_truth_topic: str = ""
    """A bulletdrive_msgs/msg/LaneGroundTruth topic; empty: found by schema."""
    odometry_topic: str = ""
    """A nav_msgs/msg/Odometry topic whose poses (world frame) give the vehicle's motion between frames for the
    perception's line memory, as in a live drive; empty: found by schema."""
    gt_offset: Signal = field(default_factory=Signal)
    """Ground-truth lateral offset Δ [m] from another message type (when there is no LaneGroundTruth)."""
    gt_curvature: Signal = field(default_factory=Signal)
    """Ground-truth curvature κ [1/m] from another message type."""
    gt_tolerance_s: float = 0.05
    """Largest time difference between a frame and the ground-truth / vehicle sample matched to it [s]."""
    mask_below_px: int = 0
    """Rows from this one down (in ``camera.height`` pixels, else the image's) are blacked out before
    perception: the vehicle's own hood or dashboard. 0: no mask."""
    perception: dict[str, Any] = field(default_factory=dict)
    """Overrides of :class:`bulletdrive.perception.config.PerceptionConfig` for this source (e.g. RoI rows
    above the hood); strict keys."""


def load_profile(name_or_path: str) -> ReplayProfile:
    """A shipped profile by name (``replay/NAME.toml``) or a TOML file path."""
    p = resolve_named("replay", name_or_path, ".toml")
    if p is None or p.is_dir():
        raise BadInput(
            f"--profile: {name_or_path!r} is neither a file nor a shipped profile "
            f"(shipped: {', '.join(list_named('replay', '.toml')) or 'none'})"
        )
    data = load_toml(p)
    prof = from_dict(ReplayProfile, data, where=str(p))
    return prof if prof.name else ReplayProfile(**{**prof.__dict__, "name": Path(p).stem})


def shipped_profiles() -> list[ReplayProfile]:
    return [load_profile(str(resource_dir("replay") / f"{n}.toml")) for n in list_named("replay", ".toml")]


def match_profile(topics: set[str]) -> ReplayProfile | None:
    """The first shipped profile whose ``match_topics`` are all present in ``topics``."""
    for prof in shipped_profiles():
        if prof.match_topics and set(prof.match_topics) <= topics:
            return prof
    return None
