"""Controller presets: shipped names, user TOML files, strict keys."""
from __future__ import annotations

import pytest

from bulletdrive.control import (MPCController, PurePursuitController, StanleyController, controller_types,
                                 load_preset, make_controller, make_longitudinal)
from bulletdrive.errors import BadInput
from bulletdrive.types import VehicleParams


def test_control_shipped_presets_load():
    assert controller_types() == ["mpc", "pure_pursuit", "stanley"]
    for name, cls in [("mpc", MPCController), ("pure_pursuit", PurePursuitController),
                      ("stanley", StanleyController)]:
        assert isinstance(make_controller(name, VehicleParams()), cls)
        pre = load_preset(name)
        assert pre.type == name and pre.rate_hz == 50.0
        assert pre.longitudinal.target_speed_mps == pytest.approx(70 / 3.6, abs=1e-3)
    assert make_longitudinal("mpc", VehicleParams()).config.lat_accel_max_mps2 == 3.0


def test_control_user_preset_file(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('type = "mpc"\nrate_hz = 20.0\n[lateral]\nhorizon_s = 1.0\ndt_s = 0.1\nsolver = "qrqp"\n')
    c = make_controller(str(f), VehicleParams())
    assert c.config.n_steps == 10 and c.config.solver == "qrqp"
    assert load_preset(str(f)).rate_hz == 20.0


@pytest.mark.parametrize("text,msg", [
    ('type = "mpc"\n[lateral]\nhorizon = 1.0\n', "unknown key 'horizon'"),
    ('type = "lqr"\n', "type: expected one of"),
    ('type = "mpc"\nspeed = 3\n', "unknown key 'speed'"),
    ('type = "mpc"\n[lateral]\nsolver = "gurobi"\n', "is not one of"),
    ('type = "mpc"\n[lateral]\ndt_s = 5.0\n', "dt_s"),
    ('type = "mpc"\nrate_hz = 0\n', "rate_hz"),
])
def test_control_bad_presets_are_bad_input(tmp_path, text, msg):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(BadInput, match=msg):
        make_controller(str(f), VehicleParams())


def test_control_unknown_name_lists_presets():
    with pytest.raises(BadInput, match="mpc, pure_pursuit, stanley"):
        load_preset("nonexistent")
