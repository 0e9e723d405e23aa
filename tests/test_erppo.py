"""ERPPO: drop-in equivalence with PPO, determinism, round trips, the term's effect, gating and bad input."""

from __future__ import annotations

import inspect
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_erppo import ERPPO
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


def test_er_term_values_by_hand() -> None:
    """The penalty itself: |ΔH| where ambiguous, ½ΔH² otherwise, per gating mode."""
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, seed=0, ambiguity_threshold=0.5)
    obs = {"ambiguity": th.tensor([[0.9, 0, 0], [0.1, 0, 0], [0.8, 0, 0], [0.0, 0, 0]])}

    class Data:
        observations = obs
        old_entropy = th.tensor([1.0, 1.0, 1.0, 1.0])

    new_entropy = th.tensor([1.5, 0.5, 1.0, 3.0])
    ratio = th.ones(4)
    model.er_gating = "sample"
    loss, l1_fraction, change, amb_mean = map(float, model._er_term(Data, ratio, th.zeros(4), new_entropy, 0.5))
    assert loss == pytest.approx((0.5 + 0.5 * 0.25 + 0.0 + 0.5 * 4.0) / 4)
    assert l1_fraction == 0.5 and change == pytest.approx(0.5) and amb_mean == pytest.approx(0.45)
    model.er_gating = "batch"  # E[M̂] = 0.45 < 0.5: L2 on the mean change
    loss, l1_fraction, change, _ = map(float, model._er_term(Data, ratio, th.zeros(4), new_entropy, 0.5))
    assert loss == pytest.approx(0.5 * 0.5**2) and l1_fraction == 0.0
    loss, l1_fraction, _, _ = map(float, model._er_term(Data, ratio, th.zeros(4), new_entropy, 0.4))  # now L1
    assert loss == pytest.approx(0.5) and l1_fraction == 1.0


def test_detection_entropy_variant_uses_importance_ratio() -> None:
    model = ERPPO("MultiInputPolicy", dict_venv(), n_steps=8, batch_size=8, seed=0, er_entropy="detection",
                  er_gating="sample")
    obs = {"ambiguity": th.tensor([[0.9, 0, 0], [0.2, 0, 0]])}

    class Data:
        observations = obs
        old_entropy = th.zeros(2)

    ratio = th.tensor([1.2, 0.5])
    loss, _, change, _ = map(float, model._er_term(Data, ratio, th.zeros(2), None, 0.5))
    # ΔH_i = (ratio_i - 1) · H_det_i ; sample 0 ambiguous (L1), sample 1 clear (L2)
    assert change == pytest.approx(((0.2 * 0.9) + (-0.5 * 0.2)) / 2)
    assert loss == pytest.approx((0.18 + 0.5 * 0.1**2) / 2)
    model.learn(16)  # and it trains
    assert model._n_updates > 0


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
    for key in ("train/er_loss", "train/er_l1_fraction", "train/entropy_change", "train/ambiguity_mean", "train/approx_kl"):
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
    assert model.policy.actor_keys == ("obs", "ambiguity") and model.policy.critic_keys == ("state",)
    assert any(not th.equal(before[k], v) for k, v in model.policy.state_dict().items())
    for record in model.records:
        assert all(np.isfinite(record[k]) for k in ("train/loss", "train/er_loss", "train/value_loss"))
        assert 0.0 <= record["train/er_l1_fraction"] <= 1.0 and 0.0 <= record["train/ambiguity_mean"] <= 1.0
    venv.close()
