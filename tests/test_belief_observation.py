"""The belief map in the simulator (v1): observation keys, the POS reward, its errors, and the map extractor."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import CombinedExtractor

import maritime_env
from maritime_env.belief import map_weights
from maritime_env.config import V0_OVERRIDES, make_config
from maritime_env.core import MAP_CHANNELS, MAP_COARSE_CHANNELS
from sb3_erppo import ERPPO
from sb3_erppo.erppo.extractors import GridCNN, MapExtractor


def _play(env, steps, rng, actions=None):
    for _ in range(steps):
        if not env.agents:
            break
        acts = actions if actions is not None else {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        yield env.step(acts)


def test_v1_observation_keys_shapes_and_bounds():
    env = maritime_env.parallel_env("sar")
    cells, coarse, crop = env.config.map_shape
    assert (cells, coarse, crop) == (32, 8, 9)  # 31 footprint-wide cells, rounded up to whole 8 × 8 blocks
    space = env.observation_space("uav_0")
    assert space["map"].shape == (len(MAP_CHANNELS), crop, crop)
    assert space["map_coarse"].shape == (len(MAP_COARSE_CHANNELS), coarse, coarse)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for obs, *_ in _play(env, 40, rng):
        cells = env.core._pooled()["cells"][0]
        for i, (agent, o) in enumerate(obs.items()):
            assert space.contains(o), agent
            # the UAV is in one block of its coarse view while it flies over the map (which drifts with the water)
            assert o["map_coarse"][4].sum() == float(np.all((cells[i] >= 0) & (cells[i] < 32)))
    assert list(maritime_env.parallel_env(**V0_OVERRIDES).observation_space("uav_0").spaces) == ["obs", "state"]


def test_a_look_lowers_poc_and_raises_coverage_where_the_uav_looks():
    env = maritime_env.parallel_env("sar", weather_change_std=0.0)
    datum_uav = None
    obs, infos = env.reset(seed=3, options={"weather": {"fog": 0.0, "rain": 0.0, "wave_amplitude": 5.0}})
    core = env.core
    # put UAV 0 over the datum, low enough to see a person, and hover there
    datum = infos["uav_0"]["datum"]
    uavs = core.uav_positions[0].copy()
    uavs[0] = [datum[0], datum[1], 30.0]
    uavs[1] = [datum[0], datum[1], 30.0]  # a teammate in the same cell
    obs, infos = env.reset(seed=3, options={"weather": {"fog": 0.0, "rain": 0.0, "wave_amplitude": 5.0},
                                            "uav_positions": uavs})
    r = env.config.map_shape[2] // 2
    first = obs["uav_0"]["map"]
    # own and team coverage of the cell looked at (a 30 m footprint covers about a third of a 62.5 m cell); the
    # teammate over the same cell adds its look to the team's
    assert 0.0 < first[1, r, r] < first[2, r, r]
    assert first[3, r, r] == pytest.approx(1.0 / (env.config.n_uavs - 1))  # one teammate in the cell
    cfg = env.config
    hold_30 = 2.0 * (30.0 - cfg.min_altitude) / (cfg.max_altitude - cfg.min_altitude) - 1.0  # target altitude 30 m
    hover = {a: np.array([0.0, 0.0, hold_30], np.float32) for a in env.agents}
    before = core.belief.mass[0].sum()
    for obs, *_ in _play(env, 3, None, hover):
        datum_uav = obs["uav_0"]
    np.testing.assert_allclose(core.uav_positions[0, :2], uavs[:2], atol=1e-4)  # both held their pose
    assert core.belief.mass[0].sum() < before  # looking without finding takes probability away
    assert datum_uav["map"][1, r, r] > first[1, r, r]  # looking again covers more
    assert datum_uav["map"][0, r, r] < first[0, r, r] or first[0, r, r] == 0.0  # and leaves less to find there
    # POS pools the persons' map and the vessel's by count (map_objects="all"): the vessel starts at the datum, so
    # looking there finds most of its probability
    w_person, w_vessel = map_weights(cfg)
    vessel_found = 1.0 - core.vessel_belief.mass[0].sum()
    assert core.pos[0] == pytest.approx(w_person * (1.0 - core.belief.mass[0].sum()) + w_vessel * vessel_found, abs=1e-9)
    assert vessel_found > 0.5
    # the vessel's channel: its POC under the UAV until it is confirmed, then 0 everywhere (its map is of one object)
    vessel_confirmed = bool(core.confirmed[0, cfg.n_persons])
    assert (datum_uav["map"][4].max() == 0.0) == vessel_confirmed
    assert (datum_uav["map_coarse"][5].max() == 0.0) == vessel_confirmed
    assert first[4, r, r] > 0.0 or bool(core.best_probability[0, cfg.n_persons] >= cfg.confirm_threshold)


def test_pos_reward_is_potential_based_shaping_plus_the_confirmation_terms():
    env = maritime_env.parallel_env("easy", confirm_bonus=0.0, false_confirm_penalty=0.0, shaping_gamma=1.0,
                                    max_steps=40)
    env.reset(seed=7)
    start = env.core.pos[0]
    total, rng = 0.0, np.random.default_rng(2)
    for _, rewards, terms, _truncs, _ in _play(env, 50, rng):
        total += rewards["uav_0"]
        assert len(set(rewards.values())) == 1  # a team reward
        ended = any(terms.values())
    end = 0.0 if ended else env.core.pos[0]
    # with γ = 1 the shaping telescopes: its sum is Φ(last) − Φ(first), with Φ = 0 at termination
    assert total == pytest.approx(end - start, abs=1e-5)
    # the bonus counts first confirmations, the penalty confident clutter or wrong-class detections
    env = maritime_env.parallel_env("easy", confirm_bonus=2.0, false_confirm_penalty=0.5, pos_reward_scale=0.0)
    env.reset(seed=8)
    core = env.core
    for _ in range(100):
        if not env.agents:
            break
        confirmed = core.confirmed[0].copy()
        _, rewards, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        newly = int((core.confirmed[0] & ~confirmed).sum())
        assert rewards["uav_0"] == pytest.approx(2.0 * newly - 0.5 * core.false_confirmations[0])


def test_both_backends_give_the_same_maps():
    kwargs = dict(preset="easy", max_steps=15)
    batched = maritime_env.make_vec_env(2, seed=4, backend="batched", **kwargs)
    supersuit = maritime_env.make_vec_env(2, seed=4, backend="supersuit", **kwargs)
    a, b = batched.reset(), supersuit.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        for key in ("map", "map_coarse", "state"):
            np.testing.assert_array_equal(a[key], b[key])
        actions = rng.uniform(-1, 1, (batched.num_envs, 3)).astype(np.float32)
        a, ra, _, _ = batched.step(actions)
        b, rb, _, _ = supersuit.step(actions)
        np.testing.assert_array_equal(ra, rb)
    supersuit.close()


@pytest.mark.parametrize(("overrides", "message"), [
    ({"map_cells": 12}, r"map_cells=12 is not a multiple of map_coarse=8"),
    ({"map_crop": 4}, r"map_crop=4: allowed an odd number"),
    ({"map_cells": 8, "map_crop": 9}, r"map_crop=9 is larger than the map \(8 cells per side"),
    ({"belief_map": False}, r"reward='pos' needs the belief map"),
    ({"shaping_gamma": 0.0}, r"shaping_gamma=0.0: allowed \(0, 1\]"),
    ({"map_coarse": 0}, r"map_coarse=0: allowed an integer >= 1"),
    ({"map_objects": "ships"}, r"map_objects='ships': allowed \['all', 'persons'\]"),
    ({"map_cells": 16, "map_crop": 17}, r"allowed an odd number <= 15"),
    ({"area_size": 1e5}, r"map_cells=None gives 1544 cells per side .* set map_cells"),
])
def test_bad_map_settings_name_the_key(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_config("sar", **overrides)


def test_a_drift_model_needs_its_datum():
    from maritime_env.belief import BeliefMap

    belief = BeliefMap(make_config("sar"), 2)
    with pytest.raises(ValueError, match="needs the datum"):
        belief.reset([0, 1], None)


def test_map_extractor_is_combined_extractor_on_vector_keys_and_a_cnn_on_maps():
    vector = spaces.Dict({"a": spaces.Box(-1, 1, (3,)), "b": spaces.Box(-1, 1, (5,))})
    ours, sb3 = MapExtractor(vector), CombinedExtractor(vector)
    assert ours.features_dim == sb3.features_dim == 8 and not list(ours.parameters())
    x = {"a": th.rand(4, 3), "b": th.rand(4, 5)}
    assert th.equal(ours(x), sb3(x))
    space = maritime_env.parallel_env("sar").observation_space("uav_0")
    extractor = MapExtractor(spaces.Dict({k: space[k] for k in ("obs", "map", "map_coarse")}))
    assert isinstance(extractor.extractors["map"], GridCNN) and isinstance(extractor.extractors["map_coarse"], GridCNN)
    assert extractor.features_dim == space["obs"].shape[0] + 2 * 64
    with pytest.raises(ValueError, match="channels=\\(\\)"):
        GridCNN(space["map"], channels=())


def test_the_map_policy_trains_and_acts_on_local_keys_only():
    venv = maritime_env.make_vec_env(2, seed=0, backend="batched", preset="easy", max_steps=20)
    model = ERPPO("CentralizedCriticPolicy", venv, n_steps=16, batch_size=48, n_epochs=1, seed=0, device="cpu")
    assert model.policy.actor_keys == ("obs", "map", "map_coarse")
    before = [p.detach().clone() for p in model.policy.pi_features_extractor.parameters()]
    model.learn(96)
    after = list(model.policy.pi_features_extractor.parameters())
    assert any(not th.equal(a, b) for a, b in zip(after, before, strict=True))  # the map CNN learns
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    local, _ = model.predict({k: v for k, v in obs.items() if k != "state"}, deterministic=True)
    np.testing.assert_array_equal(actions, local)


def test_the_mission_map_shows_the_belief_map_and_the_tracks():
    env = maritime_env.parallel_env("easy", render_mode="rgb_array")
    env.reset(seed=5)
    for _ in range(12):
        env.step({a: np.array([1.0, 0.0, 0.0], np.float32) for a in env.agents})
    core = env.core
    np.testing.assert_array_equal(core.tracks[0, 12], core.uav_positions[0, :, :2].astype(np.float32))
    assert np.all(core.tracks[0, 13:] == 0)
    picture = env.render()
    plain = maritime_env.parallel_env("easy", render_mode="rgb_array", **V0_OVERRIDES)
    plain.reset(seed=5)
    for _ in range(12):
        plain.step({a: np.array([1.0, 0.0, 0.0], np.float32) for a in plain.agents})
    assert picture.shape == plain.render().shape
    assert not np.array_equal(picture, plain.render())  # the heat map and the tracks are drawn on v1's mission map


def test_a_pod_provider_injected_into_the_vec_env_drives_the_map_and_the_reward():
    from maritime_env.vec_env import set_pod_provider
    from sb3_erppo.dsa import AmbiguityPOD, DSALearner, survey

    blind = lambda altitude, weather, sun: np.zeros(np.asarray(altitude).size)  # noqa: E731 (a PODProvider)
    for backend in ("batched", "supersuit"):
        venv = maritime_env.make_vec_env(2, seed=3, backend=backend, preset="easy", confirm_bonus=0.0,
                                         false_confirm_penalty=0.0)
        assert set_pod_provider(venv, blind) == 2
        venv.reset()
        for _ in range(5):
            _, rewards, _, _ = venv.step(np.zeros((venv.num_envs, 3), np.float32))
            np.testing.assert_array_equal(rewards, 0.0)  # a blind sensor finds nothing: no POS to gain
        venv.close()
    with pytest.raises(ValueError, match="keeps no belief map"):
        set_pod_provider(maritime_env.make_vec_env(1, seed=0, backend="batched", **V0_OVERRIDES), blind)
    learner = DSALearner(seed=0)
    learner.fit(survey(n_samples=600, preset="easy", seed=0), epochs=2)
    pod = AmbiguityPOD(learner, make_config("easy"))
    values = pod(np.array([20.0, 60.0, 110.0]), np.tile([0.0, 0.0, 1000.0, 10.0], (3, 1)), np.full(3, 45.0))
    assert values.shape == (3,) and np.all((values >= 0) & (values <= 1))
    with pytest.raises(ValueError, match="fitted"):
        AmbiguityPOD(DSALearner(), make_config("easy"))


def test_an_episode_replayed_from_its_seed_gives_the_same_map_and_rewards():
    env = maritime_env.parallel_env("sar")
    runs = []
    for _ in range(2):  # the second reset finds the POD tables of the first episode's weather: they must not matter
        env.reset(seed=5)
        rewards = [r["uav_0"] for _, r, *_ in _play(env, 12, np.random.default_rng(1))]
        runs.append((rewards, env.core.belief.found.copy(), env.core.belief.mass.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def test_the_vessel_channels_are_read_on_the_persons_cells_after_drift():
    """The vessel's map drifts in a frame of its own (a vessel's leeway is about 3x a person's); its channels are
    shifted onto the persons' cells, which the UAVs' crops and blocks index: after many steps of drift in a strong
    wind, the vessel's peak in "map_coarse" and the state is where its own map puts it on the ground."""
    from maritime_env.belief import shift_onto

    env = maritime_env.parallel_env("sar", weather_change_std=0.0, max_steps=300)
    env.reset(seed=5, options={"weather": {"fog": 0.0, "rain": 0.0, "wave_length": 600.0, "wave_amplitude": 80.0}})
    core, cfg = env.core, env.config
    hold = 2.0 * (100.0 - cfg.min_altitude) / (cfg.max_altitude - cfg.min_altitude) - 1.0  # hover high, far
    away = {a: np.array([0.0, 0.0, hold], np.float32) for a in env.agents}
    for _ in _play(env, 250, None, away):
        pass
    person, vessel = core.belief, core.vessel_belief
    shift = (vessel.offset[0] - person.offset[0]) / person.cell_size
    assert np.abs(shift).max() >= 1.5  # the frames have drifted apart by more than a cell
    g = core.map_cells
    expected = shift_onto(vessel.mass[0] * vessel._evidence[0], vessel.offset[0] - person.offset[0], person.cell_size)
    pooled = core._pooled()["vessel"][0, :g, :g]
    assert np.unravel_index(np.argmax(pooled), pooled.shape) == np.unravel_index(np.argmax(expected), expected.shape)
    np.testing.assert_allclose(pooled, expected / expected.max(), atol=1e-6)
