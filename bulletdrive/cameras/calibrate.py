"""``bulletdrive calibrate-camera``: intrinsics and Brown–Conrady distortion from chessboard images (OpenCV
``findChessboardCorners`` + ``cornerSubPix`` + ``calibrateCamera``), written as a camera file.

Every image where the board is found is used. Images of another size than the dominant one (Udacity's
camera_cal has two 1281x721 among 1280x720) are mapped to the dominant size by the alignment that fits the
dominant images' calibration best: each candidate (crop the extra right/bottom pixels, crop top/left, or
resize) is scored by the reprojection error of those images' corners under a calibration of the dominant
images alone (solvePnP with that K and distortion), and the best candidate is applied to all of them (ties
within ``ALIGN_TIE_PX``: the first, ``crop``). The decision and its evidence are part of the report.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bulletdrive.errors import BadInput

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
ALIGNMENTS = ("crop", "crop_top_left", "resize")
"""How an image of another size is mapped to the dominant size: keep pixel coordinates and drop the extra
right/bottom pixels; drop the extra top/left pixels (coordinates shift); or resize (coordinates scale)."""
ALIGN_TIE_PX = 0.01
"""Alignment candidates within this RMS [px] of the best count as tied (the first in ALIGNMENTS wins)."""
SUBPIX_CRITERIA = (3, 30, 0.001)  # cv2.TERM_CRITERIA_EPS + MAX_ITER, 30 iterations, 0.001 px


@dataclass
class BoardView:
    """One image's detected chessboard: corners (N, 2) [px] in the image's own pixels."""

    path: Path
    size: tuple[int, int]
    """(width, height) [px]."""
    corners: np.ndarray
    aligned: np.ndarray | None = None
    """Corners in the dominant image size's pixels (after the alignment)."""


@dataclass
class Calibration:
    """Result of :func:`calibrate`."""

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    rms_px: float
    images: list[str]
    found: list[str]
    not_found: list[str]
    per_image_rms_px: dict[str, float]
    alignment: str | None
    alignment_evidence: dict[str, float] = field(default_factory=dict)
    object_points: list[np.ndarray] = field(default_factory=list, repr=False)
    image_points: list[np.ndarray] = field(default_factory=list, repr=False)

    def summary(self) -> dict[str, Any]:
        return {"rms_px": self.rms_px, "width": self.size[0], "height": self.size[1],
                "K": self.K.tolist(), "dist": self.dist.ravel().tolist(), "images": len(self.images),
                "found": len(self.found), "not_found": self.not_found,
                "per_image_rms_px": self.per_image_rms_px, "other_size_alignment": self.alignment,
                "alignment_rms_px": self.alignment_evidence}


def parse_board(text: str) -> tuple[int, int]:
    """``9x6`` -> (9, 6) inner corners (columns, rows)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise BadInput(f"--board {text}: expected inner corners COLSxROWS, e.g. 9x6")
    return int(m.group(1)), int(m.group(2))


def _natural(p: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name))


def find_boards(images: list[Path], board: tuple[int, int]) -> tuple[list[BoardView], list[Path]]:
    """Detected boards (sub-pixel corners) and the images where none was found."""
    import cv2

    views, missing = [], []
    for path in images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise BadInput(f"{path}: not a readable image")
        ok, corners = cv2.findChessboardCorners(img, board)
        if not ok:
            missing.append(path)
            continue
        corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), SUBPIX_CRITERIA)
        views.append(BoardView(path, (img.shape[1], img.shape[0]), corners.reshape(-1, 2).astype(np.float64)))
    return views, missing


def object_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """Board corner positions (N, 3) on z = 0 [m], in findChessboardCorners' order (row by row)."""
    cols, rows = board
    g = np.zeros((rows * cols, 3), np.float32)
    g[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return g


def align(corners: np.ndarray, size: tuple[int, int], target: tuple[int, int], how: str) -> np.ndarray:
    """Corners of an image of ``size`` expressed in pixels of the ``target`` size (see ``ALIGNMENTS``)."""
    (w, h), (tw, th) = size, target
    if how == "crop":
        return corners.copy()
    if how == "crop_top_left":
        return corners - np.array([w - tw, h - th], float)
    if how == "resize":
        return (corners + 0.5) * np.array([tw / w, th / h]) - 0.5
    raise ValueError(how)


def _calibrate(obj: list[np.ndarray], img: list[np.ndarray], size: tuple[int, int]):
    import cv2

    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera([o.astype(np.float32) for o in obj],
                                                     [i.reshape(-1, 1, 2).astype(np.float32) for i in img],
                                                     size, None, None)
    return float(rms), K, dist, rvecs, tvecs


def _reprojection_rms(obj: np.ndarray, pts: np.ndarray, K: np.ndarray, dist: np.ndarray,
                      rvec: np.ndarray | None = None, tvec: np.ndarray | None = None) -> float:
    import cv2

    if rvec is None:
        ok, rvec, tvec = cv2.solvePnP(obj, pts.reshape(-1, 1, 2).astype(np.float32), K, dist)
        if not ok:
            return math.inf
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pts) ** 2, axis=1))))


def calibrate(images_dir: str | Path, board: tuple[int, int] = (9, 6), square_m: float = 0.025) -> Calibration:
    """Calibrate from every chessboard image in ``images_dir`` (see the module docstring)."""
    d = Path(images_dir)
    if not d.is_dir():
        raise BadInput(f"{d}: no such images folder")
    if not (square_m > 0 and math.isfinite(square_m)):
        raise BadInput(f"--square-m: expected a positive size [m], got {square_m}")
    files = sorted((p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()), key=_natural)
    if not files:
        raise BadInput(f"{d}: no images ({', '.join(IMAGE_SUFFIXES)})")
    views, missing = find_boards(files, board)
    if len(views) < 3:
        raise BadInput(f"{d}: the {board[0]}x{board[1]} board was found in {len(views)} of {len(files)} images; "
                       f"at least 3 are needed")
    size = Counter(v.size for v in views).most_common(1)[0][0]
    obj = object_points(board, square_m)
    main = [v for v in views if v.size == size]
    other = [v for v in views if v.size != size]
    alignment, evidence = None, {}
    if other:
        if len(main) < 3:
            raise BadInput(f"{d}: only {len(main)} images of the dominant size {size[0]}x{size[1]}; "
                           f"at least 3 are needed to decide how to use the others")
        _, K0, d0, _, _ = _calibrate([obj] * len(main), [v.corners for v in main], size)
        for how in ALIGNMENTS:
            errs = [_reprojection_rms(obj, align(v.corners, v.size, size, how), K0, d0) for v in other]
            evidence[how] = float(np.sqrt(np.mean(np.square(errs))))
        best = min(evidence.values())
        # A one-pixel shift or a 0.1 % scale is nearly absorbed by the board pose, so candidates often tie:
        # then keep the first (crop: pixel coordinates unchanged), unless another is better by > 0.01 px.
        alignment = next(how for how in ALIGNMENTS if evidence[how] <= best + ALIGN_TIE_PX)
    for v in views:
        v.aligned = v.corners if v.size == size else align(v.corners, v.size, size, alignment)
    img_pts = [v.aligned for v in views]
    rms, K, dist, rvecs, tvecs = _calibrate([obj] * len(views), img_pts, size)
    per = {v.path.name: _reprojection_rms(obj, v.aligned, K, dist, r, t) for v, r, t in zip(views, rvecs, tvecs)}
    return Calibration(K=K, dist=dist.ravel(), size=size, rms_px=rms, images=[str(f) for f in files],
                       found=[v.path.name for v in views], not_found=[p.name for p in missing],
                       per_image_rms_px=per, alignment=alignment, alignment_evidence=evidence,
                       object_points=[obj] * len(views), image_points=img_pts)


def run_calibrate_camera(images_dir: str | Path, out: str | Path, board: str | tuple[int, int] = "9x6",
                         square_m: float = 0.025, name: str = "", mount: dict[str, float] | None = None) -> dict:
    """Calibrate and write the camera file ``out`` (TOML or JSON by suffix). ``mount``: camera-file mount keys
    (x_m, z_m, pitch_deg, ...; default: the default mount). Returns the calibration summary."""
    from bulletdrive.cameras import camera_from_table, write_camera_file

    b = parse_board(board) if isinstance(board, str) else tuple(board)
    out = Path(out)
    if out.suffix.lower() not in (".toml", ".json"):
        raise BadInput(f"--out {out}: expected a .toml or .json camera file")
    if out.exists() and out.is_dir():
        raise BadInput(f"--out {out}: is a folder")
    cal = calibrate(images_dir, b, square_m)
    K, w, h = cal.K, cal.size[0], cal.size[1]
    table = {"width": w, "height": h, "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
             "cy": float(K[1, 2]), "distortion_model": "plumb_bob", "distortion": [float(x) for x in cal.dist]}
    if mount:
        table["mount"] = dict(mount)
    cam = camera_from_table(table, "calibration: ")
    source = {"method": "bulletdrive calibrate-camera (OpenCV calibrateCamera)", "images_dir": str(images_dir),
              "board": f"{b[0]}x{b[1]}", "square_m": square_m, "images_used": len(cal.found),
              "images_total": len(cal.images), "rms_px": round(cal.rms_px, 6),
              "other_size_alignment": cal.alignment or "none"}
    write_camera_file(out, cam, name=name or out.stem,
                      description=f"calibrated from {len(cal.found)} chessboard images of {images_dir}",
                      source=source)
    res = cal.summary()
    res["out"] = str(out)
    return res
