"""Evaluation on named episode lists (sb3_erppo.evaluation): the same episodes for every policy, disjoint seeds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sb3_erppo.evaluation import (
    STREAM_STRIDE,
    EpisodeList,
    evaluate_episodes,
    reference_policy,
    stream_seed,
    summarize,
)
from sb3_erppo.zoo.run import maritime_vec_env

EASY = {"preset": "easy", "reward": "information", "max_steps": 30}


def _venv(n: int, backend: str = "batched", seed: int = 0):
    return maritime_vec_env("MaritimeSearch-v0", n, seed, {**EASY, "backend": backend})


def test_two_policies_see_the_same_initial_states_on_one_list() -> None:
    episodes = EpisodeList.for_seed(3, 10)
    venv = _venv(4)
    a = evaluate_episodes(reference_policy("datum", venv), venv, episodes)
    b = evaluate_episodes(reference_policy("random", venv, seed=1), venv, episodes)
    assert [e["initial_state"] for e in a] == [e["initial_state"] for e in b]
    assert [e["episode_seed"] for e in a] == episodes.seeds and [e["episode"] for e in a] == list(range(10))
    assert len({e["initial_state"] for e in a}) == 10  # ten different episodes
    assert summarize(a)["return"] != summarize(b)["return"]  # the policies differ, the episodes do not


def test_an_episode_depends_only_on_its_seed() -> None:
    """Not on the copy count, not on which policy played the episodes before it, not on its place in a batch."""
    episodes = EpisodeList.for_seed(0, 9)
    wide, narrow = _venv(8), _venv(3)
    first = evaluate_episodes(reference_policy("lawnmower", wide), wide, episodes)
    evaluate_episodes(reference_policy("random", narrow), narrow, episodes.head(2))  # something else played first
    second = evaluate_episodes(reference_policy("lawnmower", narrow), narrow, episodes)
    for x, y in zip(first, second, strict=True):
        assert x["initial_state"] == y["initial_state"] and x["return"] == y["return"]
    shifted = evaluate_episodes(reference_policy("lawnmower", narrow), narrow, EpisodeList(episodes.base_seed + 4, 2))
    assert [e["initial_state"] for e in shifted] == [e["initial_state"] for e in first[4:6]]


def test_both_backends_play_the_same_episodes() -> None:
    episodes = EpisodeList.for_seed(1, 4)
    batched, supersuit = _venv(2, "batched"), _venv(2, "supersuit")
    a = evaluate_episodes(reference_policy("datum", batched), batched, episodes)
    b = evaluate_episodes(reference_policy("datum", supersuit), supersuit, episodes)
    assert [(e["return"], e["confirmed"], e["length"]) for e in a] == [(e["return"], e["confirmed"], e["length"]) for e in b]
    supersuit.close()


def test_seed_streams_are_disjoint_across_seeds_roles_and_copies() -> None:
    ranges = []
    for seed in range(50):
        for role in ("train", "eval"):
            start = stream_seed(seed, role, 0)
            assert stream_seed(seed, role, STREAM_STRIDE - 1) == start + STREAM_STRIDE - 1
            ranges.append((start, start + STREAM_STRIDE))
    ranges.sort()
    assert all(a_end <= b_start for (_, a_end), (b_start, _) in itertools.pairwise(ranges))
    assert stream_seed(0, "train", 5) == 5  # training seed 0 keeps a plain seed=0 run's copies
    assert EpisodeList.for_seed(2, 3).seeds == [stream_seed(2, "eval", i) for i in range(3)]


@pytest.mark.parametrize("call, message", [
    (lambda: stream_seed(-1), "seed=-1"),
    (lambda: stream_seed(0, "test"), "role='test'"),
    (lambda: stream_seed(0, "eval", STREAM_STRIDE), f"index={STREAM_STRIDE}"),
    (lambda: EpisodeList(0, 0), "n_episodes=0"),
    (lambda: EpisodeList(-3, 2), "base_seed=-3"),
    (lambda: EpisodeList(0, 4).head(5), "n=5"),
    (lambda: EpisodeList.from_dict({"base_seed": 1}), "n_episodes"),
    (lambda: reference_policy("sweep", _venv(1)), "'sweep' is unknown"),
])
def test_bad_input_is_named(call, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        call()


def test_episode_list_round_trips() -> None:
    episodes = EpisodeList.for_seed(4, 100)
    assert EpisodeList.from_dict(episodes.to_dict()) == episodes


def test_the_datum_rule_reads_only_its_own_observation() -> None:
    venv = _venv(2)
    policy = reference_policy("datum", venv)
    obs = venv.reset()
    own = policy({"obs": obs["obs"]})  # no global state needed
    assert np.array_equal(own, policy(obs))
    # it closes on the datum: the horizontal offset shrinks over a few steps
    start = np.abs(obs["obs"][:, 4:6]).sum()
    for _ in range(5):
        obs, *_ = venv.step(policy(obs))
    assert np.abs(obs["obs"][:, 4:6]).sum() < start


def test_the_digest_names_the_episode_on_both_backends_under_any_wrapper():
    from stable_baselines3.common.vec_env import VecMonitor

    episodes = EpisodeList.for_seed(2, 4)
    batched = VecMonitor(_venv(2, "batched"))
    supersuit = VecMonitor(_venv(2, "supersuit"))
    a = evaluate_episodes(reference_policy("datum", batched), batched, episodes)
    b = evaluate_episodes(reference_policy("datum", supersuit), supersuit, episodes)
    assert [e["initial_state"] for e in a] == [e["initial_state"] for e in b]
    assert len({e["initial_state"] for e in b}) == 4
    supersuit.close()


def test_on_step_marks_the_rows_of_scored_episodes():
    """Five episodes on three copies: the second batch scores two copies; idling copies are marked -1."""
    episodes = EpisodeList.for_seed(0, 5)
    venv = _venv(3)
    seen: list[np.ndarray] = []
    lengths = {}

    def on_step(_venv, _obs, _actions, infos, episode):
        seen.append(episode.copy())

    played = evaluate_episodes(reference_policy("random", venv, seed=2), venv, episodes, on_step=on_step)
    for e in played:
        lengths[e["episode"]] = e["length"]
    marked = np.stack(seen)  # (calls, num_envs)
    n_uavs = venv.num_envs // 3
    assert set(np.unique(marked)) == {-1, 0, 1, 2, 3, 4}
    for index, length in lengths.items():
        # the reset row plus one row per step before the episode's last: the episode's own observations
        assert (marked == index).sum() == length * n_uavs
    assert (marked[:, 2 * n_uavs:] != 5).all()  # no sixth episode


def test_pos_at_horizon_scores_the_looks_the_same_on_both_backends():
    episodes = EpisodeList.for_seed(3, 2)
    batched, supersuit = _venv(2, "batched"), _venv(2, "supersuit")
    a = evaluate_episodes(reference_policy("lawnmower", batched), batched, episodes)
    b = evaluate_episodes(reference_policy("lawnmower", supersuit), supersuit, episodes)
    assert all(0.0 <= e["pos_at_horizon"] <= 1.0 for e in a)
    np.testing.assert_allclose([e["pos_at_horizon"] for e in a], [e["pos_at_horizon"] for e in b], rtol=1e-9)
    still = evaluate_episodes(lambda obs: np.zeros((batched.num_envs, 3), np.float32), batched, episodes)
    assert all(e["pos_at_horizon"] < x["pos_at_horizon"] for e, x in zip(still, a, strict=True))  # hovering finds less
    assert "pos_at_horizon" not in evaluate_episodes(reference_policy("datum", batched), batched, episodes, pos=False)[0]
    supersuit.close()
