"""The run builder (sb3_erppo.zoo.run): the CLI and the benchmark build the same run, one meaning per knob."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

from benchmarks import learning
from sb3_erppo import AmbiguityObservation, DSALearner, survey
from sb3_erppo.dsa import DSACallback
from sb3_erppo.zoo.run import EVAL_SEED_OFFSET, DSASettings, RunSpec, build_run

PROFILE = learning.PROFILES["smoke"]


def _stack(venv: Any) -> list[str]:
    names = []
    while isinstance(venv, VecEnvWrapper):
        names.append(type(venv).__name__)
        venv = venv.venv
    return [*names, type(venv).__name__]


def _hyperparameters(model: Any) -> dict[str, Any]:
    names = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm",
             "er_coef", "ambiguity_threshold", "er_gating", "er_entropy", "value_loss", "huber_delta", "normalize_advantage",
             "target_kl", "n_envs", "seed", "ambiguity_key")
    out = {name: getattr(model, name) for name in names}
    out["learning_rate"] = model.lr_schedule(1.0), model.lr_schedule(0.5)
    out["clip_range"] = model.clip_range(1.0), model.clip_range(0.5)
    out["policy"] = type(model.policy).__name__
    out["rollout_buffer"] = model.rollout_buffer_class.__name__
    out["policy_kwargs"] = repr(sorted(model.policy_kwargs.items()))
    return out


def _dsa_callback_settings(callbacks: list[Any]) -> dict[str, Any]:
    (callback,) = [c for c in callbacks if isinstance(c, DSACallback)]
    names = ("retrain_freq", "epochs", "min_records", "batch_size", "weight_decay", "lr", "val_fraction", "sigma", "seed")
    return {k: getattr(callback, k) for k in names} | {"capacity": callback.buffer.capacity}


@pytest.fixture(scope="module")
def shared_learner(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("dsa") / "dsa_learner.pt"
    learner = DSALearner(hidden_sizes=(16,))
    learner.fit(survey(n_samples=300, preset=PROFILE.preset, seed=0), epochs=1)
    learner.save(path)
    return path


def test_cli_and_benchmark_build_the_same_run(tmp_path: Path, shared_learner: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """`python -m sb3_erppo.train` with the profile's settings as a user types them, and the benchmark's own task."""
    from sb3_erppo.zoo import exp_manager
    from sb3_erppo.zoo.train import main

    built: dict[str, Any] = {}

    def capture(self: Any, model: Any) -> None:  # the zoo's learn(): keep the model, train nothing
        built["model"], built["callbacks"], built["spec"] = model, list(self.callbacks), self.run_spec

    monkeypatch.setattr(exp_manager.MaritimeExperimentManager, "learn", capture)
    monkeypatch.setattr(exp_manager.MaritimeExperimentManager, "save_trained_model", lambda self, model: None)
    dsa = {**learning.load_hyperparameters("erppo", "continuous")["dsa"], **PROFILE.dsa_overrides,
           "learner": str(shared_learner)}
    main(["--algo", "erppo", "--env", "MaritimeSearch-v1", "-n", str(PROFILE.ppo_timesteps), "--seed", "0",
          "-f", str(tmp_path / "logs"), "--eval-freq", "-1", "--verbose", "0",
          "--env-kwargs", f"preset:'{PROFILE.preset}'", "reward:'information'",
          "-params", f"n_envs:{PROFILE.n_envs}", f"dsa:{dsa!r}"])
    cli_model, cli_callbacks = built["model"], built["callbacks"]

    task = {"profile": "smoke", "contestant": "erppo", "action_type": "continuous", "seed": 0,
            "dsa_learner": str(shared_learner), "dir": str(tmp_path / "bench")}
    bench = learning.build_learner_run(task, tmp_path / "bench")

    assert _stack(cli_model.env) == _stack(bench.model.env) == ["VecMonitor", "AmbiguityObservation", "BatchedMaritimeVecEnv"]
    assert cli_model.observation_space == bench.model.observation_space
    assert cli_model.num_timesteps == bench.model.num_timesteps == 0
    assert _hyperparameters(cli_model) == _hyperparameters(bench.model)
    assert _dsa_callback_settings(cli_callbacks) == _dsa_callback_settings(bench.callbacks)
    # the same seed: the same initial weights and the same first observations
    for (name, a), (_, b) in zip(cli_model.policy.state_dict().items(), bench.model.policy.state_dict().items(),
                                 strict=True):
        assert th.equal(a, b), name
    first_cli, first_bench = cli_model.env.reset(), bench.model.env.reset()
    for key in first_cli:
        np.testing.assert_array_equal(first_cli[key], first_bench[key])
    # the benchmark records the hyperparameters the CLI saved (the YAML entry with the same overrides)
    import yaml

    run_dir = next((tmp_path / "logs" / "erppo").glob("MaritimeSearch-v1_*"))
    saved = yaml.load((run_dir / "MaritimeSearch-v1" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    recorded = learning.effective_hyperparameters("erppo", "continuous", PROFILE)
    # (rl_zoo3 saves the YAML's n_timesteps in config.yml; the budget the run uses is -n, the spec's)
    assert {k: v for k, v in dict(saved).items() if k not in ("dsa", "n_timesteps")} == \
        {k: v for k, v in recorded.items() if k not in ("dsa", "n_timesteps")}
    assert built["spec"].n_timesteps == recorded["n_timesteps"] == bench.spec.n_timesteps == PROFILE.ppo_timesteps
    same = dict(source="", dsa=dataclasses.replace(bench.spec.dsa, learner=None))
    assert built["spec"].replace(**same) == bench.spec.replace(**same)
    assert dataclasses.replace(DSASettings.from_mapping(dict(saved)["dsa"]), learner=None) == \
        DSASettings.from_mapping(recorded["dsa"])


def test_n_envs_counts_oceans() -> None:
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 3, "dsa": None},
                               env_kwargs={"preset": "easy", "n_uavs": 2}, n_timesteps=100)
    assert (spec.n_envs, spec.n_uavs, spec.num_envs) == (3, 2, 6)
    venv = spec.make_vec_env()
    assert venv.num_envs == 6
    assert (venv.unwrapped.n_copies, venv.unwrapped.n_uavs) == (3, 2)


def test_mappo_means_the_term_is_off() -> None:
    spec = RunSpec.from_config("mappo", "MaritimeSearch-v0", n_timesteps=100)
    assert spec.model_kwargs()["er_coef"] == 0.0
    with pytest.raises(ValueError, match=r"--algo mappo is ERPPO with the entropy term off, but er_coef=0.5"):
        RunSpec.from_config("mappo", "MaritimeSearch-v0", overrides={"er_coef": 0.5}, n_timesteps=100)


def test_the_ambiguity_observation_sees_every_episodes_first_pose(shared_learner: Path) -> None:
    """Under a VecMonitor the first M̂ of an episode would be stale: the builder puts the wrapper on the simulator."""
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 1},
                               env_kwargs={"preset": "easy", "n_uavs": 2, "max_steps": 5}, n_timesteps=100)
    learner = DSALearner.load(shared_learner)
    venv = spec.make_vec_env(learner=learner)
    wrapper = venv.venv
    assert isinstance(venv, VecMonitor) and isinstance(wrapper, AmbiguityObservation)
    # the same run with full infos, to read each episode's reset infos
    full = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 1},
                               env_kwargs={"preset": "easy", "n_uavs": 2, "max_steps": 5, "infos": "full"},
                               n_timesteps=100).make_vec_env(learner=learner).venv.venv
    obs = venv.reset()
    full.reset()
    np.testing.assert_allclose(obs["ambiguity"], wrapper.ambiguity_from_infos(full.reset_infos))
    for _ in range(5):  # the episode ends at step 5: the returned observation is the next episode's first
        action = np.zeros((venv.num_envs, *venv.action_space.shape), dtype=np.float32)
        obs, _, dones, _ = venv.step(action)
        full.step(action)
    assert dones.all()
    np.testing.assert_allclose(obs["ambiguity"], wrapper.ambiguity_from_infos(full.reset_infos))


def test_dsa_settings_reach_the_fit_and_the_retraining() -> None:
    settings = DSASettings.from_mapping({"weight_decay": 1e-3, "fit_batch_size": 256, "retrain_freq": 1000})
    callback = settings.make_callback(DSALearner(hidden_sizes=(4,)), save_path=None, seed=1)
    assert (callback.weight_decay, callback.batch_size, callback.retrain_freq) == (1e-3, 256, 1000)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['fit_lr'\] in 'dsa'"):
        DSASettings.from_mapping({"fit_lr": 1.0})
    with pytest.raises(ValueError, match=r"dsa.retrain_freq=2.5 must be an integer"):
        DSASettings.from_mapping({"retrain_freq": 2.5})


def test_dsa_defaults_are_the_functions_defaults() -> None:
    import inspect

    def default(function: Any, name: str) -> Any:
        return inspect.signature(function).parameters[name].default

    settings = DSASettings()
    assert settings.survey_samples == default(survey, "n_samples")
    assert settings.fit_epochs == default(DSALearner.fit, "epochs")
    assert settings.retrain_epochs == default(DSACallback.__init__, "epochs")
    assert settings.neighbourhood == default(AmbiguityObservation.__init__, "neighbourhood")


def test_spec_round_trips_and_reads_a_0_1_run_config() -> None:
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 2}, env_kwargs={"preset": "easy"},
                               seed=5, n_timesteps=1000)
    assert RunSpec.from_dict(spec.to_dict()) == spec
    legacy = {"algo": "mappo", "env_id": "MaritimeSearch-v0", "n_envs": 1, "seed": 4, "n_timesteps": 400,
              "env_kwargs": {"max_steps": 20}, "hyperparams": {"n_envs": 1, "n_timesteps": 2e6, "policy": "MlpPolicy",
                                                              "n_steps": 16, "batch_size": 40},
              "dsa": None, "save_freq": 16, "tensorboard_log": None}
    restored = RunSpec.from_dict(legacy)
    assert (restored.n_timesteps, restored.n_envs, restored.hyperparams["n_steps"]) == (400, 1, 16)
    assert "n_timesteps" not in restored.hyperparams


def test_bad_specs_name_the_problem() -> None:
    with pytest.raises(ValueError, match="unknown hyperparameter 'n_step' for ERPPO"):
        RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_step": 8}, n_timesteps=10)
    with pytest.raises(ValueError, match=r"n_envs=0 must be >= 1 \(oceans\)"):
        RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 0}, n_timesteps=10)
    with pytest.raises(ValueError, match="'frame_stack' is not supported on MaritimeSearch-v0"):
        RunSpec.from_config("mappo", "MaritimeSearch-v0", overrides={"frame_stack": 4}, n_timesteps=10)
    with pytest.raises(ValueError, match="a 'dsa' block needs ERPPO"):
        RunSpec.from_config("ppo", "MaritimeSearch-v0", overrides={"dsa": {}}, n_timesteps=10)


def test_build_run_trains_and_evaluates_on_other_seeds(shared_learner: Path, tmp_path: Path) -> None:
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"n_envs": 1, "n_steps": 8, "batch_size": 10,
                                                                          "dsa": {"learner": str(shared_learner)}},
                               env_kwargs={"preset": "easy", "n_uavs": 2, "max_steps": 10}, seed=3, n_timesteps=16)
    run = build_run(spec, save_path=tmp_path, device="cpu")
    assert (tmp_path / "dsa_learner.pt").is_file() and (tmp_path / "vec.monitor.csv").is_file()
    run.model.learn(spec.n_timesteps, callback=run.callbacks)
    assert run.model.num_timesteps == 16
    eval_env = run.make_eval_env()
    assert eval_env.venv.learner is run.dsa_learner  # one learner, retrained in place, seen by both envs
    train_first = spec.make_vec_env(learner=run.dsa_learner).reset()["obs"]
    eval_first = eval_env.reset()["obs"]
    assert not np.array_equal(train_first, eval_first)
    np.testing.assert_array_equal(eval_first, spec.make_vec_env(seed=3 + EVAL_SEED_OFFSET).reset()["obs"])


def test_the_commands_dsa_defaults_are_the_dsa_settings() -> None:
    """One default per knob: the survey, fit-dsa and demo commands default to the ``dsa:`` block's values, and
    DSACallback's retraining to DSALearner.fit's."""
    import inspect

    from sb3_erppo.zoo import demo, fit_dsa
    from sb3_erppo.zoo import survey as survey_command

    settings = DSASettings()
    survey_args = survey_command.build_parser().parse_args(["-o", "out.npz"])
    assert (survey_args.n_samples, survey_args.seed, survey_args.detector) == (
        settings.survey_samples, settings.survey_seed, settings.detector)
    assert survey_args.resolution == inspect.signature(survey).parameters["resolution"].default
    fit_args = fit_dsa.build_parser().parse_args(["data.npz", "-o", "learner.pt"])
    assert (fit_args.epochs, fit_args.batch_size, fit_args.weight_decay, tuple(fit_args.hidden_sizes)) == (
        settings.fit_epochs, settings.fit_batch_size, settings.weight_decay, settings.hidden_sizes)
    fit = inspect.signature(DSALearner.fit).parameters
    assert (fit_args.val_fraction, fit_args.seed) == (fit["val_fraction"].default, fit["seed"].default)
    demo_args = demo.build_parser().parse_args([])
    assert (demo_args.survey_samples, demo_args.fit_epochs) == (settings.survey_samples, settings.fit_epochs)
    callback = inspect.signature(DSACallback.__init__).parameters
    assert (callback["batch_size"].default, callback["weight_decay"].default) == (
        fit["batch_size"].default, fit["weight_decay"].default)


def test_the_demo_reads_its_dsa_settings_and_evaluates_on_the_eval_seeds(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The demo passes its DSA flags to the training (no fit_epochs of its own), trains on sar by default, and
    evaluates on the seed's named evaluation episodes (disjoint from the training copies)."""
    import sb3_erppo.zoo.enjoy as enjoy
    import sb3_erppo.zoo.train as train
    from sb3_erppo.zoo import demo

    class Stop(Exception):
        pass

    seen: dict[str, Any] = {}

    def fake_train(argv: list[str]) -> None:
        seen["dsa"] = next(a for a in argv if a.startswith("dsa:"))
        seen["argv"] = argv
        (tmp_path / "logs" / "erppo" / "MaritimeSearch-v1_1").mkdir(parents=True)

    def fake_build_env(*args: Any, seed: int, **kwargs: Any) -> Any:
        seen["eval_seed"] = seed
        raise Stop

    monkeypatch.setattr(th, "set_num_threads", lambda n: None)  # the demo's own setting, not this process's
    monkeypatch.setattr(train, "main", fake_train)
    monkeypatch.setattr("sb3_erppo.zoo.plot.plot", lambda *a, **k: None)
    monkeypatch.setattr("sb3_erppo.dsa.DSALearner.load", lambda *a, **k: None)
    monkeypatch.setattr("sb3_erppo.dsa.plotting.plot_ambiguity_map", lambda *a, **k: None)
    monkeypatch.setattr(enjoy, "load_run_config", lambda *a: ({}, {}))
    monkeypatch.setattr(enjoy, "build_env", fake_build_env)
    with pytest.raises(Stop):
        demo.main(["-o", str(tmp_path), "--seed", "7", "--timesteps", "3000"])
    settings = DSASettings()
    assert seen["dsa"] == (f"dsa:dict(survey_samples={settings.survey_samples},fit_epochs={settings.fit_epochs},"
                           "retrain_freq=1000)")
    from sb3_erppo.evaluation import stream_seed

    assert seen["eval_seed"] == stream_seed(7, "eval", 0)
    assert "preset:'sar'" in seen["argv"] and "reward:'pos'" in seen["argv"] and "MaritimeSearch-v1" in seen["argv"]


def test_the_eval_env_starts_from_the_training_statistics(shared_learner: Path) -> None:
    """With ``normalize``, the eval env's VecNormalize is frozen and gets the training env's statistics."""
    from stable_baselines3.common.vec_env import VecNormalize, sync_envs_normalization

    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0",
                               overrides={"n_envs": 1, "n_steps": 8, "batch_size": 10, "normalize": True,
                                          "dsa": {"learner": str(shared_learner)}},
                               env_kwargs={"preset": "easy", "n_uavs": 2, "max_steps": 10}, seed=3, n_timesteps=32)
    run = build_run(spec, device="cpu", monitor=False)
    run.model.learn(16, callback=run.callbacks)
    train, eval_env = run.env, run.make_eval_env()
    assert isinstance(train, VecNormalize) and isinstance(eval_env, VecNormalize)
    assert not eval_env.training and not eval_env.norm_reward
    assert "ambiguity" not in eval_env.obs_rms  # M̂ is never normalized

    def same_statistics() -> bool:
        return all(np.array_equal(eval_env.obs_rms[k].mean, train.obs_rms[k].mean)
                   and np.array_equal(eval_env.obs_rms[k].var, train.obs_rms[k].var)
                   and eval_env.obs_rms[k].count == train.obs_rms[k].count for k in train.obs_rms)

    assert train.obs_rms["obs"].count > 1 and same_statistics()
    eval_env.reset()
    eval_env.step(np.zeros((eval_env.num_envs, *eval_env.action_space.shape), np.float32))
    assert same_statistics()  # frozen: evaluation does not move them
    run.model.learn(16, callback=run.callbacks, reset_num_timesteps=False)
    assert not same_statistics()  # training moved on ...
    sync_envs_normalization(train, eval_env)
    assert same_statistics()  # ... and the next evaluation syncs (the benchmark does, before each one)


def test_the_survey_uses_the_dsa_blocks_detector() -> None:
    """The env's detector is the env's; the DSA survey's is the dsa block's, with the weights only where it reads them."""
    onnx = {"preset": "easy", "detector": "onnx", "detector_weights": "model.onnx"}
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", env_kwargs=onnx, n_timesteps=10)
    assert spec.survey_config() == {"preset": "easy"}  # dsa detector "analytic": no weights, no env detector
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", overrides={"dsa": {"detector": "onnx"}}, env_kwargs=onnx,
                               n_timesteps=10)
    assert spec.survey_config() == {"preset": "easy", "detector_weights": "model.onnx"}


def test_the_survey_sets_the_action_path_itself() -> None:
    """A run flown with the v0 climb-rate control or other speeds still surveys: the survey teleports its cameras."""
    kwargs = {"preset": "easy", "altitude_control": "rate", "horizontal_control": "waypoint", "waypoint_range": 90.0,
              "max_speed": 12.0, "max_climb_speed": 4.0, "observe_weather": True}  # the survey reads no observation
    spec = RunSpec.from_config("erppo", "MaritimeSearch-v1", env_kwargs=kwargs, n_timesteps=10)
    assert spec.survey_config() == {"preset": "easy"}
    from sb3_erppo.dsa import survey

    assert len(survey(n_samples=64, seed=0, n_envs=4, **spec.survey_config())) == 64


def test_the_dsa_learner_follows_the_runs_device() -> None:
    """``--device auto`` (SB3's meaning) puts the DSA learner where the model goes: the CPU on a machine without CUDA."""
    import torch

    learner = DSASettings(survey_samples=300, fit_epochs=1).make_learner({"preset": "easy"}, device="auto")
    assert learner.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
