"""The one camera model: pinhole intrinsics, mount pose in the vehicle frame, world/vehicle <-> pixel
projection, the flat-ground homography (inverse perspective mapping) and PyBullet view/projection matrices.
Rendering, labelling, IPM and replay calibration all use this class.

Pixel coordinates follow OpenCV: (u right, v down), integer values at pixel centres, so the pixel in row r,
column c is centred at (u, v) = (c, r) and a symmetric camera has its principal point at
((W-1)/2, (H-1)/2). Camera frame: OpenCV (x right, y down, z forward). Vehicle frame: ISO 8855.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


MAX_SIDE_PX = 16384
"""Largest camera width or height [px]."""


def _intrinsic_matrix(K: Any) -> np.ndarray:
    """K as a (3, 3) float array with finite, positive focal lengths; ``ValueError`` naming what is wrong."""
    try:
        K = np.asarray(K, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("camera K: expected a 3x3 matrix of numbers") from None
    if K.shape != (3, 3):
        raise ValueError(f"camera K: expected a 3x3 matrix, got shape {K.shape}")
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"camera K: expected finite entries and positive focal lengths, got fx={K[0, 0]:g} "
                         f"fy={K[1, 1]:g}")
    return K


# Columns: the OpenCV camera axes (x right, y down, z forward) expressed in the vehicle frame at zero angles.
_CV_IN_VEHICLE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraMount:
    """Pose of the camera in the vehicle frame (ISO 8855: x forward, y left, z up; origin CG on the ground)."""

    x_m: float = 0.8
    """Forward of the CG [m]."""
    y_m: float = 0.0
    """Left of the CG [m]."""
    z_m: float = 1.3
    """Height above the ground [m]."""
    pitch_rad: float = math.radians(5.0)
    """Pitch, positive looking down (ISO 8855 rotation about y-left) [rad]."""
    yaw_rad: float = 0.0
    """Yaw, positive looking left [rad]."""
    roll_rad: float = 0.0
    """Roll about the optical axis direction (vehicle x), positive right side down [rad]."""

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "z_m", "pitch_rad", "yaw_rad", "roll_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"camera mount {name}: expected a finite number, got {v!r}")

    def rotation(self) -> np.ndarray:
        """R_vc: maps camera-frame (OpenCV) vectors into the vehicle frame."""
        return _rot_z(self.yaw_rad) @ _rot_y(self.pitch_rad) @ _rot_x(self.roll_rad) @ _CV_IN_VEHICLE

    def matrix(self) -> np.ndarray:
        """T_vc (4x4): camera frame (OpenCV) -> vehicle frame."""
        T = np.eye(4)
        T[:3, :3] = self.rotation()
        T[:3, 3] = (self.x_m, self.y_m, self.z_m)
        return T


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with square pixels. ``fx``/``fy``/``cx``/``cy`` default from the resolution and the
    vertical field of view; give them explicitly (``from_intrinsics``) for a calibrated real camera."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 60.0
    """Vertical field of view [deg] (used when fx/fy are not given)."""
    mount: CameraMount = field(default_factory=CameraMount)
    near_m: float = 0.1
    far_m: float = 250.0
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v <= MAX_SIDE_PX:
                raise ValueError(f"camera {name}: expected an integer from 1 to {MAX_SIDE_PX} px, got {v!r}")
        if not (isinstance(self.fov_y_deg, (int, float)) and 0.0 < self.fov_y_deg < 180.0):
            raise ValueError(f"camera fov_y_deg: expected a number in (0, 180), got {self.fov_y_deg!r}")
        f = 0.5 * self.height / math.tan(math.radians(self.fov_y_deg) / 2)
        for name, value in (("fx", f), ("fy", f), ("cx", (self.width - 1) / 2), ("cy", (self.height - 1) / 2)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float(value))
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)) or (name[0] == "f" and v <= 0):
                raise ValueError(f"camera {name}: expected a finite{' positive' if name[0] == 'f' else ''} "
                                 f"number of pixels, got {v!r}")

    def check_ground_view(self) -> None:
        """``ValueError`` unless the camera sees the ground: mounted above it (``z_m`` > 0) and pitched so
        that its bottom image row looks below the horizon (a camera pitched up sees no road)."""
        if self.mount.z_m <= 0:
            raise ValueError(f"camera mount z_m: the camera must be above the ground, got {self.mount.z_m!r} m")
        ground = self.pixel_to_ground(np.array([[self.cx, self.height - 1.0]]))[0]
        if not np.all(np.isfinite(ground)):
            raise ValueError(f"camera mount pitch_rad {self.mount.pitch_rad:.4g}: the bottom image row looks "
                             "at or above the horizon, so no ground is visible")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_intrinsics(cls, K: np.ndarray, width: int, height: int, mount: CameraMount | None = None,
                        **kw: Any) -> "Camera":
        """A camera with the given 3x3 intrinsic matrix (OpenCV convention)."""
        K = _intrinsic_matrix(K)
        fov = math.degrees(2 * math.atan(0.5 * height / K[1, 1]))
        return cls(width=width, height=height, fov_y_deg=fov, mount=mount or CameraMount(), fx=float(K[0, 0]),
                   fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]), **kw)

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera imaged at another resolution (intrinsics scaled; pixel-centre convention kept)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def with_mount(self, mount: CameraMount) -> "Camera":
        return replace(self, mount=mount)

    def to_dict(self) -> dict[str, Any]:
        m = self.mount
        return {"width": self.width, "height": self.height, "fov_y_deg": self.fov_y_deg,
                "K": self.K.tolist(), "distortion": None, "near_m": self.near_m, "far_m": self.far_m,
                "mount": {"x_m": m.x_m, "y_m": m.y_m, "z_m": m.z_m, "pitch_rad": m.pitch_rad,
                          "yaw_rad": m.yaw_rad, "roll_rad": m.roll_rad}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Camera":
        """Inverse of :meth:`to_dict`; ``KeyError``/``TypeError``/``ValueError`` naming the field when one is
        missing or of the wrong type or shape."""
        if not isinstance(d, dict):
            raise TypeError(f"camera: expected an object, got {type(d).__name__}")
        K = _intrinsic_matrix(d["K"])
        if not isinstance(d["mount"], dict):
            raise TypeError(f"camera mount: expected an object, got {type(d['mount']).__name__}")
        def num(key: str, default: Any = None, kind: type = float) -> Any:
            v = d[key] if default is None else d.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int and v != int(v)):
                raise TypeError(f"camera {key}: expected {'an integer' if kind is int else 'a number'}, got {v!r:.40}")
            return kind(v)

        return cls(width=num("width", kind=int), height=num("height", kind=int), fov_y_deg=num("fov_y_deg"),
                   mount=CameraMount(**d["mount"]), near_m=num("near_m", 0.1),
                   far_m=num("far_m", 250.0), fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
                   cy=float(K[1, 2]))

    # ------------------------------------------------------------------ intrinsics / extrinsics
    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def T_vehicle_camera(self) -> np.ndarray:
        """4x4: camera frame (OpenCV) -> vehicle frame."""
        return self.mount.matrix()

    # ------------------------------------------------------------------ projection
    def project_vehicle(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) vehicle-frame points. Returns (uv (N, 2), depth (N,)); points behind the camera get
        NaN pixel coordinates and non-positive depth."""
        pts = np.atleast_2d(np.asarray(pts, dtype=float))
        R = self.mount.rotation()
        t = np.array([self.mount.x_m, self.mount.y_m, self.mount.z_m])
        pc = (pts - t) @ R  # == R^T (p - t) row-wise
        depth = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * pc[:, 0] / depth + self.cx
            v = self.fy * pc[:, 1] / depth + self.cy
        uv = np.stack([u, v], axis=1)
        uv[depth <= 1e-9] = np.nan
        return uv, depth

    def project_world(self, pts: np.ndarray, T_world_vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points seen from a vehicle at pose ``T_world_vehicle`` (4x4)."""
        pts = np.atleast_2d(np.asarray(pts, dtype=float))
        Tinv = np.linalg.inv(T_world_vehicle)
        pv = pts @ Tinv[:3, :3].T + Tinv[:3, 3]
        return self.project_vehicle(pv)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of pixel coordinates inside the image (pixel-centre convention)."""
        u, v = uv[:, 0], uv[:, 1]
        return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def ground_homography(self) -> np.ndarray:
        """H (3x3) mapping vehicle-frame ground points (x, y, 1) on z = 0 to pixels (u, v, 1) up to scale."""
        R = self.mount.rotation()
        t = np.array([self.mount.x_m, self.mount.y_m, self.mount.z_m])
        Rt = R.T
        return self.K @ np.column_stack([Rt[:, 0], Rt[:, 1], -Rt @ t])

    def pixel_to_ground(self, uv: np.ndarray) -> np.ndarray:
        """Intersect the rays through pixels (N, 2) with the flat ground z = 0: vehicle-frame (N, 2) x, y [m].
        Pixels at or above the horizon give NaN."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        R = self.mount.rotation()
        rays_c = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy,
                                  np.ones(len(uv))])
        rays_v = rays_c @ R.T
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -self.mount.z_m / rays_v[:, 2]
        out = np.column_stack([self.mount.x_m + lam * rays_v[:, 0], self.mount.y_m + lam * rays_v[:, 1]])
        out[~(lam > 0)] = np.nan
        return out

    def horizon_v(self) -> float:
        """Image row of the horizon of the flat ground at the principal column (for a roll-free mount)."""
        d = self.mount.rotation().T @ np.array([math.cos(self.mount.yaw_rad), math.sin(self.mount.yaw_rad), 0.0])
        return float(self.fy * d[1] / d[2] + self.cy)

    # ------------------------------------------------------------------ PyBullet matrices
    def view_matrix(self, T_world_vehicle: np.ndarray) -> list[float]:
        """PyBullet/OpenGL view matrix (16 floats, column-major) for the vehicle pose ``T_world_vehicle``."""
        T_wc = np.asarray(T_world_vehicle, dtype=float) @ self.T_vehicle_camera
        T_wgl = T_wc @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> OpenGL camera axes
        return list(np.linalg.inv(T_wgl).flatten(order="F"))

    def projection_matrix(self) -> list[float]:
        """PyBullet/OpenGL projection matrix (16 floats, column-major) reproducing K exactly."""
        w, h, n, f = self.width, self.height, self.near_m, self.far_m
        P = np.array([
            [2 * self.fx / w, 0.0, 1 - 2 * (self.cx + 0.5) / w, 0.0],
            [0.0, 2 * self.fy / h, 2 * (self.cy + 0.5) / h - 1, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ])
        return list(P.flatten(order="F"))


def vehicle_pose_matrix(x: float, y: float, yaw: float, z: float = 0.0, pitch: float = 0.0,
                        roll: float = 0.0) -> np.ndarray:
    """T_world_vehicle (4x4) for a vehicle CG-on-ground at (x, y, z) with yaw/pitch/roll (ISO 8855)."""
    T = np.eye(4)
    T[:3, :3] = _rot_z(yaw) @ _rot_y(pitch) @ _rot_x(roll)
    T[:3, 3] = (x, y, z)
    return T
