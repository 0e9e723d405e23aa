"""The rl_zoo3 workflow: YAMLs build every algorithm, schedules reach ERPPO, train -> enjoy -> plot, bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_erppo import ERPPO
from sb3_erppo.zoo.exp_manager import HYPERPARAMS_DIR, MARITIME_ENV_IDS, install, validate_hyperparameters

ROOT = Path(__file__).resolve().parent.parent
# Tiny budgets: one small rollout per run (1 ocean x 5 UAVs), a small DSA survey.
TINY = ["n_envs:1", "n_steps:16", "batch_size:40"]
TINY_DSA = "dsa:dict(survey_samples=400,fit_epochs=1,retrain_freq=40,min_records=20,buffer_size=2000)"


def run_cli(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def train_in_process(tmp_path: Path, algo: str, env_id: str, *params: str, n: int = 80) -> Path:
    from sb3_erppo.zoo.train import main

    main(["--algo", algo, "--env", env_id, "-n", str(n), "--seed", "3", "-f", str(tmp_path), "--eval-freq", "-1",
          "--verbose", "0", "-params", *params])
    runs = sorted((tmp_path / algo).glob(f"{env_id}_*"))
    return runs[-1]


def yaml_entries() -> list[tuple[str, str]]:
    entries = []
    for path in sorted(Path(HYPERPARAMS_DIR).glob("*.yml")):
        for env_id in yaml.safe_load(path.read_text()):
            entries.append((path.stem, env_id))
    return entries


def test_packaged_yamls_cover_the_algorithms_and_env_ids() -> None:
    entries = yaml_entries()
    algos = {algo for algo, _ in entries}
    assert {"erppo", "mappo", "ppo", "sac", "dqn"} <= algos
    for algo in ("erppo", "mappo", "ppo"):
        assert {(algo, env_id) for env_id in MARITIME_ENV_IDS} <= set(entries)
    erppo = yaml.safe_load((Path(HYPERPARAMS_DIR) / "erppo.yml").read_text())["MaritimeSearch-v0"]
    assert (erppo["gamma"], erppo["gae_lambda"], erppo["learning_rate"], erppo["clip_range"]) == (0.99, 0.95, 5e-4, 0.2)
    assert "dsa" in erppo


@pytest.mark.parametrize("algo, env_id", yaml_entries())
def test_every_yaml_entry_builds_and_trains(tmp_path: Path, algo: str, env_id: str) -> None:
    import rl_zoo3.utils

    install()
    params = [*TINY]
    if algo in ("sac", "dqn", "ddqn"):
        params = ["n_envs:1", "learning_starts:10", "batch_size:8", "buffer_size:1000"]
    if algo == "erppo":
        params.append(TINY_DSA)
    run = train_in_process(tmp_path, algo, env_id, *params)
    model_path = run / f"{env_id}.zip"
    assert model_path.is_file()
    model = rl_zoo3.utils.ALGOS[algo].load(model_path, device="cpu")
    assert model.num_timesteps > 0
    if algo == "erppo":
        assert (run / "dsa_learner.pt").is_file()
        assert "ambiguity" in model.observation_space.spaces
    if algo == "mappo":
        assert model.er_coef == 0.0 and model.value_loss == "huber" and model.policy.normalize_value


def test_schedules_reach_erppo(tmp_path: Path) -> None:
    run = train_in_process(tmp_path, "erppo", "MaritimeSearch-v0", *TINY, TINY_DSA, "er_coef:'lin_0.5'",
                           "ambiguity_threshold:'lin_0.8'")
    model = ERPPO.load(run / "MaritimeSearch-v0.zip", device="cpu")
    assert model.er_coef_schedule(1.0) == pytest.approx(0.5)
    assert model.er_coef_schedule(0.5) == pytest.approx(0.25)
    assert model.ambiguity_threshold_schedule(0.5) == pytest.approx(0.4)


def test_mappo_refuses_a_term(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"--algo mappo is ERPPO with the entropy term off, but er_coef='lin_0.5'"):
        train_in_process(tmp_path, "mappo", "MaritimeSearch-v0", *TINY, "er_coef:'lin_0.5'")


def test_save_and_eval_frequencies_count_env_steps(tmp_path: Path) -> None:
    from sb3_erppo.zoo.train import main

    main(["--algo", "mappo", "--env", "MaritimeSearch-v0", "-n", "320", "--seed", "0", "-f", str(tmp_path),
          "--save-freq", "160", "--eval-freq", "160", "--eval-episodes", "5", "--verbose", "0", "-params", *TINY])
    run = sorted((tmp_path / "mappo").glob("MaritimeSearch-v0_*"))[-1]
    checkpoints = sorted(p.name for p in run.glob("rl_model_*_steps.zip"))
    # 5 sub-envs step together: a checkpoint every 160 env steps = every 32 VecEnv steps
    assert checkpoints == ["rl_model_160_steps.zip", "rl_model_320_steps.zip"]
    import numpy as np

    evaluations = np.load(run / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [160, 320]


def test_train_enjoy_plot_end_to_end(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    train = run_cli("-m", "sb3_erppo.train", "--algo", "erppo", "--env", "MaritimeSearchDiscrete-v0", "-n", "400",
                    "--seed", "1", "-f", str(logs), "--eval-freq", "-1", "--env-kwargs", "max_steps:20",
                    "-params", *TINY, TINY_DSA)
    assert train.returncode == 0, train.stderr[-3000:]
    video = tmp_path / "episode.gif"
    enjoy = run_cli("-m", "sb3_erppo.enjoy", "--algo", "erppo", "--env", "MaritimeSearchDiscrete-v0", "-f", str(logs),
                    "--n-episodes", "1", "--video", str(video), "--baselines")
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    assert "confirmed" in enjoy.stdout and "random" in enjoy.stdout
    assert video.stat().st_size > 10_000
    curves = tmp_path / "curves.png"
    plot = run_cli("-m", "sb3_erppo.plot", str(logs / "erppo"), "-o", str(curves))
    assert plot.returncode == 0, plot.stderr[-3000:]
    assert curves.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_enjoy_takes_rl_zoo3_flags(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    train = run_cli("-m", "sb3_erppo.train", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-n", "160", "--seed", "2",
                    "-f", str(logs), "--eval-freq", "-1", "--save-freq", "80", "--env-kwargs", "max_steps:20",
                    "-params", *TINY, TINY_DSA)
    assert train.returncode == 0, train.stderr[-3000:]
    video = tmp_path / "never.gif"
    # -n counts steps of one ocean and rounds up to whole episodes (max_steps 20: 30 steps -> 2 episodes)
    enjoy = run_cli("-m", "sb3_erppo.enjoy", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-f", str(logs),
                    "--exp-id", "1", "-n", "30", "--load-checkpoint", "80", "--deterministic", "--no-render",
                    "--video", str(video))
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    row = next(line for line in enjoy.stdout.splitlines() if line.startswith("erppo"))
    assert float(row.split()[1]) == 2.0  # the "episodes" column
    assert not video.exists()
    last = run_cli("-m", "sb3_erppo.enjoy", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-f", str(logs),
                   "--load-last-checkpoint", "--n-episodes", "1")
    assert last.returncode == 0, last.stderr[-3000:]
    missing = run_cli("-m", "sb3_erppo.enjoy", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-f", str(logs),
                      "--load-checkpoint", "999")
    assert missing.returncode == 2 and "no checkpoint at 999 steps" in missing.stderr and "[80, 160]" in missing.stderr
    both = run_cli("-m", "sb3_erppo.enjoy", "-f", str(logs), "--deterministic", "--stochastic")
    assert both.returncode == 2 and "not allowed with argument" in both.stderr


def test_demo_shows_progress(tmp_path: Path) -> None:
    demo = run_cli("-m", "sb3_erppo.demo", "-o", str(tmp_path / "demo"), "--timesteps", "1600", "--survey-samples", "400",
                   "--n-envs", "1", "--eval-episodes", "1")
    assert demo.returncode == 0, demo.stderr[-3000:]
    output = demo.stdout + demo.stderr
    # the training's progress bar (sar): 10 rollouts of 5 sub-envs x 32 steps, one episode (300 steps) finished
    assert "100%" in output and "1,600/1,600" in output
    assert "DSA fit" in output and "DSA survey" in output  # the survey's and the fit's
    table = (tmp_path / "demo" / "objects_found.md").read_text()
    assert "`sar` preset" in table and all(name in table for name in ("parallel sweep", "datum rule", "greedy", "oracle"))


def test_console_script_dispatches() -> None:
    result = run_cli("-m", "sb3_erppo.cli", "nonsense")
    assert result.returncode == 2 and "unknown command 'nonsense'" in result.stderr
    help_text = run_cli("-m", "sb3_erppo.cli", "--help")
    assert help_text.returncode == 0 and "fit-dsa" in help_text.stdout


# --- bad input ------------------------------------------------------------------------------------------------


def test_unknown_hyperparameter_names_file_and_key() -> None:
    with pytest.raises(ValueError, match=r"erppo.yml \[MaritimeSearch-v0\]: unknown hyperparameter 'er_coeff'.*allowed"):
        validate_hyperparameters(ERPPO, {"er_coeff": 1.0}, "erppo.yml [MaritimeSearch-v0]")
    with pytest.raises(ValueError, match=r"'n_steps'='many' has the wrong type; it must be an integer"):
        validate_hyperparameters(ERPPO, {"n_steps": "many"}, "f.yml")
    with pytest.raises(ValueError, match=r"'learning_rate'='fast'.*a number \(or a 'lin_<number>' schedule\)"):
        validate_hyperparameters(ERPPO, {"learning_rate": "fast"}, "f.yml")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['surveys'\] in 'dsa'"):
        validate_hyperparameters(ERPPO, {"dsa": {"surveys": 3}}, "f.yml")
    validate_hyperparameters(ERPPO, {"learning_rate": "lin_5e-4", "er_coef": "lin_1.0", "n_steps": 16}, "f.yml")


def test_bad_yaml_fails_before_training(tmp_path: Path) -> None:
    config = tmp_path / "bad.yml"
    config.write_text("MaritimeSearch-v0:\n  n_timesteps: 100\n  policy: MultiInputPolicy\n  clip_rnage: 0.2\n")
    result = run_cli("-m", "sb3_erppo.train", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-conf", str(config),
                     "-f", str(tmp_path / "logs"))
    assert result.returncode != 0
    assert "bad.yml [MaritimeSearch-v0]: unknown hyperparameter 'clip_rnage'" in result.stderr
    assert not (tmp_path / "logs" / "erppo").exists() or not any((tmp_path / "logs" / "erppo").rglob("*.zip"))


def test_unknown_env_id_fails() -> None:
    result = run_cli("-m", "sb3_erppo.train", "--algo", "erppo", "--env", "MaritimeSearh-v0", "-n", "10")
    assert result.returncode != 0 and "MaritimeSearh-v0 not found in gym registry" in result.stderr
    assert "MaritimeSearch-v0" in result.stderr  # the closest match is suggested


def test_enjoy_missing_or_corrupt_model(tmp_path: Path) -> None:
    missing = run_cli("-m", "sb3_erppo.enjoy", "--model", str(tmp_path / "nope.zip"))
    assert missing.returncode == 2 and str(tmp_path / "nope.zip") in missing.stderr
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"not a zip at all")
    result = run_cli("-m", "sb3_erppo.enjoy", "--model", str(corrupt))
    assert result.returncode == 2 and f"cannot load model {corrupt}" in result.stderr


def test_optimize_samplers_are_registered() -> None:
    import optuna
    from rl_zoo3 import hyperparams_opt

    from sb3_erppo.zoo.exp_manager import sample_erppo_params

    install()
    assert {"erppo", "mappo", "ddqn"} <= set(hyperparams_opt.HYPERPARAMS_SAMPLER)
    fixed = {"batch_size_pow": 12, "n_steps_pow": 5, "one_minus_gamma": 0.01, "one_minus_gae_lambda": 0.05,
             "learning_rate": 3e-4, "ent_coef": 1e-3, "clip_range": 0.2, "n_epochs": 2, "max_grad_norm": 0.5,
             "net_arch": "small", "activation_fn": "tanh", "er_coef": 0.5, "ambiguity_threshold": 0.4,
             "er_gating": "sample"}
    params = sample_erppo_params(optuna.trial.FixedTrial(fixed), 3, 1, {})
    assert (params["er_coef"], params["ambiguity_threshold"], params["er_gating"]) == (0.5, 0.4, "sample")
    assert (params["n_steps"], params["batch_size"], params["n_epochs"]) == (32, 4096, 2)
    validate_hyperparameters(ERPPO, params, "sampled")
    # the search space is the fast YAMLs' knobs: short rollouts, few epochs (erppo and mappo)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for sampler in (hyperparams_opt.HYPERPARAMS_SAMPLER["erppo"], hyperparams_opt.HYPERPARAMS_SAMPLER["mappo"]):
        for _ in range(20):
            params = sampler(study.ask(), 3, 256, {})
            assert 16 <= params["n_steps"] <= 128 and 256 <= params["batch_size"] <= 8192
            assert 1 <= params["n_epochs"] <= 5


@pytest.mark.slow
def test_optimize_runs_a_trial(tmp_path: Path) -> None:
    result = run_cli("-m", "sb3_erppo.train", "--algo", "erppo", "--env", "MaritimeSearch-v0", "-n", "400", "-optimize",
                     "--n-trials", "1", "--n-jobs", "1", "--n-evaluations", "1", "--eval-episodes", "5", "-f",
                     str(tmp_path), "--env-kwargs", "max_steps:20", "-params", "n_envs:1",
                     "dsa:dict(survey_samples=300,fit_epochs=1)", timeout=3000)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Number of finished trials: 1" in result.stdout


def test_erppo_on_a_zoo_env_uses_the_zoo_ppo_settings(tmp_path: Path) -> None:
    from sb3_erppo.zoo.exp_manager import default_config

    assert default_config("erppo", "MaritimeSearch-v0").endswith("sb3_erppo/hyperparams/erppo.yml")
    assert default_config("erppo", "CartPole-v1").endswith("rl_zoo3/hyperparams/ppo.yml")
    assert default_config("ddqn", "CartPole-v1").endswith("rl_zoo3/hyperparams/dqn.yml")
    run = train_in_process(tmp_path, "erppo", "CartPole-v1", "n_envs:2", "n_steps:16", "batch_size:32", n=64)
    model = ERPPO.load(run / "CartPole-v1.zip", device="cpu")
    assert model.num_timesteps >= 64 and model.er_coef == 1.0


def test_mappo_on_a_zoo_env_has_the_term_off(tmp_path: Path) -> None:
    # rl_zoo3's ppo.yml has no er_coef: ERPPO's default of 1.0 must not make "MAPPO" run with the term on
    run = train_in_process(tmp_path, "mappo", "CartPole-v1", "n_envs:2", "n_steps:16", "batch_size:32", n=64)
    model = ERPPO.load(run / "CartPole-v1.zip", device="cpu")
    assert model.er_coef == 0.0
