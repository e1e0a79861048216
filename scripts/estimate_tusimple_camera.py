"""Estimate a TuSimple-like highway camera (the ``tusimple`` preset) from UNLABELLED frames only: frames 1-19
of ../shared/data/real/tusimple_clip_0313 (the label file of frame 20 is never read).

Square pixels and a centred principal point are assumed (TuSimple publishes no calibration), no roll.
1. Vanishing point: Canny + probabilistic Hough segments below the horizon band of every frame; the point
   minimising the length-weighted squared distances to the segments' lines (iteratively re-weighted, segments
   more than 8 px off dropped).  -> pitch and yaw once the focal length is known.
2. Lane spacing: every segment's line through the vanishing point meets the bottom row somewhere; the
   histogram of those crossings (all frames) peaks at the painted lines; the median spacing of adjacent
   peaks is one lane (3.7 m). On a flat road the lane width in pixels is w(v) = w_b (v - v_h)/(H - 1 - v_h),
   and the camera height is h = 3.7 (v - v_h) / w(v) (independent of the focal length).
3. Focal length: the dashed line with the most dash edges (US MUTCD dashes: 10 ft paint, 30 ft gap, a
   12.19 m period) is sampled along its ray in every frame; its dash starts, in u = 1/(v - v_h), are
   f h u metres ahead, so the median period P_u gives f = 12.19 / (h P_u).
Writes bulletdrive/cameras/presets/tusimple.toml (run from the repository root):
    python scripts/estimate_tusimple_camera.py [--frames DIR] [--out FILE] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

LANE_WIDTH_M = 3.7
DASH_PERIOD_M = 12.19  # 10 ft + 30 ft (MUTCD broken line)


def load_frames(d: Path, camera=None) -> list[np.ndarray]:
    """Frames 1-19 of a TuSimple clip folder (20.jpg, the labelled frame, is skipped), or every 10th of the
    first 200 frames of a video; undistorted through ``camera`` when given."""
    frames = []
    if d.suffix.lower() in (".mp4", ".avi", ".mov"):
        cap = cv2.VideoCapture(str(d))
        k = 0
        while k < 200:
            ok, img = cap.read()
            if not ok:
                break
            if k % 10 == 0:
                frames.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
            k += 1
        cap.release()
    else:
        for k in range(1, 20):  # frames 1-19 only: 20.jpg is the labelled frame
            img = cv2.imread(str(d / f"{k}.jpg"), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise SystemExit(f"{d / f'{k}.jpg'}: missing")
            frames.append(img)
    if not frames:
        raise SystemExit(f"{d}: no frames")
    if camera is not None:
        frames = [camera.undistort_image(f) for f in frames]
    return frames


def segments(img: np.ndarray, top: int) -> np.ndarray:
    edges = cv2.Canny(cv2.GaussianBlur(img, (5, 5), 0), 60, 150)
    edges[:top] = 0
    segs = cv2.HoughLinesP(edges, 1, np.pi / 360, 40, minLineLength=30, maxLineGap=5)
    if segs is None:
        return np.zeros((0, 4))
    s = segs.reshape(-1, 4).astype(float)
    ang = np.degrees(np.arctan2(np.abs(s[:, 3] - s[:, 1]), np.abs(s[:, 2] - s[:, 0])))
    return s[(ang > 12) & (ang < 85)]  # not horizontal (cars, shadows), not vertical (poles)


def vanishing_point(segs: np.ndarray) -> tuple[float, float, int]:
    p, q = segs[:, :2], segs[:, 2:]
    d = q - p
    length = np.linalg.norm(d, axis=1)
    n = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    c = np.sum(n * p, axis=1)
    w = length.copy()
    vp = None
    for _ in range(10):
        A = n * np.sqrt(w)[:, None]
        b = c * np.sqrt(w)
        vp = np.linalg.lstsq(A, b, rcond=None)[0]
        r = np.abs(n @ vp - c)
        w = np.where(r < 8.0, length, 0.0)
    return float(vp[0]), float(vp[1]), int(np.count_nonzero(w))


def bottom_crossings(segs: np.ndarray, vp: tuple[float, float], H: int) -> tuple[np.ndarray, np.ndarray]:
    mid = 0.5 * (segs[:, :2] + segs[:, 2:])
    t = (H - 1 - vp[1]) / (mid[:, 1] - vp[1])
    x = vp[0] + t * (mid[:, 0] - vp[0])
    return x, np.linalg.norm(segs[:, 2:] - segs[:, :2], axis=1)


def peaks(x: np.ndarray, w: np.ndarray, lo: float, hi: float, bin_px: float = 8.0) -> list[float]:
    bins = np.arange(lo, hi + bin_px, bin_px)
    h, e = np.histogram(x, bins=bins, weights=w)
    h = np.convolve(h, [1, 2, 3, 2, 1], mode="same")
    out = []
    for k in range(3, len(h) - 3):
        if h[k] == h[k - 3:k + 4].max() and h[k] > 0.08 * h.max():
            out.append(0.5 * (e[k] + e[k + 1]))
    return out


def dash_starts(img: np.ndarray, vp: tuple[float, float], xb: float, v0: int, lane_px_bottom: float) -> list[float]:
    """Rows where a dash begins (its far end) along the ray vp -> (xb, H-1)."""
    H, W = img.shape
    vs = np.arange(v0, H)
    xs = vp[0] + (xb - vp[0]) * (vs - vp[1]) / (H - 1 - vp[1])
    scores = np.full(len(vs), np.nan)
    for k, (v, x) in enumerate(zip(vs, xs)):
        lane_px = lane_px_bottom * (v - vp[1]) / (H - 1 - vp[1])
        half = max(1, int(round(0.5 * 0.15 / LANE_WIDTH_M * lane_px)) + 1)
        road = max(half + 3, int(0.2 * lane_px))
        xi = int(round(x))
        if xi - road < 0 or xi + road >= W:
            continue
        line = img[v, xi - half:xi + half + 1].astype(float)
        around = np.concatenate([img[v, xi - road:xi - half - 1], img[v, xi + half + 2:xi + road + 1]]).astype(float)
        scores[k] = line.max() - np.median(around)
    ok = np.isfinite(scores)
    if ok.sum() < 20:
        return []
    paint = np.zeros(len(vs), bool)
    paint[ok] = scores[ok] > 25.0
    paint = cv2.morphologyEx(paint.astype(np.uint8).reshape(-1, 1), cv2.MORPH_CLOSE, np.ones((3, 1), np.uint8)).ravel() > 0
    d = np.diff(np.concatenate([[0], paint.astype(int), [0]]))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    # a dash: at least 3 rows, not cut by the image bottom
    return [float(vs[s]) for s, e in zip(starts, ends) if e - s >= 3 and e < len(vs)]


def estimate(frames_dir: Path, camera=None) -> dict:
    """The estimate; with ``camera`` (known intrinsics, e.g. from calibrate-camera) the focal length and
    principal point are taken from it and only the mount is estimated."""
    frames = load_frames(frames_dir, camera)
    H, W = frames[0].shape
    top = int(0.3 * H)
    segs = np.concatenate([segments(f, top) for f in frames])
    u_vp, v_vp, inliers = vanishing_point(segs)
    xb, wb = bottom_crossings(segs, (u_vp, v_vp), H)
    pk = peaks(xb, wb, -1.5 * W, 2.5 * W)
    cx0 = (W - 1) / 2 if camera is None else camera.cx
    left = [x for x in pk if x < cx0]
    right = [x for x in pk if x >= cx0]
    if not left or not right:
        raise SystemExit(f"no line on both sides of the image centre at the bottom row (peaks {pk})")
    ego = (max(left), min(right))  # the lane the camera is in
    lane_px = float(ego[1] - ego[0])
    # height (focal-free): h = 3.7 (v - v_h) / w(v) at the bottom row
    h = LANE_WIDTH_M * (H - 1 - v_vp) / lane_px
    # dash period in u = 1/(v - v_h): the ray with most dash starts over the frames
    v0 = int(v_vp + 25)
    best = None
    for x in pk:
        periods, n_starts = [], 0
        for f in frames:
            st = dash_starts(f, (u_vp, v_vp), x, v0, lane_px)
            n_starts += len(st)
            u = sorted(1.0 / (np.array(st) - v_vp))
            periods += list(np.diff(u)[::-1]) if len(u) > 1 else []
        if len(periods) >= 5 and (best is None or n_starts > best[1]):
            best = (x, n_starts, periods)
    if best is None:
        raise SystemExit("no dashed line found: cannot estimate the focal length")
    x_dash, n_starts, periods = best
    P_u = float(np.median(np.abs(periods)))
    f = DASH_PERIOD_M / (h * P_u)
    f_dash = f
    cx, cy = (W - 1) / 2, (H - 1) / 2
    fy = f
    if camera is not None:
        f, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    pitch = math.degrees(math.atan((cy - v_vp) / fy))  # vanishing point above the centre: looking down
    yaw = math.degrees(math.atan((u_vp - cx) / f))  # vanishing point right of the centre: camera yawed left
    # refine the height with the exact model (pitch): the lane spacing at the bottom row through the camera
    from bulletdrive.sim.camera import Camera, CameraMount

    cam1 = Camera(width=W, height=H, fx=f, fy=fy, cx=cx, cy=cy,
                  mount=CameraMount(z_m=1.0, pitch_rad=math.radians(pitch), yaw_rad=math.radians(yaw)))
    g = cam1.pixel_to_ground(np.array([[ego[0], H - 1.0], [ego[1], H - 1.0]]))
    h_exact = LANE_WIDTH_M / abs(float(g[1, 1] - g[0, 1]))  # lateral separation of two parallel lines
    far, _ = cam1.project_vehicle(np.array([[1e4, 0.0, 0.0]]))
    assert np.allclose(far[0], [u_vp, v_vp], atol=1.5), (far, u_vp, v_vp)  # the mount reproduces the VP
    return {"width": W, "height": H, "fx": f, "fy": fy, "cx": cx, "cy": cy, "fx_from_dashes": f_dash,
            "ego_lines_bottom_px": list(ego), "vanishing_point_px": [u_vp, v_vp],
            "vp_segments": inliers, "segments": len(segs), "line_peaks_bottom_px": pk, "lane_px_bottom": lane_px,
            "height_m_flat_approx": h, "height_m": h_exact, "dash_line_bottom_px": x_dash,
            "dash_starts": n_starts, "dash_period_u": P_u, "dash_periods": len(periods), "pitch_deg": pitch,
            "yaw_deg": yaw, "fov_x_deg": math.degrees(2 * math.atan(0.5 * W / f)),
            "fov_y_deg": math.degrees(2 * math.atan(0.5 * H / f))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=Path, default=REPO.parent / "shared/data/real/tusimple_clip_0313/clips/0313-1/900")
    ap.add_argument("--out", type=Path, default=REPO / "bulletdrive/cameras/presets/tusimple.toml")
    ap.add_argument("--intrinsics", metavar="CAMERA", help="known camera (preset/file): estimate the mount only")
    ap.add_argument("--name", default="tusimple")
    ap.add_argument("--description", default="TuSimple-like 1280x720 highway camera estimated from unlabelled "
                    "frames of tusimple_clip_0313")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from dataclasses import replace

    from bulletdrive.cameras import camera_from_table, load_camera, write_camera_file
    from bulletdrive.sim.camera import CameraMount

    known = load_camera(args.intrinsics) if args.intrinsics else None
    est = estimate(args.frames, known)
    mount = {"x_m": 0.8, "y_m": 0.0, "z_m": est["height_m"], "pitch_deg": est["pitch_deg"],
             "yaw_deg": est["yaw_deg"], "roll_deg": 0.0}
    if known is None:
        table = {"width": est["width"], "height": est["height"], "fx": est["fx"], "fy": est["fx"], "cx": est["cx"],
                 "cy": est["cy"], "mount": mount}
        cam = camera_from_table(table, "estimate: ")
    else:
        cam = replace(known, mount=CameraMount(x_m=0.8, z_m=est["height_m"], pitch_rad=math.radians(est["pitch_deg"]),
                                               yaw_rad=math.radians(est["yaw_deg"])))
    method = ("scripts/estimate_tusimple_camera.py (vanishing point, 3.7 m lanes, 12.19 m dash period; square pixels, "
              "centred principal point, no roll, no distortion assumed)" if known is None else
              f"intrinsics and distortion from {args.intrinsics}; mount from scripts/estimate_tusimple_camera.py "
              f"--intrinsics (vanishing point of the undistorted frames, 3.7 m lanes; no roll)")
    src = {"method": method,
           "frames": f"{args.frames} (unlabelled" + (", frames 1-19; the label file is not read)" if
                                                        args.frames.is_dir() else ", every 10th of the first 200)"),
           "vanishing_point_u_px": round(est["vanishing_point_px"][0], 2),
           "vanishing_point_v_px": round(est["vanishing_point_px"][1], 2),
           "lane_px_bottom": round(est["lane_px_bottom"], 2), "dash_periods": est["dash_periods"]}
    write_camera_file(args.out, cam, name=args.name, description=args.description, source=src)
    print(json.dumps(est, indent=1) if args.json else
          f"f {est['fx']:.1f} px (fov {est['fov_x_deg']:.1f}x{est['fov_y_deg']:.1f} deg), height {est['height_m']:.2f} m, "
          f"pitch {est['pitch_deg']:.2f} deg, yaw {est['yaw_deg']:.2f} deg, VP {est['vanishing_point_px']} -> {args.out}")


if __name__ == "__main__":
    main()
