"""The PettingZoo ParallelEnv / AEC env of maritime_env: API conformance, determinism, options, rewards, bad input."""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import maritime_env
from maritime_env import PRESETS, MaritimeSearchConfig
from maritime_env.config import V0_OVERRIDES

INFO_KEYS = {"detections", "pose", "weather", "step", "locational_probabilities", "n_false_positives", "sun_elevation",
             "datum"}
HAS_RENDERING = importlib.util.find_spec("cv2") is not None and importlib.util.find_spec("maritime_env.rendering")


def _random_actions(env, rng):
    if env.config.action_type == "continuous":
        return {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
    return {a: int(rng.integers(0, 7)) for a in env.agents}


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
def test_parallel_api(preset, action_type):
    env = maritime_env.parallel_env(preset, action_type=action_type)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # parallel_api_test passes options={"options": 1}: ignored with a warning
        parallel_api_test(env, num_cycles=40)


def test_aec_api():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(maritime_env.env("easy"), num_cycles=20)


def test_metadata_and_cached_spaces():
    env = maritime_env.parallel_env()
    assert env.metadata["name"] == "maritime_search_v1"
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    assert env.metadata["is_parallelizable"]
    assert env.possible_agents == [f"uav_{i}" for i in range(5)]
    assert env.observation_space("uav_0") is env.observation_space("uav_0")
    assert env.action_space("uav_3") is env.action_space("uav_3")
    assert env.observation_space("uav_0")["obs"].shape == (59,)
    # v1: the pooled 8 × 8 team map (a person's POC, team coverage, the vessel's POC) after the 41 numbers of v0, and
    # the two map keys
    assert env.observation_space("uav_0")["state"].shape == (41 + 3 * 64,)
    assert env.observation_space("uav_0")["map"].shape == (5, 7, 7)  # 8 cells of 62.5 m: the largest odd crop is 7
    assert env.observation_space("uav_0")["map_coarse"].shape == (6, 8, 8)
    v0 = maritime_env.parallel_env(**V0_OVERRIDES)
    assert list(v0.observation_space("uav_0").spaces) == ["obs", "state"]
    assert v0.observation_space("uav_0")["state"].shape == (41,)


def test_paper_preset_matches_table():
    cfg = PRESETS["paper"]
    assert (cfg.n_uavs, cfg.n_persons, cfg.n_ships) == (5, 2, 1)
    assert (cfg.area_size, cfg.max_altitude, cfg.max_steps, cfg.max_speed) == (500.0, 500.0, 200, 1.0)
    assert cfg.fog_range == (0.0, 0.3) and cfg.rain_range == (0.0, 1.0)
    assert cfg.wave_length_range == (521.0, 6000.0) and cfg.wave_amplitude_range == (4.0, 80.0)


def _rollout(seed, n_steps, preset="paper", **overrides):
    env = maritime_env.parallel_env(preset, **overrides)
    rng = np.random.default_rng(123)
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(n_steps):
        if not env.agents:
            obs, infos = env.reset()
            trace.append((obs, infos))
            continue
        trace.append(env.step(_random_actions(env, rng)))
    return trace


def _assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    else:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
def test_multistep_determinism(action_type):
    # 230 steps: crosses the 200-step truncation and an automatic new episode (reset(seed=None) continues the stream)
    a = _rollout(7, 230, action_type=action_type)
    b = _rollout(7, 230, action_type=action_type)
    _assert_same(a, b)
    c = _rollout(8, 5, action_type=action_type)
    assert not np.array_equal(a[0][0]["uav_0"]["obs"], c[0][0]["uav_0"]["obs"])


def test_reset_without_seed_starts_a_new_episode_and_reseeding_replays():
    env = maritime_env.parallel_env()
    first, _ = env.reset(seed=3)
    second, _ = env.reset()
    assert not np.array_equal(first["uav_0"]["state"], second["uav_0"]["state"])
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first["uav_0"]["state"], again["uav_0"]["state"])


def test_observations_infos_and_state():
    env = maritime_env.parallel_env("storm")
    obs, infos = env.reset(seed=0)
    space = env.observation_space("uav_0")
    rng = np.random.default_rng(0)
    k, n_objects = env.config.max_detections, env.config.n_objects
    for t in range(60):
        for agent in env.possible_agents:
            assert space.contains(obs[agent])
            assert np.all(np.isfinite(obs[agent]["obs"])) and np.all(np.isfinite(obs[agent]["state"]))
            np.testing.assert_array_equal(obs[agent]["state"], env.state())
            info = infos[agent]
            assert set(info) == INFO_KEYS
            assert info["detections"].shape == (k, 7) and info["detections"].dtype == np.float32
            assert info["pose"].shape == (3,) and info["pose"].dtype == np.float64
            assert set(info["weather"]) == {"fog", "rain", "wave_length", "wave_amplitude"}
            assert all(isinstance(v, float) for v in info["weather"].values())
            assert info["step"] == t and isinstance(info["step"], int)
            lp = info["locational_probabilities"]
            assert lp.shape == (n_objects,) and lp.dtype == np.float32 and np.all((lp >= 0) & (lp <= 1))
            assert isinstance(info["n_false_positives"], int)
            low, high = env.unwrapped.config.sun_elevation_range if hasattr(env, "unwrapped") else (0.0, 90.0)
            assert isinstance(info["sun_elevation"], float) and low - 1e-9 <= info["sun_elevation"] <= high + 1e-9
            det = info["detections"]
            empty = det[:, 1] == 0
            assert np.all(det[empty, 6] == -1) and np.all(det[empty, :6] == 0)
            assert np.all(np.diff(det[:, 1]) <= 0)  # sorted by confidence
            assert info["n_false_positives"] == int(np.sum((det[:, 6] == -1) & (det[:, 1] > 0)))
        obs, rewards, _terms, _truncs, infos = env.step(_random_actions(env, rng))
        assert all(isinstance(r, float) and np.isfinite(r) for r in rewards.values())


def test_reset_options_are_applied():
    env = maritime_env.parallel_env()
    uavs = np.array([[100.0, 100.0, 30.0], [200, 200, 60], [300, 300, 90], [400, 400, 120], [50, 450, 500]])
    objects = np.array([[101.0, 99.0], [10.0, 10.0], [480.0, 20.0]])
    weather = {"fog": 0.25, "rain": 0.5, "wave_length": 1000.0, "wave_amplitude": 30.0}
    obs, infos = env.reset(seed=1, options={"weather": weather, "uav_positions": uavs, "object_positions": objects})
    assert infos["uav_0"]["weather"] == weather
    np.testing.assert_array_equal(infos["uav_2"]["pose"], uavs[2])
    np.testing.assert_array_equal(env.core.object_positions[0], objects)
    # the shared initial ship position (row n_persons) relative to uav_0
    np.testing.assert_allclose(obs["uav_0"]["obs"][4:6], (objects[2] - uavs[0, :2]) / 500.0, rtol=1e-6)
    # partial options keep the seeded draws for the rest
    _, infos_partial = env.reset(seed=1, options={"weather": {"fog": 0.0}})
    _, infos_plain = env.reset(seed=1)
    assert infos_partial["uav_0"]["weather"]["fog"] == 0.0
    assert infos_partial["uav_0"]["weather"]["rain"] == infos_plain["uav_0"]["weather"]["rain"]


def test_positions_stay_in_area_and_altitude_band():
    env = maritime_env.parallel_env("easy", action_type="discrete", max_speed=20.0)
    env.reset(seed=0)
    cfg = env.config
    for action in (1, 3, 5, 5, 2, 4, 6, 6, 6):
        for _ in range(5):
            if env.agents:
                env.step({a: action for a in env.agents})
        pos = env.core.uav_positions[0]
        assert np.all((pos[:, :2] >= 0) & (pos[:, :2] <= cfg.area_size))
        assert np.all((pos[:, 2] >= cfg.min_altitude) & (pos[:, 2] <= cfg.max_altitude))
        assert np.all((env.core.object_positions >= 0) & (env.core.object_positions <= cfg.area_size))


def _calm_scene(env, seed=0, altitude=12.0):
    n_u = env.config.n_uavs
    objects = np.array([[100.0 + 3 * i, 100.0] for i in range(env.config.n_objects)])
    uavs = np.array([[100.0 + 3, 100.0, altitude]] * n_u)
    weather = {"fog": 0.0, "rain": 0.0, "wave_length": 3000.0, "wave_amplitude": 4.0}
    return env.reset(seed=seed, options={"weather": weather, "uav_positions": uavs, "object_positions": objects})


def test_confirmation_terminates_and_detection_reward_counts_objects():
    env = maritime_env.parallel_env("easy", action_type="discrete", reward="detections")
    _calm_scene(env)
    total = 0
    for _ in range(20):
        obs, rewards, terms, truncs, infos = env.step({a: 0 for a in env.agents})
        # team reward = number of distinct objects detected with the right class by any UAV
        lp = np.stack([infos[a]["locational_probabilities"] for a in env.possible_agents])
        assert rewards["uav_0"] == float(np.sum(np.any(lp > 0, axis=0)))
        assert len(set(rewards.values())) == 1
        total += 1
        if terms["uav_0"]:
            break
    assert terms["uav_0"] and not truncs["uav_0"] and env.agents == []
    n_u, n_o = env.config.n_uavs, env.config.n_objects
    confirmed_flags = obs["uav_0"]["state"][3 * n_u + 4:3 * n_u + 6 * n_o:6]
    assert confirmed_flags.shape == (n_o,) and np.all(confirmed_flags == 1.0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_individual_and_information_rewards():
    env = maritime_env.parallel_env("easy", action_type="discrete", team_reward=False, reward="detections")
    _calm_scene(env)
    _, rewards, _, _, infos = env.step({a: 0 for a in env.agents})
    for a in env.possible_agents:
        assert rewards[a] == float(np.sum(infos[a]["locational_probabilities"] > 0))
    env = maritime_env.parallel_env("easy", action_type="discrete", reward="information")
    _, infos = _calm_scene(env)
    initial = np.max([infos[a]["locational_probabilities"] for a in env.possible_agents], axis=0)
    best, gained = initial.copy(), 0.0
    for _ in range(5):
        if not env.agents:
            break
        _, rewards, _, _, infos = env.step({a: 0 for a in env.agents})
        assert rewards["uav_0"] >= 0.0 and len(set(rewards.values())) == 1
        gained += rewards["uav_0"]
        best = np.maximum(best, np.max([infos[a]["locational_probabilities"] for a in env.possible_agents], axis=0))
    np.testing.assert_allclose(gained, float(best.sum() - initial.sum()), atol=1e-5)


def test_truncation_at_max_steps():
    env = maritime_env.parallel_env("easy", max_steps=7)
    env.reset(seed=0)
    for _t in range(7):
        _, _, terms, truncs, infos = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert infos["uav_0"]["step"] == 7
    assert truncs["uav_0"] or terms["uav_0"]
    assert env.agents == []


@pytest.mark.skipif(not HAS_RENDERING, reason="maritime_env.rendering / opencv not available")
def test_render_rgb_array():
    env = maritime_env.parallel_env("easy", render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: np.zeros(3, np.float32) for a in env.agents})
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.std() > 0
    assert maritime_env.parallel_env("easy").render() is None


@pytest.mark.skipif(not HAS_RENDERING, reason="maritime_env.rendering / opencv not available")
def test_image_detector_runs_and_is_deterministic():
    # the OpenCV image detector is validated on the paper's 256 x 144 camera and objects (docs/maritime_env.md)
    old_camera = {"image_size": (256, 144), "render_size": None, "person_size": (1.7, 0.6), "ship_size": (40.0, 10.0)}

    def run():
        env = maritime_env.parallel_env("easy", detector="image", action_type="discrete", **old_camera)
        _calm_scene(env, altitude=15.0)
        out = [env.step({a: 0 for a in env.agents}) for _ in range(2)]
        return out

    a, b = run(), run()
    _assert_same(a, b)
    infos = a[-1][4]
    assert any(np.any(infos[u]["detections"][:, 6] >= 0) for u in infos)  # the calm close scene is seen


def test_camera_scene_helper():
    env = maritime_env.parallel_env()
    env.reset(seed=0)
    if not HAS_RENDERING:
        pytest.skip("rendering module missing")
    scene = env.camera_scene("uav_1")
    np.testing.assert_array_equal(scene.uav_position, env.core.uav_positions[0, 1])
    assert scene.object_positions.shape == (3, 2) and scene.image_size == (256, 144)


# ---------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"n_uavs": 0}, "n_uavs=0"),
        ({"area_size": -5.0}, "area_size=-5.0"),
        ({"max_altitude": 0.0}, "max_altitude"),
        ({"max_steps": 0}, "max_steps=0"),
        ({"max_speed": float("nan")}, "max_speed"),
        ({"fog_range": (0.3, 0.1)}, "fog_range.*low must be <= high"),
        ({"rain_range": (0.0, 1.5)}, r"rain_range.*rain scale"),
        ({"fog_range": (-0.1, 0.2)}, "fog_range"),
        ({"wave_amplitude_range": (4.0, 1000.0)}, "wave_amplitude_range"),
        ({"action_type": "teleport"}, "action_type='teleport'.*'continuous', 'discrete'"),
        ({"detector": "oracle"}, "detector='oracle'.*'analytic', 'image'"),
        ({"reward": "money"}, "reward='money'.*'detections', 'information'"),
        ({"image_size": (256,)}, "image_size"),
        ({"min_altitude": 600.0}, "min_altitude"),
        ({"initial_altitude_range": (5.0, 50.0)}, "initial_altitude_range"),
        ({"not_a_key": 1}, "unknown config key"),
    ],
)
def test_bad_config_raises(overrides, match):
    with pytest.raises(ValueError, match=match):
        maritime_env.parallel_env(**overrides)


def test_bad_preset_raises():
    with pytest.raises(ValueError, match=r"preset='hurricane'.*allowed"):
        maritime_env.parallel_env("hurricane")
    with pytest.raises(ValueError, match="n_persons"):
        MaritimeSearchConfig(n_persons=-1)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ("fog", "allowed None or a dict"),
        ({"weather": {"fog": 2.0}}, r"options\['weather'\]\['fog'\]=2.0"),
        ({"weather": {"fog": "thick"}}, r"options\['weather'\]\['fog'\]"),
        ({"weather": {"snow": 1.0}}, "unknown key.*snow"),
        ({"weather": [0.1]}, r"options\['weather'\]"),
        ({"uav_positions": np.zeros((4, 3))}, r"uav_positions.*shape \(4, 3\).*\(5, 3\)"),
        ({"uav_positions": np.full((5, 3), np.nan)}, "NaN"),
        ({"uav_positions": np.full((5, 3), 5.0)}, r"uav_positions.*\[:, 2\].*altitude band"),
        ({"object_positions": np.full((3, 2), 900.0)}, r"object_positions.*\[0.0, 500.0\]"),
        ({"object_positions": [["a", "b"]] * 3}, "not numeric"),
    ],
)
def test_bad_reset_options_raise(options, match):
    env = maritime_env.parallel_env()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_unknown_reset_option_warns():
    env = maritime_env.parallel_env()
    with pytest.warns(UserWarning, match="ignored"):
        env.reset(seed=0, options={"uav_position": 1})


def test_bad_seed_raises():
    with pytest.raises(ValueError, match="seed=-1"):
        maritime_env.parallel_env().reset(seed=-1)


def test_bad_actions_raise():
    env = maritime_env.parallel_env()
    env.reset(seed=0)
    acts = {a: np.zeros(3, np.float32) for a in env.agents}
    acts["uav_2"] = np.array([np.nan, 0, 0], np.float32)
    with pytest.raises(ValueError, match="NaN"):
        env.step(acts)
    with pytest.raises(ValueError, match="missing"):
        env.step({"uav_0": np.zeros(3)})
    with pytest.raises(ValueError, match="shape"):
        env.step({a: np.zeros(2) for a in env.agents})
    env = maritime_env.parallel_env(action_type="discrete")
    env.reset(seed=0)
    for bad in (7, -1, 2.5, float("nan")):
        acts = {a: 0 for a in env.agents}
        acts["uav_1"] = bad
        with pytest.raises(ValueError, match="discrete actions"):
            env.step(acts)
    # integer-valued floats and numpy ints are fine
    env.step({a: np.int64(1) if i % 2 else 3.0 for i, a in enumerate(env.agents)})


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="before reset"):
        maritime_env.parallel_env().step({})


def test_observation_layout_matches_the_card():
    env = maritime_env.parallel_env("easy")
    obs, infos = _calm_scene(env, altitude=15.0)
    cfg, core = env.config, env.core
    a, span, k = cfg.area_size, cfg.max_altitude - cfg.min_altitude, cfg.max_detections
    pos = core.uav_positions[0]
    o = obs["uav_0"]["obs"]
    np.testing.assert_allclose(o[0:3], [2 * pos[0, 0] / a - 1, 2 * pos[0, 1] / a - 1,
                                        2 * (pos[0, 2] - cfg.min_altitude) / span - 1], rtol=1e-5)
    assert o[3] == 1.0  # all the time is left at reset
    others = (pos[1:] - pos[0]) / np.array([a, a, span])
    np.testing.assert_allclose(o[6:6 + 3 * (cfg.n_uavs - 1)], others.reshape(-1), rtol=1e-5, atol=1e-7)
    slots = o[6 + 3 * (cfg.n_uavs - 1):-1].reshape(k, 5)
    det = infos["uav_0"]["detections"]
    assert np.any(det[:, 1] > 0)
    gsd = 2 * pos[0, 2] * np.tan(np.deg2rad(cfg.camera_fov_deg) / 2) / cfg.image_size[0]
    for slot, row in zip(slots, det, strict=True):
        if row[1] == 0:
            assert np.all(slot == 0)
            continue
        assert slot[0] == (row[0] == 0) and slot[1] == (row[0] == 1) and slot[2] == row[1]
        np.testing.assert_allclose(slot[3], (row[2] - cfg.image_size[0] / 2) * gsd / a, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(slot[4], (row[3] - cfg.image_size[1] / 2) * gsd / a, rtol=1e-4, atol=1e-6)
    assert 0.0 < o[-1] <= 1.0  # sensed visibility


def _core_state(core, b):
    return [core.uav_positions[b], core.object_positions[b], core.weather[b], core.wind_direction[b],
            core.clutter_wavevectors[b], core.detections[b], core.locational_probabilities[b], core.steps[b],
            core.episodes[b]]


def test_reset_of_a_subset_equals_resets_of_single_envs():
    # the reset is vectorized over the envs it resets: a subset reset of a batch must give each env exactly what
    # a batch of one with the same seed and options gets
    from maritime_env.core import SimulationCore

    cfg = maritime_env.make_config("storm")
    core = SimulationCore(cfg, 4)
    core.reset(seeds=[0, 1, 2, 3])
    options = [{"weather": {"fog": 0.2}, "uav_positions": np.full((cfg.n_uavs, 3), 60.0)}, None]
    core.reset([3, 1], seeds=[7, 8], options=options)
    for b, seed, opts in ((3, 7, options[0]), (1, 8, options[1])):
        single = SimulationCore(cfg, 1)
        single.reset(seeds=[seed], options=[opts])
        single.episodes[0] = core.episodes[b]  # the batch env was reset twice
        for got, want in zip(_core_state(core, b), _core_state(single, 0), strict=True):
            np.testing.assert_array_equal(got, want)
    # the untouched envs kept their episode
    fresh = SimulationCore(cfg, 4)
    fresh.reset(seeds=[0, 1, 2, 3])
    for b in (0, 2):
        np.testing.assert_array_equal(core.uav_positions[b], fresh.uav_positions[b])


def test_reset_rejects_repeated_or_out_of_range_indices():
    from maritime_env.core import SimulationCore

    core = SimulationCore(maritime_env.make_config("easy"), 3)
    with pytest.raises(ValueError, match=r"env_indices=\[1, 1\]: allowed distinct indices in \[0, 3\)"):
        core.reset([1, 1])
    with pytest.raises(ValueError, match=r"env_indices=\[3\]"):
        core.reset([3])
    with pytest.raises(ValueError, match=r"env_indices=\[-1, 2\]"):  # the same env twice
        core.reset([-1, 2])


def test_info_arrays_are_read_only_views():
    env = maritime_env.parallel_env(preset="easy")
    _, infos = env.reset(seed=0)
    before = env.core.uav_positions.copy()
    for key in ("pose", "detections", "locational_probabilities"):
        with pytest.raises(ValueError, match="read-only"):
            infos["uav_0"][key][...] = 0
    np.testing.assert_array_equal(env.core.uav_positions, before)
