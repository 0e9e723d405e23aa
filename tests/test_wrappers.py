"""AmbiguityObservation on a tiny fake multi-UAV env that emits the simulator's info keys (and on the real
simulator's VecEnv when maritime_env provides make_vec_env)."""

from typing import ClassVar

import gymnasium as gym
import numpy as np

import maritime_env
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_erppo.dsa import DetectionDataset, DSALearner
from sb3_erppo.dsa.wrappers import AMBIGUITY_KEY, AmbiguityObservation, neighbourhood_offsets

AREA = 500.0
MAX_ALT = 500.0


class FakeUAVEnv(gym.Env):
    """One UAV over a 500 m square with one person at a fixed spot: its locational probability falls with
    altitude and fog, so the labels carry signal. Emits the simulator's info keys."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, max_steps: int = 12, k: int = 4):
        self.observation_space = spaces.Dict(
            {
                "obs": spaces.Box(-np.inf, np.inf, (5,), np.float32),
                "state": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.max_steps = max_steps
        self.k = k
        self.object = np.array([250.0, 250.0])
        self.config = maritime_env.make_config("paper")  # the camera and confirm threshold the DSA pieces read

    def _info(self):
        d = np.hypot(*(self.pose[:2] - self.object))
        footprint = 0.6 * self.pose[2]
        seen = d < footprint
        p = float(np.clip(1.2 - self.pose[2] / 400 - 2.5 * self.weather["fog"], 0.02, 0.98)) if seen else 0.0
        detections = np.zeros((self.k, 7), np.float32)
        detections[:, 6] = -1
        if seen:
            detections[0] = [0, p, 128, 72, 4, 4, 0]
        if self.np_random.random() < 0.2:
            detections[1] = [0, self.np_random.uniform(0.1, 0.4), 30, 30, 3, 3, -1]
        return {
            "pose": self.pose.copy(),
            "step": self.t,
            "weather": dict(self.weather),
            "locational_probabilities": np.array([p], np.float32),
            "detections": detections,
            "n_false_positives": int(detections[1, 1] > 0),
            "sun_elevation": 45.0,
            "datum": np.array([25.0, 25.0]),
        }

    def _obs(self):
        return {
            "obs": np.concatenate([self.pose / AREA, [self.t / self.max_steps, self.weather["fog"]]]).astype(np.float32),
            "state": (self.pose / AREA).astype(np.float32),
        }

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.pose = np.array(
            [self.np_random.uniform(150, 350), self.np_random.uniform(150, 350), self.np_random.uniform(20, 480)]
        )
        self.weather = {
            "fog": float(self.np_random.uniform(0, 0.3)),
            "rain": float(self.np_random.uniform(0, 1)),
            "wave_length": float(self.np_random.uniform(521, 6000)),
            "wave_amplitude": float(self.np_random.uniform(4, 80)),
        }
        return self._obs(), self._info()

    def step(self, action):
        self.t += 1
        self.pose = np.clip(self.pose + 25.0 * np.asarray(action, dtype=np.float64), [0, 0, 10], [AREA, AREA, MAX_ALT])
        info = self._info()
        reward = float(info["locational_probabilities"][0])
        return self._obs(), reward, False, self.t >= self.max_steps, info


def make_fake_vec_env(n_envs: int = 3, seed: int = 0, max_steps: int = 12) -> DummyVecEnv:
    venv = DummyVecEnv([lambda: FakeUAVEnv(max_steps=max_steps) for _ in range(n_envs)])
    venv.seed(seed)
    return venv


def fitted_learner(n: int = 3000, seed: int = 0) -> DSALearner:
    rng = np.random.default_rng(seed)
    f = np.column_stack(
        [rng.uniform(0, AREA, n), rng.uniform(0, AREA, n), rng.uniform(0, MAX_ALT, n), rng.integers(0, 12, n),
         rng.uniform(0, 1, n), rng.uniform(0, 0.3, n), rng.uniform(521, 6000, n), rng.uniform(4, 80, n)]
    )
    labels = (f[:, 2] > 250).astype(np.int8)
    ds = DetectionDataset(f, np.zeros((n, 1)), labels, {"sigma": 0.5, "area_size": AREA, "max_altitude": MAX_ALT})
    learner = DSALearner(hidden_sizes=(16,))
    learner.fit(ds, epochs=3, val_fraction=0.0, lr=1e-2)
    return learner


@pytest.fixture(scope="module")
def learner():
    return fitted_learner()


def test_space_and_reset(learner):
    venv = AmbiguityObservation(make_fake_vec_env(), learner, neighbourhood=10.0)
    space = venv.observation_space[AMBIGUITY_KEY]
    # -1 (UNKNOWN_AMBIGUITY) marks an unknown M̂, which ERPPO masks out of its term
    assert space.shape == (7,) and space.dtype == np.float32 and space.low.min() == -1 and space.high.max() == 1
    obs = venv.reset()
    assert set(obs) == {"obs", "state", AMBIGUITY_KEY}
    assert obs[AMBIGUITY_KEY].shape == (3, 7)
    for i in range(3):
        assert venv.observation_space.contains({k: v[i] for k, v in obs.items()})
    # element 0 is M̂ at the pose from reset_infos
    poses = np.array([info["pose"] for info in venv.reset_infos])
    infos = venv.reset_infos
    feats = np.array(
        [[*info["pose"], info["step"], *(info["weather"][k] for k in ("rain", "fog", "wave_length", "wave_amplitude"))]
         for info in infos]
    )
    np.testing.assert_allclose(obs[AMBIGUITY_KEY][:, 0], learner.predict(feats), atol=1e-6)
    assert poses.shape == (3, 3)


def test_steps_stay_in_space_and_terminal_observation(learner):
    venv = AmbiguityObservation(make_fake_vec_env(max_steps=5), learner, neighbourhood=30.0)
    venv.reset()
    saw_terminal = False
    rng = np.random.default_rng(0)
    for _ in range(12):
        obs, _rewards, dones, infos = venv.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
        for i in range(3):
            assert venv.observation_space.contains({k: v[i] for k, v in obs.items()})
            if dones[i]:
                saw_terminal = True
                term = infos[i]["terminal_observation"]
                assert AMBIGUITY_KEY in term and venv.observation_space.contains(term)
                # the new first observation is predicted at the reset pose, the terminal one at the last pose
                f0 = venv.reset_infos[i]
                assert f0["step"] == 0
                feat = [*f0["pose"], 0, *(f0["weather"][k] for k in ("rain", "fog", "wave_length", "wave_amplitude"))]
                assert obs[AMBIGUITY_KEY][i, 0] == pytest.approx(float(learner.predict(np.array(feat))[0]), abs=1e-6)
    assert saw_terminal


def test_unfitted_learner_gives_default():
    venv = AmbiguityObservation(make_fake_vec_env(2), DSALearner(), neighbourhood=0.0, default_value=0.0)
    obs = venv.reset()
    assert obs[AMBIGUITY_KEY].shape == (2, 1) and np.all(obs[AMBIGUITY_KEY] == 0.0)


def test_neighbour_positions_are_clipped(learner):
    venv = AmbiguityObservation(make_fake_vec_env(1), learner, offsets=[[0, 0, 0], [0, 0, 10_000], [0, 0, 400]])
    venv.reset()
    info = dict(venv.reset_infos[0])
    values = venv.ambiguity_from_infos([info])
    top = dict(info)
    top["pose"] = np.array([info["pose"][0], info["pose"][1], MAX_ALT])
    assert values[0, 1] == pytest.approx(venv.ambiguity_from_infos([top])[0, 0], abs=1e-6)


def test_bad_construction(learner):
    box_venv = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    with pytest.raises(ValueError, match="Dict"):
        AmbiguityObservation(box_venv, learner)
    with pytest.raises(ValueError, match="neighbourhood"):
        AmbiguityObservation(make_fake_vec_env(1), learner, neighbourhood=-1)
    with pytest.raises(ValueError, match="offsets"):
        AmbiguityObservation(make_fake_vec_env(1), learner, offsets=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="learner"):
        AmbiguityObservation(make_fake_vec_env(1), "not a learner")
    with pytest.raises(ValueError, match="already"):
        AmbiguityObservation(AmbiguityObservation(make_fake_vec_env(1), learner), learner)


def test_neighbourhood_offsets():
    assert neighbourhood_offsets(0).shape == (1, 3)
    off = neighbourhood_offsets(5)
    assert off.shape == (7, 3) and np.all(off[0] == 0) and np.abs(off).max() == 5


@pytest.mark.parametrize("backend", ["batched", "supersuit"])
def test_on_the_simulator_vec_env(backend):
    maritime_env = pytest.importorskip("maritime_env")
    from sb3_erppo.dsa import survey

    data = survey(2000, preset="easy", seed=0, n_envs=8)
    learner = DSALearner(hidden_sizes=(16,))
    learner.fit(data, epochs=2, val_fraction=0.0)
    venv = AmbiguityObservation(maritime_env.make_vec_env(2, seed=0, backend=backend, preset="easy", max_steps=4), learner)
    obs = venv.reset()
    n = venv.num_envs
    assert n == 2 * 3 and obs[AMBIGUITY_KEY].shape == (n, 7)
    rng = np.random.default_rng(0)
    saw_terminal = False
    for _ in range(6):
        actions = rng.uniform(-1, 1, (n, *venv.action_space.shape)).astype(np.float32)
        obs, _, dones, infos = venv.step(actions)
        for i in range(n):
            assert venv.observation_space.contains({k: v[i] for k, v in obs.items()})
            if dones[i]:
                saw_terminal = True
                assert venv.observation_space.contains(infos[i]["terminal_observation"])
                assert venv.reset_infos[i]["step"] == 0
    assert saw_terminal
    venv.close()


@pytest.mark.parametrize("stack", ["monitor", "monitor+normalize"])
def test_each_episodes_first_mhat_anywhere_in_the_stack(learner, stack):
    """SB3's wrappers keep empty reset_infos of their own: above them the wrapper must still see each episode's own
    first pose (from the simulator underneath), not a stale one or the default."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    def build(on_top: bool):
        base = maritime_env.make_vec_env(1, seed=5, preset="easy", n_uavs=2, max_steps=4)
        if not on_top:
            return AmbiguityObservation(base, learner), base
        inner = VecMonitor(base)
        if stack == "monitor+normalize":
            inner = VecNormalize(inner, norm_obs_keys=["obs", "state"])
        return AmbiguityObservation(inner, learner), base

    below, _ = build(False)
    above, base = build(True)
    actions = np.zeros((below.num_envs, *below.action_space.shape), dtype=np.float32)
    first_below, first_above = below.reset()[AMBIGUITY_KEY], above.reset()[AMBIGUITY_KEY]
    np.testing.assert_allclose(first_above, first_below)
    assert np.all(first_above >= 0)  # a real M̂, not the unknown marker
    for _ in range(4):  # the episode ends at step 4: the returned observation is the next episode's first
        obs_below, *_ = below.step(actions)
        obs_above, _, dones, _ = above.step(actions)
    assert dones.all()
    np.testing.assert_allclose(obs_above[AMBIGUITY_KEY], obs_below[AMBIGUITY_KEY])
    np.testing.assert_allclose(obs_above[AMBIGUITY_KEY], above.ambiguity_from_infos(base.reset_infos))
    # and those infos are the new episode's: their poses are where the simulator's UAVs start it
    if hasattr(base, "core"):
        np.testing.assert_allclose([info["pose"] for info in base.reset_infos], base.core.uav_positions.reshape(-1, 3))
    assert all(info["step"] == 0 for info in base.reset_infos)


def test_a_learner_whose_schema_the_env_cannot_feed_raises():
    """A learner that reads the sun on an env whose infos do not report it: a clear error, not a silent M̂."""
    from sb3_erppo.dsa import survey

    learner = DSALearner(hidden_sizes=(4,))
    learner.fit(survey(300, preset="easy", seed=0), epochs=1)
    assert "sun_elevation" in learner.feature_names
    venv = AmbiguityObservation(make_fake_vec_env(1), learner)
    info = dict(venv.venv.envs[0].reset()[1])
    info.pop("sun_elevation")
    with pytest.raises(ValueError, match="feature schema does not match this env"):
        venv.ambiguity_from_infos([info])
    info = dict(venv.venv.envs[0].reset()[1])
    info.pop("datum")
    with pytest.raises(ValueError, match="lack 'datum'"):
        venv.ambiguity_from_infos([info])
    with pytest.raises(ValueError, match=r"unknown DSA feature\(s\) \['altitude'\]"):
        from sb3_erppo.dsa.features import check_feature_names

        check_feature_names(["x", "altitude"])
