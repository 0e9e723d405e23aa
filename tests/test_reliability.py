"""Reliability: checkpoints survive SIGKILL, resume continues the run, bad files fail clearly, determinism across
back-ends, and simulator configs hold their contracts (property-based)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_erppo import ERPPO
from sb3_erppo.common.checkpoints import MANIFEST, AtomicCheckpointCallback, check_model_file, read_manifest
from tests.dict_envs import AmbiguityDictEnv

ROOT = Path(__file__).resolve().parent.parent
TRAIN_ARGS = [
    "--algo", "erppo", "--env", "MaritimeSearch-v0", "--seed", "4", "--eval-freq", "-1", "--save-freq", "80",
    "--verbose", "0", "--env-kwargs", "max_steps:20", "-params", "n_envs:1", "n_steps:16", "batch_size:40",
    "dsa:dict(survey_samples=400,fit_epochs=1,retrain_freq=160,min_records=20,buffer_size=2000)",
]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}


def _start_training(log_dir: Path, n_timesteps: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sb3_erppo.train", "-n", str(n_timesteps), "-f", str(log_dir), *TRAIN_ARGS],
                            cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_for_manifest(run_parent: Path, process: subprocess.Popen, timeout: float = 240.0) -> Path:
    deadline = time.time() + timeout
    while time.time() < deadline:
        manifests = list(run_parent.glob(f"*/{MANIFEST}"))
        if manifests:
            return manifests[0].parent
        if process.poll() is not None:
            raise AssertionError(f"training ended early: {process.stderr.read().decode()[-3000:]}")
        time.sleep(0.05)
    raise AssertionError("no checkpoint within the timeout")


def _assert_checkpoint_loads(run_dir: Path) -> int:
    from sb3_erppo.dsa import DetectionDataset, DSALearner

    manifest = read_manifest(run_dir)
    files = manifest["files"]
    model = ERPPO.load(run_dir / files["model"], device="cpu")
    assert model.num_timesteps == manifest["num_timesteps"]
    DSALearner.load(run_dir / files["dsa"] / "dsa_learner.pt")
    DetectionDataset.load(run_dir / files["dsa"] / "dsa_buffer.npz")
    json.loads((run_dir / files["config"]).read_text())
    return int(manifest["num_timesteps"])


@pytest.mark.parametrize("delay", [0.0, 0.7])
def test_sigkill_leaves_a_loadable_checkpoint_and_resume_finishes(tmp_path: Path, delay: float) -> None:
    process = _start_training(tmp_path, n_timesteps=100_000)
    try:
        run_dir = _wait_for_manifest(tmp_path / "erppo", process)
        time.sleep(delay)  # somewhere in the following updates and checkpoint writes
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    steps = _assert_checkpoint_loads(run_dir)
    assert steps >= 80 and steps % 80 == 0

    total = steps + 160
    resumed = subprocess.run([sys.executable, "-m", "sb3_erppo.train", "--resume", str(run_dir), "-n", str(total),
                              "--verbose", "0"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    model = ERPPO.load(run_dir / "MaritimeSearch-v0.zip", device="cpu")
    assert model.num_timesteps == total
    assert read_manifest(run_dir)["num_timesteps"] == total


def test_resume_continues_step_count_schedules_and_learner(tmp_path: Path) -> None:
    from sb3_erppo.dsa import DSALearner
    from sb3_erppo.zoo.plot import load_curve
    from sb3_erppo.zoo.resume import resume_training
    from sb3_erppo.zoo.train import main

    main(["-n", "400", "-f", str(tmp_path), *TRAIN_ARGS, "learning_rate:'lin_1e-3'"])
    run_dir = next((tmp_path / "erppo").glob("MaritimeSearch-v0_*"))
    first = ERPPO.load(run_dir / "rl_model_400_steps.zip", device="cpu")
    learner_at_checkpoint = DSALearner.load(run_dir / "dsa_400_steps" / "dsa_learner.pt")
    model = resume_training(run_dir, total_timesteps=800, verbose=0)
    assert model.num_timesteps == 800 and model._n_updates > first._n_updates
    assert (model.n_steps, model.batch_size, model.er_coef, model.ambiguity_threshold) == (
        first.n_steps, first.batch_size, first.er_coef, first.ambiguity_threshold)
    # the linear schedule went on from where it stopped: progress 0.5 at the checkpoint, 0 at the end
    assert model._current_progress_remaining == pytest.approx(1 - (800 - 16 * 5) / 800, abs=0.11)
    assert model.lr_schedule(0.5) == pytest.approx(first.lr_schedule(0.5))
    from sb3_erppo.dsa.wrappers import AmbiguityObservation

    env = model.get_env()
    while not isinstance(env, AmbiguityObservation):
        env = env.venv
    assert env.learner.n_fits > learner_at_checkpoint.n_fits  # the checkpoint's learner, retrained further
    steps, _ = load_curve(run_dir)
    assert np.all(np.diff(steps) > 0) and 400 < steps[-1] <= 800  # one joined curve


def test_failed_checkpoint_write_keeps_the_previous_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.env_util import make_vec_env

    model = ERPPO("MultiInputPolicy", make_vec_env(AmbiguityDictEnv, n_envs=1, seed=0), n_steps=16, batch_size=16, seed=0)
    callback = AtomicCheckpointCallback(save_freq=16, save_path=tmp_path, config={"run": "test"})
    model.learn(16, callback=callback)
    before = read_manifest(tmp_path)
    model_bytes = (tmp_path / before["files"]["model"]).read_bytes()
    original_save = BaseAlgorithm.save

    def failing_save(self, path, *args, **kwargs):  # writes half a file, then the process "dies"
        original_save(self, path, *args, **kwargs)
        path.truncate(100)
        raise OSError("disk full")

    monkeypatch.setattr(BaseAlgorithm, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        model.learn(16, callback=callback, reset_num_timesteps=False)
    monkeypatch.undo()
    assert read_manifest(tmp_path) == before
    assert (tmp_path / before["files"]["model"]).read_bytes() == model_bytes
    assert not list(tmp_path.glob(".*tmp")), "temporary files are cleaned up"
    # and a plain model.save never clobbers a good file either
    model.save(tmp_path / "good.zip")
    monkeypatch.setattr(BaseAlgorithm, "save", failing_save)
    with pytest.raises(OSError):
        model.save(tmp_path / "good.zip")
    check_model_file(tmp_path / "good.zip")


# --- bad files -------------------------------------------------------------------------------------------------


def test_corrupt_truncated_and_foreign_files_name_the_file(tmp_path: Path) -> None:
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(AmbiguityDictEnv, n_envs=1, seed=0)
    model = ERPPO("MultiInputPolicy", venv, n_steps=16, batch_size=16, seed=0)
    model.save(tmp_path / "model.zip")
    data = (tmp_path / "model.zip").read_bytes()
    (tmp_path / "truncated.zip").write_bytes(data[: len(data) // 2])
    truncated = r"truncated\.zip is (corrupt or truncated|truncated or not a Stable-Baselines3 model)"
    with pytest.raises(ValueError, match=truncated):
        ERPPO.load(tmp_path / "truncated.zip")
    (tmp_path / "noise.zip").write_bytes(os.urandom(2048))
    with pytest.raises(ValueError, match=r"noise.zip is corrupt or truncated"):
        ERPPO.load(tmp_path / "noise.zip")
    with zipfile.ZipFile(tmp_path / "foreign.zip", "w") as archive:
        archive.writestr("readme.txt", "not a model")
    with pytest.raises(ValueError, match=r"foreign.zip is truncated or not a Stable-Baselines3 model.*'data', 'policy.pth'"):
        ERPPO.load(tmp_path / "foreign.zip")
    with pytest.raises(FileNotFoundError, match=r"missing.zip does not exist"):
        ERPPO.load(tmp_path / "missing.zip")
    assert ERPPO.load(tmp_path / "model").num_timesteps == 0  # SB3's suffix rule still works


def test_corrupt_or_incompatible_manifest(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no checkpoint manifest"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match=re.escape(f"{MANIFEST} is corrupt")):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text(json.dumps({"version": 99, "files": {}}))
    with pytest.raises(ValueError, match=r"incompatible format \(version 99"):
        read_manifest(tmp_path)


def test_corrupt_learner_and_dataset_files_name_the_file(tmp_path: Path) -> None:
    from sb3_erppo.dsa import DetectionDataset, DSALearner

    (tmp_path / "learner.pt").write_bytes(b"garbage" * 10)
    with pytest.raises(ValueError, match=r"learner\.pt"):
        DSALearner.load(tmp_path / "learner.pt")
    (tmp_path / "data.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match=r"data\.npz"):
        DetectionDataset.load(tmp_path / "data.npz")


# --- determinism across back-ends --------------------------------------------------------------------------------


def _erppo_on(backend: str, num_cpus: int = 0) -> tuple[dict[str, th.Tensor], list[float]]:
    import maritime_env
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(maritime_env.make_vec_env(2, seed=11, backend=backend, num_cpus=num_cpus, max_steps=20))
    try:
        model = ERPPO("CentralizedCriticPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=11, device="cpu")
        model.learn(32 * 10 * 3)
        rewards = [info["r"] for info in model.ep_info_buffer]
    finally:
        venv.close()  # worker processes must not outlive the test
    return model.policy.state_dict(), rewards


@pytest.mark.parametrize("backend, num_cpus", [("supersuit", 0), ("supersuit", 2)])
def test_same_seed_same_learning_curve_on_every_backend(backend: str, num_cpus: int) -> None:
    reference_params, reference_curve = _erppo_on("batched")
    params, curve = _erppo_on(backend, num_cpus)
    assert curve == reference_curve and len(curve) > 0
    for key in reference_params:
        assert th.equal(params[key], reference_params[key]), key


def _obs_rms(path_or_env: Path | object) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    import pickle

    env = path_or_env
    if isinstance(path_or_env, Path):
        with open(path_or_env, "rb") as handle:
            env = pickle.load(handle)
    return {k: (rms.mean.copy(), rms.var.copy(), float(rms.count)) for k, rms in env.obs_rms.items()}


def _same(a: dict[str, tuple[np.ndarray, np.ndarray, float]], b: dict[str, tuple[np.ndarray, np.ndarray, float]]) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k][0], b[k][0]) and np.array_equal(a[k][1], b[k][1]) and a[k][2] == b[k][2] for k in a)


def test_normalized_runs_keep_the_statistics_of_what_they_load(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``enjoy --load-checkpoint N`` plays with the checkpoint's VecNormalize statistics, and ``--resume`` leaves
    the final statistics of the resumed training beside the final model."""
    from sb3_erppo.zoo import enjoy
    from sb3_erppo.zoo.resume import resume_training
    from sb3_erppo.zoo.train import main

    main(["-n", "160", "-f", str(tmp_path), *TRAIN_ARGS, "normalize:True"])
    run_dir = next((tmp_path / "erppo").glob("MaritimeSearch-v0_*"))
    final_stats = run_dir / "MaritimeSearch-v0" / "vecnormalize.pkl"
    at_80 = _obs_rms(run_dir / "rl_model_vecnormalize_80_steps.pkl")
    at_160 = _obs_rms(final_stats)
    assert not _same(at_80, at_160)

    played: list[dict] = []
    load_model = enjoy.load_model

    def recording_load_model(algo: str, model_path: Path, venv: object) -> object:
        played.append(_obs_rms(venv))
        assert not venv.training  # frozen for playing
        return load_model(algo, model_path, venv)

    monkeypatch.setattr(enjoy, "load_model", recording_load_model)
    common = ["--algo", "erppo", "--env", "MaritimeSearch-v0", "-f", str(tmp_path), "--n-episodes", "1"]
    enjoy.main([*common, "--load-checkpoint", "80"])
    enjoy.main(common)
    assert _same(played[0], at_80) and _same(played[1], at_160)

    model = resume_training(run_dir, total_timesteps=240, verbose=0)
    assert model.num_timesteps == 240
    resumed = _obs_rms(final_stats)
    assert _same(resumed, _obs_rms(model.get_vec_normalize_env()))
    assert _same(resumed, _obs_rms(run_dir / "rl_model_vecnormalize_240_steps.pkl")) and not _same(resumed, at_160)
