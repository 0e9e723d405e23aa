"""ERPPO: Entropy Regularization-based Proximal Policy Optimization (Lee & Cho), as a drop-in for SB3's PPO.

The loss (paper Eq. (mappo2)) adds to PPO's clipped surrogate an entropy-change penalty whose form is chosen
by the estimated ambiguity M̂ of the DSA learner::

    L = L_CLIP + vf_coef·L_VF + ent_coef·L_ENT + er_coef · ( |ΔH|      if M̂ ≥ σ   (ambiguous: L1)
                                                            ½·ΔH²     otherwise   (clear: L2) )
    ΔH = H(π_θ) − H(π_θk)

What the two branches do (measured by ``benchmarks/er_branches.py``, docs/erppo.md "What the branches do"): the
gradient of the L1 branch is ``er_coef·sign(ΔH)``, of constant size however small the change, while the gradient
of the L2 branch is ``er_coef·ΔH`` and vanishes as ΔH → 0. Entropy changes per update are far below 1, so **L1
holds the entropy tighter than L2** (maritime ``easy``, er_coef 1: mean |ΔH| per update 0.0022 on L1 against
0.019 on L2; 0.0051 against 0.041 at er_coef 0.1): the L1 branch keeps the policy's entropy where detection is
ambiguous, and the L2 branch lets it drift where detection is clear. A lower σ puts more samples on the tighter L1 branch.
(The paper's words, "L1: more important updates, L2: retention of previous policies", hold only for |ΔH| > 1.)

Open choices the paper leaves, offered as arguments (and compared in the benchmarks):

- ``er_entropy="policy"``: H is the action entropy of the policy, of π_θ against the rollout-time policy π_θk
  (computed once per update, at the start of ``train()``, while the weights are still the rollout weights).
- ``er_entropy="detection"``: the paper's Eq. (exp_entropy), the expected detection entropy along the states the
  policy visits, J_H(θ) = E_{τ~π_θ}[Σ_t (γλ)^t H_det(s_{t+1})]. Its change against π_θk is estimated to first order
  with the policy-gradient surrogate (Kakade & Langford; TRPO): ΔH(θ) = mean((ratio − 1)·Â^H), with Â^H the
  rollout's returns-to-go of H_det minus their minibatch mean; 0 at θ = θ_k, with the policy gradient of J_H as
  its gradient (derivation in docs/erppo.md). H_det is element 0 of ``detection_entropy_key``, or the binary
  entropy (bits) of M̂ when that is not given.
- ``er_gating="batch"`` (as the paper writes it): one statistic of M̂ over the minibatch decides L1 or L2 for the
  whole minibatch: ``er_batch_statistic="mean"`` is the paper's E[M̂], the default ``"q0.9"`` its 90th
  percentile. ``er_gating="sample"``: each sample is penalized with L1 or L2 by its own M̂.
- ``ambiguity_threshold``: σ as a number, a schedule, or ``"q<float>"``, a quantile of the known M̂ of the
  latest rollout.

M̂ is element 0 of the Dict observation key ``ambiguity_key`` (added by ``sb3_erppo.dsa.AmbiguityObservation``).
An element equal to :data:`UNKNOWN_AMBIGUITY` (-1, an unfitted learner or a missing pose) marks the sample as
unknown: it is masked out of the ER term (neither L1 nor L2) and counted in ``train/ambiguity_unknown_fraction``.
When the observations have no such key (a Box space, or a Dict without it) every sample counts as non-ambiguous,
so the term is the L2 penalty everywhere.

With ``er_coef=0`` the update is PPO's, bit for bit (tests/test_erppo.py checks the parameters after several
updates on CartPole-v1 and Pendulum-v1).
"""

from __future__ import annotations

import io
import os
import warnings
from collections.abc import Iterable
from typing import Any, ClassVar, NamedTuple, TypeVar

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

#: the value of an unknown M̂ (an unfitted learner, a missing pose): such samples are masked out of the ER term.
#: Any value below 0 would do for the mask; the rollout check admits exactly this one, so that a normalized or
#: foreign key still raises.
UNKNOWN_AMBIGUITY = -1.0

SelfERPPO = TypeVar("SelfERPPO", bound="ERPPO")

ER_GATINGS = ("batch", "sample")
ER_ENTROPIES = ("policy", "detection")
VALUE_LOSSES = ("mse", "huber")
#: the default statistic of M̂ that gates a minibatch under ``er_gating="batch"`` (see ``er_batch_statistic``)
DEFAULT_ER_BATCH_STATISTIC = "q0.9"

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


def parse_quantile(value: Any, where: str = "ambiguity_threshold") -> float | None:
    """The quantile of a quantile spec ``"q<float>"`` (``"q0.8"`` → 0.8), or None when ``value`` is not a string
    starting with ``"q"``.

    :param value: the value to read
    :param where: the argument's name, for the error message
    :raises ValueError: a ``"q..."`` string whose number is missing or not strictly between 0 and 1
    """
    if not isinstance(value, str) or not value.startswith("q"):
        return None
    try:
        quantile = float(value[1:])
    except ValueError:
        quantile = float("nan")
    if not (0.0 < quantile < 1.0):  # also false for NaN
        raise ValueError(
            f"{where}={value!r} is not allowed: a quantile spec is 'q<float>' with the float strictly between 0 and 1, "
            "e.g. 'q0.8' (the 80th percentile)"
        )
    return quantile


def _check_threshold_argument(value: Any) -> None:
    """``ambiguity_threshold`` at construction: a float in [0, 1], a schedule, or a quantile spec."""
    if callable(value):
        return
    if isinstance(value, str):
        if parse_quantile(value) is None:
            raise ValueError(
                f"ambiguity_threshold={value!r} is not allowed: use a number in [0, 1], a schedule (a callable of the "
                "remaining progress) or a quantile spec 'q<float>' such as 'q0.8' (the zoo turns its 'lin_<x>' "
                "strings into schedules before they reach ERPPO)"
            )
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(
            f"ambiguity_threshold={value!r} is not allowed: use a number in [0, 1], a schedule or a quantile spec 'q<float>'"
        )
    _check_threshold(value)


def _check_batch_statistic(value: Any) -> str:
    if value == "mean" or (isinstance(value, str) and parse_quantile(value, "er_batch_statistic") is not None):
        return value
    raise ValueError(
        f"er_batch_statistic={value!r} is not allowed: use 'mean' (the paper's E[M̂]) or a quantile spec 'q<float>' "
        "with the float strictly between 0 and 1, e.g. 'q0.9'"
    )


def _binary_entropy_bits(p: np.ndarray) -> np.ndarray:
    """H_b(p) in bits, element-wise (0 at p ∈ {0, 1}, 1 at p = 0.5)."""
    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
        terms += np.where(p < 1, -(1 - p) * np.log2(np.where(p < 1, 1 - p, 1.0)), 0.0)
    return np.maximum(terms, 0.0)


class _ERTerm(NamedTuple):
    """The ER term of one minibatch and its statistics (0-d tensors, so nothing waits on ``.item()``)."""

    loss: th.Tensor  # the penalty, averaged over the known samples (0 when there is none)
    l1_count: th.Tensor  # known samples on the L1 branch
    known_count: th.Tensor  # samples with a known M̂ (all of them when the observations have no ambiguity key)
    unknown_count: th.Tensor  # samples whose M̂ is UNKNOWN_AMBIGUITY
    change_sum: th.Tensor  # Σ over the known samples of ΔH (the minibatch ΔH × known_count under batch gating)
    ambiguity_sum: th.Tensor  # Σ of the known M̂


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
    :param ambiguity_threshold: σ: M̂ ≥ σ counts as ambiguous (L1 penalty). A number in [0, 1]; a schedule of
        the remaining progress (a value outside [0, 1] raises when it is evaluated); or a quantile spec
        ``"q<float>"`` with the float in (0, 1), e.g. ``"q0.8"``: σ is the 80th percentile of the known M̂ (element
        0, unknown values left out) of the latest rollout, computed at the start of each ``train()`` and logged as
        ``train/ambiguity_threshold`` (NaN when the rollout has no known M̂: the term then has no known sample,
        or, without an ambiguity key, is L2 everywhere). A quantile σ opens the gate on a fixed share of the
        samples of every rollout wherever they are; a number compares M̂ with the same level in every rollout.
    :param er_gating: ``"batch"`` (one statistic of M̂ over the minibatch decides L1 or L2 for the whole
        minibatch, the paper's form) or ``"sample"`` (each sample by its own M̂).
    :param er_batch_statistic: the statistic of the minibatch's known M̂ that ``er_gating="batch"`` compares with
        σ (ignored by ``"sample"``): ``"mean"``, the paper's E[M̂], or a quantile spec ``"q<float>"``. Default
        ``"q0.9"``: the minibatch goes to L1 when about 10 % or more of its known samples have M̂ ≥ σ. The paper's
        mean cannot open where ambiguous views are rare: the mean of a minibatch (a random shuffle of the rollout)
        sits near the rollout's mean M̂ (0.04–0.06 with the DSA learner of sb3-erppo 0.1, which never reached
        σ = 0.5). Where M̂ is high almost everywhere (the 0.2 learner's "unconfirmed" M̂ averages 0.9 on the
        ``paper`` preset) any batch statistic at σ = 0.5 opens every minibatch: measured, the L1 fraction was 1.0 in
        both ``easy`` and ``storm`` (``benchmarks/gate_weather.py``); the packaged ``erppo.yml`` therefore gates per
        sample at σ = 0.9. Since SB3 draws minibatches uniformly from the rollout, the batch gate is in
        effect a gate per update. With a quantile σ, prefer ``"mean"`` or sample gating: the minibatch's 90th
        percentile is at or above a rollout's 80th almost always.
    :param er_entropy: ``"policy"`` (action entropy) or ``"detection"`` (the change of the expected detection
        entropy of the visited states, paper Eq. (exp_entropy), estimated with the policy-gradient surrogate
        mean((ratio − 1)·Â^H); docs/erppo.md derives it).
    :param ambiguity_key: Dict observation key carrying M̂ (element 0 is used); None: ``"ambiguity"``, the key
        :class:`~sb3_erppo.dsa.AmbiguityObservation` adds. Values must lie in [0, 1] or be exactly
        :data:`UNKNOWN_AMBIGUITY` (-1: unknown, masked out of the term and counted in
        ``train/ambiguity_unknown_fraction``); anything else raises (exclude the key from ``VecNormalize``'s
        ``norm_obs_keys``). Missing key: every sample non-ambiguous, the L2 branch everywhere. That warns only
        when the key was passed explicitly; on a plain env (as PPO's drop-in) it is logged at ``verbose >= 2``.
    :param detection_entropy_key: Dict key whose element 0 is the detection entropy H_det of the state (≥ 0, or
        :data:`UNKNOWN_AMBIGUITY`) for ``er_entropy="detection"``. ``None``: H_det is the binary entropy in bits
        of M̂, H_b(M̂), the entropy of the outcome "detection here is ambiguous" under the learner (1 bit at
        M̂ = 0.5, 0 where the learner is sure either way). M̂ itself is a probability, not an entropy. H_b(M̂) does
        not rank states as M̂ does: it rises with M̂ below 0.5 and falls above, so a pose where a look surely fails
        (M̂ → 1, frequent with the 0.2 learner: its M̂ averages 0.9 on ``paper``) counts as low entropy, the
        outcome being certain. Pass a key when the observation carries a real detection entropy (e.g. the belief
        map's).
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
        ambiguity_threshold: float | Schedule | str = 0.5,
        er_gating: str = "batch",
        er_batch_statistic: str = DEFAULT_ER_BATCH_STATISTIC,
        er_entropy: str = "policy",
        ambiguity_key: str | None = None,
        detection_entropy_key: str | None = None,
        value_loss: str = "mse",
        huber_delta: float = 10.0,
    ):
        # Validate before SB3 does anything with the environment.
        if not callable(er_coef):
            _check_er_coef(er_coef)
        _check_threshold_argument(ambiguity_threshold)
        _check_choice("er_gating", er_gating, ER_GATINGS)
        _check_batch_statistic(er_batch_statistic)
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
        self.er_batch_statistic = er_batch_statistic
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
        # a quantile spec has no schedule: sigma is computed from each rollout (see _threshold)
        self.ambiguity_threshold_quantile = parse_quantile(self.ambiguity_threshold)
        self.ambiguity_threshold_schedule = (
            None if self.ambiguity_threshold_quantile is not None else FloatSchedule(self.ambiguity_threshold)
        )
        self._check_er_setup()

    def _obs_keys(self) -> list[str]:
        return list(self.observation_space.spaces) if isinstance(self.observation_space, spaces.Dict) else []

    def _check_er_setup(self) -> None:
        keys = self._obs_keys()
        if not issubclass(self.rollout_buffer_class, _OldEntropyMixin):  # type: ignore[arg-type]
            needs = "rollout-time entropy" if self.er_entropy == "policy" else "detection-entropy returns"
            raise ValueError(
                f"rollout_buffer_class={self.rollout_buffer_class.__name__} does not store the {needs} that "
                f"er_entropy={self.er_entropy!r} needs; use (a subclass of) sb3_erppo.erppo.ERRolloutBuffer / "
                "ERDictRolloutBuffer"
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
        """M̂ must be a probability or exactly UNKNOWN_AMBIGUITY, H_det an entropy (≥ 0) or UNKNOWN_AMBIGUITY:
        a normalized or foreign value would gate silently wrong."""
        observations = self.rollout_buffer.observations
        if not isinstance(observations, dict):
            return
        for key in dict.fromkeys(k for k in (self.ambiguity_key, self.detection_entropy_key) if k is not None):
            if key not in observations:
                continue
            values = np.asarray(observations[key])
            unknown = values == UNKNOWN_AMBIGUITY
            known = values[~unknown]
            is_ambiguity = key == self.ambiguity_key
            high_allowed = 1.0 if is_ambiguity else np.inf
            finite = bool(np.isfinite(known).all())
            low = float(np.min(known)) if known.size else 0.0
            high = float(np.max(known)) if known.size else 0.0
            if not finite or low < 0.0 or high > high_allowed:
                allowed = "in [0, 1] (an ambiguity estimate)" if is_ambiguity else ">= 0 (an entropy)"
                raise ValueError(
                    f"observation key {key!r} must hold values {allowed} or exactly UNKNOWN_AMBIGUITY="
                    f"{UNKNOWN_AMBIGUITY} (unknown), but the rollout has other values in [{low}, {high}]"
                    f"{'' if finite else ' (and non-finite ones)'}. If VecNormalize normalizes it, exclude it "
                    "with norm_obs_keys=[...]."
                )

    def _rollout_ambiguity(self) -> np.ndarray | None:
        """Element 0 of M̂ for every rollout sample (shape (n_steps, n_envs)), None without the key."""
        observations = self.rollout_buffer.observations
        if not isinstance(observations, dict) or self.ambiguity_key not in observations:
            return None
        values = np.asarray(observations[self.ambiguity_key])
        buffer = self.rollout_buffer
        return values.reshape(buffer.buffer_size, buffer.n_envs, -1)[..., 0]

    def _threshold(self) -> float:
        """σ for this update: the schedule's value, or the quantile of the rollout's known M̂."""
        if self.ambiguity_threshold_quantile is None:
            assert self.ambiguity_threshold_schedule is not None
            return _check_threshold(
                self.ambiguity_threshold_schedule(self._current_progress_remaining), "ambiguity_threshold (schedule value)"
            )
        ambiguity = self._rollout_ambiguity()
        known = np.empty(0) if ambiguity is None else ambiguity[ambiguity >= 0.0]
        if known.size == 0:
            return float("nan")
        return float(np.quantile(known.astype(np.float64), self.ambiguity_threshold_quantile))

    def _detection_entropy_of(self, observations: Any) -> np.ndarray:
        """H_det (element 0 of ``detection_entropy_key``, else H_b(M̂) in bits) per row; NaN where unknown."""
        key = self.detection_entropy_key or self.ambiguity_key
        values = np.asarray(observations[key])
        values = values.reshape(values.shape[0], -1)[:, 0].astype(np.float64)
        unknown = values < 0.0
        if self.detection_entropy_key is None:
            values = _binary_entropy_bits(values)
        return np.where(unknown, np.nan, values)

    def _store_detection_return(self) -> None:
        """The returns-to-go of H_det(s_{t+1}) with the zero critic, for ``er_entropy="detection"``."""
        buffer = self.rollout_buffer
        assert isinstance(buffer, _OldEntropyMixin)
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        observations = buffer.observations
        assert isinstance(observations, dict)
        key = self.detection_entropy_key or self.ambiguity_key
        flat = {key: np.asarray(observations[key]).reshape(n_steps * n_envs, -1)}
        entropy = self._detection_entropy_of(flat).reshape(n_steps, n_envs)
        last_obs = self._last_obs
        last_entropy = None
        if isinstance(last_obs, dict) and key in last_obs:
            last_entropy = self._detection_entropy_of(last_obs)
        last_starts = self._last_episode_starts if last_entropy is not None else None
        buffer.compute_detection_return(entropy, last_entropy, last_starts, self.gamma * self.gae_lambda)

    def _store_rollout_entropy(self) -> None:
        """H(π_θk) for every sample of the rollout, with the rollout weights (before any gradient step)."""
        buffer = self.rollout_buffer
        assert isinstance(buffer, _OldEntropyMixin)
        n_total = buffer.buffer_size * buffer.n_envs
        with th.no_grad():
            action_dist = getattr(self.policy, "action_dist", None)
            log_std = getattr(self.policy, "log_std", None)
            if type(action_dist) is DiagGaussianDistribution and isinstance(log_std, th.Tensor) and log_std.dim() == 1:
                # State-independent std (SB3's Gaussian policy without gSDE): the entropy is the same for every
                # state. Computed through the same distribution code as in evaluate_actions, so it is exact.
                # A policy without a log_std parameter vector or with its own Gaussian (e.g. a state-dependent std
                # head) takes the general path.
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
    ) -> _ERTerm:
        """The paper's entropy-change penalty for one minibatch, averaged over its samples with a known M̂.

        Samples whose M̂ is unknown (< 0, i.e. :data:`UNKNOWN_AMBIGUITY`) are on neither branch; a minibatch
        without a known sample contributes 0. The gate is computed with tensor ops, so nothing waits on a
        ``.item()`` inside the minibatch loop.
        """
        ambiguity = self._first_element(rollout_data.observations, self.ambiguity_key)
        if ambiguity is None:  # no key: every sample known and clear (the L2 branch everywhere)
            known = th.ones_like(ratio, dtype=th.bool)
            ambiguity = th.zeros_like(ratio)
            no_key = True
        else:
            known = ambiguity >= 0.0
            no_key = False
        known_f = known.float()
        known_count = known_f.sum()
        denominator = known_count.clamp(min=1.0)
        if self.er_entropy == "policy":
            new_entropy = -log_prob if entropy is None else entropy
            change = new_entropy - rollout_data.old_entropy
        else:
            # first-order change of the expected detection entropy (docs/erppo.md): (ratio − 1)·(G − Ḡ), Ḡ the
            # minibatch's mean return over its known samples; exactly 0 at θ = θ_k, the policy gradient of J_H
            returns = rollout_data.detection_return
            baseline = (returns * known_f).sum() / denominator
            change = (ratio - 1.0) * (returns - baseline)
        change = th.where(known, change, th.zeros_like(change))
        if self.er_gating == "batch":
            batch_change = change.sum() / denominator
            if no_key:
                ambiguous = th.zeros((), dtype=th.bool, device=ratio.device)
            elif self.er_batch_statistic == "mean":
                ambiguous = (ambiguity * known_f).sum() / denominator >= threshold
            else:
                masked = th.where(known, ambiguity, th.full_like(ambiguity, float("nan")))
                statistic = th.nanquantile(masked, parse_quantile(self.er_batch_statistic, "er_batch_statistic"))
                ambiguous = statistic >= threshold  # NaN (no known sample): False
            ambiguous = ambiguous & (known_count > 0)
            er_loss = th.where(ambiguous, th.abs(batch_change), 0.5 * batch_change.pow(2))
            l1_count = ambiguous.float() * known_count
        else:
            mask = known & (ambiguity >= threshold) if not no_key else th.zeros_like(known)
            per_sample = th.where(mask, th.abs(change), 0.5 * change.pow(2))
            er_loss = (per_sample * known_f).sum() / denominator
            l1_count = mask.float().sum()
        return _ERTerm(
            loss=er_loss,
            l1_count=l1_count.detach(),
            known_count=known_count.detach(),
            unknown_count=(ratio.numel() - known_count).detach(),
            change_sum=change.detach().sum(),
            ambiguity_sum=(ambiguity * known_f).sum().detach(),
        )

    # --- the update (PPO.train() with the ER term; keep the rest identical to SB3) ---------------------------
    def train(self) -> None:
        """Update policy using the currently gathered rollout buffer (SB3 PPO's update plus the ER term)."""
        # ERPPO: rollout-time quantities, while the weights are still those that collected the rollout.
        er_coef = _check_er_coef(self.er_coef_schedule(self._current_progress_remaining), "er_coef (schedule value)")
        self._check_ambiguity_values()
        threshold = self._threshold()
        if self.er_entropy == "policy":
            self.policy.set_training_mode(False)
            self._store_rollout_entropy()
        else:
            self._store_detection_return()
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
        er_losses: list[th.Tensor] = []
        er_counts: list[th.Tensor] = []  # per minibatch: L1, known, unknown, Σ ΔH, Σ M̂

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
                er_term = self._er_term(rollout_data, ratio, log_prob, entropy, threshold)
                er_loss = er_term.loss
                er_losses.append(er_loss.detach())
                er_counts.append(th.stack([er_term.l1_count, er_term.known_count, er_term.unknown_count,
                                           er_term.change_sum, er_term.ambiguity_sum]).float())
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
        std = self._policy_std()
        if std is not None:
            self.logger.record("train/std", std)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
        # ERPPO's own metrics (docs/erppo.md explains each)
        # one synchronisation for all of ERPPO's per-minibatch metrics
        er_loss_mean = th.stack(er_losses).float().mean()
        l1, known, unknown, change_sum, ambiguity_sum = th.stack(er_counts).sum(dim=0).tolist()
        self.logger.record("train/er_loss", float(er_loss_mean.item()))
        self.logger.record("train/er_l1_fraction", l1 / known if known > 0 else 0.0)
        self.logger.record("train/entropy_change", change_sum / known if known > 0 else 0.0)
        self.logger.record("train/ambiguity_mean", ambiguity_sum / known if known > 0 else 0.0)
        self.logger.record("train/ambiguity_unknown_fraction", unknown / (known + unknown) if known + unknown else 0.0)
        self.logger.record("train/er_coef", er_coef)
        self.logger.record("train/ambiguity_threshold", threshold)

    def _policy_std(self) -> float | None:
        """The mean action std: of ``log_std`` when the policy has that parameter (SB3's Gaussian), else of the last
        minibatch's Gaussian distribution (a state-dependent std head), else None (not a Gaussian policy)."""
        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, th.Tensor):
            return float(th.exp(log_std).mean().item())
        distribution = getattr(getattr(self.policy, "action_dist", None), "distribution", None)
        if isinstance(distribution, th.distributions.Normal):
            return float(distribution.stddev.detach().mean().item())
        return None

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


__all__ = [
    "DEFAULT_ER_BATCH_STATISTIC",
    "ERPPO",
    "ER_ENTROPIES",
    "ER_GATINGS",
    "UNKNOWN_AMBIGUITY",
    "parse_quantile",
]
