"""World: independent PyBullet clients, scenery bodies, the invisible host, contacts, fixed stepping and
exact lane ground truth."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from bulletdrive.sim.camera import Camera, CameraMount
from bulletdrive.sim.world import World, WorldConfig
from bulletdrive.track import TrackSpec, generate_track, load_track
from bulletdrive.types import VehicleState


@pytest.fixture(scope="module")
def track7():
    return load_track("track7")


@pytest.fixture(scope="module")
def hilly():
    return generate_track(
        TrackSpec(
            seed=3,
            length_m=900.0,
            lanes=2,
            min_radius_m=40.0,
            elevation_m=4.0,
            banking_rad=0.05,
            name="hilly",
        )
    )


def _body_xy(world: World, vehicle) -> np.ndarray:
    pos, _ = p.getBasePositionAndOrientation(vehicle.body_id, physicsClientId=world.client)
    return np.array(pos)


def test_two_worlds_in_one_process_are_independent(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny")) as a, World(track7, WorldConfig(renderer="tiny")) as b:
        assert a.client != b.client
        ha = a.spawn_host(100.0, 0, speed_mps=10.0)
        hb = b.spawn_host(100.0, 2, speed_mps=20.0)
        b_before = hb.state
        a.step(100)
        assert a.t == pytest.approx(1.0) and b.t == 0.0
        assert hb.state.x == b_before.x and hb.state.y == b_before.y
        # The PyBullet body of each host follows its own world's state.
        np.testing.assert_allclose(_body_xy(a, ha)[:2], [ha.state.x, ha.state.y], atol=1e-9)
        np.testing.assert_allclose(_body_xy(b, hb)[:2], [b_before.x, b_before.y], atol=1e-9)
        a.close()
        b.step(10)  # the other world keeps working after one is closed
        assert b.t == pytest.approx(0.1)
        assert hb.state.x != b_before.x


def test_scenery_has_one_body_per_lane_line(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny")) as w:
        assert sorted(w.line_bodies.values()) == list(range(track7.n_lanes + 1))
        assert set(w.scenery_bodies) >= {"road", "ground"}
        for body in w.line_bodies:
            assert p.getVisualShapeData(body, physicsClientId=w.client)  # a real visual body


def _seg_behind(world: World, T_host: np.ndarray) -> np.ndarray:
    """Segmentation of a low-res camera 10 m behind the host, looking at it."""
    cam = Camera(width=80, height=60, mount=CameraMount(x_m=-10.0, z_m=2.0, pitch_rad=math.radians(5.0)))
    _, _, _, _, seg = p.getCameraImage(
        cam.width,
        cam.height,
        cam.view_matrix(T_host),
        cam.projection_matrix(),
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=world.client,
    )
    return np.asarray(seg).reshape(cam.height, cam.width)


@pytest.mark.parametrize("visible", [False, True])
def test_host_has_no_visual_shape_by_default(track7, visible: bool) -> None:
    with World(track7, WorldConfig(renderer="tiny", host_visible=visible)) as w:
        host = w.spawn_host(200.0, 1)
        seen = host.body_id in np.unique(_seg_behind(w, host.pose_matrix()))
        assert seen == visible
        # Ego camera: never its own body, even when visible=False and the host is the only car.
        cam = Camera(width=80, height=60)
        _, _, _, _, seg = p.getCameraImage(
            80,
            60,
            cam.view_matrix(host.pose_matrix()),
            cam.projection_matrix(),
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=w.client,
        )
        if not visible:
            assert host.body_id not in np.unique(seg)
        # The collision shape is there either way.
        assert p.getCollisionShapeData(host.body_id, -1, physicsClientId=w.client)


def test_contacts_are_exact_box_contacts(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False)) as w:
        host = w.spawn_host(500.0, 1, speed_mps=0.0)
        other = w.spawn_agents(1)[0]
        hs = host.state
        width = host.params.width_m
        nx, ny = -math.sin(hs.yaw), math.cos(hs.yaw)
        for gap, touching in ((0.01, False), (-0.01, True)):
            other.state = VehicleState(x=hs.x + (width + gap) * nx, y=hs.y + (width + gap) * ny, yaw=hs.yaw)
            assert w.contacts() == ([(host.id, other.id)] if touching else [])
        # Contacts are detected while stepping, as events.
        other.state = VehicleState(x=hs.x + (width - 0.2) * nx, y=hs.y + (width - 0.2) * ny, yaw=hs.yaw)
        w.step(1)
        assert [e[1:] for e in w.contact_events] == [(host.id, other.id)]


def test_fixed_step_and_body_poses_follow_the_model(track7) -> None:
    with World(track7, WorldConfig(renderer="tiny", n_agents=3)) as w:
        host = w.spawn_host(0.0, 1, speed_mps=12.0)
        w.spawn_agents()
        host.command(0.02, 0.5)
        w.step(250)
        assert w.t == pytest.approx(2.5, abs=1e-12)
        assert host.state.vx == pytest.approx(12.0 + 0.5 * 2.5, rel=1e-9)
        assert host.state.steer == pytest.approx(0.02, abs=1e-6)
        for v in w.vehicles:
            st = v.state
            pos, q = p.getBasePositionAndOrientation(v.body_id, physicsClientId=w.client)
            assert pos[0] == pytest.approx(st.x, abs=1e-9) and pos[1] == pytest.approx(st.y, abs=1e-9)
            yaw = p.getEulerFromQuaternion(q)[2]
            assert math.remainder(yaw - st.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
            np.testing.assert_allclose(v.pose_matrix()[:3, 3], pos, atol=1e-9)


@pytest.mark.parametrize("s, lane, offset", [(37.0, 0, 0.4), (1234.5, 1, -0.7), (3000.0, 2, 1.1)])
def test_ground_truth_is_exact(track7, s: float, lane: int, offset: float) -> None:
    with World(track7, WorldConfig(renderer="tiny", scenery=False)) as w:
        host = w.spawn_host(s, lane, offset_m=offset)
        gt = w.ground_truth(host)
        assert gt.lane == lane and gt.s_m == pytest.approx(s, abs=1e-3)
        assert gt.offset_m == pytest.approx(offset, abs=1e-3)
        assert gt.heading_rad == pytest.approx(0.0, abs=1e-9)
        dc = track7.lane_center_d(lane)
        assert gt.curvature_1pm == pytest.approx(track7.curvature_at(s, dc), abs=1e-12)
        assert gt.lane_width_m == track7.lane_width_m
        # A yawed car: ψ is the yaw minus the lane tangent.
        st = host.state
        st.yaw += 0.05
        host.state = st
        assert w.ground_truth(host).heading_rad == pytest.approx(0.05, abs=1e-9)
        # The incrementally tracked lane coordinates agree with Track.frenet.
        sd = w.lane_coordinates()
        assert sd[0][host.id] == pytest.approx(gt.s_m, abs=1e-3)
        assert sd[1][host.id] == pytest.approx(dc + offset, abs=1e-3)


def test_pose_matrix_follows_elevation_and_banking(hilly) -> None:
    with World(hilly, WorldConfig(renderer="tiny", scenery=False)) as w:
        s = float(np.argmax(np.abs(hilly.curvature(np.arange(0.0, 900.0)))))  # in the tightest corner
        host = w.spawn_host(s, 1, offset_m=0.3)
        T = host.pose_matrix()
        d = hilly.lane_center_d(1) + 0.3
        assert T[2, 3] == pytest.approx(float(hilly.pose(s, d)[2]), abs=1e-6)
        # Roll about the forward axis equals the bank; the car's z axis is the road normal.
        roll = math.atan2(T[2, 1], T[2, 2])
        assert roll == pytest.approx(float(hilly.bank(s)), abs=1e-6)
        h = 0.5
        slope = (hilly.pose(s + h, d)[2] - hilly.pose(s - h, d)[2]) / (2 * h)
        assert T[2, 0] == pytest.approx(math.sin(math.atan(slope)), abs=1e-4)  # nose up on a climb


def test_spawned_agents_are_deterministic_and_on_free_slots(track7) -> None:
    def layout(seed: int) -> np.ndarray:
        with World(track7, WorldConfig(renderer="tiny", scenery=False, seed=seed)) as w:
            w.spawn_host(300.0, 1)
            w.spawn_agents()
            w.step(200)
            return np.array([[v.state.x, v.state.y, v.state.vx] for v in w.vehicles])

    a, b, c = layout(5), layout(5), layout(6)
    assert a.shape == (7, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_car_meshes_are_closed_obj_files_and_cars_render(track7, tmp_path) -> None:
    from bulletdrive.sim.cars import CAR_COLORS, car_mesh_files
    from bulletdrive.types import VehicleParams

    paint, dark = car_mesh_files(VehicleParams(), root=tmp_path)
    for obj in (paint, dark):
        text = obj.read_text()
        verts = np.array(
            [[float(x) for x in ln.split()[1:]] for ln in text.splitlines() if ln.startswith("v ")]
        )
        assert len(verts) > 0 and text.count("\nf ") > 0
        params = VehicleParams()
        assert verts[:, 2].min() >= 0.0 and verts[:, 2].max() <= params.height_m + 1e-9
        assert np.abs(verts[:, 1]).max() <= 0.5 * params.width_m + 0.011
    assert car_mesh_files(VehicleParams(), root=tmp_path) == (paint, dark)  # cached, same paths
    with World(track7, WorldConfig(renderer="tiny", n_agents=3)) as w:
        host = w.spawn_host(200.0, 1)
        a = w.spawn_agent(215.0, 1, speed_mps=10.0)
        assert a.color == CAR_COLORS[0]
        seg = _seg_behind(w, host.pose_matrix())
        assert a.body_id in np.unique(seg)  # the agent 15 m ahead is drawn


def test_too_many_agents_is_a_bad_input() -> None:
    from bulletdrive.errors import BadInput

    small = generate_track(TrackSpec(seed=2, length_m=600.0, lanes=1, min_radius_m=50.0))
    with (
        World(small, WorldConfig(renderer="tiny", scenery=False)) as w,
        pytest.raises(BadInput, match="agents: only 18 of 30"),
    ):
        w.spawn_agents(30)


@pytest.mark.parametrize("kind", ["egl", "tiny"])
def test_a_reused_client_renders_what_a_fresh_one_renders(track7, kind: str) -> None:
    """``reuse_client``: the next World takes the reset client (its EGL plugin kept) and renders the same
    image and segmentation as a World on a new client, after a different world lived on it."""
    from bulletdrive.sim import render

    def frame(track, reuse: bool, seed: int) -> tuple[int, np.ndarray, np.ndarray]:
        with World(track, WorldConfig(renderer=kind, n_agents=3, seed=seed), reuse_client=reuse) as w:
            host = w.spawn_host(120.0, 0, speed_mps=15.0)
            w.spawn_agents(3, rng=np.random.default_rng(seed))
            w.step(20)
            with render.Renderer(w, Camera().scaled(160, 120), kind) as r:
                res = r.render(host.pose_matrix())
            return w.client, res.rgb, res.seg

    render.close_spare_clients()
    try:
        first, _, _ = frame(load_track("train-2"), True, 1)  # another track and cars on the client first
        assert render._SPARE_CLIENTS[kind] == [first]
        again, rgb, seg = frame(track7, True, 5)
        assert again == first and render._SPARE_CLIENTS[kind] == [first]
        if kind == "egl":
            assert first in render._EGL_PLUGINS  # kept loaded, not reloaded
        render.close_spare_clients()
        assert not render._SPARE_CLIENTS
        with pytest.raises(p.error):
            p.getNumBodies(physicsClientId=first)
        _, rgb_new, seg_new = frame(track7, False, 5)  # a new client, disconnected at close
        assert not render._SPARE_CLIENTS
        np.testing.assert_array_equal(rgb, rgb_new)
        np.testing.assert_array_equal(seg, seg_new)
    finally:
        render.close_spare_clients()


def test_unloading_an_egl_plugin_disconnects_the_spare_clients(track7) -> None:
    """Unloading one client's EGL plugin ends the process's EGL display for the others (a render there then
    crashes): a spare client is disconnected with it, and the next World gets a working new one."""
    from bulletdrive.sim import render

    render.close_spare_clients()
    try:
        with World(track7, WorldConfig(renderer="egl", scenery=False), reuse_client=True) as w:
            kept = w.client
        assert render._SPARE_CLIENTS["egl"] == [kept]
        raw = p.connect(p.DIRECT)  # a client of its own, its plugin loaded and unloaded by a Renderer
        try:
            with render.Renderer(raw, Camera().scaled(64, 48), "egl") as r:
                assert r.kind == "egl" and kept in render._EGL_PLUGINS and raw in render._EGL_PLUGINS
        finally:
            p.disconnect(raw)
        assert not render._SPARE_CLIENTS.get("egl") and kept not in render._EGL_PLUGINS
        with World(track7, WorldConfig(renderer="egl", n_agents=1)) as w:
            host = w.spawn_host(120.0, 0)
            w.spawn_agents(1, rng=np.random.default_rng(0))
            with render.Renderer(w, Camera().scaled(64, 48), "egl") as r:
                assert (r.render(host.pose_matrix()).seg >= 0).any()
    finally:
        render.close_spare_clients()
