"""The camera model: projection and IPM round trips, homography, scaling, the default RoI, and that PyBullet
renders (TinyRenderer and EGL) through Camera.view_matrix/projection_matrix land where project_world says."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from bulletdrive.sim.camera import Camera, CameraMount, vehicle_pose_matrix
from bulletdrive.sim.render import Renderer, prepare_client, release_client

MOUNTS = [CameraMount(), CameraMount(x_m=1.2, y_m=0.3, z_m=1.5, pitch_rad=0.12, yaw_rad=0.05, roll_rad=0.02)]


@pytest.mark.parametrize("mount", MOUNTS)
def test_pixel_ground_round_trip_to_the_mm(mount: CameraMount) -> None:
    cam = Camera(mount=mount)
    rng = np.random.default_rng(1)
    ground = np.column_stack([rng.uniform(4, 60, 200), rng.uniform(-8, 8, 200), np.zeros(200)])
    uv, depth = cam.project_vehicle(ground)
    assert np.all(depth > 0)
    back = cam.pixel_to_ground(uv)
    assert np.max(np.abs(back - ground[:, :2])) < 1e-3


@pytest.mark.parametrize("mount", MOUNTS)
def test_homography_equals_projection(mount: CameraMount) -> None:
    cam = Camera(mount=mount)
    xy = np.array([[5.0, 0.0], [10.0, 1.75], [30.0, -3.5], [7.5, -1.2]])
    uv, _ = cam.project_vehicle(np.column_stack([xy, np.zeros(len(xy))]))
    h = np.column_stack([xy, np.ones(len(xy))]) @ cam.ground_homography().T
    assert np.allclose(h[:, :2] / h[:, 2:], uv, atol=1e-9)


def test_world_projection_matches_vehicle_projection() -> None:
    cam = Camera()
    T = vehicle_pose_matrix(12.0, -3.0, 0.7, z=0.4, pitch=0.01, roll=-0.02)
    pv = np.array([[10.0, 1.0, 0.0], [20.0, -2.0, 0.5]])
    pw = pv @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(cam.project_world(pw, T)[0], cam.project_vehicle(pv)[0], atol=1e-9)


def test_points_behind_the_camera_are_nan() -> None:
    uv, depth = Camera().project_vehicle(np.array([[-5.0, 0.0, 0.0]]))
    assert depth[0] < 0 and np.all(np.isnan(uv))


def test_principal_point_and_optical_axis() -> None:
    cam = Camera()
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    m = cam.mount
    ahead = np.array([m.x_m + 10 * math.cos(m.pitch_rad), 0.0, m.z_m - 10 * math.sin(m.pitch_rad)])
    uv, _ = cam.project_vehicle(ahead)
    assert np.allclose(uv[0], [319.5, 239.5], atol=1e-9)


def test_scaled_keeps_rays() -> None:
    cam = Camera()
    small = cam.scaled(320, 240)
    pts = np.array([[8.0, 1.0, 0.0], [25.0, -3.0, 0.2]])
    uv, _ = cam.project_vehicle(pts)
    uv2, _ = small.project_vehicle(pts)
    # Pixel-centre convention: u' + 0.5 = (u + 0.5) * scale.
    assert np.allclose(uv2 + 0.5, (uv + 0.5) * 0.5, atol=1e-9)
    assert (small.cx, small.cy) == (159.5, 119.5)
    assert math.isclose(small.horizon_v() + 0.5, (cam.horizon_v() + 0.5) * 0.5)


def test_dict_round_trip() -> None:
    cam = Camera(mount=MOUNTS[1]).scaled(320, 240)
    again = Camera.from_dict(cam.to_dict())
    assert np.allclose(again.K, cam.K) and again.mount == cam.mount
    assert (again.width, again.height) == (320, 240)


def test_default_roi_sees_the_road_a_few_metres_ahead() -> None:
    cam = Camera()
    ground = cam.pixel_to_ground(np.array([[319.5, 336.0], [319.5, 344.0], [0.0, 340.0], [639.0, 340.0]]))
    near, far = ground[1, 0], ground[0, 0]
    assert 3.0 < near < far < 12.0  # rows 336-344 look at the road 3-12 m ahead
    # The RoI spans more than a 3.75 m lane on each side at that distance.
    assert ground[2, 1] > 3.75 / 2 and ground[3, 1] < -3.75 / 2
    assert cam.horizon_v() < 336


def test_view_matrix_is_rigid_inverse_of_the_camera_pose() -> None:
    cam = Camera(mount=MOUNTS[1])
    T = vehicle_pose_matrix(3.0, 4.0, -1.2)
    V = np.array(cam.view_matrix(T)).reshape(4, 4, order="F")
    p_world = np.array([30.0, -10.0, 0.5, 1.0])
    pc = V @ p_world  # OpenGL camera: x right, y up, z backwards
    P = np.array(cam.projection_matrix()).reshape(4, 4, order="F")
    clip = P @ pc
    ndc = clip[:3] / clip[3]
    u = (ndc[0] + 1) / 2 * cam.width - 0.5
    v = (1 - ndc[1]) / 2 * cam.height - 0.5
    uv, _ = cam.project_world(p_world[:3], T)
    assert np.allclose([u, v], uv[0], atol=1e-6)


def _sphere_scene(
    client: int, T: np.ndarray, rng: np.random.Generator, n: int = 12
) -> tuple[list[int], np.ndarray]:
    """Small spheres at random points ahead of a vehicle at ``T``; returns (body ids, world centres)."""
    ids, centres = [], []
    for _ in range(n):
        pv = np.array([rng.uniform(8, 30), rng.uniform(-5, 5), rng.uniform(0, 2), 1.0])
        pw = (T @ pv)[:3]
        vs = p.createVisualShape(p.GEOM_SPHERE, radius=0.25, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
        ids.append(p.createMultiBody(0, -1, vs, basePosition=pw.tolist(), physicsClientId=client))
        centres.append(pw)
    return ids, np.array(centres)


@pytest.mark.parametrize("kind", ["tiny", "egl"])
@pytest.mark.parametrize("size", [(640, 480), (320, 240)])
def test_render_matches_projection(kind: str, size: tuple[int, int]) -> None:
    """Segmentation centroids of spheres rendered through the camera's matrices agree with project_world to
    well under a pixel (TinyRenderer's half-pixel corner sampling is compensated in Renderer)."""
    cam = Camera(mount=MOUNTS[1]).scaled(*size)
    client = p.connect(p.DIRECT)
    try:
        assert prepare_client(client, kind) == kind
        T = vehicle_pose_matrix(1.0, 2.0, 0.3)
        ids, centres = _sphere_scene(client, T, np.random.default_rng(0))
        r = Renderer(client, cam, kind)
        assert r.kind == kind
        res = r.render(T)
        assert res.rgb.shape == (size[1], size[0], 3) and res.seg.shape == (size[1], size[0])
        uv, _ = cam.project_world(centres, T)
        errs = []
        for body, target in zip(ids, uv):
            vv, uu = np.nonzero(res.seg == body)
            if len(uu) >= 20:  # a sphere centroid is its centre's projection up to ~0.1 px at these sizes
                errs.append([uu.mean() - target[0], vv.mean() - target[1]])
        errs = np.array(errs)
        assert len(errs) >= 6
        assert np.max(np.abs(errs)) < 0.5
        assert np.max(np.abs(errs.mean(axis=0))) < 0.15
        # Sphere pixels are white-ish, background is the clear colour.
        body_px = res.rgb[res.seg == ids[0]]
        assert body_px.size and body_px.mean() > 100
    finally:
        release_client(client)
        p.disconnect(client)
