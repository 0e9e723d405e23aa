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


def _pos(name, preset, episodes, **overrides):
    from sb3_erppo.evaluation import evaluate_episodes, reference_policy

    venv = maritime_env.make_vec_env(8, seed=0, backend="batched", preset=preset, **overrides)
    played = evaluate_episodes(reference_policy(name, venv, seed=0), venv, episodes)
    return float(np.mean([e["pos_at_horizon"] for e in played]))


@pytest.mark.slow
def test_the_greedy_planner_beats_the_sweep_on_a_datum_prior_and_matches_it_on_a_uniform_one():
    """Search theory's sanity check (issue "search that learns"): with the persons concentrated around the datum the
    greedy POS planner beats the parallel sweep on POS at the horizon; with a prior spread over the whole area
    (``person_spread`` beyond the area's diagonal), where a sweep is near-optimal, it comes within 10 % of it."""
    from sb3_erppo.evaluation import EpisodeList

    episodes = EpisodeList(base_seed=90_000, n_episodes=16)
    concentrated = {name: _pos(name, "sar", episodes) for name in ("greedy", "lawnmower")}
    assert concentrated["greedy"] > concentrated["lawnmower"], concentrated
    spread = {"person_spread": 3_000.0}
    uniform = {name: _pos(name, "sar", episodes, **spread) for name in ("greedy", "lawnmower")}
    assert uniform["greedy"] >= 0.9 * uniform["lawnmower"], uniform


@pytest.mark.parametrize("name", ["lawnmower", "greedy", "datum"])
def test_a_reference_flies_the_same_episodes_under_every_action_interface(name):
    """The references steer through ``_steer``: under waypoint or rate control they fly what they fly under the
    default velocity and target-altitude control, so their scores do not depend on the interface a learner uses."""
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, reference_policy

    episodes = EpisodeList.for_seed(0, 4)
    played = {}
    for controls in ({}, {"horizontal_control": "waypoint"}, {"altitude_control": "rate"}):
        venv = maritime_env.make_vec_env(4, seed=0, backend="batched", preset="easy", **controls)
        played[str(controls)] = evaluate_episodes(reference_policy(name, venv, seed=0), venv, episodes)
    first, *others = played.values()
    for other in others:  # the same flights, up to the float32 rounding of the action
        assert [e["initial_state"] for e in other] == [e["initial_state"] for e in first]
        assert [e["confirmed"] for e in other] == [e["confirmed"] for e in first]
        np.testing.assert_allclose([e["pos_at_horizon"] for e in other], [e["pos_at_horizon"] for e in first], rtol=1e-6)


def test_object_misses_splits_every_object_into_confirmed_seen_or_never_seen():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks.object_misses import play
    from sb3_erppo.evaluation import reference_policy

    # the per-object tally is checked against evaluate_episodes' confirmations inside play
    out = play(lambda venv: reference_policy("oracle", venv, seed=0), "continuous", "easy", 0, 4, 4)
    for cls in ("person", "vessel"):
        shares = out[cls]
        assert shares["confirmed"] + shares["seen_not_confirmed"] + shares["never_seen"] == pytest.approx(1.0)
    assert out["vessel"]["never_seen"] == 0.0 and out["confirmed"] >= 1.0  # the oracle flies to the vessel
    lazy = play(lambda venv: (lambda obs: np.zeros((venv.num_envs, 3), dtype=np.float32)), "continuous", "easy", 0, 4, 4)
    assert lazy["person"]["never_seen"] >= out["person"]["never_seen"]
