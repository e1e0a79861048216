"""Camera files and presets: reading and writing the one camera model (:class:`bulletdrive.sim.camera.Camera`)
from a bulletdrive camera file (TOML or JSON, docs/formats.md "Camera files"), an OpenCV calibration
(``camera_matrix`` + ``dist_coeffs``), a ROS ``sensor_msgs/CameraInfo`` (message dict or
``camera_calibration`` YAML; distortion models ``plumb_bob`` and ``rational_polynomial``), or a preset name
(``bulletdrive/cameras/presets/NAME.toml``). Every value is validated; a bad one is a :class:`BadInput`
naming the file and the field (CLI exit 2).
"""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from bulletdrive.errors import BadInput

PRESET_DIR = Path(__file__).parent / "presets"
MAX_SIDE_PX = 8192
"""Largest accepted image width/height [px]."""
SUPPORTED_MODELS = {"none": (0,), "plumb_bob": (4, 5), "rational_polynomial": (8,)}
"""ROS distortion model -> accepted coefficient counts (OpenCV order)."""
_MOUNT_KEYS = ("x_m", "y_m", "z_m", "pitch_deg", "yaw_deg", "roll_deg")
_TOP_KEYS = ("name", "description", "width", "height", "fx", "fy", "cx", "cy", "fov_y_deg", "distortion_model",
             "distortion", "near_m", "far_m", "mount", "source")
# Sane ranges: (low, high) inclusive.
_MOUNT_RANGES = {"x_m": (-20.0, 20.0), "y_m": (-10.0, 10.0), "z_m": (0.05, 10.0), "pitch_deg": (-30.0, 60.0),
                 "yaw_deg": (-180.0, 180.0), "roll_deg": (-45.0, 45.0)}


def list_presets() -> list[str]:
    """Names of the shipped camera presets."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def _num(v: Any, where: str, positive: bool = False, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadInput(f"{where}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise BadInput(f"{where}: expected a finite number, got {v}")
    if positive and not v > 0:
        raise BadInput(f"{where}: expected a positive number, got {v:g}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise BadInput(f"{where}: {v:g} is outside the sane range [{lo:g}, {hi:g}]")
    return v


def _size(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
        raise BadInput(f"{where}: expected a whole number of pixels, got {v!r}")
    if not 1 <= int(v) <= MAX_SIDE_PX:
        raise BadInput(f"{where}: expected 1..{MAX_SIDE_PX} px, got {int(v)}")
    return int(v)


def _dist(v: Any, model: str, where: str) -> tuple[float, ...]:
    if model not in SUPPORTED_MODELS:
        raise BadInput(f"{where}distortion_model: {model!r} is not supported (supported: "
                       f"{', '.join(SUPPORTED_MODELS)})")
    if v is None:
        v = []
    if not isinstance(v, (list, tuple)):
        raise BadInput(f"{where}distortion: expected a list of numbers, got {v!r}")
    d = tuple(_num(x, f"{where}distortion[{i}]") for i, x in enumerate(v))
    if model == "none" and d and any(d):
        model = "plumb_bob" if len(d) in (4, 5) else "rational_polynomial" if len(d) == 8 else model
    if model == "rational_polynomial" and len(d) in (4, 5):
        d = d + (0.0,) * (8 - len(d))
    if model == "plumb_bob" and len(d) == 8 and not any(d[5:]):
        d = d[:5]
    if len(d) not in SUPPORTED_MODELS[model] and (d or model != "none"):
        raise BadInput(f"{where}distortion: {model} needs {' or '.join(map(str, SUPPORTED_MODELS[model]))} "
                       f"coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {len(d)}")
    return d


def _build(width: int, height: int, fx: float, fy: float, cx: float, cy: float, dist: tuple[float, ...],
           mount: Any, where: str, near_m: float = 0.1, far_m: float = 250.0, fov_y_deg: float | None = None):
    from bulletdrive.sim.camera import Camera

    for name, v, lim in (("cx", cx, width), ("cy", cy, height)):
        if not -lim <= v <= 2 * lim:
            raise BadInput(f"{where}{name}: principal point {v:g} is far outside the {width}x{height} image")
    if not 0 < near_m < far_m:
        raise BadInput(f"{where}near_m/far_m: expected 0 < near_m < far_m, got {near_m:g}, {far_m:g}")
    try:
        fov = fov_y_deg if fov_y_deg is not None else math.degrees(2 * math.atan(0.5 * height / fy))
        cam = Camera(width=width, height=height, fov_y_deg=fov,
                     mount=mount, fx=fx, fy=fy, cx=cx, cy=cy, dist=dist, near_m=near_m, far_m=far_m)
        cam.render_camera()  # a lens the renderer cannot produce is a bad file, not a crash later
    except ValueError as e:
        raise BadInput(f"{where}distortion: {e}") from None
    return cam


def _mount(d: Any, where: str):
    from bulletdrive.sim.camera import CameraMount

    if d is None:
        return CameraMount()
    if not isinstance(d, dict):
        raise BadInput(f"{where}mount: expected a table, got {d!r}")
    unknown = sorted(set(d) - set(_MOUNT_KEYS))
    if unknown:
        raise BadInput(f"{where}mount.{unknown[0]}: unknown key (valid keys: {', '.join(_MOUNT_KEYS)})")
    base = CameraMount()
    defaults = {"x_m": base.x_m, "y_m": base.y_m, "z_m": base.z_m, "pitch_deg": math.degrees(base.pitch_rad),
                "yaw_deg": math.degrees(base.yaw_rad), "roll_deg": math.degrees(base.roll_rad)}
    v = {k: _num(d.get(k, defaults[k]), f"{where}mount.{k}", lo=_MOUNT_RANGES[k][0], hi=_MOUNT_RANGES[k][1])
         for k in _MOUNT_KEYS}
    return CameraMount(x_m=v["x_m"], y_m=v["y_m"], z_m=v["z_m"], pitch_rad=math.radians(v["pitch_deg"]),
                       yaw_rad=math.radians(v["yaw_deg"]), roll_rad=math.radians(v["roll_deg"]))


def camera_from_table(d: dict[str, Any], where: str = ""):
    """A Camera from a bulletdrive camera table (the keys of docs/formats.md "Camera files"), strictly."""
    if not isinstance(d, dict):
        raise BadInput(f"{where}expected a table of camera keys")
    unknown = sorted(set(d) - set(_TOP_KEYS))
    if unknown:
        raise BadInput(f"{where}{unknown[0]}: unknown key (valid keys: {', '.join(_TOP_KEYS)})")
    for k in ("width", "height"):
        if k not in d:
            raise BadInput(f"{where}{k}: missing (image size in pixels)")
    w, h = _size(d["width"], f"{where}width"), _size(d["height"], f"{where}height")
    fov = None
    if "fx" in d or "fy" in d:
        if "fov_y_deg" in d:
            raise BadInput(f"{where}fov_y_deg: give either fx/fy or fov_y_deg, not both")
        fx = _num(d.get("fx", d.get("fy")), f"{where}fx", positive=True, hi=1e5)
        fy = _num(d.get("fy", d.get("fx")), f"{where}fy", positive=True, hi=1e5)
    else:
        fov = _num(d.get("fov_y_deg", 60.0), f"{where}fov_y_deg", lo=1.0, hi=170.0)
        fx = fy = 0.5 * h / math.tan(math.radians(fov) / 2)
        fov = float(fov)
    cx = _num(d.get("cx", (w - 1) / 2), f"{where}cx")
    cy = _num(d.get("cy", (h - 1) / 2), f"{where}cy")
    model = d.get("distortion_model", "none" if not d.get("distortion") else "plumb_bob")
    if not isinstance(model, str):
        raise BadInput(f"{where}distortion_model: expected a string, got {model!r}")
    dist = _dist(d.get("distortion"), model, where)
    for k in ("name", "description"):
        if k in d and not isinstance(d[k], str):
            raise BadInput(f"{where}{k}: expected a string")
    if "source" in d and not isinstance(d["source"], dict):
        raise BadInput(f"{where}source: expected a table")
    near = _num(d.get("near_m", 0.1), f"{where}near_m", positive=True)
    far = _num(d.get("far_m", 250.0), f"{where}far_m", positive=True)
    return _build(w, h, fx, fy, cx, cy, dist, _mount(d.get("mount"), where), where, near, far, fov)


def _matrix(v: Any, where: str) -> list[list[float]]:
    if isinstance(v, dict):  # OpenCV/ROS YAML {rows, cols, data}
        v = v.get("data")
    if isinstance(v, (list, tuple)) and len(v) == 9 and not isinstance(v[0], (list, tuple)):
        v = [list(v[0:3]), list(v[3:6]), list(v[6:9])]
    if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(r, (list, tuple)) and len(r) == 3
                                                                  for r in v)):
        raise BadInput(f"{where}: expected a 3x3 matrix (nested or 9 numbers)")
    K = [[_num(x, f"{where}[{i}][{j}]") for j, x in enumerate(r)] for i, r in enumerate(v)]
    if K[0][1] != 0 or K[1][0] != 0 or K[2] != [0.0, 0.0, 1.0]:
        raise BadInput(f"{where}: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
    return K


def camera_from_opencv(d: dict[str, Any], where: str = ""):
    """A Camera from an OpenCV calibration (``camera_matrix`` + ``dist_coeffs`` / ``distortion_coefficients``,
    size as ``image_width``/``image_height`` or ``width``/``height``) or a ROS ``camera_calibration`` YAML
    (same keys, plus ``distortion_model``). Optional ``mount`` table as in a camera file."""
    K = _matrix(d["camera_matrix"], f"{where}camera_matrix")
    w = _size(d.get("image_width", d.get("width")), f"{where}image_width")
    h = _size(d.get("image_height", d.get("height")), f"{where}image_height")
    raw = d.get("dist_coeffs", d.get("distortion_coefficients"))
    if isinstance(raw, dict):
        raw = raw.get("data")
    if isinstance(raw, (list, tuple)) and raw and isinstance(raw[0], (list, tuple)):
        raw = [x for r in raw for x in r]
    model = d.get("distortion_model", "plumb_bob" if raw and len(raw) in (4, 5) else
                  "rational_polynomial" if raw and len(raw) in (8,) else "none")
    if isinstance(raw, (list, tuple)) and len(raw) > 8 and model != "rational_polynomial":
        raise BadInput(f"{where}dist_coeffs: {len(raw)} coefficients (thin-prism/tilted models) are not "
                       f"supported; use 4, 5 or 8")
    dist = _dist(raw, str(model), where)
    return _build(w, h, _num(K[0][0], f"{where}fx", positive=True), _num(K[1][1], f"{where}fy", positive=True),
                  K[0][2], K[1][2], dist, _mount(d.get("mount"), where), where)


def camera_from_camera_info(msg: dict[str, Any], mount: Any = None, where: str = "CameraInfo: "):
    """A Camera from a ``sensor_msgs/CameraInfo`` message dict (ROS 2 ``k``/``d`` or ROS 1 ``K``/``D``
    fields). ``distortion_model`` plumb_bob or rational_polynomial (or empty with zero ``d``)."""
    from bulletdrive.sim.camera import CameraMount

    k = msg.get("k", msg.get("K"))
    d = msg.get("d", msg.get("D"))
    if k is None:
        raise BadInput(f"{where}k: missing (the 3x3 intrinsic matrix)")
    flat = [float(x) for x in list(k)]
    model = str(msg.get("distortion_model") or "none")
    dl = [float(x) for x in list(d if d is not None else [])]
    if model == "none" and dl and not any(dl):
        dl = []
    dist = _dist(dl, model, where)
    w = _size(int(msg.get("width", 0)), f"{where}width")
    h = _size(int(msg.get("height", 0)), f"{where}height")
    K = _matrix(flat, f"{where}k")
    return _build(w, h, _num(K[0][0], f"{where}fx", positive=True), _num(K[1][1], f"{where}fy", positive=True),
                  K[0][2], K[1][2], dist, mount or CameraMount(), where)


def camera_from_mapping(d: dict[str, Any], where: str = ""):
    """Any supported camera mapping: a bulletdrive camera table (optionally under ``camera``), a
    ``Camera.to_dict`` (dataset.json form), an OpenCV/ROS calibration, or a CameraInfo message dict."""
    from bulletdrive.sim.camera import Camera

    if not isinstance(d, dict):
        raise BadInput(f"{where}expected a camera table/object")
    if "camera" in d and isinstance(d["camera"], dict) and "camera_matrix" not in d:
        extra = sorted(set(d) - {"camera"})
        if extra and "width" not in d:
            raise BadInput(f"{where}{extra[0]}: unknown key beside the [camera] table")
        d = d["camera"]
    if "camera_matrix" in d:
        return camera_from_opencv(d, where)
    if "K" in d and "mount" in d and "fov_y_deg" in d:  # Camera.to_dict (dataset.json)
        try:
            cam = Camera.from_dict(d)
        except (KeyError, TypeError, ValueError) as e:
            raise BadInput(f"{where}not a valid camera object ({e})") from None
        m = cam.mount
        table = {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx,
                 "cy": cam.cy, "distortion": list(cam.dist), "near_m": cam.near_m, "far_m": cam.far_m,
                 "mount": {"x_m": m.x_m, "y_m": m.y_m, "z_m": m.z_m, "pitch_deg": math.degrees(m.pitch_rad),
                           "yaw_deg": math.degrees(m.yaw_rad), "roll_deg": math.degrees(m.roll_rad)}}
        checked = camera_from_table(table, where)  # validates every value
        return replace(checked, fov_y_deg=cam.fov_y_deg, mount=cam.mount)
    if ("k" in d or "K" in d) and ("d" in d or "D" in d):
        return camera_from_camera_info(d, where=where)
    return camera_from_table(d, where)


def read_camera_file(path: str | Path):
    """A Camera from a file: ``.toml`` (bulletdrive camera file), ``.json`` (camera file keys, dataset.json
    camera, OpenCV calibration or CameraInfo) or ``.yaml``/``.yml`` (ROS camera_calibration / OpenCV)."""
    p = Path(path)
    where = f"{p}: "
    if p.is_dir():
        raise BadInput(f"{p}: is a folder, expected a camera file")
    if not p.is_file():
        raise BadInput(f"{p}: no such camera file")
    suffix = p.suffix.lower()
    if suffix == ".toml":
        from bulletdrive.config import load_toml

        data = load_toml(p)
    elif suffix == ".json":
        from bulletdrive.io import read_json

        data = read_json(p)  # depth-capped, NaN literals refused, one-line errors
    elif suffix in (".yaml", ".yml"):
        data = _read_yaml(p)
    else:
        raise BadInput(f"{p}: unknown camera file type {suffix!r} (expected .toml, .json, .yaml)")
    return camera_from_mapping(data, where)


def _read_yaml(p: Path) -> dict[str, Any]:
    import yaml

    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{p}: not valid UTF-8 (byte {e.start})") from None
    if text.startswith("%YAML"):  # OpenCV FileStorage header (%YAML:1.0) and !!opencv-matrix tags
        text = "\n".join(line for line in text.splitlines() if not line.startswith("%YAML"))
        text = text.replace("!!opencv-matrix", "")
    from bulletdrive.io import MAX_JSON_DEPTH

    depth = deepest = 0
    for ch in text:  # PyYAML takes ~1 min on 10,000 nested flow brackets before its RecursionError
        depth += (ch in "[{") - (ch in "]}")
        deepest = max(deepest, depth)
    if deepest > MAX_JSON_DEPTH:
        raise BadInput(f"{p}: not valid YAML (nested deeper than {MAX_JSON_DEPTH} levels)")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise BadInput(f"{p}: not valid YAML ({str(e).splitlines()[0]})") from None
    except RecursionError:
        raise BadInput(f"{p}: not valid YAML (nested too deeply)") from None
    if not isinstance(data, dict):
        raise BadInput(f"{p}: expected a YAML mapping with camera_matrix")
    return data


def load_camera(spec: str | Path, width: int | None = None, height: int | None = None,
                where: str = "--camera"):
    """The camera named by ``spec``: a preset name (``list_presets()``) or a camera file path; scaled to
    ``width`` x ``height`` when given (intrinsics scale; distortion is resolution-free)."""
    s = str(spec)
    path = Path(s)
    if path.suffix == "" and "/" not in s and not path.exists():
        if s not in list_presets():
            raise BadInput(f"{where} {s}: no such camera preset or file (presets: {', '.join(list_presets())})")
        path = PRESET_DIR / f"{s}.toml"
    try:
        cam = read_camera_file(path)
    except BadInput as e:
        raise BadInput(f"{where} {e}") from None
    if width is not None and height is not None and (width, height) != (cam.width, cam.height):
        cam = cam.scaled(int(width), int(height))
    return cam


def camera_table(camera: Any, name: str = "", description: str = "",
                 source: dict[str, Any] | None = None) -> dict[str, Any]:
    """The camera file table (docs/formats.md) of ``camera``."""
    m = camera.mount
    t: dict[str, Any] = {}
    if name:
        t["name"] = name
    if description:
        t["description"] = description
    t.update(width=camera.width, height=camera.height, fx=round(camera.fx, 6), fy=round(camera.fy, 6),
             cx=round(camera.cx, 6), cy=round(camera.cy, 6))
    if camera.dist:
        t["distortion_model"] = "rational_polynomial" if len(camera.dist) == 8 else "plumb_bob"
        t["distortion"] = [float(f"{x:.9g}") for x in camera.dist]
    t["mount"] = {"x_m": round(m.x_m, 6), "y_m": round(m.y_m, 6), "z_m": round(m.z_m, 6),
                  "pitch_deg": round(math.degrees(m.pitch_rad), 6), "yaw_deg": round(math.degrees(m.yaw_rad), 6),
                  "roll_deg": round(math.degrees(m.roll_rad), 6)}
    if source:
        t["source"] = dict(source)
    return t


def write_camera_file(path: str | Path, camera: Any, name: str = "", description: str = "",
                      source: dict[str, Any] | None = None) -> Path:
    """Write ``camera`` as a camera file (atomically): TOML for ``.toml``, JSON otherwise."""
    from bulletdrive.config import dump_toml
    from bulletdrive.io import atomic_write_text, dumps_json

    p = Path(path)
    t = camera_table(camera, name, description, source)
    text = dump_toml(t) if p.suffix.lower() == ".toml" else dumps_json(t) + "\n"
    atomic_write_text(p, "# bulletdrive camera file (docs/formats.md \"Camera files\")\n" + text
                      if p.suffix.lower() == ".toml" else text)
    return p


__all__ = ["camera_from_camera_info", "camera_from_mapping", "camera_from_opencv", "camera_from_table",
           "camera_table", "list_presets", "load_camera", "read_camera_file", "write_camera_file"]
