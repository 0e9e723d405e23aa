"""Policies for ERPPO: a centralized-value (MAPPO-style) actor-critic on Dict observations.

``CentralizedCriticPolicy`` implements centralized training with decentralized execution: the actor reads only
its *actor keys* (default ``"obs"``, plus ``"ambiguity"`` when the space has it) and the critic reads only its
*critic keys* (default ``"state"``, the global state). SB3's ``share_features_extractor=False`` alone does not do
this: both of its extractors see the whole Dict. Here each side gets its own extractor built on the
sub-space of its own keys, so a change of ``"state"`` cannot reach the actor (tests/test_policies.py proves it),
and ``predict({"obs": ...})`` works without ``"state"``.

The details of the official MAPPO recipe that matter (Yu et al. 2022, marlbenchmark/on-policy) are opt-in here,
off by default so that the policy behaves like SB3's ``MultiInputPolicy`` with routed inputs:

- ``layer_norm``: LayerNorm after each hidden Linear layer of the actor and critic MLPs (MAPPO's ``use_feature_normalization``
  and ``use_layer_norm``);
- ``normalize_value``: the critic predicts values normalized by running statistics of the returns (MAPPO's
  ``ValueNorm``); the policy always *returns* values in the return scale, so GAE and SB3's logging are unchanged;
- ``critic_lr_scale``: the critic's learning rate is ``critic_lr_scale`` × the actor's (MAPPO uses separate actor and
  critic optimizers; here both are parameter groups of one optimizer, which ERPPO's learning-rate update honours).

For Box actions the policies here can make the action std a function of the observation (``state_dependent_std``,
:class:`StateDependentDiagGaussianDistribution`): a linear log-std head on the actor's latent, next to SB3's mean
head. SB3's Gaussian has one free ``log_std`` vector, so its entropy is the same in every state and ERPPO's entropy
term can move nothing but that vector; with the head the entropy is per state, and the term's gradient reaches the
actor's layers. gSDE (``use_sde=True``) does not do this: SB3 builds it with ``learn_features=False``, which detaches
the latent from its std. ``CentralizedCriticPolicy`` uses the head by default for Box actions; ``MlpPolicy``,
``CnnPolicy`` and ``MultiInputPolicy`` accept the option and keep SB3's state-independent std by default.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy, BaseModel, MultiInputActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim, is_image_space, maybe_transpose
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.utils import get_device, is_vectorized_observation, obs_as_tensor
from torch import nn
from torch.distributions import Normal

from sb3_erppo.erppo.extractors import MapExtractor

_base_extract_features = BaseModel.extract_features

#: the range the state-dependent log-std is clamped to (SAC's ``LOG_STD_MIN`` / ``LOG_STD_MAX``): std in [2e-9, 7.4]
LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0

SelfStateDependentDiagGaussianDistribution = TypeVar(
    "SelfStateDependentDiagGaussianDistribution", bound="StateDependentDiagGaussianDistribution"
)


class StateDependentDiagGaussianDistribution(DiagGaussianDistribution):
    """Diagonal Gaussian whose log-std is a linear function of the actor's latent, not a free parameter.

    ``proba_distribution_net`` returns two ``nn.Linear`` heads on the latent, the mean and the log-std. The log-std
    head starts with zero weights and bias ``log_std_init``, so that at initialization the std is
    ``exp(log_std_init)`` in every state, as with SB3's :class:`DiagGaussianDistribution`; the head's weights then
    learn how the std depends on the state. ``proba_distribution`` clamps the log-std to
    [:data:`LOG_STD_MIN`, :data:`LOG_STD_MAX`] (outside that range its gradient is 0), so that neither the
    log-probabilities nor the entropy can overflow.

    :param action_dim: dimension of the action space
    """

    def proba_distribution_net(self, latent_dim: int, log_std_init: float = 0.0) -> tuple[nn.Module, nn.Module]:  # type: ignore[override]
        """The mean head and the log-std head, both ``nn.Linear(latent_dim, action_dim)``.

        :param latent_dim: size of the actor's latent (the last layer of the policy network)
        :param log_std_init: the log-std of every state at initialization
        """
        mean_actions = nn.Linear(latent_dim, self.action_dim)
        log_std = nn.Linear(latent_dim, self.action_dim)
        nn.init.zeros_(log_std.weight)
        nn.init.constant_(log_std.bias, float(log_std_init))
        return mean_actions, log_std

    def proba_distribution(  # type: ignore[override]
        self: SelfStateDependentDiagGaussianDistribution, mean_actions: th.Tensor, log_std: th.Tensor
    ) -> SelfStateDependentDiagGaussianDistribution:
        """The Gaussian of each state.

        :param mean_actions: ``(batch, action_dim)`` means
        :param log_std: ``(batch, action_dim)`` log-stds, the log-std head's output (clamped here)
        """
        log_std = th.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX)
        self.distribution = Normal(mean_actions, log_std.exp())
        return self


class StateDependentStdMixin:
    """Adds the option ``state_dependent_std`` to an SB3 ``ActorCriticPolicy`` (put it first among the bases).

    :param state_dependent_std: ``True``: for Box actions the log-std is a head on the actor's latent
        (:class:`StateDependentDiagGaussianDistribution`), so the action std and the entropy depend on the
        observation; the head is the module ``log_std_net`` and the policy has no ``log_std`` parameter.
        ``False``: SB3's state-independent ``log_std`` parameter. ``None`` (default): the class's default for Box
        actions without gSDE (:attr:`state_dependent_std_default`), ``False`` otherwise; and a policy left at
        ``None`` follows the weights it loads: a state dict with SB3's ``log_std`` parameter and no head (a model
        saved before this option existed, e.g. by sb3-erppo 0.1, whose ``policy_kwargs`` do not name it) turns the
        policy into a state-independent one, its optimizer included, so that it predicts as it did when saved.
        ``True`` with gSDE (``use_sde=True``) or with a non-Box action space raises ``ValueError``.
    """

    #: what ``state_dependent_std=None`` means for Box actions without gSDE
    state_dependent_std_default: ClassVar[bool] = False

    def __init__(self, *args: Any, state_dependent_std: bool | None = None, **kwargs: Any) -> None:
        if state_dependent_std is not None and not isinstance(state_dependent_std, (bool, np.bool_)):
            raise ValueError(f"state_dependent_std={state_dependent_std!r} must be True, False or None (the default)")
        # read by _build, which ActorCriticPolicy.__init__ calls at its end
        self._state_dependent_std_arg = None if state_dependent_std is None else bool(state_dependent_std)
        super().__init__(*args, **kwargs)

    def _resolve_state_dependent_std(self) -> bool:
        requested = self._state_dependent_std_arg
        is_box = isinstance(self.action_space, spaces.Box)  # type: ignore[attr-defined]
        if requested is None:
            return bool(self.state_dependent_std_default and is_box and not self.use_sde)  # type: ignore[attr-defined]
        if requested and self.use_sde:  # type: ignore[attr-defined]
            raise ValueError(
                "state_dependent_std=True cannot be combined with use_sde=True: gSDE has its own state-dependent "
                "noise (with the latent detached from its std). Pass one of the two."
            )
        if requested and not is_box:
            raise ValueError(
                f"state_dependent_std=True needs a Box action space (a Gaussian policy), but the action space is "
                f"{self.action_space}; its distribution already depends on the state. Leave state_dependent_std "  # type: ignore[attr-defined]
                "at None or pass False."
            )
        return requested

    def _build(self, lr_schedule: Schedule) -> None:
        self.state_dependent_std = self._resolve_state_dependent_std()
        if self.state_dependent_std:
            self.action_dist = StateDependentDiagGaussianDistribution(get_action_dim(self.action_space))  # type: ignore[attr-defined]
        super()._build(lr_schedule)  # type: ignore[misc]
        if self.state_dependent_std:
            # SB3's _build stores the second output of proba_distribution_net as ``log_std``, a name that means a
            # parameter vector elsewhere (PPO logs exp(policy.log_std), ERPPO reads it as every state's entropy):
            # rename the head ``log_std_net``, in place, so that the module order stays that of the optimizer.
            modules = self._modules  # type: ignore[attr-defined]
            self._modules = {("log_std_net" if name == "log_std" else name): m for name, m in modules.items()}

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Distribution:
        if self.state_dependent_std:
            mean_actions = self.action_net(latent_pi)  # type: ignore[attr-defined]
            return self.action_dist.proba_distribution(mean_actions, self.log_std_net(latent_pi))  # type: ignore[attr-defined]
        return super()._get_action_dist_from_latent(latent_pi)  # type: ignore[misc]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data.update(state_dependent_std=self.state_dependent_std)
        return data

    # --- models saved with SB3's state-independent log_std ------------------------------------------------------
    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """``nn.Module.load_state_dict``; a policy left at ``state_dependent_std=None`` follows the saved weights."""
        if (
            self.state_dependent_std
            and self._state_dependent_std_arg is None
            and "log_std" in state_dict
            and not any(key.startswith("log_std_net.") for key in state_dict)
        ):
            self._use_state_independent_std()
        return super().load_state_dict(state_dict, strict=strict, assign=assign)  # type: ignore[misc]

    def _use_state_independent_std(self) -> None:
        """Replace the log-std head by SB3's ``log_std`` parameter, as if the policy had been built with ``False``.

        The optimizer is rebuilt on the same groups and settings, with ``log_std`` where a state-independent build
        puts it (first: it is a parameter of the policy module itself), so that a saved optimizer state loads.
        """
        head: nn.Module = self.log_std_net  # type: ignore[attr-defined]
        head_ids = {id(p) for p in head.parameters()}
        del self.log_std_net
        self.state_dependent_std = False
        self.action_dist = DiagGaussianDistribution(get_action_dim(self.action_space))  # type: ignore[attr-defined]
        like = next(iter(head.parameters()))
        self.log_std = nn.Parameter(
            th.full((self.action_dist.action_dim,), float(self.log_std_init), dtype=like.dtype, device=like.device)  # type: ignore[attr-defined]
        )
        old = self.optimizer  # type: ignore[has-type]
        groups = []
        for group in old.param_groups:
            params = [p for p in group["params"] if id(p) not in head_ids]
            if len(params) != len(group["params"]):
                params = [self.log_std, *params]
            groups.append({**{k: v for k, v in group.items() if k != "params"}, "params": params})
        self.optimizer = self.optimizer_class(groups, lr=old.param_groups[0]["lr"], **self.optimizer_kwargs)  # type: ignore[attr-defined]


class MlpPolicy(StateDependentStdMixin, ActorCriticPolicy):
    """SB3's ``MlpPolicy`` (``ActorCriticPolicy``) with the option ``state_dependent_std`` (default: off)."""


class CnnPolicy(StateDependentStdMixin, ActorCriticCnnPolicy):
    """SB3's ``CnnPolicy`` (``ActorCriticCnnPolicy``) with the option ``state_dependent_std`` (default: off)."""


class MultiInputPolicy(StateDependentStdMixin, MultiInputActorCriticPolicy):
    """SB3's ``MultiInputPolicy`` (``MultiInputActorCriticPolicy``) with the option ``state_dependent_std`` (default: off)."""


class ValueNormalizer(nn.Module):
    """Running mean and variance of the value targets, debiased exponential averages (MAPPO's ``ValueNorm``).

    :param beta: decay of the running averages; MAPPO's default 0.99999 makes them close to a plain average
        over the whole run.
    :param epsilon: floor for the debiasing term and the variance, avoids division by zero before any update.
    """

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5) -> None:
        super().__init__()
        if not 0.0 < beta < 1.0:
            raise ValueError(f"ValueNormalizer beta={beta!r} must lie in (0, 1)")
        self.beta = beta
        self.epsilon = epsilon
        self.register_buffer("running_mean", th.zeros(1, dtype=th.float64))
        self.register_buffer("running_mean_sq", th.zeros(1, dtype=th.float64))
        self.register_buffer("debiasing_term", th.zeros(1, dtype=th.float64))

    def mean_var(self) -> tuple[th.Tensor, th.Tensor]:
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        mean_sq = self.running_mean_sq / debias
        var = (mean_sq - mean**2).clamp(min=1e-2)
        return mean, var

    @th.no_grad()
    def update(self, targets: th.Tensor) -> None:
        targets = targets.detach().to(th.float64).flatten()
        self.running_mean.mul_(self.beta).add_(targets.mean() * (1.0 - self.beta))
        self.running_mean_sq.mul_(self.beta).add_((targets**2).mean() * (1.0 - self.beta))
        self.debiasing_term.mul_(self.beta).add_(1.0 - self.beta)

    def normalize(self, values: th.Tensor) -> th.Tensor:
        mean, var = self.mean_var()
        return ((values - mean.to(values.dtype)) / th.sqrt(var).to(values.dtype)).to(values.dtype)

    def denormalize(self, values: th.Tensor) -> th.Tensor:
        mean, var = self.mean_var()
        return (values * th.sqrt(var).to(values.dtype) + mean.to(values.dtype)).to(values.dtype)


class RoutedMlpExtractor(nn.Module):
    """SB3's ``MlpExtractor`` with separate input sizes for the actor and the critic, and optional LayerNorm.

    :param pi_feature_dim: size of the actor's features
    :param vf_feature_dim: size of the critic's features
    :param net_arch: a list (same layers for both) or ``dict(pi=[...], vf=[...])``, as in SB3
    :param activation_fn: activation after each hidden layer
    :param layer_norm: insert ``nn.LayerNorm`` after each hidden Linear layer (before the activation)
    """

    def __init__(
        self,
        pi_feature_dim: int,
        vf_feature_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        layer_norm: bool = False,
        device: th.device | str = "auto",
    ) -> None:
        super().__init__()
        if isinstance(net_arch, dict):
            pi_layers, vf_layers = net_arch.get("pi", []), net_arch.get("vf", [])
        else:
            pi_layers = vf_layers = list(net_arch)
        self.policy_net, self.latent_dim_pi = self._mlp(pi_feature_dim, pi_layers, activation_fn, layer_norm)
        self.value_net, self.latent_dim_vf = self._mlp(vf_feature_dim, vf_layers, activation_fn, layer_norm)
        self.to(get_device(device))

    @staticmethod
    def _mlp(
        in_dim: int, layers: Sequence[int], activation_fn: type[nn.Module], layer_norm: bool
    ) -> tuple[nn.Sequential, int]:
        modules: list[nn.Module] = []
        last = in_dim
        for width in layers:
            modules.append(nn.Linear(last, width))
            if layer_norm:
                modules.append(nn.LayerNorm(width))
            modules.append(activation_fn())
            last = width
        return nn.Sequential(*modules), last

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        raise RuntimeError("RoutedMlpExtractor has separate actor and critic inputs: call forward_actor / forward_critic")

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


def _check_keys(observation_space: spaces.Dict, keys: Sequence[str], role: str) -> tuple[str, ...]:
    keys = tuple(keys)
    if len(keys) == 0:
        raise ValueError(f"CentralizedCriticPolicy needs at least one {role} key, got {keys!r}")
    found = list(observation_space.spaces)
    missing = [k for k in keys if k not in observation_space.spaces]
    if missing:
        raise ValueError(
            f"CentralizedCriticPolicy {role} keys {missing} are not in the observation space; "
            f"the observation space has the keys {found}. Pass {role}_keys=... with keys from that list."
        )
    return keys


class CentralizedCriticPolicy(StateDependentStdMixin, MultiInputActorCriticPolicy):
    """Actor on local observations, critic on the global state (MAPPO's centralized value function).

    All of SB3's ``MultiInputActorCriticPolicy`` arguments keep their meaning, except that the features extractor
    can never be shared (``share_features_extractor=True`` raises): each side builds ``features_extractor_class`` on
    the sub-space of its own keys. The default extractor is :class:`~sb3_erppo.erppo.extractors.MapExtractor`: a
    small CNN per map key, otherwise exactly SB3's ``CombinedExtractor``.

    :param actor_keys: Dict keys the actor (and so deployment) reads. Default: ``("obs",)``, plus ``"ambiguity"``
        (the DSA learner's M̂, the paper's inductive bias for the actor), ``"map"`` and ``"map_coarse"`` (the
        simulator's belief map) when the observation space has them.
    :param critic_keys: Dict keys the critic reads. Default ``("state",)``: the environment's global state.
        With parameter sharing every agent's critic input is then the same; add ``"obs"`` to give the critic the
        agent's own view too (MAPPO's "agent-specific global state").
    :param layer_norm: LayerNorm in the actor and critic MLPs (MAPPO recipe; default off)
    :param normalize_value: learn normalized values with running return statistics (MAPPO recipe; default off)
    :param critic_lr_scale: critic learning rate = ``critic_lr_scale`` × learning rate (default 1.0: one rate)
    :param state_dependent_std: for Box actions, the action std is a head on the actor's latent, so that the entropy
        (and ERPPO's entropy term) acts per state. ``None`` (default) means ``True`` for Box actions without gSDE,
        and follows the saved weights on load (models saved by sb3-erppo 0.1 keep their state-independent std);
        see :class:`StateDependentStdMixin`.
    """

    state_dependent_std_default: ClassVar[bool] = True

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        use_sde: bool = False,
        log_std_init: float = 0.0,
        full_std: bool = True,
        use_expln: bool = False,
        squash_output: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = MapExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = False,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        actor_keys: Sequence[str] | None = None,
        critic_keys: Sequence[str] = ("state",),
        layer_norm: bool = False,
        normalize_value: bool = False,
        critic_lr_scale: float = 1.0,
        state_dependent_std: bool | None = None,
    ):
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"CentralizedCriticPolicy needs a Dict observation space with actor and critic keys, got {observation_space}"
            )
        if share_features_extractor:
            raise ValueError(
                "CentralizedCriticPolicy routes different keys to the actor and the critic, so it cannot share a "
                "features extractor: share_features_extractor must be False"
            )
        if actor_keys is None:
            actor_keys = tuple(k for k in ("obs", "ambiguity", "map", "map_coarse") if k in observation_space.spaces)
        self.actor_keys = _check_keys(observation_space, actor_keys, "actor")
        self.critic_keys = _check_keys(observation_space, critic_keys, "critic")
        if not (isinstance(critic_lr_scale, (int, float)) and np.isfinite(critic_lr_scale) and critic_lr_scale > 0):
            raise ValueError(f"critic_lr_scale={critic_lr_scale!r} must be a finite number > 0")
        self.layer_norm = bool(layer_norm)
        self.normalize_value = bool(normalize_value)
        self.critic_lr_scale = float(critic_lr_scale)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch,
            activation_fn,
            ortho_init,
            use_sde,
            log_std_init,
            full_std,
            use_expln,
            squash_output,
            features_extractor_class,
            features_extractor_kwargs,
            False,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            state_dependent_std=state_dependent_std,
        )

    # --- construction -------------------------------------------------------------------------------------
    def _make_routed_extractor(self, keys: tuple[str, ...]) -> BaseFeaturesExtractor:
        sub_space = spaces.Dict({key: self.observation_space[key] for key in keys})  # type: ignore[index]
        return self.features_extractor_class(sub_space, **self.features_extractor_kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = RoutedMlpExtractor(  # type: ignore[assignment]
            self.pi_features_extractor.features_dim,
            self.vf_features_extractor.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            layer_norm=self.layer_norm,
            device=self.device,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        # SB3 built two extractors on the whole Dict; replace them with key-routed ones before the networks.
        self.pi_features_extractor = self._make_routed_extractor(self.actor_keys)
        self.vf_features_extractor = self._make_routed_extractor(self.critic_keys)
        self.features_extractor = self.pi_features_extractor
        self.features_dim = self.pi_features_extractor.features_dim
        self.value_normalizer = ValueNormalizer() if self.normalize_value else None
        super()._build(lr_schedule)
        if self.critic_lr_scale != 1.0:
            critic_ids = {id(p) for p in self.critic_parameters()}
            actor_params = [p for p in self.parameters() if id(p) not in critic_ids]
            self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
                [
                    {"params": actor_params, "lr_scale": 1.0},
                    {"params": list(self.critic_parameters()), "lr_scale": self.critic_lr_scale},
                ],
                lr=lr_schedule(1),
                **self.optimizer_kwargs,
            )
            for group in self.optimizer.param_groups:
                group["lr"] = lr_schedule(1) * group["lr_scale"]

    def critic_parameters(self) -> list[nn.Parameter]:
        """Parameters that only the value function uses."""
        modules = (self.vf_features_extractor, self.mlp_extractor.value_net, self.value_net)
        return [p for module in modules for p in module.parameters()]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            actor_keys=self.actor_keys,
            critic_keys=self.critic_keys,
            layer_norm=self.layer_norm,
            normalize_value=self.normalize_value,
            critic_lr_scale=self.critic_lr_scale,
        )
        return data

    # --- values in the return scale --------------------------------------------------------------------------
    def _denormalize(self, values: th.Tensor) -> th.Tensor:
        return values if self.value_normalizer is None else self.value_normalizer.denormalize(values)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        actions, values, log_prob = super().forward(obs, deterministic)
        return actions, self._denormalize(values), log_prob

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        values, log_prob, entropy = super().evaluate_actions(obs, actions)
        return self._denormalize(values), log_prob, entropy

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:
        missing = [k for k in self.critic_keys if k not in obs]  # type: ignore[operator]
        if missing:
            raise ValueError(f"the critic needs the observation keys {list(self.critic_keys)}; missing {missing}")
        return self._denormalize(super().predict_values(obs))

    def extract_features(  # type: ignore[override]
        self, obs: PyTorchObs, features_extractor: BaseFeaturesExtractor | None = None
    ) -> th.Tensor | tuple[th.Tensor, th.Tensor]:
        """Actor and critic features, each side preprocessing only the keys it reads.

        (``get_distribution`` and ``predict_values`` call SB3's ``BaseModel.extract_features`` with their own
        extractor, which already reads only that extractor's keys.)
        """
        if features_extractor is not None:
            return _base_extract_features(self, obs, features_extractor)
        return (
            _base_extract_features(self, {k: obs[k] for k in self.actor_keys}, self.pi_features_extractor),  # type: ignore[index]
            _base_extract_features(self, {k: obs[k] for k in self.critic_keys}, self.vf_features_extractor),  # type: ignore[index]
        )

    # --- decentralized execution ---------------------------------------------------------------------------
    def obs_to_tensor(self, observation: np.ndarray | dict[str, np.ndarray]) -> tuple[PyTorchObs, bool]:
        """SB3's conversion, accepting Dicts that carry only the actor's keys (deployment without ``"state"``)."""
        if not isinstance(observation, dict):
            raise ValueError(f"CentralizedCriticPolicy expects a dict observation with keys {list(self.actor_keys)}")
        unknown = [k for k in observation if k not in self.observation_space.spaces]  # type: ignore[attr-defined]
        missing_actor = [k for k in self.actor_keys if k not in observation]
        if unknown or missing_actor:
            raise ValueError(
                f"observation keys {sorted(observation)} do not fit the policy: the actor needs {list(self.actor_keys)}"
                f" (missing {missing_actor}), the space has {list(self.observation_space.spaces)}"  # type: ignore[attr-defined]
                + (f" (unknown {unknown})" if unknown else "")
            )
        observation = copy.deepcopy(observation)
        vectorized_env = False
        for key, obs in observation.items():
            obs_space = self.observation_space.spaces[key]  # type: ignore[attr-defined]
            obs_ = maybe_transpose(obs, obs_space) if is_image_space(obs_space) else np.array(obs)
            vectorized_env = vectorized_env or is_vectorized_observation(obs_, obs_space)
            observation[key] = obs_.reshape((-1, *obs_space.shape))
        return obs_as_tensor(observation, self.device), vectorized_env


__all__ = [
    "LOG_STD_MAX",
    "LOG_STD_MIN",
    "CentralizedCriticPolicy",
    "CnnPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "RoutedMlpExtractor",
    "StateDependentDiagGaussianDistribution",
    "StateDependentStdMixin",
    "ValueNormalizer",
]
