"""Camera file for the Udacity P4 videos (../shared/data/real/udacity_p4): intrinsics from the 20 chessboard
images (OpenCV calibrateCamera, 9x6 inner corners), pitch from the vanishing point of the straight lane
lines in test_images/straight_lines1.jpg, height from the US lane width (3.7 m) in the same image.

    python scripts/udacity_camera.py ../shared/data/real/udacity_p4 replay/cameras/udacity_p4.toml

The lens distortion (k1 about -0.24) is printed but not applied: bulletdrive's camera model is a pinhole
until the camera-file work with Brown-Conrady distortion lands; the lane region near the image centre is
the least distorted.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

# Lane-line points on straight_lines1.jpg (1280x720) [px]: left and right line, near and far ends, read off
# the image (the lines of the ego lane of a straight road).
LEFT = ((203.0, 720.0), (585.0, 455.0))
RIGHT = ((1127.0, 720.0), (697.0, 455.0))
LANE_WIDTH_M = 3.7


def calibrate(folder: Path) -> tuple[np.ndarray, np.ndarray, float, tuple[int, int]]:
    obj = np.zeros((9 * 6, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    objs, imgs, size = [], [], None
    for p in sorted(folder.glob("calibration*.jpg")):
        g = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2GRAY)
        ok, corners = cv2.findChessboardCorners(g, (9, 6))
        if not ok:
            continue
        corners = cv2.cornerSubPix(g, corners, (11, 11), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
        objs.append(obj)
        imgs.append(corners)
        size = g.shape[::-1]
    rms, K, D, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    print(f"{len(objs)} chessboards, RMS reprojection error {rms:.3f} px", file=sys.stderr)
    return K, D.ravel(), rms, size


def _intersect(a, b):
    (x1, y1), (x2, y2) = a
    (x3, y3), (x4, y4) = b
    d = (x1 - x2) * (y3 - y4) - (y1 - y2) * (x3 - x4)
    px = ((x1 * y2 - y1 * x2) * (x3 - x4) - (x1 - x2) * (x3 * y4 - y3 * x4)) / d
    py = ((x1 * y2 - y1 * x2) * (y3 - y4) - (y1 - y2) * (x3 * y4 - y3 * x4)) / d
    return px, py


def main(folder: str, out: str) -> None:
    root = Path(folder)
    K, D, rms, (w, h) = calibrate(root / "camera_cal")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    vx, vy = _intersect(LEFT, RIGHT)
    pitch = math.degrees(math.atan2(cy - vy, fy))  # the road's vanishing point above the principal point
    yaw = math.degrees(math.atan2(vx - cx, fx))
    # height: the lane width at the bottom row equals LANE_WIDTH_M on a flat road
    from bulletdrive.sim.camera import Camera, CameraMount

    cam = Camera.from_intrinsics(K, w, h, mount=CameraMount(z_m=1.0, pitch_rad=math.radians(pitch),
                                                            yaw_rad=math.radians(yaw)))
    g = cam.pixel_to_ground(np.array([LEFT[0], RIGHT[0]]))
    z = LANE_WIDTH_M / abs(g[0, 1] - g[1, 1])
    text = (
        "# Udacity P4 camera (../shared/data/real/udacity_p4), written by scripts/udacity_camera.py:\n"
        f"# intrinsics from {root / 'camera_cal'} (OpenCV calibrateCamera, RMS {rms:.3f} px);\n"
        f"# distortion k1 k2 p1 p2 k3 = {', '.join(f'{v:.4f}' for v in D)} (not applied: pinhole model);\n"
        f"# pitch from the lane lines' vanishing point ({vx:.1f}, {vy:.1f}) px of straight_lines1.jpg, height\n"
        f"# from the {LANE_WIDTH_M} m US lane width at its bottom row.\n"
        "[camera]\n"
        f"width = {w}\nheight = {h}\nfx = {fx:.2f}\nfy = {fy:.2f}\ncx = {cx:.2f}\ncy = {cy:.2f}\n"
        f"mount_z_m = {z:.3f}\npitch_deg = {pitch:.3f}\nyaw_deg = {yaw:.3f}\n"
    )
    Path(out).write_text(text)
    print(text)


if __name__ == "__main__":
    main(*sys.argv[1:3])
