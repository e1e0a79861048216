"""Renderer back ends: TinyRenderer and EGL both render RGB + segmentation, auto falls back to TinyRenderer
when EGL cannot load, lighting changes shading, and the segmentation decoder handles link-index masks."""

from __future__ import annotations

import logging
import sys

import numpy as np
import pybullet as p
import pytest

from bulletdrive.sim import render
from bulletdrive.sim.camera import Camera, vehicle_pose_matrix
from bulletdrive.sim.render import Lighting, Renderer, RendererUnavailable, decode_segmentation

CAM = Camera().scaled(160, 120)


def _scene(client: int) -> tuple[int, int]:
    ground = p.createMultiBody(
        0,
        -1,
        p.createVisualShape(
            p.GEOM_BOX, halfExtents=[50, 50, 0.01], rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=client
        ),
        basePosition=[0, 0, -0.01],
        physicsClientId=client,
    )
    box = p.createMultiBody(
        0,
        -1,
        p.createVisualShape(
            p.GEOM_BOX, halfExtents=[1, 1, 1], rgbaColor=[1, 0, 0, 1], physicsClientId=client
        ),
        basePosition=[15, 0, 1],
        physicsClientId=client,
    )
    return ground, box


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    yield c
    render.release_client(c)
    p.disconnect(c)


@pytest.mark.parametrize("kind", ["tiny", "egl"])
def test_both_back_ends_render_rgb_and_segmentation(client: int, kind: str) -> None:
    assert render.prepare_client(client, kind) == kind
    ground, box = _scene(client)
    r = Renderer(client, CAM, kind)
    res = r.render(np.eye(4))
    assert res.rgb.dtype == np.uint8 and res.seg.dtype == np.int32
    assert set(np.unique(res.seg)) == {-1, ground, box}
    red = res.rgb[res.seg == box].astype(int)
    assert red[:, 0].mean() > 100 and red[:, 1].mean() < 30  # the box is red
    # The box is centred in the image (it sits on the optical axis' azimuth).
    _, uu = np.nonzero(res.seg == box)
    assert abs(uu.mean() - CAM.cx) < 0.5


@pytest.mark.parametrize("kind", ["tiny", "egl"])
def test_rgb_only_render_skips_segmentation(client: int, kind: str) -> None:
    render.prepare_client(client, kind)
    _scene(client)
    r = Renderer(client, CAM, kind)
    full, rgb_only = r.render(np.eye(4)), r.render(np.eye(4), segmentation=False)
    assert rgb_only.seg is None
    np.testing.assert_array_equal(rgb_only.rgb, full.rgb)


def test_tiny_and_egl_segment_the_same_pixels(client: int) -> None:
    render.prepare_client(client, "egl")
    _scene(client)
    T = vehicle_pose_matrix(0.0, 1.0, 0.1)
    seg_egl = Renderer(client, CAM, "egl").render(T).seg
    seg_tiny = Renderer(client, CAM, "tiny").render(T).seg
    assert np.mean(seg_egl != seg_tiny) < 0.01


@pytest.mark.parametrize("preference", [None, "egl"])
def test_auto_falls_back_to_tiny_when_egl_cannot_load(client: int, monkeypatch, caplog, preference) -> None:
    if preference is None:
        monkeypatch.delenv("BULLETDRIVE_RENDERER", raising=False)
    else:
        monkeypatch.setenv("BULLETDRIVE_RENDERER", preference)

    def broken(_client: int) -> int:
        raise RendererUnavailable("no EGL display (test)")

    monkeypatch.setattr(render, "_load_egl_plugin", broken)
    with caplog.at_level(logging.WARNING, logger="bulletdrive.sim.render"):
        kind = render.prepare_client(client, "auto")
    assert kind == "tiny"
    assert any("falling back to TinyRenderer" in rec.message for rec in caplog.records)
    _scene(client)
    r = Renderer(client, CAM, "auto")
    assert r.kind == "tiny" and (r.render(np.eye(4)).seg >= 0).any()
    with pytest.raises(RendererUnavailable):
        render.prepare_client(client, "egl")


def test_auto_prefers_egl(client: int, monkeypatch) -> None:
    monkeypatch.delenv("BULLETDRIVE_RENDERER", raising=False)
    assert render.prepare_client(client, "auto") == "egl"
    _scene(client)
    assert Renderer(client, CAM, "auto").kind == "egl"


def test_auto_can_be_told_to_use_tiny(client: int, monkeypatch) -> None:
    monkeypatch.setenv("BULLETDRIVE_RENDERER", "tiny")
    assert render.prepare_client(client, "auto") == "tiny"
    assert Renderer(client, CAM, "auto").kind == "tiny"


def test_egl_plugin_output_is_silenced(capfd) -> None:
    c = p.connect(p.DIRECT)
    try:
        assert render.prepare_client(c, "egl") == "egl"
        _scene(c)
        Renderer(c, CAM, "egl").render(np.eye(4))
    finally:
        render.release_client(c)
        p.disconnect(c)
    out, err = capfd.readouterr()
    assert "GL_VENDOR" not in out and "EGL" not in out and "ven =" not in out


def test_egl_on_an_unprepared_populated_client_is_refused(client: int) -> None:
    _scene(client)
    with pytest.raises(RendererUnavailable, match="prepare_client"):
        Renderer(client, CAM, "egl")


def test_unknown_kind_is_rejected(client: int) -> None:
    with pytest.raises(ValueError, match="renderer must be one of"):
        Renderer(client, CAM, "opengl")


def test_lighting_changes_shading_not_segmentation(client: int) -> None:
    _scene(client)
    r = Renderer(client, CAM, "tiny")
    a = r.render(np.eye(4), lighting=Lighting(ambient=0.8, diffuse=0.2))
    b = r.render(np.eye(4), lighting=Lighting(ambient=0.3, diffuse=0.3, color=(1.0, 0.8, 0.6)))
    assert np.array_equal(a.seg, b.seg)
    ground = a.seg == 0
    assert a.rgb[ground].mean() > b.rgb[ground].mean() + 10
    assert Lighting.from_dict(Lighting(direction=(1, 2, 3)).to_dict()) == Lighting(direction=(1, 2, 3))


def test_egl_shadow_map_pass_follows_lighting_shadow(client: int) -> None:
    """The EGL plugin ignores getCameraImage's shadow flag; the renderer sets the plugin's own switch from
    Lighting.shadow (off by default: the pass costs more than the frame on llvmpipe) and the labels stay."""
    render.prepare_client(client, "egl")
    _scene(client)
    r = Renderer(client, CAM, "egl")
    T = vehicle_pose_matrix(0.0, 1.0, 0.1)
    off = r.render(T)
    switch = render.egl_shadow_switch()
    assert switch is not None and switch.value is False
    assert render.egl_shadow_pass() is False  # what bench records
    on = r.render(T, lighting=Lighting(shadow=True))
    assert switch.value is True
    again = r.render(T)
    assert switch.value is False
    np.testing.assert_array_equal(again.rgb, off.rgb)
    np.testing.assert_array_equal(on.seg, off.seg)
    # this scene lies at the world origin, inside the light's shadow map: the pass shades it differently
    assert np.abs(on.rgb.astype(int) - off.rgb).mean() > 1.0


def test_shadow_switch_lookup_refuses_a_file_without_the_flag() -> None:
    assert render._find_shadow_switch(sys.executable) is None


def test_render_is_deterministic(client: int) -> None:
    _scene(client)
    r = Renderer(client, CAM, "tiny")
    a, b = r.render(np.eye(4)), r.render(np.eye(4))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.seg, b.seg)


def test_decode_segmentation_with_link_index() -> None:
    raw = np.array([[-1, 5, 5 + (1 << 24)], [7 + (3 << 24), 0, 2]], dtype=np.int32)
    assert decode_segmentation(raw).tolist() == [[-1, 5, 5], [7, 0, 2]]
