"""Property-based tests over simulator configurations (hypothesis).

Every valid configuration passes PettingZoo's API checks for some steps and never yields NaN or an observation
outside its space; every invalid one raises ``ValueError`` naming the key.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import maritime_env
from maritime_env.config import WEATHER_SCALES


def ordered_pair(low: float, high: float) -> st.SearchStrategy[tuple[float, float]]:
    values = st.floats(low, high, allow_nan=False, allow_infinity=False)
    return st.tuples(values, values).map(lambda pair: (min(pair), max(pair)))


@st.composite
def valid_configs(draw: st.DrawFn) -> dict:
    min_altitude = draw(st.floats(1.0, 50.0))
    max_altitude = draw(st.floats(min_altitude + 1.0, 600.0))
    area = draw(st.floats(20.0, 2000.0))
    config = {
        "preset": draw(st.sampled_from(sorted(maritime_env.PRESETS))),
        "n_uavs": draw(st.integers(1, 6)),
        "n_persons": draw(st.integers(0, 3)),
        "n_ships": draw(st.integers(1, 2)),
        "area_size": area,
        "min_altitude": min_altitude,
        "max_altitude": max_altitude,
        "initial_altitude_range": draw(ordered_pair(min_altitude, max_altitude)),
        "max_steps": draw(st.integers(1, 30)),
        "max_speed": draw(st.floats(0.1, 30.0)),
        "action_type": draw(st.sampled_from(["continuous", "discrete"])),
        "reward": draw(st.sampled_from(["detections", "information"])),
        "team_reward": draw(st.booleans()),
        "camera_fov_deg": draw(st.floats(10.0, 150.0)),
        "max_detections": draw(st.integers(1, 12)),
        "confirm_threshold": draw(st.floats(0.05, 1.0)),
        "weather_change_std": draw(st.floats(0.0, 0.05)),
        "person_spread": draw(st.floats(0.0, 300.0)),
        # explicit: the default map (cells about one footprint wide) of a tiny altitude band can exceed the 1024-cell
        # limit, which validation refuses with its own message (tested in test_belief_observation)
        "map_cells": draw(st.sampled_from([8, 16, 32])),
    }
    for name, weather in (("fog_range", "fog"), ("rain_range", "rain"), ("wave_length_range", "wave_length"),
                          ("wave_amplitude_range", "wave_amplitude")):
        config[name] = draw(ordered_pair(*WEATHER_SCALES[weather]))
    return config


def _assert_finite_in_space(env, observations) -> None:
    for agent, obs in observations.items():
        space = env.observation_space(agent)
        for key, value in obs.items():
            assert np.all(np.isfinite(value)), f"{key} of {agent} is not finite"
        assert space.contains(obs), f"observation of {agent} outside its space"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config=valid_configs(), seed=st.integers(0, 2**31 - 1))
def test_valid_configs_run_without_nan(config: dict, seed: int) -> None:
    preset = config.pop("preset")
    env = maritime_env.parallel_env(preset, **config)
    observations, infos = env.reset(seed=seed)
    _assert_finite_in_space(env, observations)
    rng = np.random.default_rng(seed)
    for _ in range(min(config["max_steps"], 15)):
        if not env.agents:
            break
        if config["action_type"] == "continuous":
            actions = {a: rng.uniform(-1.5, 1.5, 3).astype(np.float32) for a in env.agents}
        else:
            actions = {a: int(rng.integers(7)) for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        _assert_finite_in_space(env, observations)
        assert all(math.isfinite(r) for r in rewards.values())
        for info in infos.values():
            assert np.all(np.isfinite(info["detections"])) and np.all(np.isfinite(info["locational_probabilities"]))
        assert np.all(np.isfinite(env.state()))


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config=valid_configs())
def test_valid_configs_pass_the_parallel_api_test(config: dict) -> None:
    preset = config.pop("preset")
    config["max_steps"] = max(config["max_steps"], 5)
    parallel_api_test(maritime_env.parallel_env(preset, **config), num_cycles=5)


INVALID = {
    "n_uavs": st.sampled_from([0, -1, 2.5, True]),
    "n_persons": st.sampled_from([-1, 1.5]),
    "area_size": st.sampled_from([0.0, -10.0, float("nan"), float("inf")]),
    "max_steps": st.sampled_from([0, -5]),
    "max_speed": st.sampled_from([0.0, -1.0]),
    "fog_range": st.sampled_from([(0.3, 0.1), (-0.1, 0.2), (0.0, 1.5), (0.1,), "fog"]),
    "rain_range": st.sampled_from([(1.0, 0.0), (0.0, 2.0)]),
    "wave_length_range": st.sampled_from([(6000.0, 521.0), (10.0, 600.0)]),
    "wave_amplitude_range": st.sampled_from([(80.0, 4.0), (-1.0, 4.0), (0.0, 1e4)]),
    "action_type": st.sampled_from(["continous", "box", ""]),
    "detector": st.sampled_from(["yolo", "analytical"]),
    "reward": st.sampled_from(["dense", "detection"]),
    "camera_fov_deg": st.sampled_from([0.0, 180.0, -5.0]),
    "confirm_threshold": st.sampled_from([0.0, 1.5]),
}


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(sorted(INVALID)), data=st.data())
def test_invalid_configs_raise_value_error_naming_the_key(key: str, data: st.DataObject) -> None:
    value = data.draw(INVALID[key])
    with pytest.raises(ValueError, match=key):
        maritime_env.parallel_env("paper", **{key: value})
    with pytest.raises(ValueError, match=key):
        maritime_env.make_vec_env(1, seed=0, backend="batched", **{key: value})


def test_unknown_key_and_preset_raise() -> None:
    with pytest.raises(ValueError, match="n_drones"):
        maritime_env.parallel_env("paper", n_drones=3)
    with pytest.raises(ValueError, match="preset='hurricane'"):
        maritime_env.parallel_env("hurricane")
