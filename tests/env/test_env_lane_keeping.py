"""bulletdrive/LaneKeeping-v0: the Gymnasium checker for every observation mode, seeded determinism, a 300 m
drive with a simple policy, async vector envs in lockstep, and the same trajectory as `drive` for the same
seed and steering. Small images, few agents, short distances, TinyRenderer (no EGL plugin per world)."""
from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import bulletdrive  # noqa: F401 - registers the environment
from bulletdrive.drive.runner import DriveSetup, run_drive_loop
from bulletdrive.env.lane_keeping import ESTIMATE_KEYS, LANE_KEYS, VEHICLE_KEYS

ENV_ID = "bulletdrive/LaneKeeping-v0"
SMALL = dict(agents=1, distance_m=60.0, renderer="tiny")
MODES = {
    "exact": dict(observation="exact"),
    "estimate": dict(observation="estimate", perception="oracle", width=160, height=120),
    "camera": dict(observation="camera", width=64, height=48),
    "exact+accel": dict(observation="exact", action="steer_accel"),
}


def _keep_lane(obs: dict[str, np.ndarray]) -> float:
    """A simple lane keeper on the exact state: curvature feedforward plus offset and heading feedback [rad]."""
    offset, heading, curvature = (float(x) for x in obs["lane"])
    return float(np.arctan(2.7 * curvature) - 0.15 * offset - 0.8 * heading)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_check_env_passes(mode):
    env = gym.make(ENV_ID, **SMALL, **MODES[mode])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [str(w.message) for w in caught if "WARN:" in str(w.message)]  # gymnasium.logger.warn
    # physical units are asked for: only the acceleration range [-8, 3] m/s^2 is not "normalised"
    assert all("symmetric and normalized" in m for m in messages), messages
    env.close()
    env.close()


def test_spaces_are_the_documented_ones():
    env = gym.make(ENV_ID, **SMALL, observation="camera", width=64, height=48, action="steer_accel")
    assert set(env.observation_space.spaces) == {"image", "vehicle"}
    assert env.observation_space["image"].shape == (48, 64, 3)
    assert env.observation_space["image"].dtype == np.uint8
    assert env.observation_space["vehicle"].shape == (len(VEHICLE_KEYS),)
    p = env.unwrapped.params
    np.testing.assert_allclose(env.action_space.low, [-p.steer_max_rad, -p.decel_max_mps2])
    np.testing.assert_allclose(env.action_space.high, [p.steer_max_rad, p.accel_max_mps2])
    exact = gym.make(ENV_ID, **SMALL)
    assert exact.observation_space["lane"].shape == (len(LANE_KEYS),)
    est = gym.make(ENV_ID, **SMALL, **MODES["estimate"])
    assert est.observation_space["estimate"].shape == (len(ESTIMATE_KEYS),)
    assert exact.unwrapped.metadata["render_fps"] == pytest.approx(10.0)


@pytest.mark.parametrize("mode", ["camera", "estimate", "exact"])
def test_same_seed_gives_byte_identical_observations(mode):
    env = gym.make(ENV_ID, **SMALL, **MODES[mode])
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        seq = [obs]
        for k in range(4):
            obs, *_ = env.step(np.array([0.02 * (k % 2)], np.float32))
            seq.append(obs)
        runs.append(seq)
    for a, b in zip(*runs):
        for key in a:
            assert a[key].tobytes() == b[key].tobytes(), key
    env.close()


@pytest.mark.slow
def test_drive_300_m_with_a_simple_policy_stays_in_lane():
    env = gym.make(ENV_ID, agents=2, distance_m=300.0, renderer="tiny")
    obs, info = env.reset(seed=0)
    worst, total, steps = 0.0, 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.array([_keep_lane(obs)], np.float32))
        worst = max(worst, abs(info["lateral_error_m"]))
        total += reward
        steps += 1
        assert not terminated, info
        if truncated:
            break
    assert info["end_reason"] == "distance reached" and info["distance_m"] >= 300.0
    assert not info["lane_departure"] and not info["collision"]
    assert worst < 0.3
    assert info["t_s"] == pytest.approx(0.1 * steps)          # one step = one camera period
    assert total > 0.8 * steps                                 # centred and smooth: rewards near 1
    env.close()


def test_departure_terminates_with_the_penalty():
    env = gym.make(ENV_ID, agents=0, distance_m=200.0, renderer="tiny", departure_penalty=5.0)
    env.reset(seed=0)
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([0.1], np.float32))
        if terminated:
            break
    assert terminated and not truncated and info["lane_departure"] and reward == -5.0
    env.close()


def test_max_steps_truncates():
    env = gym.make(ENV_ID, agents=0, renderer="tiny", max_steps=3, step_s=0.05)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1, np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]
    assert env.unwrapped._loop.t == pytest.approx(0.15)
    env.close()


def test_make_vec_async_steps_in_lockstep():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", agents=1, distance_m=500.0,
                        renderer="tiny")
    try:
        obs, info = envs.reset(seed=[3, 4])
        assert obs["lane"].shape == (2, len(LANE_KEYS)) and list(info["seed"]) == [3, 4]
        for k in range(1, 6):
            actions = np.array([[_keep_lane({"lane": obs["lane"][i]})] for i in range(2)], np.float32)
            obs, reward, terminated, truncated, info = envs.step(actions)
            np.testing.assert_allclose(info["t_s"], [0.1 * k, 0.1 * k])
            assert not terminated.any() and not truncated.any()
        assert not np.array_equal(info["distance_m"][0], info["distance_m"][1])  # two different worlds
    finally:
        envs.close()
    single = gym.make(ENV_ID, agents=1, distance_m=500.0, renderer="tiny")
    o, _ = single.reset(seed=3)
    for _ in range(5):
        o, *_, inf = single.step(np.array([_keep_lane(o)], np.float32))
    assert inf["distance_m"] == info["distance_m"][0]                         # env 0 is seed 3, exactly
    single.close()


@pytest.mark.parametrize("model", ["exact", pytest.param("oracle", marks=pytest.mark.slow)])
def test_env_steps_and_drive_give_the_same_trajectory(model):
    """Feed the env (one step = one control period, the lateral controller replaced by the agent) the steering
    a drive commanded with the same seed: the same states at every control tick, bit for bit. The env's
    longitudinal controller, on the same perception and latency, runs as in the drive."""
    common = dict(track="track7", agents=2, distance_m=40.0, renderer="tiny", controller="pure_pursuit")
    if model == "oracle":
        common.update(width=320, height=240)
    ref = run_drive_loop(model, DriveSetup(seed=3, **common), progress=False).log.arrays("steps")
    env = gym.make(ENV_ID, perception=model, step_s=0.02, **common)
    env.reset(seed=3)
    got = []
    for steer in ref["steer_cmd"]:
        _, _, terminated, truncated, info = env.step(np.array([steer]))  # float64: the drive's exact value
        got.append((info["x_m"], info["y_m"], info["yaw_rad"], info["speed_mps"], info["accel_cmd_mps2"]))
        if terminated or truncated:
            break
    assert truncated and info["end_reason"] == "distance reached"
    got = np.array(got)
    # The drive ends at control tick n - 1 (the distance reached); the env truncates the step that ends there.
    # After step i the state is the one the drive logged at control tick i + 1.
    assert len(got) == len(ref["t"]) - 1
    for col, key in enumerate(("x", "y", "yaw", "speed")):
        np.testing.assert_array_equal(got[:, col], ref[key][1:].astype(float), err_msg=key)
    np.testing.assert_array_equal(got[:, 4], ref["accel"][:-1].astype(float))
    env.close()


@pytest.mark.slow
def test_estimate_mode_with_dsunet_follows_the_exact_offset():
    """The CNN-PP estimate (shipped DSUNet, default renderer and camera) as the observation: valid from the
    first steps and, once the line fit has settled, within centimetres of the exact lateral offset on the
    straight start of track7. (At a 320x240 camera, which no training frame had, the shipped r9 weights are
    0.17-0.32 m off on steps 2-4 while the car starts in a gap of the dashes: docs/results.md.)"""
    env = gym.make(ENV_ID, observation="estimate", perception="dsunet", agents=0, distance_m=100.0)
    obs, _ = env.reset(seed=0)
    errors = []
    for _ in range(12):
        obs, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        assert not (terminated or truncated)
        valid, offset_ok, offset = obs["estimate"][:3]
        if valid and offset_ok:
            errors.append(abs(float(offset) - info["lateral_error_m"]))
    assert len(errors) >= 8 and float(np.median(errors)) < 0.05 and max(errors) < 0.25, errors
    env.close()
