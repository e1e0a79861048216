"""The network's input transform: crop the camera image to the road part, resize, normalise; and the
inverse mapping of the network's probability map back to the camera image.

The transform is stored in every checkpoint (:meth:`InputTransform.to_dict`), so inference reproduces
exactly what training did. Rows are given as fractions of the image height so that one checkpoint serves
any camera resolution with the same field of view."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from bulletdrive.errors import BadInput


@dataclass(frozen=True)
class InputTransform:
    """Crop rows [crop_top, crop_bottom) (fractions of the height), resize to ``height`` x ``width``,
    then ``(rgb/255 - mean) / std`` per channel."""

    crop_top: float = 0.40
    """First row kept, as a fraction of the image height (the default camera's horizon is at 0.423)."""
    crop_bottom: float = 1.0
    """One past the last row kept, as a fraction of the image height."""
    height: int = 128
    """Network input height [px], a multiple of 16."""
    width: int = 256
    """Network input width [px], a multiple of 16."""
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)

    def __post_init__(self) -> None:
        if not (0.0 <= self.crop_top < self.crop_bottom <= 1.0):
            raise BadInput(f"input transform: need 0 <= crop_top < crop_bottom <= 1, got "
                           f"{self.crop_top}, {self.crop_bottom}")
        if self.height <= 0 or self.width <= 0 or self.height % 16 or self.width % 16:
            raise BadInput(f"--input: height and width must be positive multiples of 16, got "
                           f"{self.height}x{self.width}")
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        object.__setattr__(self, "std", tuple(float(v) for v in self.std))

    # -- (de)serialisation ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "InputTransform":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise BadInput(f"input transform: unknown keys {sorted(unknown)}; expected {sorted(known)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    # -- geometry -------------------------------------------------------------------------------------------
    def crop_rows(self, image_height: int) -> tuple[int, int]:
        """Row range [r0, r1) of the crop in an image of ``image_height`` rows."""
        r0 = int(round(self.crop_top * image_height))
        r1 = int(round(self.crop_bottom * image_height))
        return r0, max(r1, r0 + 1)

    def crop_resize(self, img: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
        """Crop and resize an (H, W[, C]) array to (height, width[, C]) (no normalisation)."""
        r0, r1 = self.crop_rows(img.shape[0])
        return cv2.resize(np.ascontiguousarray(img[r0:r1]), (self.width, self.height),
                          interpolation=interpolation)

    def normalise(self, rgb_small: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 -> (3, h, w) float32 normalised."""
        x = rgb_small.astype(np.float32) * (1.0 / 255.0)
        x = (x - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        return np.ascontiguousarray(x.transpose(2, 0, 1))

    def preprocess(self, rgb: np.ndarray) -> np.ndarray:
        """Camera image (H, W, 3) uint8 RGB -> network input (3, height, width) float32."""
        check_rgb(rgb)
        return self.normalise(self.crop_resize(rgb))

    def target(self, mask: np.ndarray) -> np.ndarray:
        """Camera-resolution 0/1 mask -> (height, width) float32 0/1 training target: a network pixel is
        a lane pixel when at least half of the camera pixels it covers are (area resampling, then >= 0.5),
        so that the bilinear up-sampling of :meth:`postprocess` gives lines of about the right width."""
        cov = self.crop_resize(mask.astype(np.float32), cv2.INTER_AREA)
        return (cov >= 0.5).astype(np.float32)

    def postprocess(self, prob_small: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
        """Network probability (height, width) -> (H, W) float32 at camera resolution: bilinear
        up-sampling into the crop rows, zeros outside the crop."""
        H, W = image_hw
        r0, r1 = self.crop_rows(H)
        out = np.zeros((H, W), np.float32)
        out[r0:r1] = cv2.resize(prob_small.astype(np.float32), (W, r1 - r0), interpolation=cv2.INTER_LINEAR)
        np.clip(out, 0.0, 1.0, out=out)
        return out


def check_rgb(rgb: np.ndarray) -> None:
    """BadInput unless ``rgb`` is an (H, W, 3) uint8 array."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        shape = getattr(rgb, "shape", None)
        dtype = getattr(rgb, "dtype", type(rgb).__name__)
        raise BadInput(f"image: expected an (H, W, 3) uint8 RGB array, got shape {shape} dtype {dtype}")


def parse_hw(text: str) -> tuple[int, int]:
    """'128x256' -> (128, 256); BadInput otherwise."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadInput(f"--input: expected HxW such as 128x256, got {text!r}") from None
    if h <= 0 or w <= 0 or h % 16 or w % 16:
        raise BadInput(f"--input: height and width must be positive multiples of 16, got {text!r}")
    return h, w
