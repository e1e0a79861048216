"""Image payload decoding: every raw encoding, row padding, 16-bit, JPEG/PNG, and clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bulletdrive.replay.images import (
    ImageDecodeError,
    compressed_kind,
    decode_compressed,
    decode_raw,
    encode_raw,
    encode_rgb,
)


@pytest.fixture
def rgb() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (6, 10, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_colour_encodings_exact(rgb: np.ndarray, encoding: str) -> None:
    data, step = encode_raw(rgb, encoding)
    np.testing.assert_array_equal(decode_raw(data, 10, 6, encoding, step), rgb)


def test_mono8_and_row_padding(rgb: np.ndarray) -> None:
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    padded = np.zeros((6, 16), np.uint8)
    padded[:, :10] = gray
    out = decode_raw(padded.tobytes(), 10, 6, "mono8", step=16)
    np.testing.assert_array_equal(out, np.repeat(gray[:, :, None], 3, axis=2))


def test_mono16_big_and_little_endian() -> None:
    px = np.array([[0x1234, 0xFF00]], np.uint16)
    assert decode_raw(px.astype("<u2").tobytes(), 2, 1, "mono16")[0, :, 0].tolist() == [0x12, 0xFF]
    assert decode_raw(px.astype(">u2").tobytes(), 2, 1, "mono16", big_endian=True)[0, :, 0].tolist() == [
        0x12,
        0xFF,
    ]


def test_bayer_rggb_uniform_red() -> None:
    raw = np.zeros((4, 4), np.uint8)
    raw[0::2, 0::2] = 200  # R sites of an RGGB mosaic
    out = decode_raw(raw.tobytes(), 4, 4, "bayer_rggb8")
    assert out[1:3, 1:3, 0].min() > 150 and out[1:3, 1:3, 1:].max() < 60


def test_png_exact_jpeg_close(rgb: np.ndarray) -> None:
    np.testing.assert_array_equal(decode_compressed(encode_rgb(rgb, "png"), "png"), rgb)
    smooth = np.tile(np.linspace(0, 255, 64, dtype=np.uint8)[None, :, None], (32, 1, 3))
    out = decode_compressed(encode_rgb(smooth, "jpeg", 95), "jpeg")
    assert np.abs(out.astype(int) - smooth).max() <= 4


def test_format_names_and_errors() -> None:
    assert compressed_kind("bgr8; jpeg compressed bgr8") == "jpeg"
    assert compressed_kind("png") == "png" and compressed_kind("16UC1; compressedDepth png") is None
    with pytest.raises(ImageDecodeError, match="unsupported raw image encoding 'yuv420'.*rgb8"):
        decode_raw(b"\x00" * 100, 10, 10, "yuv420")
    with pytest.raises(ImageDecodeError, match="needs"):
        decode_raw(b"\x00" * 10, 10, 10, "rgb8")
    with pytest.raises(ImageDecodeError, match="unsupported CompressedImage format 'webp'"):
        decode_compressed(b"\x00", "webp")
    with pytest.raises(ImageDecodeError, match="corrupt"):
        decode_compressed(b"not an image", "jpeg")
