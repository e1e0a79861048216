"""Ego-camera rendering: RGB and the segmentation mask (PyBullet body ids) from one ``getCameraImage`` call,
through the one camera model (:class:`bulletdrive.sim.camera.Camera` supplies the view/projection matrices).

Two back ends: ``egl`` (PyBullet's EGL plugin, loaded per physics client by :func:`prepare_client` before
any body exists; on a machine without a GPU it runs on Mesa's llvmpipe) and ``tiny`` (TinyRenderer, pure
CPU). ``auto`` tries EGL and falls back to TinyRenderer with a log line when the plugin cannot load
(``BULLETDRIVE_RENDERER=tiny`` makes it pick TinyRenderer directly). EGL is the faster of the two on a real
track scene here, even on llvmpipe (docs/benchmarks.md). Both render through the same camera matrices and
agree with ``Camera.project_world`` to well under a pixel (TinyRenderer's half-pixel offset is compensated).
A camera with lens distortion is rendered as the pinhole image of ``Camera.render_camera()`` (same focal
lengths, the margin the lens needs) and resampled to the distorted image with ``Camera.remap_maps()`` (built
once per camera): bilinear for RGB, nearest for the segmentation, so labels stay exact body ids.
Do not mix renderers inside one dataset: they differ in colour and shading.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import pkgutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import pybullet as p

from bulletdrive.sim.camera import Camera

log = logging.getLogger(__name__)

RendererKind = Literal["auto", "egl", "tiny"]
RENDERER_KINDS: tuple[str, ...] = ("auto", "egl", "tiny")


@dataclass(frozen=True)
class Lighting:
    """Scene light for one render (PyBullet's single directional light); domain randomisation draws these."""

    direction: tuple[float, float, float] = (0.3, -0.4, 1.0)
    """Direction towards the light in the world frame (not normalised; z up)."""
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Light colour RGB in [0, 1]."""
    distance_m: float = 100.0
    """Light distance (shadow map placement) [m]."""
    ambient: float = 0.6
    """Ambient coefficient."""
    diffuse: float = 0.35
    """Diffuse coefficient."""
    specular: float = 0.05
    """Specular coefficient."""
    shadow: bool = False
    """Cast shadows (slower): TinyRenderer's shadows; with EGL the plugin's own shadow-map pass
    (:func:`egl_shadow_switch`), which only shades near the world origin and costs about a frame on llvmpipe."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "direction": list(self.direction),
            "color": list(self.color),
            "distance_m": self.distance_m,
            "ambient": self.ambient,
            "diffuse": self.diffuse,
            "specular": self.specular,
            "shadow": self.shadow,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Lighting:
        return cls(
            direction=tuple(d["direction"]),
            color=tuple(d["color"]),
            distance_m=float(d["distance_m"]),
            ambient=float(d["ambient"]),
            diffuse=float(d["diffuse"]),
            specular=float(d["specular"]),
            shadow=bool(d["shadow"]),
        )


@dataclass
class RenderResult:
    """One render: ``rgb`` (H, W, 3) uint8 and ``seg`` (H, W) int32 PyBullet body unique ids (-1: nothing;
    None when the render skipped the segmentation pass)."""

    rgb: np.ndarray
    seg: np.ndarray | None
    depth: np.ndarray | None = None
    """(H, W) float32 OpenGL depth buffer in [0, 1] (1: background), when the render was asked for it."""


class RendererUnavailable(RuntimeError):
    """The requested rendering back end cannot run in this process."""


def _egl_plugin_path() -> str:
    """File name of PyBullet's EGL renderer plugin (raises RendererUnavailable when not installed)."""
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        raise RendererUnavailable("pybullet's eglRenderer plugin is not installed")
    return loader.get_filename()  # type: ignore[union-attr]


@contextlib.contextmanager
def _quiet_fds() -> Iterator[None]:
    """Silence the C-level stdout/stderr of the EGL plugin (it prints its GL vendor/version on load and a
    line on unload), so that ``--json`` output on stdout stays clean."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError):
            pass
    saved: list[tuple[int, int]] = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
            except OSError:
                pass
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def _load_egl_plugin(client: int) -> int:
    """Load the EGL plugin into ``client``; returns the plugin id (raises RendererUnavailable on failure)."""
    path = _egl_plugin_path()
    with _quiet_fds():
        plugin = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=client)
    if plugin < 0:
        raise RendererUnavailable("pybullet could not load the eglRenderer plugin (no EGL display?)")
    return plugin


_SHADOW_SWITCH: list[Any] = []  # [] until looked up, then [ctypes.c_bool or None]


def egl_shadow_switch() -> Any:
    """The EGL plugin's shadow-map switch as a ``ctypes.c_bool`` in the loaded plugin, or None.

    PyBullet's EGL plugin ignores ``getCameraImage(shadow=...)``: its OpenGL renderer draws a shadow map from
    the light before every frame while its global ``useShadowMap`` is true, the default. On llvmpipe that pass
    costs about as much as the frame itself (``scripts/bench_egl_shadow_pass.py``: a 640x480 realistic RGB render
    27.3 -> 18.0 ms with it off, the image changing by 0.17 / 255 on average, mostly on vertical faces and near
    the world origin where the map lies; docs/benchmarks.md), so :meth:`Renderer.render` sets the switch to ``Lighting.shadow`` (False unless asked).
    The flag is a local symbol of the plugin: found in the plugin file's symbol table (pyelftools) and read
    at the library's load address (``dlinfo``). None (renders keep the plugin's shadow pass) when the plugin
    is not loaded in this process, its symbols are stripped, or the flag does not read as a bool."""
    if _SHADOW_SWITCH:
        return _SHADOW_SWITCH[0]
    if not _EGL_PLUGINS:  # not loaded yet: look again once a client has it
        return None
    switch = None
    try:
        switch = _find_shadow_switch(_egl_plugin_path())
    except Exception as e:  # noqa: BLE001 - any failure leaves the plugin as it is
        log.debug("EGL shadow switch not found: %s", e)
    if switch is None:
        log.debug("EGL shadow switch not found; EGL frames keep the plugin's shadow-map pass")
    _SHADOW_SWITCH.append(switch)
    return switch


def egl_shadow_pass() -> bool | None:
    """Whether this process's EGL frames draw the plugin's shadow-map pass when ``Lighting.shadow`` is False:
    False once :func:`egl_shadow_switch` was found (renders turn the pass off), True where it was not (the
    plugin's default stays), None before an EGL plugin was loaded here. ``bulletdrive bench`` records it."""
    return None if not _SHADOW_SWITCH else _SHADOW_SWITCH[0] is None


def _find_shadow_switch(path: str) -> Any:
    import ctypes
    import ctypes.util

    from elftools.elf.elffile import ELFFile

    with open(path, "rb") as fh:
        symtab = ELFFile(fh).get_section_by_name(".symtab")
        syms = symtab.get_symbol_by_name("useShadowMap") if symtab is not None else None
        if not syms or syms[0]["st_info"]["type"] != "STT_OBJECT" or syms[0]["st_size"] != 1:
            return None
        offset = int(syms[0]["st_value"])
    try:  # the plugin must already be in memory (RTLD_NOLOAD): p.loadPlugin dlopen()ed this file
        handle = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NOW)._handle
    except OSError:
        return None
    libdl = ctypes.CDLL(ctypes.util.find_library("dl") or None)
    link_map = ctypes.c_void_p()
    rtld_di_linkmap = 2
    if libdl.dlinfo(ctypes.c_void_p(handle), rtld_di_linkmap, ctypes.byref(link_map)) != 0 or not link_map.value:
        return None
    load_bias = ctypes.c_size_t.from_address(link_map.value).value  # struct link_map's first field, l_addr
    byte = ctypes.c_uint8.from_address(load_bias + offset)
    return ctypes.c_bool.from_address(load_bias + offset) if byte.value in (0, 1) else None


def default_auto_kind() -> str:
    """What ``auto`` tries first: ``BULLETDRIVE_RENDERER`` when set to egl/tiny, else ``egl`` (measured
    faster than TinyRenderer on a track scene even on Mesa llvmpipe, docs/benchmarks.md)."""
    env = os.environ.get("BULLETDRIVE_RENDERER", "").strip().lower()
    return env if env in ("egl", "tiny") else "egl"


# EGL plugin id per prepared physics client. Keyed by client id, so worlds never share state; an entry is
# dropped by release_client().
_EGL_PLUGINS: dict[int, int] = {}


def prepare_client(client: int, kind: RendererKind | str = "auto") -> str:
    """Get ``client`` ready to render with ``kind`` and return the resolved kind ("egl" or "tiny").

    Call right after ``p.connect`` and before creating any body: PyBullet's EGL plugin only sees bodies
    created after it is loaded. ``egl`` raises RendererUnavailable when the plugin cannot load; ``auto``
    tries EGL (unless ``BULLETDRIVE_RENDERER=tiny``) and falls back to TinyRenderer with a log line when it
    cannot load."""
    if kind not in RENDERER_KINDS:
        raise ValueError(f"renderer must be one of {', '.join(RENDERER_KINDS)}, got {kind!r}")
    if kind == "tiny":
        return "tiny"
    if client in _EGL_PLUGINS:
        return "egl"
    if kind == "auto" and default_auto_kind() == "tiny":
        log.debug("renderer auto -> tiny (BULLETDRIVE_RENDERER=tiny)")
        return "tiny"
    try:
        _EGL_PLUGINS[client] = _load_egl_plugin(client)
    except Exception as e:
        if kind == "egl":
            raise RendererUnavailable(f"EGL renderer unavailable: {e}") from e
        log.warning("renderer auto: EGL unavailable (%s); falling back to TinyRenderer", e)
        return "tiny"
    egl_shadow_switch()  # looked up once per process, here rather than in the first frame
    log.debug("renderer %s -> egl", kind)
    return "egl"


def release_client(client: int) -> None:
    """Unload the EGL plugin of ``client`` (no-op when none is loaded or the client is gone).

    Unloading one client's EGL plugin ends the process's EGL display for every other client that has it
    loaded (measured: the next render in such a client crashes the process; unloading it is safe), so the
    spare clients (:func:`disconnect_client` with ``keep``) are disconnected with it. Two Worlds rendering
    with EGL at the same time in one process have the same problem once either closes: use one at a time."""
    plugin = _EGL_PLUGINS.pop(client, None)
    if plugin is None:
        return
    with _quiet_fds():
        try:
            p.unloadPlugin(plugin, physicsClientId=client)
        except p.error:
            pass
    for spare in _SPARE_CLIENTS.pop("egl", []):
        _end(spare)


# Clients kept for reuse: resolved kind -> reset clients. A collection worker builds one World per work unit;
# taking a reset client with the EGL plugin already loaded saves the connect and the plugin load (about 0.15 s
# of a unit's 0.3 s world set-up, docs/benchmarks.md), and a drive's next World (a Gym reset) the same.
_SPARE_CLIENTS: dict[str, list[int]] = {}


def connect_client(kind: RendererKind | str = "auto") -> tuple[int, str]:
    """A DIRECT client prepared for ``kind`` (:func:`prepare_client`): ``(client, resolved kind)``. A client
    of that kind that :func:`disconnect_client` kept is taken first (an empty simulation, as
    ``p.resetSimulation`` leaves it, with its EGL plugin loaded): it renders exactly what a new one would,
    and the process then holds one EGL plugin, not two (see :func:`release_client`)."""
    want = kind if kind != "auto" else default_auto_kind()
    spare = _SPARE_CLIENTS.get(want)
    if spare:
        return spare.pop(), want
    client = p.connect(p.DIRECT)
    try:
        return client, prepare_client(client, kind)
    except BaseException:
        _disconnect(client)
        raise


def disconnect_client(client: int, kind: str, keep: bool = False) -> None:
    """End ``client`` (from :func:`connect_client`): ``keep`` resets its simulation and keeps it for the next
    :func:`connect_client` of ``kind`` in this process (until exit); else its plugin is unloaded and it is
    disconnected."""
    global _SPARES_AT_EXIT
    if keep:
        try:
            p.resetSimulation(physicsClientId=client)
        except p.error:
            pass
        else:
            if not _SPARES_AT_EXIT:
                atexit.register(close_spare_clients)
                _SPARES_AT_EXIT = True
            _SPARE_CLIENTS.setdefault(kind, []).append(client)
            return
    _end(client)


_SPARES_AT_EXIT = False


def _disconnect(client: int) -> None:
    try:
        p.disconnect(physicsClientId=client)
    except p.error:
        pass


def _end(client: int) -> None:
    """Unload ``client``'s plugin (if any) and disconnect it."""
    release_client(client)
    _disconnect(client)


def close_spare_clients() -> None:
    """Disconnect the clients kept for reuse (run at exit)."""
    while _SPARE_CLIENTS:
        for c in _SPARE_CLIENTS.popitem()[1]:
            _end(c)


class Renderer:
    """Renders the ego camera of one PyBullet client.

    ``world_or_client`` is a World (its ``client`` is used) or a raw PyBullet client id. ``kind``: ``egl``
    (the client must have been prepared with :func:`prepare_client` before its bodies were created; raises
    RendererUnavailable otherwise), ``tiny``, or ``auto`` (EGL when the client was prepared for it, else
    TinyRenderer). ``.kind`` is the resolved back end.
    """

    def __init__(
        self,
        world_or_client: Any,
        camera: Camera,
        kind: RendererKind | str = "auto",
        lighting: Lighting | None = None,
    ) -> None:
        if kind not in RENDERER_KINDS:
            raise ValueError(f"renderer must be one of {', '.join(RENDERER_KINDS)}, got {kind!r}")
        self.client: int = int(getattr(world_or_client, "client", world_or_client))
        self.camera = camera
        self.lighting = lighting or Lighting()
        prepared = self.client in _EGL_PLUGINS
        self._owns_plugin = False
        """Whether this renderer loaded the client's EGL plugin (and so unloads it at :meth:`close`)."""
        if kind == "egl" and not prepared:
            n_bodies = p.getNumBodies(physicsClientId=self.client)
            if n_bodies:
                raise RendererUnavailable(
                    f"EGL needs prepare_client() before bodies are created; client {self.client} already has "
                    f"{n_bodies} bodies"
                )
            prepare_client(self.client, "egl")
            prepared = self._owns_plugin = True
        if kind == "auto" and not prepared:
            log.debug("renderer auto -> tiny (client %d not prepared for EGL)", self.client)
        self.kind: str = "egl" if kind != "tiny" and prepared else "tiny"

    def render(
        self, T_world_vehicle: np.ndarray, camera: Camera | None = None, lighting: Lighting | None = None,
        segmentation: bool = True, depth: bool = False,
    ) -> RenderResult:
        """Render the view of ``camera`` (default: the renderer's) mounted on a vehicle at ``T_world_vehicle``
        (4x4). Returns RGB and body-id segmentation from the same render; ``segmentation=False`` skips the
        segmentation pass (``seg`` None; EGL 14 % faster at 640x480 here, the same RGB); ``depth=True`` also returns
        the depth buffer (the realistic scene's sky, shadows and haze use it; resampled like ``seg`` for a
        distorted camera)."""
        out_cam = camera or self.camera
        cam = out_cam.render_camera() if out_cam.distorted else out_cam
        light = lighting or self.lighting
        w, h = cam.width, cam.height
        # TinyRenderer samples pixel corners, not centres: measured +0.5 px in u and -0.5 px in v against the
        # camera model (tests/sim/test_sim_camera.py); shifting the principal point cancels it.
        proj_cam = replace(cam, cx=cam.cx - 0.5, cy=cam.cy + 0.5) if self.kind == "tiny" else cam
        if self.kind == "egl" and (switch := egl_shadow_switch()) is not None:
            switch.value = bool(light.shadow)
        quiet = _quiet_fds() if self.kind == "egl" else contextlib.nullcontext()
        with quiet:  # the EGL plugin prints its GL vendor on every render
            _, _, rgba, zbuf, seg = p.getCameraImage(
                w,
                h,
                viewMatrix=cam.view_matrix(T_world_vehicle),
                projectionMatrix=proj_cam.projection_matrix(),
                renderer=p.ER_BULLET_HARDWARE_OPENGL if self.kind == "egl" else p.ER_TINY_RENDERER,
                flags=0 if segmentation else p.ER_NO_SEGMENTATION_MASK,
                lightDirection=list(light.direction),
                lightColor=list(light.color),
                lightDistance=light.distance_m,
                shadow=int(light.shadow),
                lightAmbientCoeff=light.ambient,
                lightDiffuseCoeff=light.diffuse,
                lightSpecularCoeff=light.specular,
                physicsClientId=self.client,
            )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        ids = decode_segmentation(np.asarray(seg, dtype=np.int32).reshape(h, w)) if segmentation else None
        z = np.asarray(zbuf, dtype=np.float32).reshape(h, w) if depth else None
        rgb = np.ascontiguousarray(rgba[:, :, :3])
        if out_cam.distorted:
            rgb, ids = distort_render(out_cam, rgb, ids)
            if z is not None:
                import cv2

                mx, my = out_cam.remap_maps()
                z = cv2.remap(z, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
        return RenderResult(rgb=rgb, seg=ids, depth=z)

    def close(self) -> None:
        """Unload the client's EGL plugin if this renderer loaded it (the World that prepared its client
        unloads it otherwise)."""
        if self._owns_plugin:
            release_client(self.client)
            self._owns_plugin = False

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def distort_render(camera: Camera, rgb: np.ndarray, seg: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Resample the pinhole render of ``camera.render_camera()`` (``rgb`` (h, w, 3), ``seg`` (h, w) or None)
    to the distorted image of ``camera``: bilinear RGB (black outside), nearest body ids (-1 outside)."""
    import cv2

    mx, my = camera.remap_maps()
    out = cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ids = None
    if seg is not None:
        ids = cv2.remap(seg, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
    return out, ids


def decode_segmentation(seg: np.ndarray) -> np.ndarray:
    """Body unique ids from a PyBullet segmentation buffer. With
    ``ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX`` a pixel holds ``uid + ((link + 1) << 24)``; the low 24
    bits are the body id. Background (-1) stays -1."""
    seg = np.asarray(seg, dtype=np.int32)
    out = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
    return out.astype(np.int32)
