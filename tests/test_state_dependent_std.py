"""A state-dependent action std (issue 16, item 3): ERPPO's entropy term reaches the state for Box actions.

SB3's Gaussian policy has one free ``log_std``, so its entropy is the same in every state and the ER term can move
nothing else. ``state_dependent_std`` (the default of ``CentralizedCriticPolicy`` for Box actions) puts a log-std
head on the actor's latent.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.env_util import make_vec_env

from sb3_erppo import ERPPO
from sb3_erppo.erppo import CentralizedCriticPolicy, MlpPolicy, StateDependentDiagGaussianDistribution
from sb3_erppo.erppo.policies import LOG_STD_MAX
from tests.dict_envs import AmbiguityDictEnv

LEGACY = Path(__file__).resolve().parent / "data" / "legacy_0.x"


class HalfAmbiguousEnv(gym.Env):
    """Each state is ambiguous (M̂ = 1) or clear (M̂ = 0) at random, half and half; the actor sees which.

    The reward, -|a - x/2|, is the same in both kinds of state, so without the ER term nothing makes the std of
    ambiguous states differ systematically from that of clear ones.
    """

    def __init__(self, max_steps: int = 8) -> None:
        super().__init__()
        self.observation_space = spaces.Dict(
            {
                "obs": spaces.Box(-1.0, 1.0, (2,), np.float32),
                "ambiguity": spaces.Box(0.0, 1.0, (1,), np.float32),
                "state": spaces.Box(-1.0, 1.0, (2,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.max_steps = max_steps
        self._x, self._flag, self._t = 0.0, 0.0, 0

    def _draw(self) -> dict[str, np.ndarray]:
        self._x, self._flag = float(self.np_random.uniform(-1, 1)), float(self.np_random.integers(2))
        pair = np.array([self._x, self._flag], np.float32)
        return {"obs": pair, "ambiguity": np.array([self._flag], np.float32), "state": pair.copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        return self._draw(), {}

    def step(self, action):
        reward = -abs(float(np.asarray(action).reshape(-1)[0]) - 0.5 * self._x)
        self._t += 1
        return self._draw(), reward, False, self._t >= self.max_steps, {}


def dict_venv(n_envs: int = 2, seed: int = 0, **env_kwargs):
    return make_vec_env(AmbiguityDictEnv, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


def obs_batch(space: spaces.Dict, n: int = 32, seed: int = 0) -> dict[str, th.Tensor]:
    space.seed(seed)
    samples = [space.sample() for _ in range(n)]
    return {k: th.as_tensor(np.stack([s[k] for s in samples])) for k in space.spaces}


def entropy(policy, obs: dict[str, th.Tensor]) -> th.Tensor:
    with th.no_grad():
        return policy.get_distribution(obs).entropy()


# --- construction ---------------------------------------------------------------------------------------------


def test_default_for_box_actions_and_initial_std() -> None:
    env = AmbiguityDictEnv()
    policy = CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, log_std_init=-0.7)
    assert policy.state_dependent_std and isinstance(policy.action_dist, StateDependentDiagGaussianDistribution)
    assert not hasattr(policy, "log_std")  # PPO's and ERPPO's "one std for all states" code paths stay off
    assert {"log_std_net.weight", "log_std_net.bias"} <= set(policy.state_dict())
    assert th.equal(policy.log_std_net.weight, th.zeros_like(policy.log_std_net.weight))
    with th.no_grad():  # at initialization the std is exp(log_std_init) in every state, as with SB3's Gaussian
        std = policy.get_distribution(obs_batch(env.observation_space)).distribution.stddev
        assert th.allclose(std, th.full_like(std, np.exp(-0.7)))
        policy.log_std_net.bias.fill_(50.0)  # clamped for numerical safety
        assert th.allclose(policy.get_distribution(obs_batch(env.observation_space)).distribution.stddev,
                           th.full_like(std, np.exp(LOG_STD_MAX)))

    plain = CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, state_dependent_std=False)
    assert not plain.state_dependent_std and isinstance(plain.log_std, th.nn.Parameter)
    assert type(plain.action_dist) is DiagGaussianDistribution and not hasattr(plain, "log_std_net")

    discrete = AmbiguityDictEnv(discrete=True)
    assert not CentralizedCriticPolicy(discrete.observation_space, discrete.action_space, lambda _: 3e-4).state_dependent_std
    sde = CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, use_sde=True)
    assert not sde.state_dependent_std  # the default gives way to gSDE; explicitly both raises (below)


def test_mlp_policy_keeps_sb3_default_and_accepts_the_option() -> None:
    default = ERPPO("MlpPolicy", "Pendulum-v1", n_steps=32, batch_size=32, seed=0, device="cpu")
    assert not default.policy.state_dependent_std and isinstance(default.policy.log_std, th.nn.Parameter)
    model = ERPPO(MlpPolicy, "Pendulum-v1", n_steps=32, batch_size=32, n_epochs=2, seed=0, device="cpu",
                  policy_kwargs=dict(state_dependent_std=True)).learn(64)
    assert model.policy.state_dependent_std and not hasattr(model.policy, "log_std")
    obs = th.as_tensor(np.stack([model.observation_space.sample() for _ in range(8)]))
    assert entropy(model.policy, obs).shape == (8,)


def test_bad_input_raises() -> None:
    env = AmbiguityDictEnv()
    with pytest.raises(ValueError, match=r"state_dependent_std=True cannot be combined with use_sde=True"):
        CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, use_sde=True,
                                state_dependent_std=True)
    with pytest.raises(ValueError, match=r"state_dependent_std=True needs a Box action space.*Discrete\(3\)"):
        discrete = AmbiguityDictEnv(discrete=True)
        CentralizedCriticPolicy(discrete.observation_space, discrete.action_space, lambda _: 3e-4, state_dependent_std=True)
    with pytest.raises(ValueError, match=r"state_dependent_std='yes'"):
        CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, state_dependent_std="yes")
    with pytest.raises(ValueError, match=r"use_sde=True"):
        ERPPO("CentralizedCriticPolicy", dict_venv(), n_steps=8, batch_size=8, use_sde=True,
              policy_kwargs=dict(state_dependent_std=True))


# --- the ER gradient reaches the actor -------------------------------------------------------------------------


def _er_gradients(state_dependent_std: bool) -> dict[str, float]:
    """Gradient norms of the ER term alone (sample gating, as erppo.py computes it) on a rollout of a trained model."""
    model = ERPPO("CentralizedCriticPolicy", dict_venv(seed=1), n_steps=32, batch_size=16, n_epochs=2, seed=1,
                  er_gating="sample", policy_kwargs=dict(state_dependent_std=state_dependent_std)).learn(64)
    policy = model.policy
    buffer = model.rollout_buffer
    space = model.observation_space
    obs = {k: th.as_tensor(v.reshape(-1, *space[k].shape)) for k, v in buffer.observations.items()}
    actions = th.as_tensor(buffer.actions.reshape(-1, *model.action_space.shape))
    ambiguity = obs["ambiguity"][:, 0]
    assert 0 < (ambiguity >= model.ambiguity_threshold).float().mean() < 1  # both branches of the gate run
    old_entropy = entropy(policy, obs)  # H(π_θk), the rollout-time entropy erppo.py stores in the buffer
    with th.no_grad():  # the policy has moved since the rollout: ΔH != 0 (at ΔH = 0 neither branch has a gradient)
        (policy.log_std_net.bias if state_dependent_std else policy.log_std).add_(0.3)
    policy.optimizer.zero_grad()
    _, _, new_entropy = policy.evaluate_actions(obs, actions)
    change = new_entropy - old_entropy
    assert change.shape == (len(actions),)
    mask = ambiguity >= model.ambiguity_threshold
    er_loss = th.where(mask, th.abs(change), 0.5 * change.pow(2)).mean()
    er_loss.backward()
    return {name: (0.0 if p.grad is None else float(p.grad.norm())) for name, p in policy.named_parameters()}


def test_er_gradient_reaches_the_actor_layers() -> None:
    grads = _er_gradients(state_dependent_std=True)
    actor_layers = [n for n in grads if n.startswith("mlp_extractor.policy_net.") and n.endswith("weight")]
    assert len(actor_layers) == 2 and all(grads[n] > 0 for n in actor_layers)
    assert grads["log_std_net.weight"] > 0 and grads["log_std_net.bias"] > 0
    # the entropy does not depend on the mean, nor on the critic
    assert all(v == 0 for n, v in grads.items() if n.startswith(("action_net", "value_net", "mlp_extractor.value_net")))


def test_state_independent_std_lets_the_er_term_move_only_log_std() -> None:
    grads = _er_gradients(state_dependent_std=False)
    assert grads["log_std"] > 0
    assert all(v == 0 for n, v in grads.items() if n != "log_std")


# --- the entropy becomes per state ---------------------------------------------------------------------------


def _entropy_by_ambiguity(er_coef: float, state_dependent_std: bool = True, steps: int = 4096,
                          seed: int = 0) -> tuple[float, float]:
    """Mean entropy on ambiguous and on clear probes after training."""
    model = ERPPO("CentralizedCriticPolicy", make_vec_env(HalfAmbiguousEnv, n_envs=4, seed=seed), n_steps=64,
                  batch_size=64, n_epochs=5, learning_rate=3e-3, er_coef=er_coef, er_gating="sample", seed=seed,
                  device="cpu", policy_kwargs=dict(net_arch=[32], state_dependent_std=state_dependent_std))
    model.learn(steps)
    x = th.linspace(-1, 1, 9)[:, None]

    def probe(flag: float) -> dict[str, th.Tensor]:
        pair = th.cat([x, th.full_like(x, flag)], dim=1)
        return {"obs": pair, "ambiguity": th.full_like(x, flag), "state": pair}

    return float(entropy(model.policy, probe(1.0)).mean()), float(entropy(model.policy, probe(0.0)).mean())


def test_er_term_makes_the_entropy_differ_between_ambiguous_and_clear_states() -> None:
    initial = 0.5 + 0.5 * np.log(2 * np.pi)  # one action dimension, std 1
    ambiguous, clear = _entropy_by_ambiguity(er_coef=1.0)
    # L1 (ambiguous) holds each update's entropy change at 0; L2 (clear) lets the reward shrink the std
    assert abs(ambiguous - initial) < 0.1
    assert ambiguous - clear > 0.2
    free_ambiguous, free_clear = _entropy_by_ambiguity(er_coef=0.0)
    assert (ambiguous - clear) - (free_ambiguous - free_clear) > 0.5  # the term, not the task, makes the difference

    plain_ambiguous, plain_clear = _entropy_by_ambiguity(er_coef=1.0, state_dependent_std=False, steps=1024)
    assert plain_ambiguous == plain_clear  # a state-independent std cannot tell the states apart


# --- drop-in: er_coef 0 is PPO, bit for bit ------------------------------------------------------------------


def test_er_coef_zero_is_bit_identical_to_ppo_with_the_state_dependent_policy() -> None:
    kwargs = dict(n_steps=32, batch_size=16, n_epochs=3, seed=4, policy_kwargs=dict(state_dependent_std=True))
    ppo = PPO(CentralizedCriticPolicy, dict_venv(seed=4), **kwargs).learn(32 * 2 * 3)
    erppo = ERPPO(CentralizedCriticPolicy, dict_venv(seed=4), er_coef=0.0, **kwargs).learn(32 * 2 * 3)
    assert erppo._n_updates == ppo._n_updates > 0
    assert erppo.policy.state_dependent_std and ppo.policy.state_dependent_std
    state_a, state_b = ppo.policy.state_dict(), erppo.policy.state_dict()
    assert state_a.keys() == state_b.keys() and "log_std_net.weight" in state_a
    for key in state_a:
        assert th.equal(state_a[key], state_b[key]), f"parameter {key} differs"
    assert not th.equal(state_a["log_std_net.weight"], th.zeros_like(state_a["log_std_net.weight"]))


# --- saving and loading --------------------------------------------------------------------------------------


def test_save_load_round_trip_predicts_the_same(tmp_path) -> None:
    model = ERPPO("CentralizedCriticPolicy", dict_venv(seed=2), n_steps=32, batch_size=16, n_epochs=2, seed=2,
                  er_gating="sample").learn(64)
    model.save(tmp_path / "model.zip")
    loaded = ERPPO.load(tmp_path / "model.zip", env=dict_venv(seed=2), device="cpu")
    assert loaded.policy.state_dependent_std
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key
    obs = obs_batch(model.observation_space, seed=3)
    numpy_obs = {k: v.numpy() for k, v in obs.items()}
    for deterministic in (True, False):
        model.set_random_seed(0)
        expected = model.predict(numpy_obs, deterministic=deterministic)[0]
        loaded.set_random_seed(0)
        assert np.array_equal(expected, loaded.predict(numpy_obs, deterministic=deterministic)[0])
    assert th.equal(entropy(model.policy, obs), entropy(loaded.policy, obs))
    loaded.learn(64, reset_num_timesteps=False)  # the optimizer state loaded too

    model.policy.save(tmp_path / "policy.pth")  # the policy alone: its constructor parameters name the option
    policy = CentralizedCriticPolicy.load(tmp_path / "policy.pth")
    assert policy.state_dependent_std and th.equal(entropy(model.policy, obs), entropy(policy, obs))


def test_a_0_1_model_keeps_its_state_independent_std(tmp_path) -> None:
    """A model saved without the option (sb3-erppo 0.1) loads with SB3's ``log_std``, optimizer included."""
    model = ERPPO.load(LEGACY / "model.zip", device="cpu")
    assert "state_dependent_std" not in model.policy_kwargs
    policy = model.policy
    assert not policy.state_dependent_std and isinstance(policy.log_std, th.nn.Parameter)
    assert not hasattr(policy, "log_std_net") and type(policy.action_dist) is DiagGaussianDistribution
    optimizer_params = [p for group in policy.optimizer.param_groups for p in group["params"]]
    assert {id(p) for p in optimizer_params} == {id(p) for p in policy.parameters()}
    assert all(policy.optimizer.state[p]["exp_avg"].shape == p.shape for p in optimizer_params)

    with np.load(LEGACY / "expected.npz") as data:
        observations = {key[4:]: value for key, value in data.items() if key.startswith("obs_")}
    model.save(tmp_path / "again.zip")  # re-saved, it still loads the same way
    again = ERPPO.load(tmp_path / "again.zip", device="cpu")
    assert not again.policy.state_dependent_std
    assert np.array_equal(model.predict(observations, deterministic=True)[0],
                          again.predict(observations, deterministic=True)[0])
    policy.save(tmp_path / "policy.pth")
    assert not CentralizedCriticPolicy.load(tmp_path / "policy.pth").state_dependent_std

    # a policy built with state_dependent_std=True explicitly does not switch: the mismatch is an error
    explicit = CentralizedCriticPolicy(model.observation_space, model.action_space, lambda _: 3e-4,
                                       net_arch=dict(pi=[8], vf=[8]), state_dependent_std=True)
    with pytest.raises(RuntimeError, match="log_std_net"):
        explicit.load_state_dict(policy.state_dict())
