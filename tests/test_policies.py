"""CentralizedCriticPolicy: key routing, decentralized execution, the MAPPO options, round trips, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_erppo import ERPPO, CentralizedCriticPolicy
from sb3_erppo.erppo.policies import ValueNormalizer
from tests.dict_envs import AmbiguityDictEnv


def make_policy(discrete: bool = False, **kwargs) -> CentralizedCriticPolicy:
    env = AmbiguityDictEnv(discrete=discrete)
    return CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, **kwargs)


def batch(policy: CentralizedCriticPolicy, n: int = 16, seed: int = 0) -> dict[str, th.Tensor]:
    space = policy.observation_space
    space.seed(seed)
    samples = [space.sample() for _ in range(n)]
    return {k: th.as_tensor(np.stack([s[k] for s in samples])) for k in space.spaces}


@pytest.mark.parametrize("discrete", [False, True])
def test_actor_ignores_state_and_critic_ignores_obs(discrete: bool) -> None:
    policy = make_policy(discrete=discrete)
    assert policy.actor_keys == ("obs", "ambiguity") and policy.critic_keys == ("state",)
    obs = batch(policy)
    changed_state = {**obs, "state": -obs["state"] + 0.3}
    with th.no_grad():
        dist_a = policy.get_distribution(obs).distribution
        dist_b = policy.get_distribution(changed_state).distribution
        params_a = dist_a.logits if discrete else dist_a.mean
        params_b = dist_b.logits if discrete else dist_b.mean
        assert th.equal(params_a, params_b)
        _, _, log_prob_a = policy(obs, deterministic=True)
        _, _, log_prob_b = policy(changed_state, deterministic=True)
        assert th.equal(log_prob_a, log_prob_b)
        # ... while the critic does read the state, and does not read the local observation
        assert not th.equal(policy.predict_values(obs), policy.predict_values(changed_state))
        changed_obs = {**obs, "obs": -obs["obs"], "ambiguity": 1 - obs["ambiguity"]}
        assert th.equal(policy.predict_values(obs), policy.predict_values(changed_obs))


def test_gradients_of_the_actor_never_reach_the_critic_inputs() -> None:
    policy = make_policy()
    obs = batch(policy)
    obs["state"].requires_grad_(True)
    actions = th.zeros(16, 1)
    _, log_prob, _ = policy.evaluate_actions(obs, actions)
    log_prob.sum().backward()
    assert obs["state"].grad is None or th.count_nonzero(obs["state"].grad) == 0


def test_decentralized_predict_without_state() -> None:
    venv = make_vec_env(AmbiguityDictEnv, n_envs=2, seed=0)
    model = ERPPO("CentralizedCriticPolicy", venv, n_steps=16, batch_size=16, seed=0).learn(32)
    full = venv.reset()
    actor_only = {k: full[k] for k in ("obs", "ambiguity")}
    action_full, _ = model.predict(full, deterministic=True)
    action_local, _ = model.predict(actor_only, deterministic=True)
    assert np.array_equal(action_full, action_local)
    single, _ = model.predict({k: v[0] for k, v in actor_only.items()}, deterministic=True)  # not vectorized
    # a batch of 1 and a batch of 2 may take different BLAS kernels: equal up to float rounding, not bit for bit
    assert single.shape == (1,)
    np.testing.assert_allclose(single, action_local[0], rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match=r"the actor needs \['obs', 'ambiguity'\].*missing \['ambiguity'\]"):
        model.predict({"obs": full["obs"]})
    with pytest.raises(ValueError, match=r"the critic needs the observation keys \['state'\]"):
        model.policy.predict_values(model.policy.obs_to_tensor(actor_only)[0])


def test_custom_keys_and_default_without_ambiguity() -> None:
    env = AmbiguityDictEnv(with_ambiguity=False)
    policy = CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-3)
    assert policy.actor_keys == ("obs",)
    both = CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-3, critic_keys=("obs", "state"))
    assert both.vf_features_extractor.features_dim == 3 + 5
    assert both.pi_features_extractor.features_dim == 3


def test_layer_norm_and_value_normalization() -> None:
    policy = make_policy(layer_norm=True, normalize_value=True, net_arch=dict(pi=[32], vf=[16, 16]))
    norms = [m for m in policy.mlp_extractor.modules() if isinstance(m, th.nn.LayerNorm)]
    assert [n.normalized_shape[0] for n in norms] == [32, 16, 16]
    obs = batch(policy)
    raw = policy.value_net(policy.mlp_extractor.forward_critic(policy.vf_features_extractor({"state": obs["state"]}))).detach()
    policy.value_normalizer.update(th.tensor([100.0, 120.0, 80.0, 110.0]))
    mean, var = policy.value_normalizer.mean_var()
    assert mean.item() == pytest.approx(102.5)
    values = policy.predict_values(obs).detach()  # returned in the return scale
    assert th.allclose(values, raw * th.sqrt(var).float() + mean.float(), atol=1e-4)
    assert th.allclose(policy.value_normalizer.normalize(values), raw, atol=1e-4)


def test_value_normalizer_tracks_returns() -> None:
    normalizer = ValueNormalizer(beta=0.9)
    rng = np.random.default_rng(0)
    for _ in range(200):
        normalizer.update(th.as_tensor(rng.normal(50.0, 4.0, 256)))
    mean, var = normalizer.mean_var()
    assert mean.item() == pytest.approx(50.0, abs=0.5) and np.sqrt(var.item()) == pytest.approx(4.0, rel=0.1)
    with pytest.raises(ValueError, match=r"beta=1\.5"):
        ValueNormalizer(beta=1.5)


def test_policy_save_load_round_trip(tmp_path) -> None:
    policy = make_policy(layer_norm=True, normalize_value=True, critic_lr_scale=0.5, critic_keys=("state", "obs"))
    policy.value_normalizer.update(th.tensor([3.0, 5.0]))
    policy.save(tmp_path / "policy.pth")
    loaded = CentralizedCriticPolicy.load(tmp_path / "policy.pth")
    assert loaded.critic_keys == ("state", "obs") and loaded.layer_norm and loaded.critic_lr_scale == 0.5
    obs = batch(policy)
    with th.no_grad():
        assert th.equal(policy.predict_values(obs), loaded.predict_values(obs))
        assert th.equal(policy.get_distribution(obs).distribution.mean, loaded.get_distribution(obs).distribution.mean)


def test_critic_learning_rate_scale_groups() -> None:
    policy = make_policy(critic_lr_scale=4.0)
    groups = policy.optimizer.param_groups
    assert [g["lr_scale"] for g in groups] == [1.0, 4.0]
    assert groups[1]["lr"] == pytest.approx(4 * 3e-4)
    critic = {id(p) for p in groups[1]["params"]}
    assert critic == {id(p) for p in policy.critic_parameters()}
    assert all(id(p) not in critic for p in policy.action_net.parameters())
    assert len(critic) + len(groups[0]["params"]) == len(list(policy.parameters()))


def test_bad_spaces_and_keys_raise() -> None:
    env = AmbiguityDictEnv(with_state=False)
    with pytest.raises(ValueError, match=r"critic keys \['state'\] are not in the observation space.*\['ambiguity', 'obs'\]"):
        CentralizedCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-3)
    with pytest.raises(ValueError, match=r"actor keys \['camera'\]"):
        make_policy(actor_keys=("camera",))
    with pytest.raises(ValueError, match="Dict observation space"):
        CentralizedCriticPolicy(spaces.Box(-1, 1, (3,)), spaces.Discrete(2), lambda _: 1e-3)
    with pytest.raises(ValueError, match="share_features_extractor must be False"):
        make_policy(share_features_extractor=True)
    with pytest.raises(ValueError, match="critic_lr_scale=0"):
        make_policy(critic_lr_scale=0)
    with pytest.raises(ValueError, match="critic keys"):
        ERPPO("CentralizedCriticPolicy", make_vec_env(AmbiguityDictEnv, n_envs=1, env_kwargs={"with_state": False}),
              n_steps=8, batch_size=8)
