"""Files saved by sb3-erppo 0.1.0, before the 0.2 layout moved its classes, still load and predict the same.

``tests/data/legacy_0.x`` was written by ``tests/data/make_legacy_artifacts.py`` at 0.1.0; SB3's zip pickles the
policy and rollout buffer classes by their 0.1 paths (``sb3_erppo.policies``, ``sb3_erppo.buffers``).
``tests/data/legacy_0.x/zoo_run`` is a whole rl_zoo3 run folder trained by 0.1's ``python -m sb3_erppo.train`` (the
command is in that script's docstring): ``enjoy`` and ``--resume`` keep working on it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_erppo import ERPPO, DSACallback, DSALearner
from sb3_erppo.common.checkpoints import read_manifest
from sb3_erppo.dsa import DetectionDataset
from sb3_erppo.erppo import CentralizedCriticPolicy, ERDictRolloutBuffer

LEGACY = Path(__file__).resolve().parent / "data" / "legacy_0.x"
ROOT = Path(__file__).resolve().parents[1]
ZOO_RUN = LEGACY / "zoo_run"
RUN_DIR = ZOO_RUN / "erppo" / "MaritimeSearch-v0_1"
ENV_ID = "MaritimeSearch-v0"


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)


def _zoo_run_copy(tmp_path: Path) -> Path:
    """A writable copy of the committed 0.1 run folder (the commands write into it)."""
    copy = tmp_path / "zoo_run"
    shutil.copytree(ZOO_RUN, copy)
    return copy


@pytest.fixture(scope="module")
def expected() -> dict[str, np.ndarray]:
    with np.load(LEGACY / "expected.npz") as data:
        return dict(data)


def test_the_files_hold_the_old_class_paths() -> None:
    data = zipfile.ZipFile(LEGACY / "model.zip").read("data").decode()
    assert '"__module__": "sb3_erppo.policies"' in data and '"__module__": "sb3_erppo.buffers"' in data


def test_a_0_1_model_loads_and_predicts_the_same(expected: dict[str, np.ndarray]) -> None:
    model = ERPPO.load(LEGACY / "model.zip", device="cpu")
    assert type(model.policy) is CentralizedCriticPolicy and model.rollout_buffer_class is ERDictRolloutBuffer
    observations = {key[4:]: value for key, value in expected.items() if key.startswith("obs_")}
    actions, _ = model.predict(observations, deterministic=True)
    np.testing.assert_allclose(actions, expected["actions"], rtol=0, atol=1e-6)


def test_a_0_1_learner_loads_and_predicts_the_same(expected: dict[str, np.ndarray]) -> None:
    learner = DSALearner.load(LEGACY / "dsa_learner.pt")
    np.testing.assert_allclose(learner.predict(expected["dsa_features"]), expected["dsa_predictions"], rtol=0, atol=1e-6)


def test_a_0_1_checkpoint_loads_with_its_learner_and_buffer(expected: dict[str, np.ndarray]) -> None:
    folder = LEGACY / "checkpoint"
    manifest = read_manifest(folder)
    model = ERPPO.load(folder / manifest["files"]["model"], device="cpu")
    assert model.num_timesteps == manifest["num_timesteps"] == 32
    dsa_folder = folder / manifest["files"]["dsa"]
    callback = DSACallback.resume(dsa_folder)
    assert len(callback.buffer) == len(DetectionDataset.load(dsa_folder / "dsa_buffer.npz")) > 0
    np.testing.assert_allclose(callback.learner.predict(expected["dsa_features"]), expected["dsa_predictions"],
                               rtol=0, atol=1e-6)  # the learner was not retrained before the checkpoint
    observations = {key[4:]: value for key, value in expected.items() if key.startswith("obs_")}
    # the checkpoint was written during the rollout, before the update that model.zip holds
    actions, _ = model.predict(observations, deterministic=True)
    assert actions.shape == expected["actions"].shape and np.isfinite(actions).all()


def test_the_0_1_run_folder_is_a_0_1_run() -> None:
    """What the tests below rely on: the model observed M̂ in Box(0, 1) and its run config holds 0.1's DSA block."""
    import json

    from sb3_erppo.zoo.run import saved_observation_space

    space = saved_observation_space(RUN_DIR / f"{ENV_ID}.zip")
    assert float(space["ambiguity"].low.min()) == 0.0
    assert json.loads((RUN_DIR / "run_config.json").read_text())["dsa"]["default_value"] == 0.5
    assert "default_value" not in (RUN_DIR / ENV_ID / "config.yml").read_text()
    assert sum(p.stat().st_size for p in RUN_DIR.rglob("*") if p.is_file()) < 1_000_000


def test_a_0_1_run_keeps_its_unknown_ambiguity_value() -> None:
    """The env of a 0.1 run observes an unknown M̂ as 0.5 in Box(0, 1), as the model was trained; a run of today
    (or one that sets ``default_value``) keeps its own."""
    import dataclasses

    from sb3_erppo.dsa import AmbiguityObservation
    from sb3_erppo.erppo.erppo import UNKNOWN_AMBIGUITY
    from sb3_erppo.zoo.enjoy import build_env, load_run_config, run_spec
    from sb3_erppo.zoo.run import LEGACY_DEFAULT_AMBIGUITY

    config, args = load_run_config(RUN_DIR, ENV_ID)
    spec = run_spec("erppo", ENV_ID, config, args, seed=0)
    assert spec.dsa is not None and spec.dsa.default_value is None
    model = RUN_DIR / f"{ENV_ID}.zip"
    assert spec.for_saved_model(model).dsa.default_value == LEGACY_DEFAULT_AMBIGUITY == 0.5
    explicit = spec.replace(dsa=dataclasses.replace(spec.dsa, default_value=0.0))
    assert spec.for_saved_model(RUN_DIR / "missing.zip") == spec and explicit.for_saved_model(model) == explicit
    venv = build_env(ENV_ID, RUN_DIR, config, args, seed=0)
    wrapper = venv
    while not isinstance(wrapper, AmbiguityObservation):
        wrapper = wrapper.venv
    assert wrapper.default_value == 0.5 and float(venv.observation_space["ambiguity"].low.min()) == 0.0
    assert UNKNOWN_AMBIGUITY == -1  # what a run of today holds instead


def test_enjoy_plays_a_0_1_zoo_run(tmp_path: Path) -> None:
    folder = _zoo_run_copy(tmp_path)
    for extra in ([], ["--load-checkpoint", "80"], ["--load-last-checkpoint"]):
        enjoy = _cli("sb3_erppo.enjoy", "--algo", "erppo", "--env", ENV_ID, "-f", str(folder), "-n", "20", *extra)
        assert enjoy.returncode == 0, enjoy.stderr[-3000:]
        row = next(line for line in enjoy.stdout.splitlines() if line.startswith("erppo"))
        assert float(row.split()[1]) == 1.0 and float(row.split()[3]) == 20.0  # one episode (max_steps 20)


def test_resume_continues_a_0_1_zoo_run(tmp_path: Path) -> None:
    from sb3_erppo.zoo.run import saved_observation_space

    run_dir = _zoo_run_copy(tmp_path) / "erppo" / "MaritimeSearch-v0_1"
    resumed = _cli("sb3_erppo.train", "--resume", str(run_dir), "-n", "240", "--verbose", "0")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    manifest = read_manifest(run_dir)
    assert manifest["num_timesteps"] == 240 and manifest["files"]["dsa"] == "dsa_240_steps"
    model = ERPPO.load(run_dir / f"{ENV_ID}.zip", device="cpu")
    assert model.num_timesteps == 240
    assert float(saved_observation_space(run_dir / f"{ENV_ID}.zip")["ambiguity"].low.min()) == 0.0
    learner = DSALearner.load(run_dir / "dsa_learner.pt")
    assert learner.n_fits > DSALearner.load(RUN_DIR / "dsa_learner.pt").n_fits  # retrained at 240 steps
    # and the resumed run still plays
    enjoy = _cli("sb3_erppo.enjoy", "--algo", "erppo", "--env", ENV_ID, "-f", str(run_dir.parents[1]), "-n", "20")
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]


def test_a_0_2_0_learner_without_the_datum_column_still_feeds_the_wrapper() -> None:
    """0.2.0's default columns had no ``datum_distance``: such a learner computes its own 11 columns on today's env."""
    import maritime_env
    from sb3_erppo.dsa import AmbiguityObservation
    from sb3_erppo.dsa.features import FEATURE_NAMES_0_2

    learner = DSALearner.load(LEGACY / "dsa_learner_0.2.0.pt")
    assert learner.feature_names == FEATURE_NAMES_0_2
    venv = AmbiguityObservation(maritime_env.make_vec_env(n_envs=2, preset="easy", seed=0), learner)
    obs = venv.reset()
    assert np.isfinite(obs["ambiguity"]).all() and (obs["ambiguity"] >= 0).all()
    venv.close()
