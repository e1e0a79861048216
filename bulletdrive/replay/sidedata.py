"""Side data of a log matched to its camera frames: ground truth (bulletdrive's LaneGroundTruth topic or a
profile mapping), vehicle signals (speed, steering), recorded estimates (a PathEstimate topic, e.g. a drive's
own) and the first CameraInfo. Read once, before the frames, into time series."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletdrive.errors import BadInput, one_line
from bulletdrive.replay.profile import ReplayProfile, Signal
from bulletdrive.replay.reader import LogFault, McapLog, make_decoder
from bulletdrive.types import LaneGroundTruth

GT_SCHEMA = "bulletdrive_msgs/msg/LaneGroundTruth"
ESTIMATE_SCHEMA = "bulletdrive_msgs/msg/PathEstimate"
CAMERA_INFO_SCHEMA = "sensor_msgs/msg/CameraInfo"
ODOMETRY_SCHEMA = "nav_msgs/msg/Odometry"


def _num(v: Any) -> float:
    """A numeric field as float; TypeError for anything else (a string, a record, a bool)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise TypeError(f"expected a number, got {type(v).__name__} {v!r:.40}")
    return float(v)


def _expected(topic: str, aux: "SideData") -> str:
    if topic == aux.gt_topic:
        return GT_SCHEMA
    if topic == aux.odometry_topic:
        return ODOMETRY_SCHEMA
    if topic == aux.estimate_topic:
        return ESTIMATE_SCHEMA
    if topic == aux.info_topic:
        return CAMERA_INFO_SCHEMA
    fields = [f"{k}: {s.field}" for k, s in aux.signals.items() if s.topic == topic]
    return "the profile's signal (" + ", ".join(fields) + ")" if fields else "its schema"


@dataclass
class Series:
    """A scalar signal of the log: sorted times [ns] and values [SI]."""

    topic: str
    t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def at(self, t_ns: int, tol_ns: int) -> float:
        """Linear interpolation at ``t_ns`` inside the data; nearest sample within ``tol_ns`` at the ends."""
        if not len(self.t_ns):
            return math.nan
        k = int(np.searchsorted(self.t_ns, t_ns))
        if 0 < k < len(self.t_ns) and self.t_ns[k] - self.t_ns[k - 1] <= 2 * tol_ns:
            t0, t1 = self.t_ns[k - 1], self.t_ns[k]
            w = 0.0 if t1 == t0 else (t_ns - t0) / (t1 - t0)
            return float(self.values[k - 1] * (1 - w) + self.values[k] * w)
        j = min(max(k, 0), len(self.t_ns) - 1)
        cand = [i for i in (j - 1, j) if 0 <= i < len(self.t_ns)]
        i = min(cand, key=lambda i: abs(int(self.t_ns[i]) - t_ns))
        return float(self.values[i]) if abs(int(self.t_ns[i]) - t_ns) <= tol_ns else math.nan

    def nearest(self, t_ns: int, tol_ns: int) -> float:
        """The sample nearest to ``t_ns`` if within ``tol_ns`` (no interpolation), else NaN."""
        if not len(self.t_ns):
            return math.nan
        k = int(np.clip(np.searchsorted(self.t_ns, t_ns), 0, len(self.t_ns) - 1))
        i = min(
            (j for j in (k - 1, k) if 0 <= j < len(self.t_ns)), key=lambda j: abs(int(self.t_ns[j]) - t_ns)
        )
        return float(self.values[i]) if abs(int(self.t_ns[i]) - t_ns) <= tol_ns else math.nan

    def stats(self) -> dict[str, Any]:
        v = self.values
        return {
            "topic": self.topic,
            "count": len(v),
            "mean": float(np.mean(v)) if len(v) else None,
            "min": float(np.min(v)) if len(v) else None,
            "max": float(np.max(v)) if len(v) else None,
            "start_ns": int(self.t_ns[0]) if len(v) else None,
            "end_ns": int(self.t_ns[-1]) if len(v) else None,
        }


class SideData:
    """Ground truth, vehicle signals and CameraInfo read from the log before the frames."""

    def __init__(self, mlog: McapLog, prof: ReplayProfile) -> None:
        self.prof = prof
        topics = mlog.topics
        self.gt_topic = (
            prof.ground_truth_topic
            if prof.ground_truth_topic in topics
            else next((c.topic for c in mlog.channels.values() if c.schema_name == GT_SCHEMA), "")
        )
        self.info_topic = (
            prof.camera_info_topic
            if prof.camera_info_topic in topics
            else next((c.topic for c in mlog.channels.values() if c.schema_name == CAMERA_INFO_SCHEMA), "")
        )
        self.odometry_topic = (
            prof.odometry_topic
            if prof.odometry_topic in topics
            else next((c.topic for c in mlog.channels.values() if c.schema_name == ODOMETRY_SCHEMA and c.count), "")
        )
        self.estimate_topic = next(
            (c.topic for c in mlog.channels.values() if c.schema_name == ESTIMATE_SCHEMA and c.count), ""
        )
        self.signals: dict[str, Signal] = {
            k: s
            for k, s in (
                ("speed", prof.speed),
                ("steering", prof.steering),
                ("gt_offset", prof.gt_offset),
                ("gt_curvature", prof.gt_curvature),
            )
            if s.topic and s.topic in topics
        }
        # topics that look like vehicle signals but are not mapped (a profile can map them)
        self.candidates = {
            key: sorted(
                c.topic
                for c in mlog.channels.values()
                if any(w in c.topic.lower() for w in words)
                and c.topic not in (prof.speed.topic, prof.steering.topic)
            )
            for key, words, sig in (
                ("speed", ("speed", "velocity"), prof.speed),
                ("steering", ("steer",), prof.steering),
            )
            if not sig.topic
        }
        self.missing = [
            f"{k} {s.topic}"
            for k, s in (
                ("speed", prof.speed),
                ("steering", prof.steering),
                ("gt_offset", prof.gt_offset),
                ("gt_curvature", prof.gt_curvature),
            )
            if s.topic and s.topic not in topics
        ]
        self.series: dict[str, Series] = {}
        self.gt: list[tuple[int, LaneGroundTruth]] = []
        self.camera_info: dict[str, Any] | None = None
        self._pose_t, self._pose = np.zeros(0, np.int64), np.zeros((0, 3))
        self.fault: str | None = None
        self._read(mlog)

    def _read(self, mlog: McapLog) -> None:
        wanted = {s.topic for s in self.signals.values()} | {
            t for t in (self.gt_topic, self.info_topic, self.estimate_topic, self.odometry_topic) if t
        }
        if not wanted:
            return
        decoders = {}
        for c in mlog.channels.values():
            if c.topic in wanted:
                try:
                    decoders[c.topic] = make_decoder(c)
                except BadInput as e:  # an unreadable side topic is reported, not fatal
                    self.missing.append(f"{c.topic} (unreadable: {e})")
                    wanted.discard(c.topic)
        if not wanted:
            return
        raw: dict[str, tuple[list[int], list[float]]] = {k: ([], []) for k in self.signals}
        poses: list[tuple[int, float, float, float]] = []
        if self.estimate_topic:
            raw["rec_offset"], raw["rec_curvature"] = ([], []), ([], [])
        try:
            for ch, t_ns, data in mlog.messages(wanted):
                try:
                    msg = decoders[ch.topic](data)
                except Exception:  # noqa: BLE001 - a corrupt side message is skipped, frames matter
                    continue
                try:
                    self._take(ch.topic, t_ns, msg, raw, poses)
                except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as e:
                    what = f"message has no field {e}" if isinstance(e, KeyError) else one_line(e)
                    raise BadInput(
                        f"{mlog.path}: topic {ch.topic} ({ch.schema_name or '-'}): {what}; expected the fields "
                        f"of {_expected(ch.topic, self)}"
                    ) from None
        except LogFault as e:
            self.fault = str(e)
        for k, (ts, vs) in raw.items():
            order = np.argsort(np.asarray(ts, np.int64), kind="stable")
            topic = self.signals[k].topic if k in self.signals else self.estimate_topic
            self.series[k] = Series(topic, np.asarray(ts, np.int64)[order], np.asarray(vs, float)[order])
        poses.sort(key=lambda p: p[0])
        self._pose_t = np.asarray([p[0] for p in poses], np.int64)
        self._pose = np.asarray([p[1:] for p in poses], float).reshape(-1, 3)
        if len(poses):
            self._pose[:, 2] = np.unwrap(self._pose[:, 2])
        self.gt.sort(key=lambda g: g[0])
        self._gt_t = np.asarray([g[0] for g in self.gt], np.int64)

    def _take(self, topic: str, t_ns: int, msg: dict[str, Any], raw: dict[str, tuple[list[int], list[float]]],
              poses: list[tuple[int, float, float, float]]) -> None:
        """File one decoded side message (KeyError/TypeError/ValueError where its fields are not the schema's)."""
        if not isinstance(msg, dict):
            raise TypeError(f"decoded message is a {type(msg).__name__}, not a record")
        if topic == self.info_topic and self.camera_info is None:
            self.camera_info = msg
        if topic == self.gt_topic:
            self.gt.append(
                (
                    t_ns,
                    LaneGroundTruth(
                        s_m=_num(msg["s_m"]),
                        lane=int(msg["lane"]),
                        offset_m=_num(msg["offset_m"]),
                        heading_rad=_num(msg["heading_rad"]),
                        curvature_1pm=_num(msg["curvature_1pm"]),
                        lane_width_m=_num(msg["lane_width_m"]),
                    ),
                )
            )
        if topic == self.odometry_topic:
            pos, q = msg["pose"]["pose"]["position"], msg["pose"]["pose"]["orientation"]
            yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
            poses.append((t_ns, _num(pos["x"]), _num(pos["y"]), _num(yaw)))
        if topic == self.estimate_topic:
            raw["rec_offset"][0].append(t_ns)
            raw["rec_offset"][1].append(_num(msg["offset_m"]) if msg["offset_available"] else math.nan)
            raw["rec_curvature"][0].append(t_ns)
            raw["rec_curvature"][1].append(
                _num(msg["curvature_1pm"]) if msg["curvature_available"] else math.nan
            )
        for k, s in self.signals.items():
            if topic == s.topic:
                raw[k][0].append(t_ns)
                raw[k][1].append(s.read(msg))

    def pose(self, t_ns: int) -> tuple[float, float, float] | None:
        """World pose (x [m], y [m], yaw [rad]) of the vehicle at ``t_ns`` from the odometry topic: linear
        interpolation between samples at most 2x ``gt_tolerance_s`` apart, the nearest sample within it at the
        ends; None without one."""
        t, P = self._pose_t, self._pose
        if not len(t):
            return None
        tol = int(self.prof.gt_tolerance_s * 1e9)
        k = int(np.searchsorted(t, t_ns))
        if k < len(t) and t[k] == t_ns:
            return tuple(float(v) for v in P[k])  # type: ignore[return-value]
        if 0 < k < len(t) and t[k] - t[k - 1] <= 2 * tol:
            w = (t_ns - t[k - 1]) / (t[k] - t[k - 1])
            return tuple(float(v) for v in P[k - 1] * (1 - w) + P[k] * w)  # type: ignore[return-value]
        j = min((i for i in (k - 1, k) if 0 <= i < len(t)), key=lambda i: abs(int(t[i]) - t_ns))
        return tuple(float(v) for v in P[j]) if abs(int(t[j]) - t_ns) <= tol else None  # type: ignore[return-value]

    def ground_truth(self, t_ns: int) -> tuple[float, float, float, int | None, LaneGroundTruth | None]:
        """(Δ, ψ, κ, lane, record) matched to a frame at ``t_ns`` (NaN where there is none)."""
        tol = int(self.prof.gt_tolerance_s * 1e9)
        if len(self.gt):
            k = int(np.clip(np.searchsorted(self._gt_t, t_ns), 0, len(self.gt) - 1))
            best = min(
                (i for i in (k - 1, k) if 0 <= i < len(self.gt)), key=lambda i: abs(self._gt_t[i] - t_ns)
            )
            if abs(int(self._gt_t[best]) - t_ns) <= tol:
                g = self.gt[best][1]
                return g.offset_m, g.heading_rad, g.curvature_1pm, g.lane, g
        off = self.series["gt_offset"].at(t_ns, tol) if "gt_offset" in self.series else math.nan
        cur = self.series["gt_curvature"].at(t_ns, tol) if "gt_curvature" in self.series else math.nan
        return off, math.nan, cur, None, None

    @property
    def has_ground_truth(self) -> bool:
        return bool(self.gt) or any(
            k in self.series and len(self.series[k].t_ns) for k in ("gt_offset", "gt_curvature")
        )

    def ground_truth_source(self) -> str | None:
        if self.gt:
            return f"{self.gt_topic} ({GT_SCHEMA})"
        found = [self.series[k].topic for k in ("gt_offset", "gt_curvature") if k in self.series]
        return f"profile {self.prof.name}: {', '.join(found)}" if found else None
