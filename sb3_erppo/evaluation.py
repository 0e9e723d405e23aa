"""Evaluation on named episode lists: every policy, learned or not, scored on the same episodes.

An episode's initial state (the objects, the weather, the UAVs' start, the sun) is drawn at reset from the episode's
own seed, and nothing else. :class:`EpisodeList` names the episodes by their seeds; :func:`evaluate_episodes` plays
a policy on exactly those episodes, whatever the policy did in earlier ones, so two policies evaluated on one list
start every episode from the same state (the result records a digest of each initial state to prove it)::

    from sb3_erppo import ERPPO
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, model_policy, reference_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    episodes = EpisodeList.for_seed(0, 100)                    # evaluation stream of seed 0, episodes 0..99
    venv = maritime_vec_env("MaritimeSearch-v0", 8, episodes.base_seed, {"preset": "easy", "reward": "information"})
    model = ERPPO.load("model.zip")                            # a model trained on the same observation layout
    learned = evaluate_episodes(model_policy(model), venv, episodes)
    datum = evaluate_episodes(reference_policy("datum", venv), venv, episodes)
    assert [e["initial_state"] for e in learned] == [e["initial_state"] for e in datum]

How episodes are played: the VecEnv's environment copies play the list in lockstep batches. Batch k seeds copy b
with the seed of episode k·B + b and resets all copies; each copy's first episode is the one scored, and once every
copy of the batch has finished it, the next batch is reset. Copies that finish early idle into an episode that is not
scored; the last batch may score fewer copies than the VecEnv has.

Seed layout (:func:`stream_seed`). Every seed a benchmark hands to an environment comes from one layout, so the
streams never overlap: copy or episode ``i`` of run seed ``s`` in role ``r`` (0 training, 1 evaluation) uses
``(2·s + r)·STREAM_STRIDE + i``, with ``i < STREAM_STRIDE`` = 2²⁰. Training copies of different seeds, evaluation
episodes of different seeds, and training and evaluation of one seed are therefore disjoint. Training seed 0 keeps
the seeds ``0, 1, …`` a plain ``seed=0`` run uses. What stays paired by design: every contestant and reference of
seed ``s`` is scored on the same evaluation episodes.

The metrics of one episode are those of :class:`sb3_erppo.search.evaluation.EpisodeTracker` plus ``episode``
(its index in the list), ``episode_seed``, ``initial_state`` and ``pos_at_horizon`` (the search-theory probability
of success of the team's looks, scored on a belief map of its own). This module also offers the names of
:mod:`sb3_erppo.search.evaluation` (its 0.1 path), which keep working.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from maritime_env.vec_env import frames_source, require_full_infos, reset_infos_with_pose
from sb3_erppo.search.evaluation import (
    METRIC_NAMES,
    EpisodeTracker,
    Policy,
    evaluate,
    maritime_dims,
    model_policy,
    random_policy,
    summarize,
)

__all__ = [
    "METRIC_NAMES",
    "REFERENCES",
    "STREAM_STRIDE",
    "EpisodeList",
    "EpisodeTracker",
    "evaluate",
    "evaluate_episodes",
    "maritime_dims",
    "model_policy",
    "random_policy",
    "reference_policy",
    "stream_seed",
    "summarize",
]

#: the number of copies or episodes one (seed, role) stream holds; the streams of :func:`stream_seed` are this far apart
STREAM_STRIDE = 2**20
_ROLES = {"train": 0, "eval": 1}


def stream_seed(seed: int, role: str = "eval", index: int = 0) -> int:
    """The environment seed of copy (training) or episode (evaluation) ``index`` of run seed ``seed``:
    ``(2·seed + role)·STREAM_STRIDE + index`` with role 0 for ``"train"`` and 1 for ``"eval"`` (module docstring).

    :raises ValueError: naming the value, for a negative seed or index, an index ≥ :data:`STREAM_STRIDE`, or an
        unknown role
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r}: allowed an integer >= 0")
    if role not in _ROLES:
        raise ValueError(f"role={role!r}: allowed {sorted(_ROLES)}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < STREAM_STRIDE:
        raise ValueError(f"index={index!r}: allowed an integer in [0, {STREAM_STRIDE})")
    return (2 * int(seed) + _ROLES[role]) * STREAM_STRIDE + int(index)


@dataclass(frozen=True)
class EpisodeList:
    """Episodes named by their reset seeds: ``base_seed``, ``base_seed + 1``, …, ``base_seed + n_episodes − 1``.

    :param base_seed: the first episode's seed (an integer ≥ 0)
    :param n_episodes: how many (≥ 1)
    """

    base_seed: int
    n_episodes: int

    def __post_init__(self) -> None:
        if isinstance(self.base_seed, bool) or not isinstance(self.base_seed, (int, np.integer)) or self.base_seed < 0:
            raise ValueError(f"base_seed={self.base_seed!r}: allowed an integer >= 0")
        if isinstance(self.n_episodes, bool) or not isinstance(self.n_episodes, (int, np.integer)) or self.n_episodes < 1:
            raise ValueError(f"n_episodes={self.n_episodes!r}: allowed an integer >= 1")
        object.__setattr__(self, "base_seed", int(self.base_seed))
        object.__setattr__(self, "n_episodes", int(self.n_episodes))

    @classmethod
    def for_seed(cls, seed: int, n_episodes: int) -> EpisodeList:
        """The first ``n_episodes`` episodes of seed ``seed``'s evaluation stream (:func:`stream_seed`)."""
        if (isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer))
                or not 1 <= n_episodes <= STREAM_STRIDE):
            raise ValueError(f"n_episodes={n_episodes!r}: allowed an integer in [1, {STREAM_STRIDE}]")
        return cls(stream_seed(seed, "eval", 0), int(n_episodes))

    @property
    def seeds(self) -> list[int]:
        return list(range(self.base_seed, self.base_seed + self.n_episodes))

    def head(self, n: int) -> EpisodeList:
        """The first ``n`` episodes of this list."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= self.n_episodes:
            raise ValueError(f"n={n!r}: allowed an integer in 1..{self.n_episodes} (the list's length)")
        return EpisodeList(self.base_seed, int(n))

    def to_dict(self) -> dict[str, int]:
        return {"base_seed": self.base_seed, "n_episodes": self.n_episodes}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeList:
        missing = [k for k in ("base_seed", "n_episodes") if k not in data]
        if missing:
            raise ValueError(f"an episode list needs the keys {missing}; got {sorted(data)}")
        return cls(data["base_seed"], data["n_episodes"])


def _raw_state(venv: VecEnv, obs: Any) -> Any:
    """The observation with its ``"state"`` as the simulator gave it (a VecNormalize in the stack normalizes it)."""
    env: Any = venv
    while env is not None:
        if hasattr(env, "get_original_obs") and hasattr(env, "obs_rms"):
            original = env.get_original_obs()
            if isinstance(original, Mapping) and "state" in original:
                return original
        env = getattr(env, "venv", None)
    return obs


def _reset_infos_with_pose(venv: VecEnv) -> list[Mapping[str, Any]]:
    """:func:`maritime_env.vec_env.reset_infos_with_pose`, or an error naming what is missing."""
    infos = reset_infos_with_pose(venv)
    if infos is None:
        raise ValueError("evaluate_episodes: no env of the stack reports the reset poses (the batched VecEnv's frame "
                         "arrays or the SuperSuit VecEnv's reset infos); is this a maritime VecEnv?")
    return infos


def _initial_states(venv: VecEnv, n_copies: int, n_uavs: int) -> list[str]:
    """A digest of each copy's state right after a reset: the UAVs' poses, the weather, the sun and the datum, the
    same fields in the same order on both backends (the batched VecEnv's frame arrays, or the reset infos). Equal
    digests: equal initial states."""
    from maritime_env.core import WEATHER_KEYS

    source = frames_source(venv)
    if source is not None:
        frames = source.current_frames
        pose, weather = np.asarray(frames.pose), np.asarray(frames.weather)
        sun, datum = np.asarray(frames.sun_elevation), np.asarray(frames.datum)
    else:
        infos = _reset_infos_with_pose(venv)
        try:
            pose = np.array([info["pose"] for info in infos], dtype=np.float64)
            weather = np.array([[info["weather"][k] for k in WEATHER_KEYS] for info in infos], dtype=np.float64)
            sun = np.array([info["sun_elevation"] for info in infos], dtype=np.float64)
            datum = np.array([info["datum"] for info in infos], dtype=np.float64)
        except KeyError as missing:
            raise ValueError(f"evaluate_episodes: the reset infos lack {missing}, which the initial-state digest "
                             "needs (pose, weather, sun_elevation, datum)") from None
    digests = []
    for copy in range(n_copies):
        rows = slice(copy * n_uavs, (copy + 1) * n_uavs)
        h = hashlib.sha256()
        for field in (pose, weather, sun, datum):
            h.update(np.ascontiguousarray(field[rows], dtype=np.float64).tobytes())
        digests.append(h.hexdigest()[:16])
    return digests


class _POSScorer:
    """The search-theory probability of success of the team's looks in each copy's episode: a
    :class:`maritime_env.belief.BeliefMap` (the sensor's POD) fed with every UAV's pose at every step, reset from
    the datum at the batch's reset, pooled with the vessel's map as the env pools them
    (:func:`maritime_env.belief.map_weights`). Policy-independent: it scores any policy's looks the same way. Needs
    the Dict observation's ``"state"`` (for the observed wind direction)."""

    def __init__(self, venv: VecEnv, n_copies: int, n_uavs: int) -> None:
        from maritime_env.belief import BeliefMap, vessel_map
        from sb3_erppo.search.policies import vec_env_config

        self.config = vec_env_config(venv)
        self.n_copies, self.n_uavs = n_copies, n_uavs
        self.map = BeliefMap(self.config, n_copies)
        self.vessel = vessel_map(self.config, n_copies, cells=self.map.cells)
        self.source = frames_source(venv)
        self.venv = venv
        self.wind_at = 3 * n_uavs + 6 * self.config.n_objects + 4  # the wind direction's columns in "state"

    def _looks(self, infos: Any, current: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        from maritime_env.core import WEATHER_KEYS

        if self.source is not None:
            frames = self.source.current_frames if current else self.source.step_frames
            return (np.asarray(frames.pose), np.asarray(frames.weather), np.asarray(frames.sun_elevation),
                    np.asarray(frames.datum))
        rows = _reset_infos_with_pose(self.venv) if current else infos
        return (np.array([r["pose"] for r in rows], dtype=np.float64),
                np.array([[r["weather"][k] for k in WEATHER_KEYS] for r in rows], dtype=np.float64),
                np.array([r["sun_elevation"] for r in rows], dtype=np.float64),
                np.array([r["datum"] for r in rows], dtype=np.float64))

    def observe(self, obs: Any, infos: Any) -> None:
        """The reset (``infos`` None: the prior, then the first looks) or one step's looks, then a step of drift."""
        u = self.n_uavs
        pose, weather, sun, datum = self._looks(infos, current=infos is None)
        wind = np.asarray(obs["state"], dtype=np.float64)[::u, self.wind_at:self.wind_at + 2]
        for belief in (self.map, self.vessel):
            if belief is None:
                continue
            if infos is None:
                belief.reset(np.arange(self.n_copies), datum[::u])
            belief.update(pose.reshape(self.n_copies, u, 3), weather[::u], sun[::u])
            belief.advect(weather[::u], wind)

    def found(self, copy: int) -> float:
        """The copy's probability of success so far, the maps pooled."""
        from maritime_env.belief import pooled_found

        return float(pooled_found(self.map, self.vessel, self.config)[copy])


def evaluate_episodes(
    policy: Policy,
    venv: VecEnv,
    episodes: EpisodeList,
    on_step: Callable[..., None] | None = None,
    pos: bool = True,
) -> list[dict[str, Any]]:
    """Play ``policy(observation) -> actions`` on exactly the episodes of ``episodes`` (module docstring), one per
    entry, in the list's order: each dict holds the episode's metrics, ``episode``, ``episode_seed`` and
    ``initial_state``. ``venv`` is a maritime VecEnv (batched or SuperSuit, under any SB3 wrappers); its ``seed`` is
    called before every batch. ``on_step(venv, obs, actions, infos, episode)`` is called after every reset
    (``actions`` and ``infos`` None) and every step; ``episode`` (num_envs,) int64 gives, per sub-env, the list index
    of the scored episode its ``obs`` row belongs to, and −1 for a row that is not scored (a copy idling after its
    episode, or a spare copy of the last batch).

    With ``pos`` (default), each episode also carries ``pos_at_horizon``: the search-theory probability of success
    of the team's looks over the episode (:class:`maritime_env.belief.BeliefMap` with the sensor's POD, the same for
    every policy). It needs the Dict observation's ``"state"`` (the observed wind); without one it is left out.

    A VecNormalize in the stack keeps its statistics frozen only if it is in evaluation mode
    (``training=False``), as SB3's ``evaluate_policy`` expects too.
    """
    if not isinstance(episodes, EpisodeList):
        raise ValueError(f"episodes must be an EpisodeList, got {type(episodes).__name__}")
    if not isinstance(pos, bool):
        raise ValueError(f"pos={pos!r}: allowed True or False")
    source = frames_source(venv)
    if source is None:
        require_full_infos(venv, "evaluate_episodes")
    n_copies, n_uavs, n_objects, threshold = maritime_dims(venv)
    results: list[dict[str, Any]] = []
    scorer: _POSScorer | None = None
    for start in range(0, episodes.n_episodes, n_copies):
        scored = min(n_copies, episodes.n_episodes - start)
        venv.seed(episodes.base_seed + start)  # copy b: seed base + start + b (both backends' convention)
        obs = venv.reset()
        states = _initial_states(venv, n_copies, n_uavs)
        if scorer is None and pos and isinstance(obs, Mapping) and "state" in obs:
            scorer = _POSScorer(venv, n_copies, n_uavs)
        if scorer is not None:
            scorer.observe(_raw_state(venv, obs), None)
        playing = np.where(np.arange(n_copies) < scored, start + np.arange(n_copies), -1)  # per copy: its episode
        if on_step is not None:
            on_step(venv, obs, None, None, np.repeat(playing, n_uavs))
        tracker = EpisodeTracker(n_copies, n_uavs, n_objects, threshold)
        first: dict[int, dict[str, Any]] = {}
        while len(first) < scored:
            actions = policy(obs)
            obs, rewards, dones, infos = venv.step(actions)
            ended = np.flatnonzero(np.asarray(dones).reshape(n_copies, n_uavs)[:, 0])
            finished = tracker.update(rewards, dones, infos, None if source is None else source.step_frames)
            if scorer is not None:
                scorer.observe(_raw_state(venv, obs), infos)
            for copy, metrics in zip(ended.tolist(), finished, strict=True):
                if copy < scored and copy not in first:
                    if scorer is not None:
                        metrics = {**metrics, "pos_at_horizon": scorer.found(copy)}
                    first[copy] = metrics
            playing[ended] = -1  # their obs rows now start an episode that is not scored
            if on_step is not None:
                on_step(venv, obs, actions, infos, np.repeat(playing, n_uavs))
        for copy in range(scored):
            index = start + copy
            results.append({**first[copy], "episode": index, "episode_seed": episodes.base_seed + index,
                            "initial_state": states[copy]})
    return results


#: the non-learning references :func:`reference_policy` builds; ``oracle`` alone reads the true positions
REFERENCES = ("random", "lawnmower", "datum", "greedy", "oracle")


def reference_policy(name: str, venv: VecEnv, seed: int = 0) -> Policy:
    """A reference policy for ``venv``: ``"random"`` (uniform actions, seeded by ``seed``), ``"lawnmower"`` (a
    parallel sweep of the datum's box), ``"datum"`` (every UAV flies to the datum and holds there at the altitude
    where persons are confirmed best; it reads only its own observation), ``"greedy"`` (the greedy POS planner on
    the team's belief map; it reads the observations and the weather part of the state) or ``"oracle"`` (privileged:
    it reads the true object positions). :mod:`sb3_erppo.search.policies` documents them."""
    from sb3_erppo.search.policies import datum_policy, greedy_pos_policy, lawnmower_policy, oracle_policy

    if name == "random":
        return random_policy(venv, seed=seed)
    if name == "lawnmower":
        return lawnmower_policy(venv)
    if name == "datum":
        return datum_policy(venv)
    if name == "greedy":
        return greedy_pos_policy(venv)
    if name == "oracle":
        return oracle_policy(venv)
    raise ValueError(f"reference {name!r} is unknown: allowed {list(REFERENCES)}")
