"""Rollout buffers that carry ERPPO's rollout-time quantities next to SB3's fields.

ERPPO's regularizer compares the entropy of the policy being optimized, H(π_θ), with the entropy of the
policy that collected the rollout, H(π_θk) (paper Eq. (mappo2)). Two per-sample quantities are computed once at
the start of ``ERPPO.train()`` and stored here, so that each minibatch gets the values of its own samples after
SB3's shuffling:

- ``old_entropy``: the rollout-time action entropy (``er_entropy="policy"``), computed while the weights are still
  the rollout weights;
- ``detection_return``: the discounted returns-to-go of the detection entropy of the next state, i.e. GAE with a
  zero critic (``er_entropy="detection"``; ERPPO subtracts the minibatch mean as the baseline), from the rollout's
  own H_det sequence (:meth:`_OldEntropyMixin.compute_detection_return`;
  the derivation is in docs/erppo.md, "The detection variant").

The pattern follows sb3-contrib's ``MaskableRolloutBuffer``: allocate in ``reset``, flatten with the other
fields in ``get``, return an extended NamedTuple from ``_get_samples``. The shuffling itself is SB3's, untouched,
so ERPPO with the term off draws exactly the same minibatches as PPO.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize


class ERRolloutBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_entropy: th.Tensor
    detection_return: th.Tensor


class ERDictRolloutBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_entropy: th.Tensor
    detection_return: th.Tensor


def zero_critic_returns(rewards: np.ndarray, dones: np.ndarray, discount: float) -> np.ndarray:
    """Discounted returns-to-go within each episode: GAE with a zero critic, ``G_t = r_t + discount·(1 − d_t)·G_{t+1}``.

    :param rewards: ``(n_steps, n_envs)``: ``r_t`` is the reward of the transition from step ``t``
    :param dones: ``(n_steps, n_envs)``: 1 where the episode ends after step ``t`` (no later reward belongs to it)
    :param discount: the per-step discount (``gamma · gae_lambda`` for GAE with a zero critic)
    :return: ``(n_steps, n_envs)`` float32; the last step bootstraps with 0 (the rollout's end truncates the sum)
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    dones = np.asarray(dones, dtype=np.float64)
    if rewards.shape != dones.shape or rewards.ndim != 2:
        raise ValueError(f"rewards {rewards.shape} and dones {dones.shape} must both be (n_steps, n_envs)")
    returns = np.zeros_like(rewards)
    running = np.zeros(rewards.shape[1])
    for step in reversed(range(rewards.shape[0])):
        running = rewards[step] + discount * (1.0 - dones[step]) * running
        returns[step] = running
    return returns.astype(np.float32)


class _OldEntropyMixin:
    """The shared part: two extra ``(buffer_size, n_envs)`` fields, ``old_entropy`` and ``detection_return``,
    flattened and sampled with SB3's own fields. ``_samples_class`` is the NamedTuple the subclass returns."""

    buffer_size: int
    n_envs: int
    old_entropy: np.ndarray
    detection_return: np.ndarray
    episode_starts: np.ndarray
    _old_entropy_flat: bool
    _samples_class: type

    def reset(self) -> None:
        self.old_entropy = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.detection_return = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self._old_entropy_flat = False
        super().reset()  # type: ignore[misc]

    def set_old_entropy(self, entropy: np.ndarray) -> None:
        """Store the rollout-time entropy, shaped ``(buffer_size, n_envs)`` like the other fields."""
        if self._old_entropy_flat:
            raise RuntimeError("set_old_entropy() must be called before the buffer is read with get()")
        entropy = np.asarray(entropy, dtype=np.float32)
        if entropy.shape != self.old_entropy.shape:
            raise ValueError(f"old entropy has shape {entropy.shape}, the buffer needs {self.old_entropy.shape}")
        self.old_entropy[...] = entropy

    def compute_detection_return(
        self,
        entropy: np.ndarray,
        last_entropy: np.ndarray | None,
        last_episode_starts: np.ndarray | None,
        discount: float,
    ) -> None:
        """Store the returns-to-go of the "reward" r_t = H_det(s_{t+1}) (``er_entropy="detection"``).

        Uses SB3's layout: ``observations[t]`` is s_t and ``episode_starts[t]`` says that s_t opens an episode, so the
        episode ends after step t where ``episode_starts[t + 1]`` is 1; after the last step, s_{t+1} is the
        observation the next rollout starts from (``last_entropy``, with ``last_episode_starts``). A transition that
        ends an episode has no next state here (SB3 does not store the terminal observation), and an unknown H_det
        (NaN) has no value: both get the mean of the known H_det of the rollout, so they add nothing systematic.

        :param entropy: ``(buffer_size, n_envs)`` H_det(s_t) of the stored observations; NaN where unknown
        :param last_entropy: ``(n_envs,)`` H_det of the observation after the last step, or None (then filled)
        :param last_episode_starts: ``(n_envs,)``: 1 where the last step ended an episode, or None (no end)
        :param discount: ``gamma · gae_lambda``: the horizon of the estimated change
        """
        if self._old_entropy_flat:
            raise RuntimeError("compute_detection_return() must be called before the buffer is read with get()")
        shape = (self.buffer_size, self.n_envs)
        entropy = np.asarray(entropy, dtype=np.float64)
        if entropy.shape != shape:
            raise ValueError(f"detection entropy has shape {entropy.shape}, the buffer needs {shape}")
        last = np.full(self.n_envs, np.nan) if last_entropy is None else np.asarray(last_entropy, np.float64).reshape(-1)
        last_done = np.zeros(self.n_envs) if last_episode_starts is None else np.asarray(last_episode_starts, np.float64)
        next_entropy = np.concatenate([entropy[1:], last[None]], axis=0)
        dones = np.concatenate([self.episode_starts[1:], last_done.reshape(1, -1)], axis=0).astype(np.float64)
        known = np.concatenate([entropy.reshape(-1), last])
        known = known[np.isfinite(known)]
        fill = float(known.mean()) if known.size else 0.0
        rewards = np.where(np.isfinite(next_entropy) & (dones == 0.0), next_entropy, fill)
        self.detection_return[...] = zero_critic_returns(rewards, dones, discount)

    def get(self, batch_size: int | None = None) -> Generator[Any, None, None]:
        if not self._old_entropy_flat:  # flattened once, like SB3's fields (its shuffling is untouched)
            self.old_entropy = self.swap_and_flatten(self.old_entropy)  # type: ignore[attr-defined]
            self.detection_return = self.swap_and_flatten(self.detection_return)  # type: ignore[attr-defined]
            self._old_entropy_flat = True
        return super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        old_entropy = self.to_torch(self.old_entropy[batch_inds].flatten())  # type: ignore[attr-defined]
        detection_return = self.to_torch(self.detection_return[batch_inds].flatten())  # type: ignore[attr-defined]
        return self._samples_class(*samples, old_entropy=old_entropy, detection_return=detection_return)


class ERRolloutBuffer(_OldEntropyMixin, RolloutBuffer):
    """SB3's ``RolloutBuffer`` plus ``old_entropy`` and ``detection_return``."""

    _samples_class = ERRolloutBufferSamples


class ERDictRolloutBuffer(_OldEntropyMixin, DictRolloutBuffer):
    """SB3's ``DictRolloutBuffer`` plus ``old_entropy`` and ``detection_return``."""

    _samples_class = ERDictRolloutBufferSamples


__all__ = [
    "ERDictRolloutBuffer",
    "ERDictRolloutBufferSamples",
    "ERRolloutBuffer",
    "ERRolloutBufferSamples",
    "zero_critic_returns",
]
