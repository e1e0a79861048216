"""TuSimple: our ``--format tusimple`` export and the real TuSimple labels load through the same reader."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from bulletdrive.data.dataset import open_dataset
from bulletdrive.data.tusimple import (
    TuSimpleDataset,
    default_thickness,
    lane_ids,
    rasterise_lanes,
    read_label_file,
)
from bulletdrive.errors import BadInput
from tests.data.conftest import collect_small


@pytest.fixture(scope="module")
def tusimple_export(tmp_path_factory) -> Path:
    return collect_small(tmp_path_factory.mktemp("ts") / "ds", format="tusimple")


def _check_tusimple(data: TuSimpleDataset) -> None:
    """What every TuSimple folder must give: images, h_samples-consistent lanes, masks from the points."""
    assert len(data) > 0
    for i in range(len(data)):
        f = data.frames[i]
        img = data.image(i)
        h, w = img.shape[:2]
        assert img.dtype == np.uint8 and img.shape[2] == 3
        lanes, mask = data.lanes(i), data.mask(i)
        assert lanes.shape == mask.shape == (h, w)
        assert set(np.unique(mask)) <= {0, 1} and mask.any()
        assert set(np.unique(lanes)) - {0} <= set(range(1, 16))
        # Every labelled point lies on a rasterised line pixel.
        for lane in f["lanes"]:
            for x, y in zip(lane, f["h_samples"]):
                if 0 <= x < w:
                    assert lanes[y, x] > 0


def test_export_layout(tusimple_export: Path) -> None:
    recs = read_label_file(tusimple_export / "label_data.json")
    assert len(recs) == 8
    for r in recs:
        assert r["raw_file"].startswith("clips/") and (tusimple_export / r["raw_file"]).is_file()
        assert set(r) >= {"lanes", "h_samples", "raw_file"}
        assert all(len(lane) == len(r["h_samples"]) for lane in r["lanes"])
    # The native index points at the same images.
    native = open_dataset(tusimple_export)
    assert native.kind == "bulletdrive"
    assert [f["files"]["image"] for f in native.frames] == [r["raw_file"] for r in recs]


def test_export_reads_back_like_tusimple(tusimple_export: Path) -> None:
    data = open_dataset(tusimple_export / "label_data.json")
    assert isinstance(data, TuSimpleDataset)
    _check_tusimple(data)
    native = open_dataset(tusimple_export)
    for i in range(len(data)):
        assert np.array_equal(data.image(i), native.image(i))
        # The ego ids the TuSimple reader infers agree with the exact ones recorded at collection.
        ts = native.frames[i]["tusimple"]
        inferred = lane_ids(ts["lanes"], ts["h_samples"], 160, 120)
        exact = ts["ids"]
        for a, b in zip(inferred, exact):
            if b in (1, 2):
                assert a == b
        # Rasterised ego lines cover the rendered ego paint of the sampled rows to within a pixel (paint is
        # only 1-3 px wide at 160x120).
        # (A line visible in a single sample row is not exported: TuSimple lanes need two points.)
        gt = np.isin(native.lanes(i), [b for b in exact if b in (1, 2)]).astype(np.uint8)
        got = cv2.dilate(data.mask(i), np.ones((3, 3), np.uint8))
        rows = ts["h_samples"]
        hit = gt[rows] & got[rows]
        assert hit.sum() >= 0.9 * gt[rows].sum()
        assert data.ground_truth(i)["offset_m"] == native.ground_truth(i)["offset_m"]


def test_export_lanes_follow_the_course_through_dash_gaps(tusimple_export: Path) -> None:
    """The exported lanes are the lines' courses (the TuSimple convention): wherever a line's paint is seen
    in a sample row, the course is within a pixel and a half of the paint's centroid; rows between dashes
    hold points too, and no lane starts above its farthest visible paint."""
    from bulletdrive.sim.labels import tusimple_from_lanes

    native = open_dataset(tusimple_export)
    bridged = 0
    for i in range(len(native)):
        ts = native.frames[i]["tusimple"]
        paint, pids = tusimple_from_lanes(native.lanes(i), ts["h_samples"])
        for lid, lane in zip(ts["ids"], ts["lanes"]):
            c = np.array(lane)
            assert (c >= 0).sum() >= 2
            if lid not in pids:
                continue
            p = np.array(paint[pids.index(lid)])
            seen = p >= 0
            assert np.all(c[seen] >= 0)
            assert np.abs(c[seen] - p[seen]).max() <= 1.5
            farthest_paint_row = np.nonzero((native.lanes(i) == lid).any(axis=1))[0].min()
            assert ts["h_samples"][np.nonzero(c >= 0)[0].min()] >= farthest_paint_row
            bridged += int(((c >= 0) & ~seen).sum())
    assert bridged > 0


def test_real_tusimple_labels_load(real_data: Path) -> None:
    root = real_data / "tusimple_0601"
    data = open_dataset(root)
    assert isinstance(data, TuSimpleDataset) and len(data) == 6
    _check_tusimple(data)
    assert data.image(0).shape == (720, 1280, 3)
    assert default_thickness(720) == 5 and default_thickness(480) == 3
    thin = open_dataset(root, line_thickness_px=2)
    assert 0 < thin.mask(0).sum() < 0.6 * data.mask(0).sum()
    for i in range(len(data)):
        f = data.frames[i]
        ours = data.lanes(i) > 0
        # All lanes rasterised at 5 px reproduce the binary masks published with these labels exactly.
        allids = rasterise_lanes(
            f["lanes"], f["h_samples"], list(range(1, len(f["lanes"]) + 1)), 1280, 720, 5
        )
        binary = cv2.imread(
            str(root / f["raw_file"].replace("20.png", "20_gt_binary.png")), cv2.IMREAD_UNCHANGED
        )
        assert np.array_equal(allids > 0, binary > 0)
        assert np.array_equal(ours, binary > 0)
        # Ego lines: one on each side of the image centre at the bottom.
        m = data.lanes(i)
        ys, xs = np.nonzero(m == 1)
        ys2, xs2 = np.nonzero(m == 2)
        assert xs[ys.argmax()] < 640 <= xs2[ys2.argmax()]
        assert np.isnan(data.ground_truth(i)["offset_m"])


def test_lane_ids_nearest_first() -> None:
    h = [100, 200, 300]
    lanes = [[100, 50, 0], [300, 250, 200], [400, 450, 500], [-2, 600, 700]]
    assert lane_ids(lanes, h, 640, 320) == [3, 1, 2, 4]


def test_bad_label_files(tmp_path: Path) -> None:
    (tmp_path / "label_data.json").write_text('{"lanes": [[1, 2]], "h_samples": [1], "raw_file": "a.png"}\n')
    with pytest.raises(BadInput, match="one x per h_samples"):
        open_dataset(tmp_path)
    (tmp_path / "label_data.json").write_text('{"lanes": []}\n')
    with pytest.raises(BadInput, match="h_samples"):
        open_dataset(tmp_path)
    (tmp_path / "label_data.json").write_text("{nope\n")
    with pytest.raises(BadInput, match="not valid JSON"):
        open_dataset(tmp_path)
    with pytest.raises(BadInput, match="no such dataset"):
        open_dataset(tmp_path / "missing")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BadInput, match="expected a bulletdrive dataset"):
        open_dataset(empty)
