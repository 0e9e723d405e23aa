"""Tests for the non-learning search references (lawnmower, oracle)."""

import numpy as np
import pytest

import maritime_env
from sb3_erppo.search.evaluation import evaluate, random_policy, summarize
from sb3_erppo.search.policies import (
    detection_profile,
    lawnmower_altitude,
    lawnmower_policy,
    oracle_policy,
    vec_env_config,
)


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
@pytest.mark.parametrize("make_policy", [lawnmower_policy, oracle_policy])
def test_actions_are_valid(action_type, make_policy):
    venv = maritime_env.make_vec_env(2, seed=3, backend="batched", preset="easy", action_type=action_type)
    policy = make_policy(venv)
    obs = venv.reset()
    for _ in range(30):
        actions = policy(obs)
        assert len(actions) == venv.num_envs
        assert all(venv.action_space.contains(np.asarray(a, dtype=venv.action_space.dtype)) for a in actions)
        obs, _, _, _ = venv.step(actions)


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
def test_references_beat_random_on_confirmed_objects(action_type):
    results = {}
    for name, make in [("random", random_policy), ("lawnmower", lawnmower_policy), ("oracle", oracle_policy)]:
        confirmed = []
        for seed in (0, 1, 2):
            venv = maritime_env.make_vec_env(4, seed=seed, backend="batched", preset="easy", action_type=action_type)
            confirmed.append(summarize(evaluate(make(venv), venv, 4))["confirmed"])
        results[name] = np.mean(confirmed)
    assert results["lawnmower"] > results["random"] + 0.5, results
    assert results["oracle"] > results["random"] + 0.5, results


def test_altitude_derivation_is_consistent():
    cfg = maritime_env.make_config("paper")
    profile = detection_profile(cfg)
    # persons are confirmable only low down: confirmation probability falls with altitude
    assert profile["p_confirm"][0] > 0.2
    assert profile["p_confirm"][-1] == 0.0
    derivation = lawnmower_altitude(cfg)
    best = int(np.argmax(derivation["objective"]))
    assert derivation["altitude"] == derivation["altitudes"][best]
    assert np.all((derivation["pod"] >= 0) & (derivation["pod"] <= 1))
    assert np.all((derivation["coverage"] >= 0) & (derivation["coverage"] <= 1))


def test_oracle_needs_the_state_and_bad_input_fails():
    venv = maritime_env.make_vec_env(1, seed=0, backend="batched", preset="easy")
    obs = venv.reset()
    with pytest.raises(ValueError, match="state"):
        oracle_policy(venv)(obs["obs"])
    with pytest.raises(ValueError, match="altitude"):
        lawnmower_policy(venv, altitude=1e4)
    with pytest.raises(ValueError, match="object_class"):
        detection_profile(vec_env_config(venv), object_class=2)
