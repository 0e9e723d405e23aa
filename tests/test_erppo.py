"""ERPPO: drop-in equivalence with PPO, determinism, round trips, the term's effect, gating and bad input."""

from __future__ import annotations

import inspect
import warnings
from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_erppo import ERPPO
from sb3_erppo.erppo.buffers import ERRolloutBuffer, zero_critic_returns
from sb3_erppo.erppo.erppo import UNKNOWN_AMBIGUITY, parse_quantile
from tests.dict_envs import AmbiguityDictEnv


class RecordingERPPO(ERPPO):
    """ERPPO that keeps a copy of the logged values of every update."""

    def train(self) -> None:
        super().train()
        self.records = [*getattr(self, "records", []), dict(self.logger.name_to_value)]


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def assert_same_parameters(a, b) -> None:
    state_a, state_b = a.policy.state_dict(), b.policy.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:
        assert th.equal(state_a[key], state_b[key]), f"parameter {key} differs"


def dict_venv(n_envs: int = 2, seed: int = 0, **env_kwargs) -> DummyVecEnv:
    return make_vec_env(AmbiguityDictEnv, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


# --- drop-in ------------------------------------------------------------------------------------------------


def test_signature_extends_ppo() -> None:
    ppo_params = list(inspect.signature(PPO.__init__).parameters.values())
    erppo_params = list(inspect.signature(ERPPO.__init__).parameters.values())
    for ppo_param, erppo_param in zip(ppo_params, erppo_params, strict=False):
        assert (ppo_param.name, ppo_param.default, ppo_param.kind) == (erppo_param.name, erppo_param.default, erppo_param.kind)
    new = {p.name for p in erppo_params[len(ppo_params) :]}
    assert {"er_coef", "ambiguity_threshold", "er_gating", "er_entropy", "ambiguity_key"} <= new
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in erppo_params[len(ppo_params) :])
    assert inspect.signature(ERPPO.learn).parameters["tb_log_name"].default == "ERPPO"


@pytest.mark.parametrize(
    "env_id, extra",
    [
        ("CartPole-v1", {}),
        ("Pendulum-v1", {}),
        ("CartPole-v1", {"target_kl": 0.001, "learning_rate": LinearSchedule(1e-3, 1e-4, 1.0)}),
        ("Pendulum-v1", {"clip_range_vf": 0.5, "use_sde": True, "sde_sample_freq": 4}),
    ],
)
def test_er_coef_zero_is_bit_identical_to_ppo(env_id: str, extra: dict) -> None:
    kwargs = dict(n_steps=64, batch_size=32, n_epochs=3, seed=7, **extra)
    ppo = PPO("MlpPolicy", make_vec_env(env_id, n_envs=2, seed=7), **kwargs).learn(64 * 2 * 4)
    erppo = quiet(ERPPO, "MlpPolicy", make_vec_env(env_id, n_envs=2, seed=7), er_coef=0.0, **kwargs).learn(64 * 2 * 4)
    assert erppo._n_updates == ppo._n_updates > 0
    assert_same_parameters(ppo, erppo)


@pytest.mark.parametrize("discrete", [False, True])
def test_er_coef_zero_matches_ppo_on_dict_obs_with_vecnormalize(discrete: bool) -> None:
    def build(cls, **extra):
        venv = VecNormalize(dict_venv(seed=3, discrete=discrete), norm_obs_keys=["obs", "state"])
        return quiet(cls, "MultiInputPolicy", venv, n_steps=32, batch_size=16, n_epochs=2, seed=3, **extra)

    ppo = build(PPO).learn(32 * 2 * 3)
    erppo = build(ERPPO, er_coef=0.0).learn(32 * 2 * 3)
    assert_same_parameters(ppo, erppo)
    assert np.allclose(ppo.get_env().obs_rms["obs"].mean, erppo.get_env().obs_rms["obs"].mean)


def test_cnn_policy_runs() -> None:
    class ImageEnv(gym.Env):
        observation_space = spaces.Box(0, 255, (36, 36, 3), np.uint8)
        action_space = spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return self.observation_space.sample(), {}

        def step(self, action):
            self.t += 1
            return self.observation_space.sample(), float(action), self.t >= 8, False, {}

    model = quiet(ERPPO, "CnnPolicy", DummyVecEnv([ImageEnv]), n_steps=16, batch_size=8, n_epochs=1, seed=0, er_coef=0.5)
    model.learn(32)
    assert model._n_updates == 2


# --- determinism and round trips ----------------------------------------------------------------------------


def test_determinism_same_seed_same_parameters() -> None:
    def run():
        return ERPPO(
            "CentralizedCriticPolicy", dict_venv(seed=5), n_steps=32, batch_size=16, n_epochs=2, seed=5, er_gating="sample"
        ).learn(32 * 2 * 3)

    assert_same_parameters(run(), run())


def test_save_load_round_trip_keeps_new_arguments(tmp_path) -> None:
    schedule = LinearSchedule(2.0, 0.5, 1.0)
    model = ERPPO(
        "CentralizedCriticPolicy",
        dict_venv(seed=1),
        n_steps=32,
        batch_size=16,
        n_epochs=1,
        seed=1,
        er_coef=schedule,
        ambiguity_threshold=0.3,
        er_gating="sample",
        er_entropy="detection",
        value_loss="huber",
        huber_delta=5.0,
        policy_kwargs=dict(layer_norm=True, normalize_value=True, critic_lr_scale=2.0),
    ).learn(64)
    model.save(tmp_path / "model.zip")
    loaded = ERPPO.load(tmp_path / "model.zip", env=dict_venv(seed=1))
    assert loaded.er_coef_schedule(0.5) == pytest.approx(schedule(0.5))
    assert (loaded.ambiguity_threshold, loaded.er_gating, loaded.er_entropy) == (0.3, "sample", "detection")
    assert (loaded.value_loss, loaded.huber_delta) == ("huber", 5.0)
    assert loaded.policy.layer_norm and loaded.policy.normalize_value and loaded.policy.critic_lr_scale == 2.0
    assert_same_parameters(model, loaded)
    assert th.equal(model.policy.value_normalizer.running_mean, loaded.policy.value_normalizer.running_mean)
    obs = dict_venv(seed=9).reset()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(64, reset_num_timesteps=False)  # training goes on after a load
    assert loaded.num_timesteps == 128

    fresh = ERPPO("CentralizedCriticPolicy", dict_venv(seed=2), n_steps=32, batch_size=16, seed=2,
                  policy_kwargs=dict(layer_norm=True, normalize_value=True, critic_lr_scale=2.0))
    fresh.set_parameters(str(tmp_path / "model.zip"))
    assert_same_parameters(model, fresh)


# --- the term acts --------------------------------------------------------------------------------------------


def _entropy_changes(er_coef: float, ambiguity_value: float, gating: str = "batch", seed: int = 0) -> np.ndarray:
    model = RecordingERPPO(
        "MultiInputPolicy",
        dict_venv(seed=seed, ambiguity_value=ambiguity_value),
        n_steps=64,
        batch_size=32,
        n_epochs=8,
        learning_rate=3e-3,
        ent_coef=0.1,  # pushes the entropy up: the change the term must hold back
        seed=seed,
        er_coef=er_coef,
        er_gating=gating,
    )
    model.learn(64 * 2 * 6)
    return np.array([abs(r["train/entropy_change"]) for r in model.records])


@pytest.mark.parametrize("ambiguity_value", [1.0, 0.0])
def test_large_er_coef_shrinks_entropy_change(ambiguity_value: float) -> None:
    free = _entropy_changes(0.0, ambiguity_value)
    held = _entropy_changes(50.0, ambiguity_value)
    assert held.mean() < 0.5 * free.mean(), (held, free)


@pytest.mark.parametrize("gating", ["batch", "sample"])
@pytest.mark.parametrize("ambiguity_value, expected", [(1.0, 1.0), (0.9, 1.0), (0.0, 0.0), (0.2, 0.0)])
def test_l1_fraction_follows_ambiguity(gating: str, ambiguity_value: float, expected: float) -> None:
    model = RecordingERPPO(
        "MultiInputPolicy", dict_venv(ambiguity_value=ambiguity_value), n_steps=32, batch_size=16, n_epochs=1,
        seed=0, er_gating=gating, ambiguity_threshold=0.5,
    ).learn(64)
    for record in model.records:
        assert record["train/er_l1_fraction"] == expected
        assert record["train/ambiguity_mean"] == pytest.approx(ambiguity_value)


def test_sample_gating_mixes_l1_and_l2() -> None:
    model = RecordingERPPO(
        "MultiInputPolicy", dict_venv(ambiguity_value=None), n_steps=64, batch_size=64, n_epochs=1, seed=0,
        er_gating="sample", ambiguity_threshold=0.3,
    ).learn(256)
    fractions = [r["train/er_l1_fraction"] for r in model.records]
    assert 0.0 < np.mean(fractions) < 1.0


class _Data:
    """A minibatch as _er_term reads it."""

    def __init__(self, ambiguity, old_entropy=None, detection_return=None):
        n = len(ambiguity)
        self.observations = {"ambiguity": th.tensor([[m, 0.0, 0.0] for m in ambiguity])}
        self.old_entropy = th.ones(n) if old_entropy is None else th.as_tensor(old_entropy, dtype=th.float32)
        self.detection_return = th.zeros(n) if detection_return is None else th.as_tensor(detection_return).float()


def _term(model, data, new_entropy, threshold, ratio=None):
    n = len(new_entropy)
    ratio = th.ones(n) if ratio is None else ratio
    term = model._er_term(data, ratio, th.zeros(n), th.as_tensor(new_entropy, dtype=th.float32), threshold)
    known = float(term.known_count)
    return {"loss": float(term.loss), "l1_fraction": float(term.l1_count) / known if known else 0.0,
            "change": float(term.change_sum) / known if known else 0.0, "known": known,
            "unknown": float(term.unknown_count), "ambiguity_mean": float(term.ambiguity_sum) / known if known else 0.0}


def test_er_term_values_by_hand() -> None:
    """The penalty itself: |ΔH| where ambiguous, ½ΔH² otherwise, per gating mode and batch statistic."""
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, seed=0, ambiguity_threshold=0.5)
    data = _Data([0.9, 0.1, 0.8, 0.0])
    new_entropy = [1.5, 0.5, 1.0, 3.0]  # ΔH = 0.5, -0.5, 0, 2
    model.er_gating = "sample"
    out = _term(model, data, new_entropy, 0.5)
    assert out["loss"] == pytest.approx((0.5 + 0.5 * 0.25 + 0.0 + 0.5 * 4.0) / 4)
    assert out["l1_fraction"] == 0.5 and out["change"] == pytest.approx(0.5) and out["ambiguity_mean"] == pytest.approx(0.45)
    model.er_gating = "batch"
    model.er_batch_statistic = "mean"  # the paper's E[M̂] = 0.45 < 0.5: L2 on the mean change
    out = _term(model, data, new_entropy, 0.5)
    assert out["loss"] == pytest.approx(0.5 * 0.5**2) and out["l1_fraction"] == 0.0
    out = _term(model, data, new_entropy, 0.4)  # now L1
    assert out["loss"] == pytest.approx(0.5) and out["l1_fraction"] == 1.0
    model.er_batch_statistic = "q0.9"  # the 90th percentile, 0.87, opens the gate the mean keeps closed
    out = _term(model, data, new_entropy, 0.5)
    assert out["loss"] == pytest.approx(0.5) and out["l1_fraction"] == 1.0
    out = _term(model, data, new_entropy, 0.9)
    assert out["l1_fraction"] == 0.0


def test_default_batch_statistic_is_a_quantile() -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, seed=0)
    assert (model.er_gating, model.er_batch_statistic) == ("batch", "q0.9")


@pytest.mark.parametrize("gating, statistic", [("sample", "q0.9"), ("batch", "mean"), ("batch", "q0.5")])
def test_unknown_ambiguity_is_on_neither_branch(gating: str, statistic: str) -> None:
    """UNKNOWN_AMBIGUITY samples leave the term: it averages over the known ones, and counts the unknown."""
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, seed=0, er_gating=gating,
                  er_batch_statistic=statistic)
    # two known samples (ambiguous 0.9 with ΔH 0.5, clear 0.1 with ΔH -0.5), two unknown with a huge ΔH
    data = _Data([UNKNOWN_AMBIGUITY, 0.9, 0.1, UNKNOWN_AMBIGUITY])
    out = _term(model, data, [100.0, 1.5, 0.5, -50.0], 0.5)
    assert (out["known"], out["unknown"]) == (2.0, 2.0)
    assert out["ambiguity_mean"] == pytest.approx(0.5) and out["change"] == pytest.approx(0.0)
    if gating == "sample":
        assert out["loss"] == pytest.approx((0.5 + 0.5 * 0.25) / 2) and out["l1_fraction"] == 0.5
    else:  # statistic of the known M̂ only: mean 0.5, median 0.5 >= σ: L1 on the known mean change 0
        assert out["loss"] == pytest.approx(0.0) and out["l1_fraction"] == 1.0
    none_known = _term(model, _Data([UNKNOWN_AMBIGUITY] * 3), [5.0, 5.0, 5.0], 0.0)
    assert none_known["loss"] == 0.0 and none_known["known"] == 0.0 and none_known["l1_fraction"] == 0.0


def test_all_unknown_ambiguity_trains_like_er_coef_zero() -> None:
    """An unfitted learner (every M̂ unknown) puts no sample on a branch: the update is the term-off update."""
    def run(er_coef: float):
        return RecordingERPPO("MultiInputPolicy", dict_venv(seed=4, ambiguity_value=UNKNOWN_AMBIGUITY), n_steps=32,
                              batch_size=16, n_epochs=2, seed=4, er_coef=er_coef, ambiguity_threshold=0.0).learn(128)

    masked, off = run(5.0), run(0.0)
    assert_same_parameters(masked, off)
    for record in masked.records:
        assert record["train/ambiguity_unknown_fraction"] == 1.0
        assert record["train/er_l1_fraction"] == 0.0 and record["train/er_loss"] == 0.0


def test_unknown_fraction_is_logged_and_zero_when_known() -> None:
    model = RecordingERPPO("MultiInputPolicy", dict_venv(ambiguity_value=0.3), n_steps=16, batch_size=16,
                           n_epochs=1, seed=0).learn(32)
    assert model.records[-1]["train/ambiguity_unknown_fraction"] == 0.0


@pytest.mark.parametrize("value", [-0.5, -1.0001, -2.0])
def test_negative_ambiguity_other_than_unknown_raises(value: float) -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(ambiguity_value=value), n_steps=16, batch_size=16, seed=0)
    with pytest.raises(ValueError, match=r"'ambiguity' must hold values in \[0, 1\].*UNKNOWN_AMBIGUITY=-1.0"):
        model.learn(32)


# --- sigma from data ------------------------------------------------------------------------------------------


def test_quantile_threshold_is_the_rollout_quantile_of_known_values() -> None:
    model = RecordingERPPO("MultiInputPolicy", dict_venv(ambiguity_value=None), n_steps=32, batch_size=16,
                           n_epochs=1, seed=0, ambiguity_threshold="q0.8", er_gating="sample").learn(64)
    assert model.ambiguity_threshold_quantile == 0.8 and model.ambiguity_threshold_schedule is None
    values = model.rollout_buffer.observations["ambiguity"][:, 0]  # the latest rollout (order does not matter)
    assert model.records[-1]["train/ambiguity_threshold"] == pytest.approx(np.quantile(values, 0.8))
    assert model.records[-1]["train/er_l1_fraction"] == pytest.approx(0.2, abs=0.05)  # M̂ ≥ its 80th percentile
    # unknown values are left out of the quantile
    buffer = model.rollout_buffer
    buffer.observations["ambiguity"] = np.zeros((buffer.buffer_size, buffer.n_envs, 3), np.float32)
    buffer.observations["ambiguity"][:, 0, 0] = UNKNOWN_AMBIGUITY
    buffer.observations["ambiguity"][:, 1, 0] = np.linspace(0.0, 1.0, buffer.buffer_size)
    assert model._threshold() == pytest.approx(np.quantile(np.linspace(0.0, 1.0, buffer.buffer_size), 0.8))
    buffer.observations["ambiguity"][...] = UNKNOWN_AMBIGUITY
    assert np.isnan(model._threshold())


def test_quantile_threshold_survives_save_load(tmp_path) -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=16, batch_size=16, seed=0, ambiguity_threshold="q0.7",
                  er_batch_statistic="mean").learn(32)
    model.save(tmp_path / "model.zip")
    loaded = ERPPO.load(tmp_path / "model.zip", env=dict_venv())
    assert (loaded.ambiguity_threshold, loaded.ambiguity_threshold_quantile, loaded.er_batch_statistic) == ("q0.7", 0.7,
                                                                                                             "mean")
    loaded.learn(32, reset_num_timesteps=False)


def test_threshold_schedule_leaving_unit_interval_raises() -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=16, batch_size=16, seed=0,
                  ambiguity_threshold=lambda progress: 1.5 + progress)
    with pytest.raises(ValueError, match=r"ambiguity_threshold \(schedule value\)=[0-9.]+ is not allowed.*\[0, 1\]"):
        model.learn(32)


def test_parse_quantile() -> None:
    assert parse_quantile("q0.8") == 0.8 and parse_quantile(0.8) is None and parse_quantile("lin_0.5") is None
    with pytest.raises(ValueError, match=r"ambiguity_threshold='q1' .*strictly between 0 and 1"):
        parse_quantile("q1")


# --- the detection variant ------------------------------------------------------------------------------------


class NextStateAmbiguityEnv(gym.Env):
    """Action 1 moves the agent into an ambiguous state (M̂ = 0.5, H_b = 1 bit), action 0 into a clear one (M̂ = 0).

    With ``action_dependent=False`` the next state's M̂ is drawn at random, whatever the action.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, action_dependent: bool = True, max_steps: int = 10) -> None:
        super().__init__()
        self.observation_space = spaces.Dict({"obs": spaces.Box(-1.0, 1.0, (2,), np.float32),
                                              "ambiguity": spaces.Box(0.0, 1.0, (1,), np.float32)})
        self.action_space = spaces.Discrete(2)
        self.action_dependent = action_dependent
        self.max_steps = max_steps

    def _obs(self) -> dict[str, np.ndarray]:
        return {"obs": np.array([self._t / self.max_steps, self._m], np.float32), "ambiguity": np.array([self._m], np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._m = 0, 0.0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        ambiguous = int(action) == 1 if self.action_dependent else bool(self.np_random.integers(2))
        self._m = 0.5 if ambiguous else 0.0
        return self._obs(), 0.0, False, self._t >= self.max_steps, {}


def _detection_change(action_dependent: bool, p_ambiguous: float) -> tuple[float, ERPPO]:
    """ΔH estimated on a rollout of the uniform policy, for the policy that picks action 1 with p_ambiguous."""
    venv = make_vec_env(NextStateAmbiguityEnv, n_envs=4, seed=0, env_kwargs={"action_dependent": action_dependent})
    model = ERPPO("MultiInputPolicy", venv, n_steps=256, batch_size=1024, seed=0, er_entropy="detection",
                  er_batch_statistic="mean")
    action_net = model.policy.action_net
    with th.no_grad():  # the rollout policy: uniform
        action_net.weight.zero_()
        action_net.bias.zero_()
    _, callback = model._setup_learn(1024, None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    model._store_detection_return()
    with th.no_grad():  # the moved policy
        action_net.bias.copy_(th.tensor([0.0, float(np.log(p_ambiguous / (1 - p_ambiguous)))]))
    data = next(model.rollout_buffer.get(None))
    _, log_prob, entropy = model.policy.evaluate_actions(data.observations, data.actions.long().flatten())
    ratio = th.exp(log_prob - data.old_log_prob)
    term = model._er_term(data, ratio, log_prob, entropy, 0.5)
    return float(term.change_sum / term.known_count), model


def test_detection_change_follows_a_move_toward_ambiguous_states() -> None:
    """E[(ratio − 1)·Â^H] = Σ_a (π_θ − π_θk)(a)·Q^H(a) = p − 0.5 here: the policy moved toward ambiguous states."""
    change, _ = _detection_change(action_dependent=True, p_ambiguous=0.8)
    assert change == pytest.approx(0.3, abs=0.1)
    away, _ = _detection_change(action_dependent=True, p_ambiguous=0.2)
    assert away == pytest.approx(-0.3, abs=0.1)


def test_detection_change_is_zero_when_actions_do_not_move_ambiguity() -> None:
    change, _ = _detection_change(action_dependent=False, p_ambiguous=0.8)
    assert abs(change) < 0.08


def test_detection_change_is_zero_at_the_old_policy_and_has_a_gradient() -> None:
    _, model = _detection_change(action_dependent=True, p_ambiguous=0.8)
    data = next(model.rollout_buffer.get(None))
    _, log_prob, entropy = model.policy.evaluate_actions(data.observations, data.actions.long().flatten())
    ratio = th.exp(log_prob - log_prob.detach())  # exactly 1: θ = θ_k
    for gating in ("batch", "sample"):
        model.er_gating = gating
        term = model._er_term(data, ratio, log_prob, entropy, 0.0)  # L1: |ΔH|
        assert float(term.change_sum) == 0.0 and float(term.loss.detach()) == 0.0
    model.er_gating = "batch"
    model.policy.zero_grad()
    change = model._er_term(data, ratio, log_prob, entropy, 0.0).change_sum  # detached: recompute with grad
    returns = data.detection_return
    surrogate = ((ratio - 1.0) * (returns - returns.mean())).mean()
    assert float(surrogate.detach()) == 0.0 and float(change) == 0.0
    surrogate.backward()
    assert model.policy.action_net.bias.grad.abs().sum() > 0  # ∝ the policy gradient of J_H


def test_detection_returns_respect_episode_starts_and_layout() -> None:
    """r_t = H_det(s_{t+1}) within the episode, SB3's (n_steps, n_envs) layout, the next rollout's first state."""
    buffer = ERRolloutBuffer(4, spaces.Box(-1, 1, (1,)), spaces.Discrete(2), n_envs=2)
    buffer.reset()
    buffer.episode_starts[:] = np.array([[1, 1], [0, 0], [1, 0], [0, 0]], np.float32)  # env 0: new episode at t=2
    entropy = np.array([[0.1, 0.5], [0.2, 0.6], [0.3, np.nan], [0.4, 0.8]])
    buffer.compute_detection_return(entropy, np.array([0.9, 1.0]), np.array([0.0, 1.0]), discount=0.5)
    fill = np.nanmean(np.concatenate([entropy.ravel(), [0.9, 1.0]]))
    # env 0: r = [0.2, fill (episode ends after t=1), 0.4, 0.9]; env 1: r = [0.6, fill (unknown), 0.8, fill (end)]
    expected = zero_critic_returns(np.array([[0.2, 0.6], [fill, fill], [0.4, 0.8], [0.9, fill]]),
                                   np.array([[0, 0], [1, 0], [0, 0], [0, 1]]), 0.5)
    assert np.allclose(buffer.detection_return, expected)
    assert buffer.detection_return[0, 0] == pytest.approx(0.2 + 0.5 * fill)  # cut at the episode's end
    assert buffer.detection_return[2, 0] == pytest.approx(0.4 + 0.5 * 0.9)
    buffer.log_probs[:] = np.arange(8, dtype=np.float32).reshape(4, 2)  # marks each sample (t, env) as 2t + env
    buffer.full, buffer.pos = True, buffer.buffer_size
    sample = next(buffer.get(None))  # flattened and shuffled with SB3's fields: each sample keeps its own return
    marks = sample.old_log_prob.numpy().astype(int)
    assert np.allclose(sample.detection_return.numpy(), expected[marks // 2, marks % 2])


def test_detection_variant_trains_and_uses_binary_entropy_of_ambiguity() -> None:
    model = RecordingERPPO("MultiInputPolicy", dict_venv(ambiguity_value=0.5), n_steps=16, batch_size=16, seed=0,
                           er_entropy="detection", er_gating="sample")
    model.learn(32)
    assert model._n_updates > 0 and np.isfinite(model.records[-1]["train/er_loss"])
    # constant M̂ = 0.5: H_det = 1 bit everywhere; with the zero critic the returns are the discounted sums of 1s
    returns = model.rollout_buffer.detection_return
    assert returns.max() <= 1.0 / (1.0 - model.gamma * model.gae_lambda) + 1e-4 and returns.min() >= 1.0 - 1e-6


def test_no_ambiguity_key_means_all_clear() -> None:
    with pytest.warns(UserWarning, match="non-ambiguous"):  # the key was named: its absence is a mistake
        model = RecordingERPPO("MultiInputPolicy", dict_venv(with_ambiguity=False), n_steps=32, batch_size=16,
                               n_epochs=1, seed=0, ambiguity_threshold=0.0, ambiguity_key="ambiguity")
    model.learn(64)
    assert all(r["train/er_l1_fraction"] == 0.0 for r in model.records)


def test_a_plain_env_is_as_quiet_as_ppo(recwarn: pytest.WarningsRecorder, capsys: pytest.CaptureFixture) -> None:
    """SB3's own test_vec_monitor_ppo with ERPPO swapped in for PPO: verbose 1, zero warnings."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    warnings.filterwarnings(action="ignore", category=DeprecationWarning, module=r".*passive_env_checker")
    env = DummyVecEnv([lambda: gym.make("CartPole-v1")])
    env.seed(seed=0)
    monitor_env = VecMonitor(env)
    model = ERPPO("MlpPolicy", monitor_env, verbose=1, n_steps=64, device="cpu")
    model.learn(total_timesteps=250)
    evaluate_policy(model, monitor_env)
    assert len(recwarn) == 0, f"{[str(warning) for warning in recwarn]}"
    assert "no key 'ambiguity'" not in capsys.readouterr().out
    ERPPO("MlpPolicy", monitor_env, verbose=2, n_steps=64, device="cpu")  # at verbose 2 the fact is logged
    assert "no key 'ambiguity'" in capsys.readouterr().out


def test_logs_er_metrics() -> None:
    model = RecordingERPPO("MultiInputPolicy", dict_venv(), n_steps=32, batch_size=16, n_epochs=1, seed=0).learn(64)
    for key in ("train/er_loss", "train/er_l1_fraction", "train/entropy_change", "train/ambiguity_mean", "train/approx_kl",
                "train/ambiguity_unknown_fraction", "train/ambiguity_threshold"):
        assert key in model.records[-1]


def test_mappo_options_train() -> None:
    model = RecordingERPPO(
        "CentralizedCriticPolicy", dict_venv(), n_steps=32, batch_size=16, n_epochs=2, seed=0, er_coef=0.0,
        value_loss="huber", policy_kwargs=dict(layer_norm=True, normalize_value=True, critic_lr_scale=3.0),
        learning_rate=LinearSchedule(1e-3, 1e-4, 1.0),
    ).learn(128)
    groups = model.policy.optimizer.param_groups
    assert len(groups) == 2 and groups[1]["lr"] == pytest.approx(3.0 * groups[0]["lr"])
    assert groups[0]["lr"] == pytest.approx(model.lr_schedule(model._current_progress_remaining), rel=0.2)
    assert model.policy.value_normalizer.debiasing_term.item() > 0
    assert any(isinstance(m, th.nn.LayerNorm) for m in model.policy.mlp_extractor.modules())


# --- bad input ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"er_coef": -0.1}, r"er_coef=-0.1 .*>= 0"),
        ({"er_coef": float("nan")}, r"er_coef=nan"),
        ({"ambiguity_threshold": 1.5}, r"ambiguity_threshold=1.5 .*\[0, 1\]"),
        ({"ambiguity_threshold": -0.01}, r"ambiguity_threshold=-0.01"),
        ({"ambiguity_threshold": "q1.5"}, r"ambiguity_threshold='q1.5' .*strictly between 0 and 1"),
        ({"ambiguity_threshold": "q0"}, r"ambiguity_threshold='q0' .*strictly between 0 and 1"),
        ({"ambiguity_threshold": "qx"}, r"ambiguity_threshold='qx' .*'q<float>'"),
        ({"ambiguity_threshold": "lin_0.5"}, r"ambiguity_threshold='lin_0.5' .*quantile spec 'q<float>'"),
        ({"er_batch_statistic": "median"}, r"er_batch_statistic='median' .*'mean'.*'q<float>'"),
        ({"er_batch_statistic": "q1.0"}, r"er_batch_statistic='q1.0' .*strictly between 0 and 1"),
        ({"er_gating": "minibatch"}, r"er_gating='minibatch'.*\['batch', 'sample'\]"),
        ({"er_entropy": "shannon"}, r"er_entropy='shannon'.*\['policy', 'detection'\]"),
        ({"value_loss": "l1"}, r"value_loss='l1'"),
        ({"huber_delta": 0.0}, r"huber_delta=0.0"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, **kwargs)


def test_detection_entropy_without_key_raises() -> None:
    with pytest.raises(ValueError, match=r"key 'ambiguity'.*\['obs', 'state'\]"):
        ERPPO("MultiInputPolicy", dict_venv(with_ambiguity=False), n_steps=8, batch_size=8, er_entropy="detection")
    with pytest.raises(ValueError, match="not a Dict space"):
        ERPPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8, er_entropy="detection")


def test_ambiguity_outside_unit_interval_raises() -> None:
    # e.g. an ambiguity key that VecNormalize normalized
    model = ERPPO("MultiInputPolicy", dict_venv(ambiguity_value=1.7), n_steps=16, batch_size=16, seed=0)
    with pytest.raises(ValueError, match=r"'ambiguity' must hold values in \[0, 1\].*1.7.*norm_obs_keys"):
        model.learn(32)


def test_schedule_going_negative_raises() -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=16, batch_size=16, seed=0, er_coef=lambda progress: progress - 2)
    with pytest.raises(ValueError, match=r"er_coef \(schedule value\)=-[0-9.]+ is not allowed"):
        model.learn(32)


def test_custom_rollout_buffer_without_entropy_raises() -> None:
    from stable_baselines3.common.buffers import DictRolloutBuffer

    with pytest.raises(ValueError, match="rollout-time entropy"):
        ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, rollout_buffer_class=DictRolloutBuffer)


class StateStdPolicy(MultiInputActorCriticPolicy):
    """A Gaussian policy whose log-std is a head on the actor's latent (no ``log_std`` parameter)."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        del self.log_std
        self.log_std_head = th.nn.Linear(self.mlp_extractor.latent_dim_pi, int(np.prod(self.action_space.shape)))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor):
        return self.action_dist.proba_distribution(self.action_net(latent_pi), self.log_std_head(latent_pi))


def test_policy_without_log_std_logs_the_distribution_std() -> None:
    model = RecordingERPPO(StateStdPolicy, dict_venv(ambiguity_value=None), n_steps=16, batch_size=16, n_epochs=1,
                           seed=0).learn(32)
    assert not hasattr(model.policy, "log_std")
    last_std = model.policy.action_dist.distribution.stddev.mean().item()
    assert model.records[-1]["train/std"] == pytest.approx(last_std)
    assert np.std(model.rollout_buffer.old_entropy) > 0  # the rollout entropy per state, not a constant
    discrete = RecordingERPPO("MultiInputPolicy", dict_venv(discrete=True), n_steps=16, batch_size=16, n_epochs=1,
                              seed=0).learn(32)
    assert "train/std" not in discrete.records[-1]


# --- on the simulator ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
@pytest.mark.parametrize("backend", ["batched", "supersuit"])
def test_erppo_centralized_critic_learns_on_the_simulator(action_type: str, backend: str) -> None:
    import maritime_env
    from sb3_erppo.dsa import DSALearner, survey
    from sb3_erppo.dsa.wrappers import AmbiguityObservation

    learner = DSALearner()
    learner.fit(survey(n_samples=300, seed=0), epochs=1)
    venv = AmbiguityObservation(
        maritime_env.make_vec_env(1, seed=0, backend=backend, action_type=action_type, max_steps=30), learner
    )
    model = RecordingERPPO("CentralizedCriticPolicy", venv, n_steps=32, batch_size=80, n_epochs=2, seed=0,
                           ambiguity_threshold=0.3, er_gating="sample")
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(32 * 5 * 3)
    assert model.policy.actor_keys == ("obs", "ambiguity", "map", "map_coarse") and model.policy.critic_keys == ("state",)
    assert any(not th.equal(before[k], v) for k, v in model.policy.state_dict().items())
    for record in model.records:
        assert all(np.isfinite(record[k]) for k in ("train/loss", "train/er_loss", "train/value_loss"))
        assert 0.0 <= record["train/er_l1_fraction"] <= 1.0 and 0.0 <= record["train/ambiguity_mean"] <= 1.0
    venv.close()


def test_er_coef_zero_is_bit_identical_to_ppo_at_the_packaged_yamls_kind_of_settings() -> None:
    """One epoch of small minibatches with fused Adam on the batched simulator with minimal infos (erppo.yml's kind of
    run, smaller): ERPPO at er_coef 0 is still SB3's PPO bit for bit."""
    import maritime_env

    from sb3_erppo import CentralizedCriticPolicy

    kwargs = dict(n_steps=32, batch_size=64, n_epochs=1, seed=5, learning_rate=5e-4,
                  policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[32, 32]), optimizer_kwargs=dict(fused=True)))

    def venv():
        return maritime_env.make_vec_env(2, seed=5, backend="batched", infos="minimal", preset="easy")

    ppo = PPO(CentralizedCriticPolicy, venv(), **kwargs).learn(32 * 6 * 3)
    erppo = quiet(ERPPO, CentralizedCriticPolicy, venv(), er_coef=0.0, **kwargs).learn(32 * 6 * 3)
    assert erppo._n_updates == ppo._n_updates == 3
    assert ppo.policy.optimizer.defaults["fused"] and erppo.policy.optimizer.defaults["fused"]
    assert_same_parameters(ppo, erppo)
