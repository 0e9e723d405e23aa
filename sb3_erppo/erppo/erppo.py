"""ERPPO: Entropy Regularization-based Proximal Policy Optimization (Lee & Cho), as a drop-in for SB3's PPO.

The loss (paper Eq. (mappo2)) adds to PPO's clipped surrogate an entropy-change penalty whose form is chosen
by the estimated ambiguity M̂ of the DSA learner::

    L = L_CLIP + vf_coef·L_VF + ent_coef·L_ENT + er_coef · ( |ΔH|      if E[M̂] ≥ σ   (ambiguous: L1, big moves allowed)
                                                            ½·ΔH²     otherwise      (clear: L2, keep the old policy) )
    ΔH = H(π_θ) − H(π_θk)

Open choices the paper leaves, offered as arguments (and compared in the benchmarks):

- ``er_entropy="policy"``: H is the action entropy of the policy, of π_θ against the rollout-time policy π_θk
  (computed once per update, at the start of ``train()``, while the weights are still the rollout weights).
- ``er_entropy="detection"``: the paper's Eq. (exp_entropy), the expected detection entropy along the states the
  policy visits, estimated by importance sampling: H(π_θ) ≈ mean(ratio · H_det), H(π_θk) = mean(H_det), with
  H_det read from the observation (``detection_entropy_key``, or the ambiguity M̂ itself when that is not given).
- ``er_gating="batch"`` (as the paper writes it): E[M̂] over the minibatch decides L1 or L2 for the minibatch.
  ``er_gating="sample"``: each sample is penalized with L1 or L2 by its own M̂.

M̂ is element 0 of the Dict observation key ``ambiguity_key`` (added by ``sb3_erppo.dsa.AmbiguityObservation``). When the
observations have no such key (a Box space, or a Dict without it) every sample counts as non-ambiguous, so the
term is the L2 penalty everywhere.

With ``er_coef=0`` the update is PPO's, bit for bit (tests/test_erppo.py checks the parameters after several
updates on CartPole-v1 and Pendulum-v1).
"""

from __future__ import annotations

import io
import os
import warnings
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor
from torch.nn import functional as F

from sb3_erppo.erppo.buffers import ERDictRolloutBuffer, ERRolloutBuffer, _OldEntropyMixin
from sb3_erppo.erppo.policies import CentralizedCriticPolicy, CnnPolicy, MlpPolicy, MultiInputPolicy

#: the observation key of M̂ that :class:`~sb3_erppo.dsa.AmbiguityObservation` adds (the default ``ambiguity_key``)
DEFAULT_AMBIGUITY_KEY = "ambiguity"

SelfERPPO = TypeVar("SelfERPPO", bound="ERPPO")

ER_GATINGS = ("batch", "sample")
ER_ENTROPIES = ("policy", "detection")
VALUE_LOSSES = ("mse", "huber")

# Rollout-time entropies are computed in chunks of this many samples (bounded memory on big buffers).
_ENTROPY_CHUNK = 8192


def _check_er_coef(value: float, where: str = "er_coef") -> float:
    value = float(value)
    if not np.isfinite(value) or value < 0.0:
        raise ValueError(
            f"{where}={value!r} is not allowed: the entropy-regularization coefficient must be a finite number >= 0"
        )
    return value


def _check_threshold(value: float, where: str = "ambiguity_threshold") -> float:
    value = float(value)
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"{where}={value!r} is not allowed: the ambiguity threshold sigma must lie in [0, 1]")
    return value


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {list(allowed)}")
    return value


class ERPPO(PPO):
    """PPO with the paper's ambiguity-gated entropy regularization (ERPPO).

    Every argument of :class:`stable_baselines3.PPO` keeps its name, position and default; the new ones are
    keyword arguments after them.

    :param er_coef: weight of the entropy-change penalty (float or schedule of the remaining progress).
        The paper gives no coefficient; 1.0 is its literal reading. 0 turns the term off and makes ERPPO PPO.
    :param ambiguity_threshold: σ in [0, 1] (float or schedule): M̂ ≥ σ counts as ambiguous (L1 penalty).
    :param er_gating: ``"batch"`` (E[M̂] over the minibatch decides, the paper's form) or ``"sample"``.
    :param er_entropy: ``"policy"`` (action entropy) or ``"detection"`` (paper Eq. (exp_entropy)).
    :param ambiguity_key: Dict observation key carrying M̂ (element 0 is used); None: ``"ambiguity"``, the key
        :class:`~sb3_erppo.dsa.AmbiguityObservation` adds. Values must lie in [0, 1] (exclude the key from
        ``VecNormalize``'s ``norm_obs_keys``). Missing key: every sample non-ambiguous, the L2 branch everywhere.
        That warns only when the key was passed explicitly; on a plain env (as PPO's drop-in) it is logged at
        ``verbose >= 2``.
    :param detection_entropy_key: Dict key whose element 0 is the per-state detection entropy H_det for
        ``er_entropy="detection"``; ``None`` uses M̂ from ``ambiguity_key`` as the estimate of it.
    :param value_loss: ``"mse"`` (PPO) or ``"huber"`` (the MAPPO recipe)
    :param huber_delta: the Huber loss's delta (MAPPO uses 10.0)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
        "CentralizedCriticPolicy": CentralizedCriticPolicy,
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: None | float | Schedule = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        *,
        er_coef: float | Schedule = 1.0,
        ambiguity_threshold: float | Schedule = 0.5,
        er_gating: str = "batch",
        er_entropy: str = "policy",
        ambiguity_key: str | None = None,
        detection_entropy_key: str | None = None,
        value_loss: str = "mse",
        huber_delta: float = 10.0,
    ):
        # Validate before SB3 does anything with the environment.
        if not callable(er_coef):
            _check_er_coef(er_coef)
        if not callable(ambiguity_threshold):
            _check_threshold(ambiguity_threshold)
        _check_choice("er_gating", er_gating, ER_GATINGS)
        _check_choice("er_entropy", er_entropy, ER_ENTROPIES)
        _check_choice("value_loss", value_loss, VALUE_LOSSES)
        if not (np.isfinite(huber_delta) and huber_delta > 0):
            raise ValueError(f"huber_delta={huber_delta!r} must be a finite number > 0")
        if ambiguity_key is not None and (not isinstance(ambiguity_key, str) or not ambiguity_key):
            raise ValueError(f"ambiguity_key={ambiguity_key!r} must be a non-empty string (a Dict observation key) or None")

        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.er_coef = er_coef
        self.ambiguity_threshold = ambiguity_threshold
        self.er_gating = er_gating
        self.er_entropy = er_entropy
        self.ambiguity_key = DEFAULT_AMBIGUITY_KEY if ambiguity_key is None else ambiguity_key
        self.ambiguity_key_explicit = ambiguity_key is not None
        self.detection_entropy_key = detection_entropy_key
        self.value_loss = value_loss
        self.huber_delta = float(huber_delta)
        if _init_setup_model:
            self._setup_model()

    # --- setup -----------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        if self.rollout_buffer_class is None:
            is_dict = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = ERDictRolloutBuffer if is_dict else ERRolloutBuffer
        super()._setup_model()
        self.er_coef_schedule = FloatSchedule(self.er_coef)
        self.ambiguity_threshold_schedule = FloatSchedule(self.ambiguity_threshold)
        self._check_er_setup()

    def _obs_keys(self) -> list[str]:
        return list(self.observation_space.spaces) if isinstance(self.observation_space, spaces.Dict) else []

    def _check_er_setup(self) -> None:
        keys = self._obs_keys()
        if self.er_entropy == "policy" and not issubclass(self.rollout_buffer_class, _OldEntropyMixin):  # type: ignore[arg-type]
            raise ValueError(
                f"rollout_buffer_class={self.rollout_buffer_class.__name__} does not store the rollout-time entropy that "
                "er_entropy='policy' needs; use (a subclass of) sb3_erppo.erppo.ERRolloutBuffer / ERDictRolloutBuffer"
            )
        if self.er_entropy == "detection":
            key = self.detection_entropy_key or self.ambiguity_key
            if key not in keys:
                raise ValueError(
                    f"er_entropy='detection' reads the detection entropy from the observation key {key!r}, "
                    f"but the observation keys are {keys or '(not a Dict space)'}; add the DSA ambiguity wrapper "
                    "or pass detection_entropy_key=..."
                )
        if self.detection_entropy_key is not None and self.detection_entropy_key not in keys:
            raise ValueError(f"detection_entropy_key={self.detection_entropy_key!r} is not an observation key; keys: {keys}")
        er_on = callable(self.er_coef) or float(self.er_coef) > 0  # type: ignore[arg-type]
        if er_on and self.ambiguity_key not in keys and self.er_entropy == "policy":
            message = (
                f"ERPPO: the observations have no key {self.ambiguity_key!r}, so every sample counts as non-ambiguous "
                "and the entropy term is the L2 penalty everywhere. Wrap the env with sb3_erppo's ambiguity "
                "observation to gate it by M̂."
            )
            # a drop-in for PPO on a plain env is as quiet as PPO; a key the user named and forgot is a mistake
            if self.ambiguity_key_explicit:
                warnings.warn(message, stacklevel=4)
            elif self.verbose >= 2:
                print(message)

    # --- helpers used by train() ------------------------------------------------------------------------------
    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        """SB3's update, honouring a parameter group's ``lr_scale`` (the critic's learning rate in the MAPPO recipe)."""
        learning_rate = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", learning_rate)
        if not isinstance(optimizers, list):
            optimizers = [optimizers]
        for optimizer in optimizers:
            for group in optimizer.param_groups:
                group["lr"] = learning_rate * group.get("lr_scale", 1.0)

    def _first_element(self, observations: Any, key: str) -> th.Tensor | None:
        if not isinstance(observations, dict) or key not in observations:
            return None
        values = observations[key]
        return values.reshape(values.shape[0], -1)[:, 0].float()

    def _check_ambiguity_values(self) -> None:
        """M̂ must be a probability: a normalized or foreign value would gate silently wrong."""
        for key in {self.ambiguity_key, self.detection_entropy_key} - {None}:
            observations = self.rollout_buffer.observations
            if not isinstance(observations, dict) or key not in observations:
                continue
            values = observations[key]
            low, high = float(np.min(values)), float(np.max(values))
            if not (0.0 <= low and high <= 1.0) or not np.isfinite(values).all():
                raise ValueError(
                    f"observation key {key!r} must hold values in [0, 1] (an ambiguity / entropy estimate), "
                    f"but the rollout has values in [{low}, {high}]. If VecNormalize normalizes it, exclude it with "
                    f"norm_obs_keys=[...]."
                )

    def _store_rollout_entropy(self) -> None:
        """H(π_θk) for every sample of the rollout, with the rollout weights (before any gradient step)."""
        buffer = self.rollout_buffer
        assert isinstance(buffer, _OldEntropyMixin)
        n_total = buffer.buffer_size * buffer.n_envs
        with th.no_grad():
            action_dist = getattr(self.policy, "action_dist", None)
            if isinstance(action_dist, DiagGaussianDistribution) and hasattr(self.policy, "log_std"):
                # State-independent std (SB3's Gaussian policy without gSDE): the entropy is the same for every
                # state. Computed through the same distribution code as in evaluate_actions, so it is exact.
                log_std = self.policy.log_std
                distribution = action_dist.proba_distribution(th.zeros_like(log_std).unsqueeze(0), log_std)
                constant = float(distribution.entropy().item())
                buffer.set_old_entropy(np.full((buffer.buffer_size, buffer.n_envs), constant, dtype=np.float32))
                return
            observations = buffer.observations
            if isinstance(observations, dict):
                flat_obs: Any = {key: obs.reshape((n_total, *obs.shape[2:])) for key, obs in observations.items()}
            else:
                flat_obs = observations.reshape((n_total, *observations.shape[2:]))
            old_log_prob = buffer.log_probs.reshape(n_total)
            entropy = np.empty(n_total, dtype=np.float32)
            for start in range(0, n_total, _ENTROPY_CHUNK):
                chunk = slice(start, min(start + _ENTROPY_CHUNK, n_total))
                if isinstance(flat_obs, dict):
                    obs_chunk: Any = {key: obs[chunk] for key, obs in flat_obs.items()}
                else:
                    obs_chunk = flat_obs[chunk]
                chunk_entropy = self.policy.get_distribution(obs_as_tensor(obs_chunk, self.device)).entropy()
                if chunk_entropy is None:  # no analytic form: the same estimate PPO's entropy bonus uses
                    entropy[chunk] = -old_log_prob[chunk]
                else:
                    entropy[chunk] = chunk_entropy.cpu().numpy().reshape(-1)
        buffer.set_old_entropy(entropy.reshape(buffer.buffer_size, buffer.n_envs))

    def _er_term(
        self,
        rollout_data: Any,
        ratio: th.Tensor,
        log_prob: th.Tensor,
        entropy: th.Tensor | None,
        threshold: float,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """The paper's entropy-change penalty for one minibatch.

        Returns 0-d tensors (loss, L1 fraction, mean entropy change, mean M̂); the gate is computed with tensor
        ops, so nothing waits on a ``.item()`` inside the minibatch loop.
        """
        ambiguity = self._first_element(rollout_data.observations, self.ambiguity_key)
        if self.er_entropy == "policy":
            new_entropy = -log_prob if entropy is None else entropy
            old_entropy = rollout_data.old_entropy
        else:
            key = self.detection_entropy_key or self.ambiguity_key
            detection_entropy = self._first_element(rollout_data.observations, key)
            assert detection_entropy is not None
            new_entropy = ratio * detection_entropy  # importance-weighted E_{x~π_θ}[H_det] (paper Eq. (exp_entropy))
            old_entropy = detection_entropy
        if self.er_gating == "batch":
            change = new_entropy.mean() - old_entropy.mean()
            ambiguity_mean = change.new_zeros(()) if ambiguity is None else ambiguity.mean()
            ambiguous = ambiguity_mean >= threshold if ambiguity is not None else change.new_zeros((), dtype=th.bool)
            er_loss = th.where(ambiguous, th.abs(change), 0.5 * change.pow(2))
            return er_loss, ambiguous.float(), change.detach(), ambiguity_mean.detach()
        change = new_entropy - old_entropy
        if ambiguity is None:
            mask = th.zeros_like(change, dtype=th.bool)
            ambiguity_mean = change.new_zeros(())
        else:
            mask = ambiguity >= threshold
            ambiguity_mean = ambiguity.mean()
        er_loss = th.where(mask, th.abs(change), 0.5 * change.pow(2)).mean()
        return er_loss, mask.float().mean(), change.detach().mean(), ambiguity_mean.detach()

    # --- the update (PPO.train() with the ER term; keep the rest identical to SB3) ---------------------------
    def train(self) -> None:
        """Update policy using the currently gathered rollout buffer (SB3 PPO's update plus the ER term)."""
        # ERPPO: rollout-time quantities, while the weights are still those that collected the rollout.
        er_coef = _check_er_coef(self.er_coef_schedule(self._current_progress_remaining), "er_coef (schedule value)")
        threshold = _check_threshold(
            self.ambiguity_threshold_schedule(self._current_progress_remaining), "ambiguity_threshold (schedule value)"
        )
        self._check_ambiguity_values()
        if self.er_entropy == "policy":
            self.policy.set_training_mode(False)
            self._store_rollout_entropy()
        value_normalizer = getattr(self.policy, "value_normalizer", None)
        if value_normalizer is not None:
            value_normalizer.update(th.as_tensor(self.rollout_buffer.returns, device=self.device))

        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        # Update optimizer learning rate
        self._update_learning_rate(self.policy.optimizer)
        # Compute current clip range
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        # Optional: clip range for the value function
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]

        entropy_losses = []
        pg_losses, value_losses = [], []
        clip_fractions = []
        er_losses, er_l1_fractions, entropy_changes, ambiguity_means = [], [], [], []

        continue_training = True
        # train for n_epochs epochs
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            # Do a complete pass on the rollout buffer
            for rollout_data in self.rollout_buffer.get(self.batch_size):
                actions = rollout_data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    # Convert discrete action from float to long
                    actions = rollout_data.actions.long().flatten()

                values, log_prob, entropy = self.policy.evaluate_actions(rollout_data.observations, actions)
                values = values.flatten()
                # Normalize advantage
                advantages = rollout_data.advantages
                # Normalization does not make sense if mini batchsize == 1, see GH issue #325
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                # ratio between old and new policy, should be one at the first iteration
                ratio = th.exp(log_prob - rollout_data.old_log_prob)

                # clipped surrogate loss
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()

                # Logging
                pg_losses.append(policy_loss.item())
                clip_fraction = th.mean((th.abs(ratio - 1) > clip_range).float()).item()
                clip_fractions.append(clip_fraction)

                if self.clip_range_vf is None:
                    # No clipping
                    values_pred = values
                else:
                    # Clip the difference between old and new value
                    # NOTE: this depends on the reward scaling
                    values_pred = rollout_data.old_values + th.clamp(
                        values - rollout_data.old_values, -clip_range_vf, clip_range_vf
                    )
                # Value loss using the TD(gae_lambda) target
                value_loss = self._value_loss(rollout_data.returns, values_pred, value_normalizer)
                value_losses.append(value_loss.item())

                # Entropy loss favor exploration
                if entropy is None:
                    # Approximate entropy when no analytical form
                    entropy_loss = -th.mean(-log_prob)
                else:
                    entropy_loss = -th.mean(entropy)

                entropy_losses.append(entropy_loss.item())

                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                # ERPPO: the ambiguity-gated entropy-change penalty (paper Eq. (mappo2)).
                er_loss, l1_fraction, entropy_change, ambiguity_mean = self._er_term(
                    rollout_data, ratio, log_prob, entropy, threshold
                )
                er_losses.append(er_loss.detach())
                er_l1_fractions.append(l1_fraction)
                entropy_changes.append(entropy_change)
                ambiguity_means.append(ambiguity_mean)
                if er_coef > 0.0:  # skipped at 0 so that the update is PPO's bit for bit
                    loss = loss + er_coef * er_loss

                # Calculate approximate form of reverse KL Divergence for early stopping
                # see issue #417: https://github.com/DLR-RM/stable-baselines3/issues/417
                # and discussion in PR #419: https://github.com/DLR-RM/stable-baselines3/pull/419
                # and Schulman blog: http://joschu.net/blog/kl-approx.html
                with th.no_grad():
                    log_ratio = log_prob - rollout_data.old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)

                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                # Optimization step
                self.policy.optimizer.zero_grad()
                loss.backward()
                # Clip grad norm
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())

        # Logs
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
        # ERPPO's own metrics (docs/erppo.md explains each)
        # one synchronisation for all of ERPPO's per-minibatch metrics
        er_metrics = th.stack([th.stack(v).float().mean() for v in (er_losses, er_l1_fractions, entropy_changes,
                                                                     ambiguity_means)]).tolist()
        self.logger.record("train/er_loss", er_metrics[0])
        self.logger.record("train/er_l1_fraction", er_metrics[1])
        self.logger.record("train/entropy_change", er_metrics[2])
        self.logger.record("train/ambiguity_mean", er_metrics[3])
        self.logger.record("train/er_coef", er_coef)
        self.logger.record("train/ambiguity_threshold", threshold)

    def _value_loss(self, returns: th.Tensor, values_pred: th.Tensor, value_normalizer: Any) -> th.Tensor:
        if value_normalizer is not None:  # MAPPO's ValueNorm: regress in the normalized scale
            returns, values_pred = value_normalizer.normalize(returns), value_normalizer.normalize(values_pred)
        if self.value_loss == "huber":
            return F.huber_loss(values_pred, returns, delta=self.huber_delta)
        return F.mse_loss(returns, values_pred)

    # --- persistence: atomic saves, clear errors on bad files ---------------------------------------------------
    def save(
        self,
        path: str | os.PathLike | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """SB3's ``save``, written to a temporary file and renamed: a crash never leaves half a model file."""
        if isinstance(path, (str, os.PathLike)):
            from sb3_erppo.common.checkpoints import atomic_save_model

            atomic_save_model(self, path, exclude=exclude, include=include)
        else:
            super().save(path, exclude=exclude, include=include)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfERPPO],
        path: str | os.PathLike | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfERPPO:
        """SB3's ``load``; a missing, truncated or foreign file raises an error that names it."""
        if isinstance(path, (str, os.PathLike)):
            from sb3_erppo.common.checkpoints import check_model_file

            path = check_model_file(path)
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)

    def learn(
        self: SelfERPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "ERPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfERPPO:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


__all__ = ["ERPPO", "ER_ENTROPIES", "ER_GATINGS"]
