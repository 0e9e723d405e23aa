"""Rollout buffers that carry the rollout-time policy entropy next to SB3's fields.

ERPPO's regularizer compares the entropy of the policy being optimized, H(π_θ), with the entropy of the
policy that collected the rollout, H(π_θk) (paper Eq. (mappo2)). The rollout-time entropy is computed once at
the start of ``ERPPO.train()`` (the weights are still the rollout weights then) and stored here, so that each
minibatch gets the values of its own samples after SB3's shuffling.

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


class ERDictRolloutBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_entropy: th.Tensor


class _OldEntropyMixin:
    """The shared part: one extra ``(buffer_size, n_envs)`` field, ``old_entropy``, flattened and sampled with
    SB3's own fields. ``_samples_class`` is the NamedTuple the subclass returns."""

    buffer_size: int
    n_envs: int
    old_entropy: np.ndarray
    _old_entropy_flat: bool
    _samples_class: type

    def reset(self) -> None:
        self.old_entropy = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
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

    def get(self, batch_size: int | None = None) -> Generator[Any, None, None]:
        if not self._old_entropy_flat:  # flattened once, like SB3's fields (its shuffling is untouched)
            self.old_entropy = self.swap_and_flatten(self.old_entropy)  # type: ignore[attr-defined]
            self._old_entropy_flat = True
        return super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        old_entropy = self.to_torch(self.old_entropy[batch_inds].flatten())  # type: ignore[attr-defined]
        return self._samples_class(*samples, old_entropy=old_entropy)


class ERRolloutBuffer(_OldEntropyMixin, RolloutBuffer):
    """SB3's ``RolloutBuffer`` plus the rollout-time entropy ``old_entropy``."""

    _samples_class = ERRolloutBufferSamples


class ERDictRolloutBuffer(_OldEntropyMixin, DictRolloutBuffer):
    """SB3's ``DictRolloutBuffer`` plus the rollout-time entropy ``old_entropy``."""

    _samples_class = ERDictRolloutBufferSamples


__all__ = ["ERDictRolloutBuffer", "ERDictRolloutBufferSamples", "ERRolloutBuffer", "ERRolloutBufferSamples"]
