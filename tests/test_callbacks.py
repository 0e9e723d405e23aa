import os

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure

from sb3_erppo.dsa.callbacks import BUFFER_FILE, LEARNER_FILE, DSACallback, RecordBuffer
from sb3_erppo.dsa import FEATURE_NAMES, DSALearner
from sb3_erppo.erppo.erppo import UNKNOWN_AMBIGUITY
from sb3_erppo.dsa.wrappers import AMBIGUITY_KEY, AmbiguityObservation
from tests.test_wrappers import fitted_learner, make_fake_vec_env


def make_model(learner, seed=0, tmp_path=None):
    venv = AmbiguityObservation(make_fake_vec_env(3, seed=seed, max_steps=10), learner, neighbourhood=10.0)
    model = PPO("MultiInputPolicy", venv, n_steps=16, batch_size=48, n_epochs=1, seed=seed, device="cpu",
                policy_kwargs={"net_arch": [16]})
    if tmp_path is not None:
        model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    return model


def test_ring_buffer_wraps_and_keeps_newest():
    buf = RecordBuffer(5)
    for start in range(0, 12, 3):
        f = np.full((3, 8), 0.0, np.float32)
        f[:, 0] = np.arange(start, start + 3)
        buf.add(f, np.zeros((3, 2), np.float32), np.ones(3, np.int8))
    assert len(buf) == 5 and buf.total_added == 12
    ds = buf.to_dataset()
    np.testing.assert_array_equal(ds.features[:, 0], [7, 8, 9, 10, 11])  # oldest first
    big = np.zeros((9, 8), np.float32)
    big[:, 0] = np.arange(100, 109)
    buf.add(big, np.zeros((9, 3), np.float32), np.zeros(9, np.int8))  # wider K, more than capacity
    np.testing.assert_array_equal(buf.to_dataset().features[:, 0], [104, 105, 106, 107, 108])
    assert buf.confidences.shape[1] == 3
    with pytest.raises(ValueError, match="buffer_size"):
        RecordBuffer(0)


def test_ring_buffer_keeps_its_ambiguous_fraction_as_records_come_and_go():
    buf = RecordBuffer(7)
    assert np.isnan(buf.ambiguous_fraction)
    rng = np.random.default_rng(0)
    for n in (3, 5, 2, 9, 4, 1, 6):
        buf.add(np.zeros((n, 8), np.float32), np.zeros((n, 2), np.float32), rng.integers(0, 2, n).astype(np.int8))
        assert buf.ambiguous_fraction == pytest.approx(buf.to_dataset().labels.mean())


def test_callback_retrains_learner_during_learn(tmp_path):
    learner = fitted_learner(n=500)
    before = learner.parameters_vector().copy()
    model = make_model(learner, tmp_path=tmp_path)
    callback = DSACallback(learner, retrain_freq=48, min_records=30, epochs=1, batch_size=64)
    model.learn(96, callback=callback)
    assert callback.n_retrains >= 1
    assert not np.array_equal(before, learner.parameters_vector())
    # 3 sub-envs x 32 steps: one record per UAV frame with a detection (the others are not in flight-knowable)
    assert 0 < len(callback.buffer) < 96
    log = (tmp_path / "log" / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("dsa/loss", "dsa/val_auc", "dsa/records"):
        assert key in log
    # the wrapper's observations come from the same (retrained) learner object
    assert model.get_env().learner is learner


def test_callback_fits_unfitted_learner_and_obs_change():
    learner = DSALearner(hidden_sizes=(8,))
    model = make_model(learner)
    obs_before = model.get_env().reset()[AMBIGUITY_KEY].copy()
    assert np.all(obs_before == UNKNOWN_AMBIGUITY)  # not fitted: unknown, masked by ERPPO
    callback = DSACallback(learner, retrain_freq=48, min_records=30, epochs=1,
                           metadata={"area_size": 500.0, "max_altitude": 500.0})
    model.learn(48, callback=callback)
    assert learner.is_fitted and learner.metadata["area_size"] == 500.0
    after = model.get_env().reset()[AMBIGUITY_KEY]
    assert np.all((after >= 0) & (after <= 1))


def test_callback_save_and_resume(tmp_path):
    folder = tmp_path / "run"
    learner = fitted_learner(n=500)
    model = make_model(learner)
    callback = DSACallback(learner, retrain_freq=48, min_records=30, epochs=1, save_path=folder, save_freq=16,
                           save_with_steps=True)
    checkpoint = CheckpointCallback(save_freq=16, save_path=str(folder))
    model.learn(96, callback=CallbackList([checkpoint, callback]))
    recorded = len(callback.buffer)
    files = set(os.listdir(folder))
    assert {LEARNER_FILE, BUFFER_FILE, "rl_model_96_steps.zip", "dsa_learner_96_steps.pt"} <= files
    assert not [f for f in files if f.endswith(".tmp")]

    # resume into a fresh learner object held by a fresh wrapper (what a restarted process does)
    new_learner = DSALearner(hidden_sizes=(16,))
    resumed = DSACallback.resume(folder, learner=new_learner, retrain_freq=48, min_records=30, epochs=1)
    assert resumed.learner is new_learner and new_learner.is_fitted
    np.testing.assert_array_equal(new_learner.parameters_vector(), learner.parameters_vector())
    np.testing.assert_array_equal(resumed.buffer.to_dataset().features, callback.buffer.to_dataset().features)
    assert resumed.n_retrains == callback.n_retrains and resumed.last_retrain_timestep == callback.last_retrain_timestep
    venv = AmbiguityObservation(make_fake_vec_env(3, seed=1, max_steps=10), new_learner)
    model2 = PPO.load(folder / "rl_model_96_steps.zip", env=venv, device="cpu")
    assert model2.num_timesteps == 96
    before = new_learner.parameters_vector().copy()
    model2.learn(48, callback=resumed, reset_num_timesteps=False)
    assert model2.num_timesteps == 144
    assert resumed.n_retrains == callback.n_retrains + 1
    assert not np.array_equal(before, new_learner.parameters_vector())
    assert len(resumed.buffer) > recorded
    # a step-stamped learner matches the checkpoint of the same step
    at96 = DSACallback.resume(folder, steps=96)
    np.testing.assert_array_equal(at96.learner.parameters_vector(), before)


def test_callback_bad_arguments():
    learner = DSALearner()
    with pytest.raises(ValueError, match="learner"):
        DSACallback("nope")
    with pytest.raises(ValueError, match="retrain_freq"):
        DSACallback(learner, retrain_freq=0)
    with pytest.raises(ValueError, match="sigma"):
        DSACallback(learner, sigma=2.0)
    with pytest.raises(ValueError, match="save_freq"):
        DSACallback(learner, save_freq=0)
    with pytest.raises(FileNotFoundError):
        DSACallback.resume("/nonexistent/folder")


def test_callback_on_the_simulator():
    maritime_env = pytest.importorskip("maritime_env")
    learner = DSALearner(hidden_sizes=(16,))
    # a small area, so that the random UAVs see the objects within the few steps
    venv = AmbiguityObservation(maritime_env.make_vec_env(2, seed=0, backend="batched", preset="easy", area_size=150.0,
                                                          person_spread=50.0), learner)
    model = PPO("MultiInputPolicy", venv, n_steps=8, batch_size=48, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    callback = DSACallback(learner, retrain_freq=48, min_records=5, epochs=1,
                           metadata={"area_size": 150.0, "max_altitude": 120.0})
    model.learn(96, callback=callback)
    assert learner.is_fitted and callback.n_retrains >= 1 and 0 < len(callback.buffer) <= 96
    assert callback.buffer.confidences.shape[1] == 8  # the detection slots alone: no true object's probability
    assert learner.feature_names == FEATURE_NAMES


def test_online_records_use_only_what_a_uav_knows_in_flight():
    """Scrambling the ground truth (true objects' probabilities, detections' object ids) changes no record."""
    maritime_env = pytest.importorskip("maritime_env")
    venv = maritime_env.make_vec_env(4, seed=3, backend="batched", preset="easy")
    venv.reset()
    infos = []
    for _ in range(30):
        _, _, _, step_infos = venv.step(np.stack([venv.action_space.sample() for _ in range(venv.num_envs)]))
        infos.extend(step_infos)
    callback = DSACallback(DSALearner(hidden_sizes=(4,)))
    callback.set_env_config(venv.unwrapped.config)
    callback.add_infos(infos)
    honest = callback.buffer.to_dataset()
    scrambled = []
    for info in infos:
        info = dict(info)
        info["locational_probabilities"] = np.random.default_rng(0).random(len(info["locational_probabilities"]))
        detections = info["detections"].copy()
        detections[:, 6] = 99
        info["detections"] = detections
        scrambled.append(info)
    other = DSACallback(DSALearner(hidden_sizes=(4,)))
    other.set_env_config(venv.unwrapped.config)
    other.add_infos(scrambled)
    np.testing.assert_array_equal(honest.features, other.buffer.to_dataset().features)
    np.testing.assert_array_equal(honest.labels, other.buffer.to_dataset().labels)
    # a frame is recorded when it has a detection, and is ambiguous when one stayed below the confirmation threshold
    seen = [info["detections"][:, 1] for info in infos if (info["detections"][:, 1] > 0).any()]
    threshold = venv.unwrapped.config.confirm_threshold
    expected = [int(((c > 0) & (c < threshold)).any()) for c in seen]
    assert len(honest) == len(seen) and honest.labels.tolist() == expected
