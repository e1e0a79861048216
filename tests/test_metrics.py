"""The shared statistics of :mod:`bulletdrive.metrics`: values and the one empty-input convention (NaN, which
metrics.json writes as null)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bulletdrive.io import dumps_json
from bulletdrive.metrics import mae, moving_average, percent


def test_mae_skips_non_finite_and_masked_pairs():
    est = np.array([1.0, 2.0, np.nan, 4.0])
    gt = np.array([0.0, 4.0, 1.0, np.inf])
    assert mae(est, gt) == pytest.approx(1.5)
    assert mae(est, gt, np.array([True, False, True, True])) == pytest.approx(1.0)


def test_empty_input_is_nan_and_null_in_json():
    assert math.isnan(mae(np.array([]), np.array([])))
    assert math.isnan(mae(np.array([np.nan]), np.array([1.0])))
    assert math.isnan(percent(np.array([], dtype=bool)))
    assert json.loads(dumps_json({"mae": mae([], []), "pct": percent([])})) == {"mae": None, "pct": None}


def test_percent():
    assert percent([True, False, True, True]) == 75.0


def test_moving_average_centred_ignores_nan_and_cuts_windows():
    x = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    got = moving_average(x, 3)
    assert got == pytest.approx([1.5, 1.5, 3.0, 4.5, 4.5])
    assert np.isnan(moving_average(np.array([np.nan, np.nan]), 3)).all()
    # same as a brute-force centred mean for the paper's 11 frames
    rng = np.random.default_rng(0)
    y = rng.normal(size=40)
    y[[3, 17, 18]] = np.nan
    ref = [np.nanmean(y[max(0, i - 5):i + 6]) for i in range(40)]
    assert moving_average(y, 11) == pytest.approx(ref)


def test_one_understeer_gradient():
    from bulletdrive.control import base, pure_pursuit, stanley
    from bulletdrive.sim import vehicle
    from bulletdrive.types import VehicleParams

    assert base.understeer_gradient is vehicle.understeer_gradient
    for cls in (pure_pursuit.PurePursuitController, stanley.StanleyController):
        assert issubclass(cls, base.GeometricController)
        ctrl = cls(VehicleParams())
        assert isinstance(ctrl.config, cls.config_type)
        assert ctrl.understeer_steer(20.0, 0.01) == pytest.approx(
            vehicle.understeer_gradient(VehicleParams()) * 20.0**2 * 0.01)
