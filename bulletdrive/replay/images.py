"""Image payloads of camera messages: compressed (JPEG/PNG) and raw (ROS / Foxglove encodings) to RGB uint8,
and RGB to JPEG/PNG for recording. All functions return/take (H, W, 3) uint8 RGB arrays."""

from __future__ import annotations

import cv2
import numpy as np


class ImageDecodeError(ValueError):
    """An image payload that cannot be turned into RGB (unsupported encoding or corrupt bytes)."""


# raw encoding -> (channels, bytes per channel, cv2 conversion to RGB or None)
_RAW: dict[str, tuple[int, int, int | None]] = {
    "rgb8": (3, 1, None),
    "bgr8": (3, 1, cv2.COLOR_BGR2RGB),
    "8UC3": (3, 1, cv2.COLOR_BGR2RGB),
    "rgba8": (4, 1, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, 1, cv2.COLOR_BGRA2RGB),
    "mono8": (1, 1, cv2.COLOR_GRAY2RGB),
    "8UC1": (1, 1, cv2.COLOR_GRAY2RGB),
    "mono16": (1, 2, cv2.COLOR_GRAY2RGB),
    "16UC1": (1, 2, cv2.COLOR_GRAY2RGB),
    # OpenCV names Bayer patterns by the second row; ROS by the first.
    "bayer_rggb8": (1, 1, cv2.COLOR_BayerBG2RGB),
    "bayer_bggr8": (1, 1, cv2.COLOR_BayerRG2RGB),
    "bayer_gbrg8": (1, 1, cv2.COLOR_BayerGR2RGB),
    "bayer_grbg8": (1, 1, cv2.COLOR_BayerGB2RGB),
    "uyvy": (2, 1, cv2.COLOR_YUV2RGB_UYVY),
    "yuv422": (2, 1, cv2.COLOR_YUV2RGB_UYVY),
    "yuyv": (2, 1, cv2.COLOR_YUV2RGB_YUYV),
    "yuv422_yuy2": (2, 1, cv2.COLOR_YUV2RGB_YUYV),
}
RAW_ENCODINGS = tuple(_RAW)
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")

MAX_IMAGE_SIDE_PX = 4096
"""Largest width or height of a camera frame that replay decodes [px]."""
MAX_IMAGE_PIXELS = 4096 * 3072
"""Most pixels of a camera frame that replay decodes (12.6 MP; 1280x720 is 0.9 MP) [px]."""
MAX_ROW_PADDING_BYTES = 4096
"""Largest row padding (``step`` minus the bytes of one row of pixels) of a raw image [bytes]."""


def check_image_size(width: int, height: int, what: str = "image") -> None:
    """:class:`ImageDecodeError` unless ``width`` x ``height`` is within the documented caps."""
    if not (0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX) or width * height > MAX_IMAGE_PIXELS:
        raise ImageDecodeError(
            f"{what} of {width}x{height} px is outside the limits (sides 1-{MAX_IMAGE_SIDE_PX} px, at most "
            f"{MAX_IMAGE_PIXELS} px)"
        )


def compressed_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG IHDR or a JPEG start-of-frame header without decoding; None if not found."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            i += 1 if marker == 0xFF else 2
            continue
        seg = int.from_bytes(data[i + 2 : i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC) and i + 9 <= n:
            return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(data[i + 5 : i + 7], "big")
        if marker == 0xDA or seg < 2:
            return None
        i += 2 + seg
    return None


def compressed_kind(fmt: str) -> str | None:
    """``jpeg``/``png`` from a CompressedImage ``format`` (``"jpeg"``, ``"png"``, image_transport's
    ``"bgr8; jpeg compressed bgr8"``); None when the format is not one of those."""
    f = fmt.lower()
    if "compresseddepth" in f:
        return None
    if "jpeg" in f or "jpg" in f:
        return "jpeg"
    if "png" in f:
        return "png"
    return None


def decode_compressed(data: bytes, fmt: str = "") -> np.ndarray:
    """JPEG/PNG bytes -> RGB. ``fmt`` is checked when given (an empty format is sniffed from the bytes)."""
    if fmt and compressed_kind(fmt) is None:
        raise ImageDecodeError(f"unsupported CompressedImage format {fmt!r} (supported: jpeg, png)")
    if not data:
        raise ImageDecodeError(f"empty {fmt or 'compressed'} image (0 bytes)")
    size = compressed_size(data)
    if size is not None:
        check_image_size(*size, what=f"{fmt or 'compressed'} image")
    try:
        arr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as e:
        first = next((ln.strip() for ln in str(e).splitlines() if "error:" in ln), "OpenCV error")
        raise ImageDecodeError(f"corrupt {fmt or 'compressed'} image ({len(data)} bytes): {first}") from None
    if arr is None:
        raise ImageDecodeError(f"corrupt {fmt or 'compressed'} image ({len(data)} bytes)")
    check_image_size(arr.shape[1], arr.shape[0], what=f"{fmt or 'compressed'} image")
    if arr.dtype != np.uint8:
        arr = (arr >> 8).astype(np.uint8)
    if arr.ndim == 2:
        return cv2.cvtColor(arr, cv2.COLOR_GRAY2RGB)
    if arr.shape[2] == 4:
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def decode_raw(
    data: bytes, width: int, height: int, encoding: str, step: int = 0, big_endian: bool = False
) -> np.ndarray:
    """Raw pixel buffer (ROS sensor_msgs/Image or foxglove.RawImage) -> RGB."""
    if encoding not in _RAW:
        raise ImageDecodeError(f"unsupported raw image encoding {encoding!r} (supported: {', '.join(_RAW)})")
    ch, bpc, conv = _RAW[encoding]
    check_image_size(width, height, what=f"{encoding} image")
    row = width * ch * bpc
    step = step or row
    if not row <= step <= row + MAX_ROW_PADDING_BYTES:
        raise ImageDecodeError(
            f"{encoding} image {width}x{height}: row step {step} bytes is outside {row}-"
            f"{row + MAX_ROW_PADDING_BYTES} (one row of pixels plus at most {MAX_ROW_PADDING_BYTES} of padding)"
        )
    if len(data) < step * (height - 1) + row:
        raise ImageDecodeError(
            f"{encoding} image {width}x{height} step {step} needs {step * (height - 1) + row} bytes, got {len(data)}"
        )
    buf = np.frombuffer(data, dtype=np.uint8)
    rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1), writeable=False)
    if bpc == 2:
        px = rows.copy().view(">u2" if big_endian else "<u2").reshape(height, width)
        img = (px >> 8).astype(np.uint8)
    elif ch == 2:
        img = rows.reshape(height, width, 2)
    else:
        img = rows.reshape(height, width, ch) if ch > 1 else rows.reshape(height, width)
    img = np.ascontiguousarray(img)
    if conv is None:
        return img.copy()
    try:
        return cv2.cvtColor(img, conv)
    except cv2.error as e:
        first = next((ln.strip() for ln in str(e).splitlines() if "error:" in ln), "OpenCV error")
        raise ImageDecodeError(f"{encoding} image {width}x{height} cannot be converted to RGB: {first}") from None


def encode_rgb(rgb: np.ndarray, fmt: str = "jpeg", quality: int = 95) -> bytes:
    """RGB -> JPEG (``quality`` 0-100) or PNG bytes."""
    kind = compressed_kind(fmt)
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR)
    if kind == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    elif kind == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise ValueError(f"image format must be jpeg or png, got {fmt!r}")
    if not ok:
        raise ValueError(f"could not encode a {rgb.shape} image as {fmt}")
    return buf.tobytes()


def encode_raw(rgb: np.ndarray, encoding: str) -> tuple[bytes, int]:
    """RGB -> raw buffer in ``encoding`` (rgb8, bgr8, mono8, rgba8, bgra8) and its row step [bytes]."""
    conv = {
        "rgb8": None,
        "bgr8": cv2.COLOR_RGB2BGR,
        "mono8": cv2.COLOR_RGB2GRAY,
        "rgba8": cv2.COLOR_RGB2RGBA,
        "bgra8": cv2.COLOR_RGB2BGRA,
    }
    if encoding not in conv:
        raise ValueError(f"cannot write raw encoding {encoding!r} (one of {list(conv)})")
    img = rgb if conv[encoding] is None else cv2.cvtColor(rgb, conv[encoding])
    img = np.ascontiguousarray(img, dtype=np.uint8)
    return img.tobytes(), img.shape[1] * (img.shape[2] if img.ndim == 3 else 1)
