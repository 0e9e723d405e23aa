"""The team's belief map (maritime_env.belief): prior, known drift, Bayes' rule with the sensor's POD."""

from __future__ import annotations

import numpy as np
import pytest

from maritime_env import PRESETS
from maritime_env.belief import BeliefMap, SensorPOD, default_cells, known_drift_velocity
from maritime_env.core import SimulationCore

SAR = PRESETS["sar"]
CALM = np.array([0.0, 0.0, 3000.0, 5.0])


def _map(n_envs=2, cells=40, pod=None):
    m = BeliefMap(SAR, n_envs, cells=cells, pod=pod)
    m.reset(np.arange(n_envs), np.tile([1000.0, 1000.0], (n_envs, 1)))
    return m


def test_the_prior_is_the_datum_disc_and_sums_to_one():
    m = _map()
    assert np.allclose(m.mass.sum(axis=(1, 2)), 1.0) and np.allclose(m.poc, m.mass)
    c = (np.arange(40) + 0.5) * m.cell_size
    far = np.hypot(*np.meshgrid(c - 1000.0, c - 1000.0, indexing="ij")) > SAR.person_spread
    assert m.mass[0][far].sum() == 0 and (m.mass[0][~far] > 0).all()
    with pytest.raises(ValueError, match="needs the datum"):
        m.reset([0], None)
    with pytest.raises(ValueError, match="finite"):
        m.reset([0], [[1.0, float("nan")]])


def test_a_look_without_detection_removes_pod_times_overlap_and_counts_as_success():
    constant = lambda z, w, s: np.full(len(z), 0.5)  # noqa: E731
    m = _map(pod=constant)
    before = m.mass.copy()
    # a UAV over the datum at the altitude whose footprint is exactly 2 cells wide, aligned with the grid
    width = 2 * m.cell_size
    z = width / (2 * np.tan(np.radians(SAR.camera_fov_deg / 2)))
    pos = np.array([[[1000.0, 1000.0, z]], [[0.0 - 5000.0, 0.0, z]]])  # env 1 looks outside the map
    gained = m.update(pos, np.tile(CALM, (2, 1)), np.full(2, 45.0))
    looked = before[0] - m.mass[0]
    touched = looked > 1e-12
    # 2 cells across, and the footprint's 4:3 height (1.5 cells, centred on a cell edge) covers 3/4 of 2 rows:
    # each of the 4 cells keeps 1 - POD x overlap = 1 - 0.5 x 0.75
    assert touched.sum() == 4
    np.testing.assert_allclose(m.mass[0][touched] / before[0][touched], 1.0 - 0.5 * 0.75)
    assert gained[0] == pytest.approx(looked.sum()) and m.found[0] == pytest.approx(gained[0])
    assert gained[1] == 0 and np.array_equal(m.mass[1], before[1])  # nothing of the map in view
    assert np.allclose(m.poc[0].sum(), 1.0)


def test_the_sensor_pod_follows_altitude_and_weather():
    pod = SensorPOD(SAR)
    z = np.array([15.0, 30.0, 60.0, 120.0])
    calm = pod(z, np.tile(CALM, (4, 1)), np.full(4, 45.0))
    rough = pod(z, np.tile([0.28, 0.9, 3000.0, 75.0], (4, 1)), np.full(4, 45.0))
    assert np.all(np.diff(calm) <= 1e-9) and np.all(np.diff(rough) <= 1e-9)  # higher: never better
    assert np.all(rough <= calm + 1e-9) and calm[-1] > 0.8 and rough[1] < 0.05
    assert ((calm >= 0) & (calm <= 1)).all()


def test_the_map_drifts_with_the_known_drift_and_never_with_the_hidden_draws():
    """Two episodes that differ only in the persons' hidden leeway draws give the same map."""
    cores = []
    for offsets_seed in (0, 1):
        core = SimulationCore(SAR.replace(n_uavs=1), 1)
        core.reset(None, [7])
        core.leeway_offsets = np.random.default_rng(offsets_seed).standard_normal(core.leeway_offsets.shape)
        cores.append(core)
    maps = [BeliefMap(SAR.replace(n_uavs=1), 1, cells=40) for _ in cores]
    for core, m in zip(cores, maps, strict=True):
        m.reset([0], core.ship_initial_position)
        for _ in range(20):
            m.advect(core.weather, core.wind_direction)
            m.update(core.uav_positions, core.weather, core.sun_elevation)
            core.step(np.zeros((1, 1, 3)))
    assert np.array_equal(maps[0].mass, maps[1].mass) and np.array_equal(maps[0].offset, maps[1].offset)
    v = known_drift_velocity(SAR, cores[0].weather, cores[0].wind_direction)
    assert np.allclose(maps[0].offset, 20 * SAR.step_duration_s * v)
    assert np.dot(v[0], cores[0].wind_direction[0]) > 0  # downwind


def test_an_env_does_not_depend_on_the_batch():
    rng = np.random.default_rng(0)
    big, single = _map(3), _map(1)
    weather = np.tile(CALM, (3, 1))
    for _ in range(10):
        pos = np.concatenate([rng.uniform(600, 1400, (3, 5, 2)), rng.uniform(20, 80, (3, 5, 1))], axis=-1)
        big.update(pos, weather, np.full(3, 45.0))
        single.update(pos[1:2], weather[1:2], np.full(1, 45.0))
    np.testing.assert_array_equal(big.mass[1], single.mass[0])


def test_a_person_detection_raises_its_cell():
    m = _map(1)
    z = 30.0
    width, height = SAR.detection_image_size
    det = np.zeros((1, 5, 1, 7))
    det[0, 0, 0] = [0, 0.6, width / 2, height / 2, 10, 10, -1]  # a person at the nadir of UAV 0, not confirmed
    pos = np.tile([1000.0, 1000.0, z], (1, 5, 1))
    pos[0, 1:, :2] = 5000.0  # the others look outside the map
    no_detection = _map(1)
    no_detection.update(pos, CALM[None], np.full(1, 45.0))
    m.update(pos, CALM[None], np.full(1, 45.0), det)
    cell = (int(1000 // m.cell_size), int(1000 // m.cell_size))
    other = (cell[0] + 6, cell[1])
    ratio = (m.poc[0][cell] / m.poc[0][other]) / (no_detection.poc[0][cell] / no_detection.poc[0][other])
    assert ratio == pytest.approx(1.5)  # the likelihood ratio 0.6 / 0.4
    assert np.array_equal(m.mass, no_detection.mass) and m.found[0] == no_detection.found[0]  # evidence, not success
    for _ in range(3):  # later looks at the raised cell count only what the search removed, never the evidence
        m.update(pos, CALM[None], np.full(1, 45.0))
        no_detection.update(pos, CALM[None], np.full(1, 45.0))
    assert m.found[0] == pytest.approx(no_detection.found[0]) and m.found[0] <= 1.0 - m.mass[0].sum() + 1e-12
    det[0, 0, 0, 1] = 0.8  # confirmed (confirm_threshold 0.7): the person there is found
    m.update(pos, CALM[None], np.full(1, 45.0), det)
    assert m.poc[0][cell] == 0.0 and m.poc[0].sum() == pytest.approx(1.0)


def test_cells_default_to_the_footprint_and_bad_sizes_are_named():
    assert SAR.area_size / default_cells(SAR) <= 2 * 45.0 * np.tan(np.radians(SAR.camera_fov_deg / 2)) + 1e-9
    with pytest.raises(ValueError, match="cells=0"):
        BeliefMap(SAR, 1, cells=0)
    with pytest.raises(ValueError, match="n_envs=0"):
        BeliefMap(SAR, 0)


def test_the_known_spread_widens_the_map_and_keeps_its_mass():
    m = _map(1, cells=80)
    weather = np.array([[0.0, 0.0, 3000.0, 40.0]])
    c = (np.arange(80) + 0.5) * m.cell_size

    def spread():
        poc = m.poc[0]
        mean = (poc.sum(axis=1) * c).sum()
        return np.sqrt((poc.sum(axis=1) * (c - mean) ** 2).sum())

    from maritime_env.belief import drift_spread_rate

    start = spread()
    for _ in range(150):
        m.advect(weather, np.array([[1.0, 0.0]]))
    assert m.mass[0].sum() == pytest.approx(1.0)
    t = 150 * SAR.step_duration_s
    expected = drift_spread_rate(SAR, weather)[0] * t ** 2 + 2 * SAR.drift_diffusivity * t  # variance added per axis
    added = spread() ** 2 - start ** 2
    assert 0.6 * expected < added < 1.4 * expected, (added, expected)


def test_the_greedy_planner_reads_no_truth_and_searches():
    """Scrambling the objects' part of the state changes none of its actions; in calm weather its team confirms most
    objects of a small prior within 60 steps, more than random flight on the same episodes."""
    from sb3_erppo.search.policies import greedy_pos_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    kwargs = {"preset": "sar", "reward": "information", "max_steps": 60, "area_size": 800.0, "person_spread": 200.0,
              "fog_range": (0.0, 0.02), "rain_range": (0.0, 0.1), "wave_amplitude_range": (4.0, 10.0)}  # calm: POD high
    venv = maritime_vec_env("MaritimeSearch-v0", 2, 0, kwargs)
    cfg = venv.unwrapped.config
    plain, scrambled = greedy_pos_policy(venv), greedy_pos_policy(venv)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    objects = slice(3 * cfg.n_uavs, 3 * cfg.n_uavs + 6 * cfg.n_objects)
    for _ in range(20):
        fake = {k: v.copy() for k, v in obs.items()}
        fake["state"][:, objects] = rng.uniform(-1, 1, fake["state"][:, objects].shape)
        actions = plain(obs)
        np.testing.assert_array_equal(actions, scrambled(fake))
        obs, *_ = venv.step(actions)
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, reference_policy

    episodes = EpisodeList.for_seed(1, 4)
    greedy = evaluate_episodes(greedy_pos_policy(venv), venv, episodes)
    random = evaluate_episodes(reference_policy("random", venv, seed=0), venv, episodes)
    assert np.mean([e["confirmed"] for e in greedy]) >= 1.5  # of the 2 objects, in calm weather
    assert np.mean([e["confirmed"] for e in greedy]) > np.mean([e["confirmed"] for e in random])


def test_the_pod_table_matches_the_provider():
    """Steady weather reads a 1 m altitude table; changing weather asks the provider; both give the provider's POD."""
    m = BeliefMap(SAR, 3, cells=10)
    rng = np.random.default_rng(0)
    weather = np.array([CALM, [0.15, 0.5, 3000.0, 40.0], [0.28, 0.9, 3000.0, 75.0]])
    sun = np.full(3, 45.0)
    for step in range(4):
        if step == 3:
            weather = weather + np.array([0.01, 0.0, 0.0, 1.0])  # the weather moves: asked directly this step
        z = rng.uniform(SAR.min_altitude, SAR.max_altitude, (3, 5))
        expected = m.pod(z.reshape(-1), np.repeat(weather, 5, axis=0), np.repeat(sun, 5)).reshape(3, 5)
        np.testing.assert_allclose(m._pod(z, weather, sun, np.arange(len(z)), True), expected, atol=0.02)


@pytest.mark.parametrize("fog, rain, amplitude", [(0.0, 0.0, 5.0), (0.15, 0.5, 40.0), (0.28, 0.9, 75.0)])
def test_the_sensor_pod_agrees_with_the_simulator(fog, rain, amplitude):
    """SensorPOD against the simulator's own Monte Carlo of confirming a person in view (detection_profile)."""
    from sb3_erppo.search.policies import detection_profile

    cfg = SAR.replace(fog_range=(fog, fog), rain_range=(rain, rain), wave_amplitude_range=(amplitude, amplitude))
    altitudes = np.array([15.0, 30.0, 60.0, 120.0])
    simulated = detection_profile(cfg, altitudes, 0, n_weather=32)["p_confirm"]
    pod = SensorPOD(cfg)(altitudes, np.tile([fog, rain, 3000.0, amplitude], (4, 1)), np.full(4, 45.0))
    np.testing.assert_allclose(pod, simulated, atol=0.15)


def test_the_vessel_map_starts_at_the_datum_and_drifts_with_a_vessels_leeway():
    """map_objects="all": the vessel's map (object_class 1) is the datum's cell at reset and moves with the vessel's
    known drift (3 % leeway, the hull's share of the Stokes drift); the simulator's vessel follows it on average."""
    from maritime_env.belief import drift_spread_rate, vessel_map

    m = vessel_map(SAR, 1, cells=40)
    m.reset([0], [[1010.0, 990.0]])
    assert m.object_class == 1 and m.mass[0].sum() == pytest.approx(1.0)
    assert np.count_nonzero(m.mass[0]) == 1 and m.mass[0][20, 19] == 1.0  # 50 m cells: (1010, 990) is cell (20, 19)
    rough = np.array([[0.1, 0.5, 3000.0, 70.0]])
    wind = np.array([[1.0, 0.0]])
    person, vessel = known_drift_velocity(SAR, rough, wind), known_drift_velocity(SAR, rough, wind, object_class=1)
    assert vessel[0, 0] != pytest.approx(person[0, 0]) and vessel[0, 1] == 0.0
    assert drift_spread_rate(SAR, rough, 1)[0] < drift_spread_rate(SAR, rough)[0]  # a vessel's leeway spreads less
    # the simulator's vessels, over many episodes, drift as the known drift says (the hidden draws average out)
    cfg = SAR.replace(wave_amplitude_range=(60.0, 80.0))
    core = SimulationCore(cfg, 200)
    core.reset(None, list(range(200)))
    start, weather, wind = core.object_positions[:, cfg.n_persons].copy(), core.weather.copy(), core.wind_direction.copy()
    for _ in range(50):
        core.step(np.zeros((200, cfg.n_uavs, 3)))
    moved = core.object_positions[:, cfg.n_persons] - start
    expected = 50 * cfg.step_duration_s * known_drift_velocity(cfg, weather, wind, object_class=1)
    along = np.sum((moved - expected) * wind, axis=1)
    assert abs(along.mean()) < 5.0 and np.linalg.norm(expected, axis=1).mean() > 20.0  # metres over 100 s
    with pytest.raises(ValueError, match="object_class=2: allowed 0"):
        BeliefMap(SAR, 1, object_class=2)


def test_the_vessel_pod_agrees_with_the_simulator_and_a_confirmation_clears_its_map():
    from sb3_erppo.search.policies import detection_profile

    cfg = SAR.replace(fog_range=(0.28, 0.28), rain_range=(0.9, 0.9), wave_amplitude_range=(75.0, 75.0))
    altitudes = np.array([15.0, 60.0, 120.0])
    simulated = detection_profile(cfg, altitudes, 1, n_weather=32)["p_confirm"]
    pod = SensorPOD(cfg, object_class=1)(altitudes, np.tile([0.28, 0.9, 3000.0, 75.0], (3, 1)), np.full(3, 45.0))
    np.testing.assert_allclose(pod, simulated, atol=0.15)
    assert (pod > SensorPOD(cfg)(altitudes, np.tile([0.28, 0.9, 3000.0, 75.0], (3, 1)), np.full(3, 45.0))).all()
    from maritime_env.belief import vessel_map

    m = vessel_map(SAR, 2, cells=40)
    m.reset([0, 1], np.tile([1000.0, 1000.0], (2, 1)))
    m.raise_at(np.array([0, 1]), np.array([[1000.0, 1000.0], [1000.0, 1000.0]]), np.array([0.5, 0.99]))
    assert m.poc[0].sum() == pytest.approx(1.0) and m.poc[1].sum() == 0.0  # confirmed in env 1: nothing left to find
    assert vessel_map(SAR.replace(map_objects="persons"), 2) is None


def test_map_weights_pool_the_classes_by_count():
    from maritime_env.belief import map_weights

    assert map_weights(SAR) == pytest.approx((2 / 3, 1 / 3))
    assert map_weights(SAR.replace(map_objects="persons")) == (1.0, 0.0)
    assert map_weights(SAR.replace(n_persons=0)) == (0.0, 1.0)
    assert map_weights(PRESETS["easy"]) == pytest.approx((0.5, 0.5))


def test_the_greedy_planner_finds_the_vessel_with_its_map_and_names_a_bad_aim():
    """Rough seas, where persons are confirmed only from low altitudes: with the vessel's map the planner confirms
    more objects than with the persons' map alone, on the same episodes (the vessel it otherwise finds by chance)."""
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes
    from sb3_erppo.search.policies import greedy_pos_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    episodes = EpisodeList.for_seed(0, 8)
    confirmed = {}
    for objects in ("all", "persons"):
        venv = maritime_vec_env("MaritimeSearchDiscrete-v1", 8, episodes.base_seed,
                                {"preset": "sar", "map_objects": objects, "max_steps": 100,
                                 "wave_amplitude_range": (60.0, 80.0)})
        confirmed[objects] = np.mean([r["confirmed"] for r in evaluate_episodes(greedy_pos_policy(venv), venv, episodes)])
    assert confirmed["all"] >= confirmed["persons"] + 0.25, confirmed  # objects per episode (2 persons, 1 vessel)
    with pytest.raises(ValueError, match="aim='middle': allowed"):
        greedy_pos_policy(venv, aim="middle")


def test_the_vessel_map_skips_only_envs_where_no_look_meets_its_mass():
    """A whole-batch look visits only the envs where a footprint meets the vessel's cells; forcing every env (the
    env_indices path) gives the same map and the same gains."""
    from maritime_env.belief import vessel_map

    rng = np.random.default_rng(3)
    skipping, every = vessel_map(SAR, 6, cells=32), vessel_map(SAR, 6, cells=32)
    datum = rng.uniform(400, 1600, (6, 2))
    weather = np.tile([0.9, 0.9, 3000.0, 75.0], (6, 1))  # a POD that the altitude table interpolates
    wind = np.tile([0.6, 0.8], (6, 1))
    for m in (skipping, every):
        m.reset(np.arange(6), datum)
    for step in range(60):
        near = datum[:, None, :] + rng.normal(0, 150, (6, 5, 2))  # UAVs around the datum, some over it
        if step < 10:
            near[5] += 1500.0  # env 5 looks far from the vessel first: its first look at it comes later
        pos = np.concatenate([near, rng.uniform(20, 100, (6, 5, 1))], axis=-1)
        a = skipping.update(pos, weather, np.full(6, 45.0))
        b = every.update(pos, weather, np.full(6, 45.0), env_indices=np.arange(6))
        np.testing.assert_allclose(a, b, atol=1e-12)
        for m in (skipping, every):
            m.advect(weather, wind)
    np.testing.assert_allclose(skipping.mass, every.mass, atol=1e-12)
    assert 0.05 < every.found.mean() < 1.0  # the looks did find part of it


def test_shift_onto_moves_a_map_into_another_maps_frame():
    """A cell i of a map whose frame lies one cell further along x is the other map's cell i + 1 (ground position
    (i + 0.5) c + offset); what leaves the grid is dropped."""
    from maritime_env.belief import shift_onto

    grid = np.arange(16.0).reshape(4, 4)
    out = shift_onto(grid, np.array([50.0, -50.0]), 50.0)
    np.testing.assert_array_equal(out[1:, :3], grid[:3, 1:])
    assert out[0].sum() == 0 and out[:, 3].sum() == 0
    assert shift_onto(grid, np.array([400.0, 0.0]), 50.0).sum() == 0
    np.testing.assert_array_equal(shift_onto(grid, np.array([10.0, -10.0]), 50.0), grid)  # under half a cell
