"""Task metrics of the search, measured on the parameter-sharing VecEnv from what its steps report (the batched
backend's frame arrays, or the step infos).

Sub-env ``i`` of a maritime VecEnv is UAV ``i % n_uavs`` of environment copy ``i // n_uavs`` (both backends).
Per episode of each copy, :class:`EpisodeTracker` reports:

- ``return``: the team's return (the reward of UAV 0; with ``team_reward=True`` every UAV gets the same);
- ``length``: steps until the episode ended;
- ``confirmed``: objects confirmed, i.e. whose best locational probability over the team and the episode reached
  the simulator's ``confirm_threshold`` (the simulator's own rule, rebuilt from the step's locational probabilities:
  the batched backend's ``step_frames``, else ``infos["locational_probabilities"]``);
- ``confirmed_fraction``: ``confirmed / n_objects``;
- ``time_to_confirm``: mean step at which the confirmed objects were confirmed (NaN when none was);
- ``time_to_first_confirm``: step of the first confirmation (NaN when none was);
- ``time_to_confirm_all``: step at which the last object was confirmed (NaN unless all were);
- ``false_confirmations``: false-positive detections (``object_id == -1``) whose confidence reached
  ``confirm_threshold``: the times a UAV would have reported a find where there is nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from maritime_env.vec_env import frames_source, require_full_infos

METRIC_NAMES = (
    "return",
    "length",
    "confirmed",
    "confirmed_fraction",
    "time_to_confirm",
    "time_to_first_confirm",
    "time_to_confirm_all",
    "false_confirmations",
)


class EpisodeTracker:
    """Accumulates the task metrics of every environment copy of a maritime VecEnv.

    :param n_copies: environment copies (``num_envs // n_uavs``)
    :param n_uavs: UAVs per copy
    :param n_objects: objects per copy
    :param confirm_threshold: the simulator's confirmation threshold
    """

    def __init__(self, n_copies: int, n_uavs: int, n_objects: int, confirm_threshold: float) -> None:
        self.n_copies, self.n_uavs, self.n_objects = n_copies, n_uavs, n_objects
        self.confirm_threshold = float(confirm_threshold)
        self.episodes: list[dict[str, float]] = []
        self._reset(np.arange(n_copies))

    def _reset(self, copies: np.ndarray) -> None:
        if not hasattr(self, "_best"):
            self._best = np.zeros((self.n_copies, self.n_objects))
            self._confirm_step = np.full((self.n_copies, self.n_objects), np.nan)
            self._return = np.zeros(self.n_copies)
            self._length = np.zeros(self.n_copies, dtype=np.int64)
            self._false = np.zeros(self.n_copies, dtype=np.int64)
        self._best[copies] = 0.0
        self._confirm_step[copies] = np.nan
        self._return[copies] = 0.0
        self._length[copies] = 0
        self._false[copies] = 0

    def update(self, rewards: np.ndarray, dones: np.ndarray, infos: Sequence[Mapping[str, Any]] | None,
               frames: Any = None) -> list[dict[str, float]]:
        """Feed one VecEnv step; returns the metrics of the episodes that ended in it. The step's detections and
        locational probabilities come from ``frames`` (the batched VecEnv's ``step_frames``) when given, else from
        the infos."""
        n_u = self.n_uavs
        if frames is not None:
            probabilities = np.asarray(frames.locational_probabilities, dtype=np.float64)
            detections = np.asarray(frames.detections)
        else:
            if infos is None:
                raise ValueError("EpisodeTracker.update needs the step's infos or its frames")
            probabilities = np.stack([np.asarray(info["locational_probabilities"], dtype=np.float64) for info in infos])
            detections = np.stack([np.asarray(info["detections"]) for info in infos])
        probabilities = probabilities.reshape(self.n_copies, n_u, self.n_objects).max(axis=1)
        detections = detections.reshape(self.n_copies, n_u, -1, 7)
        false_hits = (detections[..., 6] < 0) & (detections[..., 1] >= self.confirm_threshold)
        self._length += 1
        self._return += np.asarray(rewards, dtype=np.float64).reshape(self.n_copies, n_u)[:, 0]
        self._false += false_hits.sum(axis=(1, 2))
        newly = (probabilities >= self.confirm_threshold) & np.isnan(self._confirm_step)
        self._confirm_step[newly] = np.broadcast_to(self._length[:, None], newly.shape)[newly]
        self._best = np.maximum(self._best, probabilities)

        ended = np.flatnonzero(np.asarray(dones).reshape(self.n_copies, n_u)[:, 0])
        finished = []
        for copy in ended.tolist():
            steps = self._confirm_step[copy]
            confirmed = int(np.sum(~np.isnan(steps)))
            finished.append(
                {
                    "return": float(self._return[copy]),
                    "length": int(self._length[copy]),
                    "confirmed": confirmed,
                    "confirmed_fraction": confirmed / max(self.n_objects, 1),
                    "time_to_confirm": float(np.nanmean(steps)) if confirmed else float("nan"),
                    "time_to_first_confirm": float(np.nanmin(steps)) if confirmed else float("nan"),
                    "time_to_confirm_all": float(np.max(steps)) if confirmed == self.n_objects else float("nan"),
                    "false_confirmations": int(self._false[copy]),
                }
            )
        if ended.size:
            self._reset(ended)
        self.episodes.extend(finished)
        return finished


def summarize(episodes: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Mean of every metric over episodes (NaN-aware for the times), plus the episode count; ``pos_at_horizon`` too
    when the episodes carry it (:func:`sb3_erppo.evaluation.evaluate_episodes`)."""
    summary: dict[str, float] = {"episodes": float(len(episodes))}
    names = [*METRIC_NAMES, *(["pos_at_horizon"] if episodes and all("pos_at_horizon" in e for e in episodes) else [])]
    for name in names:
        values = np.array([e[name] for e in episodes], dtype=np.float64)
        summary[name] = float(np.nanmean(values)) if values.size and not np.all(np.isnan(values)) else float("nan")
    return summary


def maritime_dims(venv: VecEnv) -> tuple[int, int, int, float]:
    """(copies, UAVs, objects, confirm threshold) of a (wrapped) maritime VecEnv."""
    config = venv.unwrapped.config if hasattr(venv.unwrapped, "config") else venv.get_attr("config", [0])[0]
    n_uavs = int(config.n_uavs)
    return venv.num_envs // n_uavs, n_uavs, int(config.n_persons + config.n_ships), float(config.confirm_threshold)


Policy = Callable[[Any], np.ndarray]



def evaluate(
    policy: Policy,
    venv: VecEnv,
    n_episodes: int,
    on_step: Callable[[VecEnv, Any, np.ndarray, Sequence[Mapping[str, Any]]], None] | None = None,
) -> list[dict[str, float]]:
    """Run ``policy(observation) -> actions`` on ``venv`` until ``n_episodes`` episodes (of copies) ended.

    ``venv`` is reset first; ``on_step(venv, obs, actions, infos)`` is called after the reset (with ``actions`` and
    ``infos`` None) and after every step (videos use it).
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be >= 1")
    source = frames_source(venv)
    if source is None:
        require_full_infos(venv, "evaluate")  # the step infos are what it reads
    tracker = EpisodeTracker(*maritime_dims(venv))
    obs = venv.reset()
    if on_step is not None:
        on_step(venv, obs, None, None)
    while len(tracker.episodes) < n_episodes:
        actions = policy(obs)
        obs, rewards, dones, infos = venv.step(actions)
        tracker.update(rewards, dones, infos, None if source is None else source.step_frames)
        if on_step is not None:
            on_step(venv, obs, actions, infos)
    return tracker.episodes[:n_episodes]


def random_policy(venv: VecEnv, seed: int = 0) -> Policy:
    """Uniformly random actions for every sub-env (a reference for normalized returns)."""
    space = venv.action_space
    space.seed(seed)

    def act(_obs: Any) -> np.ndarray:
        return np.stack([space.sample() for _ in range(venv.num_envs)])

    return act


def model_policy(model: Any, deterministic: bool = True) -> Policy:
    """An SB3 model as a policy."""

    def act(obs: Any) -> np.ndarray:
        return model.predict(obs, deterministic=deterministic)[0]

    return act


__all__ = ["METRIC_NAMES", "EpisodeTracker", "evaluate", "maritime_dims", "model_policy", "random_policy", "summarize"]
