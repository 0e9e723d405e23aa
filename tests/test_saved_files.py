"""Files saved by sb3-erppo 0.1.0, before the 0.2 layout moved its classes, still load and predict the same.

``tests/data/legacy_0.x`` was written by ``tests/data/make_legacy_artifacts.py`` at 0.1.0; SB3's zip pickles the
policy and rollout buffer classes by their 0.1 paths (``sb3_erppo.policies``, ``sb3_erppo.buffers``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_erppo import ERPPO, DSACallback, DSALearner
from sb3_erppo.common.checkpoints import read_manifest
from sb3_erppo.dsa import DetectionDataset
from sb3_erppo.erppo import CentralizedCriticPolicy, ERDictRolloutBuffer

LEGACY = Path(__file__).resolve().parent / "data" / "legacy_0.x"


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
