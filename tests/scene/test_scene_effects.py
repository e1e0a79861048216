"""Image effects: the 3-D point of every pixel comes back from the depth buffer through the camera model;
the sky only paints background pixels; the hood clears labels under it and nowhere else; same seed, same
image."""
from __future__ import annotations

import numpy as np

from bulletdrive.scene.effects import FrameFx, UnitLook, apply_look, pixel_points
from bulletdrive.sim.camera import Camera, vehicle_pose_matrix

LOOK = UnitLook(sky_top=(60, 110, 200), sky_horizon=(200, 210, 220), backdrop=((0.01, 3.0, 0.5),),
                backdrop_color=(60, 80, 50), shadows=True, shadow_strength=0.5, shadow_seed=3, exposure=1.1,
                white_balance=(1.02, 1.0, 0.97), haze=0.3, hood_rows=0.1, hood_color=(40, 40, 45))


def _gl_depth(z: np.ndarray, cam: Camera) -> np.ndarray:
    n, f = cam.near_m, cam.far_m
    return (f - f * n / z) / (f - n)


def test_pixel_points_invert_the_projection() -> None:
    cam = Camera(width=160, height=120)
    T = vehicle_pose_matrix(10.0, -3.0, 0.4, 0.2)
    pts = np.array([[25.0, 2.0, 0.2], [18.0, -6.0, 0.2], [40.0, 5.0, 1.5]])
    uv, ok = cam.project_world(pts, T)
    assert ok.all()
    T_wc = T @ cam.T_vehicle_camera
    z = (np.linalg.inv(T_wc) @ np.c_[pts, np.ones(3)].T)[2]
    got, dist = pixel_points(_gl_depth(z, cam), cam, T_wc, uv[:, 0], uv[:, 1])
    assert np.allclose(got, pts, atol=2e-3)
    assert np.allclose(dist, np.linalg.norm(pts - T_wc[:3, 3], axis=1), rtol=1e-4)


def test_sky_hood_and_determinism() -> None:
    cam = Camera(width=160, height=120)
    T = vehicle_pose_matrix(0.0, 0.0, 0.0)
    rgb = np.full((120, 160, 3), 100, np.uint8)
    depth = np.ones((120, 160), np.float32)
    depth[60:] = _gl_depth(np.full((60, 160), 20.0), cam)  # lower half: ground 20 m away
    seg = np.zeros((120, 160), np.int32)
    seg[60:] = 5
    fx = FrameFx(noise_std=0.0, vignetting=0.0, seed=1)
    out, seg2 = apply_look(rgb, depth, seg, cam, T, LOOK, fx)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    # sky: the top row is blue-ish (blue > red), the ground keeps its grey apart from global gains
    assert out[0, :, 2].mean() > out[0, :, 0].mean() + 20
    # hood: bottom rows cleared in the segmentation, nothing above 1 - hood_rows (+ curvature) touched
    assert (seg2[-1] == -1).all() and (seg2[:100] == seg[:100]).all()
    assert (seg2 == -1).sum() < 0.15 * seg.size
    fx2 = FrameFx(noise_std=5.0, motion_blur_px=3.0, defocus_px=1.0, vignetting=0.3, jpeg_quality=50, seed=9)
    a, _ = apply_look(rgb, depth, seg, cam, T, LOOK, fx2)
    b, _ = apply_look(rgb, depth, seg, cam, T, LOOK, fx2)
    c, _ = apply_look(rgb, depth, seg, cam, T, LOOK, FrameFx(noise_std=5.0, seed=10))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
