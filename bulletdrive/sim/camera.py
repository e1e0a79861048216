"""The one camera model: pinhole intrinsics with optional Brown–Conrady lens distortion, mount pose in the
vehicle frame, world/vehicle <-> pixel projection, the flat-ground homography (inverse perspective mapping) and
PyBullet view/projection matrices. Rendering, labelling, IPM and replay calibration all use this class.

Distortion follows OpenCV exactly (``dist`` = k1, k2, p1, p2[, k3[, k4, k5, k6]], the ``plumb_bob`` /
``rational_polynomial`` models of ROS CameraInfo): a normalised ideal point (x, y) = (X/Z, Y/Z) maps to
x' = x·R + 2·p1·x·y + p2·(r² + 2x²), y' = y·R + p1·(r² + 2y²) + 2·p2·x·y with
R = (1 + k1·r² + k2·r⁴ + k3·r⁶) / (1 + k4·r² + k5·r⁴ + k6·r⁶), then u = fx·x' + cx, v = fy·y' + cy.
:meth:`Camera.project_vehicle` returns distorted pixels; :meth:`Camera.pixel_to_ground` undistorts first;
:meth:`Camera.ground_homography` maps to *ideal* (undistorted) pixels (use :meth:`Camera.undistort_pixels`
before its inverse). A distorted image is rendered as a pinhole image of :meth:`Camera.render_camera` (the
same focal lengths, with the margin the lens needs) and resampled with :meth:`Camera.remap_maps`.

Pixel coordinates follow OpenCV: (u right, v down), integer values at pixel centres, so the pixel in row r,
column c is centred at (u, v) = (c, r) and a symmetric camera has its principal point at
((W-1)/2, (H-1)/2). Camera frame: OpenCV (x right, y down, z forward). Vehicle frame: ISO 8855.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

#: Supported lengths of ``Camera.dist`` (OpenCV order): none, k1 k2 p1 p2, + k3, + k4 k5 k6 (rational).
DIST_LENGTHS = (0, 4, 5, 8)
#: Largest render size of the pinhole image behind a distorted camera, as a multiple of its own size.
MAX_RENDER_SCALE = 3.0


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
    """Pinhole camera with optional lens distortion. ``fx``/``fy``/``cx``/``cy`` default from the resolution
    and the vertical field of view (square pixels); give them explicitly (``from_intrinsics``) for a calibrated
    real camera. ``dist``: OpenCV distortion coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]); empty = none."""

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
    dist: tuple[float, ...] = ()
    """Distortion coefficients, OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6]]); () or all zero: pinhole."""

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
        d = tuple(float(x) for x in self.dist)
        if len(d) not in DIST_LENGTHS:
            raise ValueError(f"dist: expected 4, 5 or 8 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {len(d)}")
        if not all(math.isfinite(x) for x in d):
            raise ValueError(f"dist: coefficients must be finite, got {list(d)}")
        if d and not any(d):
            d = ()
        object.__setattr__(self, "dist", d)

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

    def pinhole(self) -> "Camera":
        """The same camera without lens distortion."""
        return replace(self, dist=())

    @property
    def distorted(self) -> bool:
        """True when the camera has non-zero distortion coefficients."""
        return bool(self.dist)

    def to_dict(self) -> dict[str, Any]:
        m = self.mount
        return {"width": self.width, "height": self.height, "fov_y_deg": self.fov_y_deg,
                "K": self.K.tolist(), "distortion": list(self.dist) if self.dist else None,
                "near_m": self.near_m, "far_m": self.far_m,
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
                   cy=float(K[1, 2]), dist=tuple(float(x) for x in (d.get("distortion") or ())))

    # ------------------------------------------------------------------ lens distortion
    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Ideal normalised image points (N, 2) (x = X/Z, y = Y/Z) -> distorted normalised points (N, 2)
        (OpenCV's model; identity without distortion). Points beyond the lens' monotonic radius
        (:meth:`max_radius`, where the polynomial folds back) give NaN."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if not self.dist:
            return xy.copy()
        return _distort(xy, self.dist, self.max_radius())

    def undistort_normalized(self, xy_d: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`distort_normalized` (fixed-point iteration then Newton steps; converged to
        ~1e-12). Points the lens cannot produce give NaN."""
        xy_d = np.asarray(xy_d, dtype=float).reshape(-1, 2)
        if not self.dist:
            return xy_d.copy()
        return _undistort(xy_d, self.dist, self.max_radius())

    def distort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Ideal (pinhole) pixels (N, 2) -> distorted pixels (N, 2) of this camera."""
        return self._through_normalized(uv, self.distort_normalized)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) of this camera -> ideal (pinhole, same K) pixels (N, 2)."""
        return self._through_normalized(uv, self.undistort_normalized)

    def _through_normalized(self, uv: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Pixels (N, 2) mapped by ``fn`` in normalised image coordinates (through K and back); a copy of
        ``uv`` for a camera without distortion."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if not self.dist:
            return uv.copy()
        xy = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        d = fn(xy)
        return np.column_stack([self.fx * d[:, 0] + self.cx, self.fy * d[:, 1] + self.cy])

    def max_radius(self) -> float:
        """Largest normalised ideal radius r = |(x, y)| up to which the radial distortion r·R(r) increases
        (beyond it the polynomial folds back and the model is not invertible); inf without distortion."""
        return _max_radius(self.dist) if self.dist else math.inf

    def render_camera(self) -> "Camera":
        """The pinhole camera whose render, resampled with :meth:`remap_maps`, gives this camera's distorted
        image: same focal lengths, an image just large enough to cover every pixel of this one (plus 2 px).
        Itself when there is no distortion. Raises ValueError when the lens needs more than
        ``MAX_RENDER_SCALE`` times the image size (e.g. a fisheye)."""
        if not self.dist:
            return self
        return _render_camera(self)

    def remap_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``cv2.remap`` maps (map_x, map_y), float32 (H, W): for each pixel of this (distorted) image, its
        position in the image of :meth:`render_camera` (-1 where no ray exists). Built once per intrinsics
        (cached)."""
        return _remap_maps(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.dist)

    def undistort_image(self, img: np.ndarray, interpolation: int | None = None) -> np.ndarray:
        """The ideal (pinhole, same K and size) image of a distorted image of this camera (for display and
        for checks; perception works on the distorted image and undistorts points)."""
        import cv2

        if not self.dist:
            return img
        h, w = self.height, self.width
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        src = self.distort_pixels(np.column_stack([uu.ravel(), vv.ravel()]))
        mx = np.nan_to_num(src[:, 0], nan=-1.0).reshape(h, w).astype(np.float32)
        my = np.nan_to_num(src[:, 1], nan=-1.0).reshape(h, w).astype(np.float32)
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR if interpolation is None else interpolation,
                         borderMode=cv2.BORDER_CONSTANT)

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
            xy = pc[:, :2] / depth[:, None]
        xy[depth <= 1e-9] = np.nan
        if self.dist:
            xy = self.distort_normalized(xy)
        uv = np.column_stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy])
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
        """H (3x3) mapping vehicle-frame ground points (x, y, 1) on z = 0 to *ideal* (undistorted) pixels
        (u, v, 1) up to scale; with distortion, pass pixels through :meth:`undistort_pixels` first."""
        R = self.mount.rotation()
        t = np.array([self.mount.x_m, self.mount.y_m, self.mount.z_m])
        Rt = R.T
        return self.K @ np.column_stack([Rt[:, 0], Rt[:, 1], -Rt @ t])

    def pixel_to_ground(self, uv: np.ndarray) -> np.ndarray:
        """Intersect the rays through pixels (N, 2) with the flat ground z = 0: vehicle-frame (N, 2) x, y [m].
        Pixels at or above the horizon give NaN."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        R = self.mount.rotation()
        xy = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        if self.dist:
            xy = self.undistort_normalized(xy)
        rays_c = np.column_stack([xy, np.ones(len(uv))])
        rays_v = rays_c @ R.T
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -self.mount.z_m / rays_v[:, 2]
        out = np.column_stack([self.mount.x_m + lam * rays_v[:, 0], self.mount.y_m + lam * rays_v[:, 1]])
        out[~(lam > 0)] = np.nan
        return out

    def horizon_v(self) -> float:
        """Image row of the horizon of the flat ground at the principal column (for a roll-free mount)."""
        d = self.mount.rotation().T @ np.array([math.cos(self.mount.yaw_rad), math.sin(self.mount.yaw_rad), 0.0])
        if not self.dist:
            return float(self.fy * d[1] / d[2] + self.cy)
        xy = self.distort_normalized(np.array([[d[0] / d[2], d[1] / d[2]]]))
        return float(self.fy * xy[0, 1] + self.cy)

    # ------------------------------------------------------------------ PyBullet matrices
    def view_matrix(self, T_world_vehicle: np.ndarray) -> list[float]:
        """PyBullet/OpenGL view matrix (16 floats, column-major) for the vehicle pose ``T_world_vehicle``."""
        T_wc = np.asarray(T_world_vehicle, dtype=float) @ self.T_vehicle_camera
        T_wgl = T_wc @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> OpenGL camera axes
        return list(np.linalg.inv(T_wgl).flatten(order="F"))

    def projection_matrix(self) -> list[float]:
        """PyBullet/OpenGL projection matrix (16 floats, column-major) reproducing K exactly (the pinhole part;
        a distorted camera renders through :meth:`render_camera`)."""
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


# ---------------------------------------------------------------------- distortion helpers (module level so
# the per-intrinsics results can be cached)
def _coeffs(dist: tuple[float, ...]) -> tuple[float, ...]:
    d = list(dist) + [0.0] * (8 - len(dist))
    return tuple(d)  # k1 k2 p1 p2 k3 k4 k5 k6


def _radial(r2: np.ndarray, c: tuple[float, ...]) -> np.ndarray:
    k1, k2, _, _, k3, k4, k5, k6 = c
    with np.errstate(divide="ignore", invalid="ignore"):
        return (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))


def _distort_raw(x: np.ndarray, y: np.ndarray, c: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    p1, p2 = c[2], c[3]
    r2 = x * x + y * y
    rad = _radial(r2, c)
    return (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def _distort(xy: np.ndarray, dist: tuple[float, ...], r_max: float) -> np.ndarray:
    c = _coeffs(dist)
    x, y = xy[:, 0], xy[:, 1]
    xd, yd = _distort_raw(x, y, c)
    out = np.column_stack([xd, yd])
    with np.errstate(invalid="ignore"):
        out[~(x * x + y * y <= r_max * r_max)] = np.nan
    return out


def _undistort(xy_d: np.ndarray, dist: tuple[float, ...], r_max: float) -> np.ndarray:
    import cv2

    c = _coeffs(dist)
    xd, yd = xy_d[:, 0], xy_d[:, 1]
    out = np.full_like(xy_d, np.nan)
    ok = np.isfinite(xy_d).all(axis=1)
    if ok.any():  # OpenCV's fixed-point iteration (C++) as the start
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-14)
        start = cv2.undistortPoints(np.ascontiguousarray(xy_d[ok]).reshape(-1, 1, 2), np.eye(3),
                                    np.asarray(dist, dtype=float), R=None, P=None, criteria=crit)
        out[ok] = start.reshape(-1, 2)
    x, y = out[:, 0].copy(), out[:, 1].copy()
    fx, fy = _distort_raw(x, y, c)
    with np.errstate(invalid="ignore"):
        todo = np.nonzero(~(np.hypot(fx - xd, fy - yd) < 1e-12) & ok)[0]
    eps = 1e-7
    for _ in range(6):  # Newton steps (numerical Jacobian) where the fixed point has not converged
        if not len(todo):
            break
        xs, ys, tx, ty = x[todo], y[todo], xd[todo], yd[todo]
        f1, f2 = _distort_raw(xs, ys, c)
        ax, ay = _distort_raw(xs + eps, ys, c)
        bx, by = _distort_raw(xs, ys + eps, c)
        j11, j21, j12, j22 = (ax - f1) / eps, (ay - f2) / eps, (bx - f1) / eps, (by - f2) / eps
        ex, ey = f1 - tx, f2 - ty
        with np.errstate(divide="ignore", invalid="ignore"):
            det = j11 * j22 - j12 * j21
            x[todo] = xs - (j22 * ex - j12 * ey) / det
            y[todo] = ys - (-j21 * ex + j11 * ey) / det
        f1, f2 = _distort_raw(x[todo], y[todo], c)
        with np.errstate(invalid="ignore"):
            todo = todo[~(np.hypot(f1 - tx, f2 - ty) < 1e-12)]
    out = np.column_stack([x, y])
    bad = np.zeros(len(out), bool)
    bad[todo] = True
    if len(todo):  # what Newton could not bring below 1e-12 is accepted up to 1e-9 (normalised units)
        f1, f2 = _distort_raw(x[todo], y[todo], c)
        with np.errstate(invalid="ignore"):
            bad[todo] = ~(np.hypot(f1 - xd[todo], f2 - yd[todo]) < 1e-9)
    with np.errstate(invalid="ignore"):
        bad |= ~(x * x + y * y <= r_max * r_max)
    out[bad] = np.nan
    return out


@functools.lru_cache(maxsize=64)
def _max_radius(dist: tuple[float, ...]) -> float:
    c = _coeffs(dist)
    r = np.linspace(0.0, 4.0, 40001)
    with np.errstate(invalid="ignore"):
        rd = r * _radial(r * r, c)
        grow = np.diff(rd) > 0
    bad = np.nonzero(~grow)[0]
    return float(r[bad[0]]) if len(bad) else math.inf


def _render_camera(cam: Camera) -> Camera:
    w, h = cam.width, cam.height
    n = 256
    us = np.linspace(-0.5, w - 0.5, n)
    vs = np.linspace(-0.5, h - 0.5, n)
    border = np.concatenate([np.column_stack([us, np.full(n, -0.5)]), np.column_stack([us, np.full(n, h - 0.5)]),
                             np.column_stack([np.full(n, -0.5), vs]), np.column_stack([np.full(n, w - 0.5), vs])])
    ideal = cam.undistort_pixels(border)
    if not np.isfinite(ideal).all():
        raise ValueError("camera distortion: the image border lies beyond the lens model's valid radius "
                         "(fisheye-like lens not supported)")
    u0, u1 = math.floor(ideal[:, 0].min()) - 2, math.ceil(ideal[:, 0].max()) + 2
    v0, v1 = math.floor(ideal[:, 1].min()) - 2, math.ceil(ideal[:, 1].max()) + 2
    rw, rh = u1 - u0 + 1, v1 - v0 + 1
    if rw > MAX_RENDER_SCALE * w or rh > MAX_RENDER_SCALE * h:
        raise ValueError(f"camera distortion needs a {rw}x{rh} pinhole render for a {w}x{h} image (more than "
                         f"{MAX_RENDER_SCALE:g}x); fisheye-like lenses are not supported")
    return replace(cam, width=int(rw), height=int(rh), cx=cam.cx - u0, cy=cam.cy - v0, dist=())


@functools.lru_cache(maxsize=16)
def _remap_maps(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                dist: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    cam = Camera(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, dist=dist)
    rc = cam.render_camera()
    vv, uu = np.mgrid[0:height, 0:width].astype(float)
    ideal = cam.undistort_pixels(np.column_stack([uu.ravel(), vv.ravel()]))
    mx = ideal[:, 0] - cx + rc.cx
    my = ideal[:, 1] - cy + rc.cy
    mx = np.nan_to_num(mx, nan=-1.0).reshape(height, width).astype(np.float32)
    my = np.nan_to_num(my, nan=-1.0).reshape(height, width).astype(np.float32)
    mx.setflags(write=False)
    my.setflags(write=False)
    return mx, my
