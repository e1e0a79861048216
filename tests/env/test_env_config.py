"""LaneKeepingConfig: checked when made (at `gymnasium.make` or in `reset(options=...)`), one clear error that
names the field; fields that shape the spaces cannot change after make."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import bulletdrive  # noqa: F401 - registers the environment
from bulletdrive.env.config import EnvConfigError, LaneKeepingConfig
from bulletdrive.errors import BadInput

ENV_ID = "bulletdrive/LaneKeeping-v0"


@pytest.mark.parametrize("fields, name", [
    ({"observation": "lidar"}, "observation"),
    ({"action": "throttle"}, "action"),
    ({"agents": -1}, "agents"),
    ({"agents": 2.5}, "agents"),
    ({"agents": True}, "agents"),
    ({"camera_hz": 0.0}, "camera_hz"),
    ({"camera_hz": float("nan")}, "camera_hz"),
    ({"step_s": 0.015}, "step_s"),
    ({"width": 8}, "width"),
    ({"renderer": "opengl"}, "renderer"),
    ({"distance_m": -5.0}, "distance_m"),
    ({"max_steps": 0}, "max_steps"),
    ({"blank_camera": ((2.0, 1.0),)}, "blank_camera"),
    ({"observation": "estimate"}, "perception"),      # the estimate needs a perception model
    ({"track": "no-such-track"}, "track"),
    ({"lane": 7}, "lane"),                             # track7 has lanes 0..2
    ({"controller": "no-such-controller"}, "controller"),
    ({"wheels": 4}, "wheels"),                          # unknown field
])
def test_bad_field_is_one_clear_error_naming_it(fields, name):
    with pytest.raises(EnvConfigError) as e:
        gym.make(ENV_ID, **fields)
    msg = str(e.value)
    assert e.value.field == name and msg.startswith(f"LaneKeepingConfig.{name}: ") and "\n" not in msg
    assert isinstance(e.value, BadInput) and isinstance(e.value, ValueError)   # CLI exit 2; plain ValueError


def test_config_object_and_keyword_overrides():
    cfg = LaneKeepingConfig(agents=1, renderer="tiny", distance_m=30.0)
    env = gym.make(ENV_ID, config=cfg, step_s=0.05)
    assert env.unwrapped.config == LaneKeepingConfig(agents=1, renderer="tiny", distance_m=30.0, step_s=0.05)
    with pytest.raises(EnvConfigError, match="agents"):
        cfg.replace(agents=-2)
    assert cfg.replace(blank_camera=[[1, 2]]).blank_camera == ((1.0, 2.0),)


def test_reset_options_are_checked_at_once_and_apply_to_this_episode():
    env = gym.make(ENV_ID, agents=0, renderer="tiny", distance_m=100.0)
    env.reset(seed=0)
    with pytest.raises(EnvConfigError) as e:
        env.reset(seed=0, options={"width": 100})              # changes the observation space
    assert e.value.field == "width"
    with pytest.raises(EnvConfigError, match="LaneKeepingConfig.agents"):
        env.reset(options={"agents": "3"})
    assert env.unwrapped.config.agents == 0                     # a rejected option changes nothing
    _, info = env.reset(seed=0, options={"start_speed_mps": 10.0, "agents": 1})
    assert info["speed_mps"] == 10.0 and len(env.unwrapped._loop.world.agents) == 1
    obs, *_ = env.step(np.zeros(1, np.float32))
    _, info = env.reset(seed=0, options={"config": LaneKeepingConfig(agents=0, renderer="tiny")})
    assert info["speed_mps"] == 15.0 and not env.unwrapped._loop.world.agents
    env.close()
