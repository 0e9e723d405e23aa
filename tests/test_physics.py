"""Physics of maritime_env moves the right way, measured over many seeded samples through the whole core."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from maritime_env import PRESETS, detection, ocean, weather
from maritime_env.core import SimulationCore

N_SAMPLES = 1500
CFG = PRESETS["paper"].replace(n_uavs=1)
PERSON, SHIP = 0, CFG.n_persons  # object rows: persons first, then the ship


def _look(z, fog=0.0, rain=0.0, amp=4.0, wave_length=3000.0, target=PERSON, n=N_SAMPLES, seed=0, cfg=CFG):
    """Locational probabilities and false positives of one UAV straight above ``target`` (others far away)."""
    core = SimulationCore(cfg, n)
    objects = np.array([[5.0, 5.0]] * cfg.n_objects)
    objects[target] = (250.0, 250.0)
    options = {"weather": {"fog": fog, "rain": rain, "wave_length": wave_length, "wave_amplitude": amp},
               "uav_positions": np.array([[250.0, 250.0, z]]), "object_positions": objects}
    core.reset(None, seeds=list(range(seed, seed + n)), options=[options] * n)
    return core.locational_probabilities[:, 0, target], core.n_false_positives[:, 0]


def _mean_conf(**kw):
    return float(_look(**kw)[0].mean())


def _strictly_decreasing(values):
    return all(a > b for a, b in itertools.pairwise(values))


def test_person_confidence_falls_with_altitude():
    means = [_mean_conf(z=z) for z in (12.0, 25.0, 45.0, 70.0, 110.0)]
    assert _strictly_decreasing(means), means
    assert means[0] > 0.8 and means[-1] < 0.15


def test_person_confidence_falls_with_fog():
    means = [_mean_conf(z=40.0, fog=f) for f in (0.0, 0.1, 0.2, 0.3)]
    assert _strictly_decreasing(means), means


def test_person_confidence_falls_with_rain():
    means = [_mean_conf(z=30.0, rain=r) for r in (0.0, 0.4, 0.8, 1.0)]
    assert _strictly_decreasing(means), means


def test_person_confidence_falls_with_wave_amplitude():
    means = [_mean_conf(z=20.0, amp=a) for a in (4.0, 25.0, 45.0, 80.0)]
    assert _strictly_decreasing(means), means


def test_ship_is_more_detectable_than_person():
    for z in (60.0, 150.0, 300.0):
        person_rate = float((_look(z=z, target=PERSON)[0] > 0).mean())
        ship_rate = float((_look(z=z, target=SHIP)[0] > 0).mean())
        assert ship_rate > person_rate + 0.3, (z, ship_rate, person_rate)
    # the ship still fades out in the densest fog at altitude
    assert _mean_conf(z=300.0, fog=0.3, target=SHIP) < 0.5 * _mean_conf(z=300.0, fog=0.0, target=SHIP)


def test_false_positives_rise_with_sea_state():
    # objects out of view: every detection is clutter
    rates = [float(_look(z=80.0, amp=a, target=PERSON)[1].mean()) for a in (4.0, 30.0, 60.0, 80.0)]
    assert _strictly_decreasing(rates[::-1]), rates
    assert rates[0] < 0.1 and rates[-1] > 0.2


def test_ambiguity_comes_from_physics():
    # a person near the resolution limit in fog: intermediate confidences, high binary entropy
    lp, _ = _look(z=45.0, fog=0.2)
    seen = lp[lp > 0].astype(np.float64)
    assert seen.size > 100
    assert 0.25 < seen.mean() < 0.6
    entropy = -(seen * np.log2(seen) + (1 - seen) * np.log2(1 - seen))
    assert entropy.mean() > 0.75
    # close and clear: confident and consistent
    close, _ = _look(z=10.0)
    assert (close > 0).mean() > 0.95 and close[close > 0].mean() > 0.8
    # the confidence is a deterministic-ish function of the physics: modest spread for the never-hidden ship
    ship, _ = _look(z=200.0, target=SHIP)
    assert ship[ship > 0].std() < 0.08


def test_batch_size_does_not_change_an_env():
    rng = np.random.default_rng(0)
    cfg = PRESETS["storm"]
    big, single = SimulationCore(cfg, 3), SimulationCore(cfg, 1)
    big.reset(None, seeds=[4, 5, 6])
    single.reset(None, seeds=[5])
    for _ in range(70):  # crosses two RNG chunks
        a = rng.uniform(-1, 1, (3, cfg.n_uavs, 3))
        big.step(a)
        single.step(a[1:2])
        np.testing.assert_array_equal(big.detections[1], single.detections[0])
        np.testing.assert_array_equal(big.object_positions[1], single.object_positions[0])
        np.testing.assert_array_equal(big.weather[1], single.weather[0])
    obs_big, state_big = big.observe()
    obs_single, state_single = single.observe()
    np.testing.assert_array_equal(obs_big[1], obs_single[0])
    np.testing.assert_array_equal(state_big[1], state_single[0])


def test_objects_drift_downwind_and_stay_in_area():
    cfg = PRESETS["paper"].replace(n_uavs=1)
    n = 200
    core = SimulationCore(cfg, n)
    objects = np.array([[250.0, 250.0]] * cfg.n_objects)
    options = {"weather": {"wave_amplitude": 60.0, "wave_length": 1500.0}, "object_positions": objects}
    core.reset(None, seeds=list(range(n)), options=[options] * n)
    for _ in range(60):
        core.step(np.zeros((n, 1, 3)))
    displacement = core.object_positions - 250.0  # (B, O, 2)
    downwind = np.einsum("boi,bi->bo", displacement, core.wind_direction)
    assert np.all(downwind.mean(axis=0) > 1.0)  # metres over 60 s
    assert np.all(np.isfinite(core.object_positions))


def test_weather_changes_slowly_in_storm_and_stays_in_range():
    cfg = PRESETS["storm"]
    core = SimulationCore(cfg, 8)
    core.reset(None, seeds=list(range(8)))
    start = core.weather.copy()
    for _ in range(100):
        core.step(np.zeros((8, cfg.n_uavs, 3)))
    assert np.all(core.weather != start)
    low = np.array([cfg.fog_range[0], cfg.rain_range[0], cfg.wave_length_range[0], cfg.wave_amplitude_range[0]])
    high = np.array([cfg.fog_range[1], cfg.rain_range[1], cfg.wave_length_range[1], cfg.wave_amplitude_range[1]])
    assert np.all((core.weather >= low) & (core.weather <= high))
    still = SimulationCore(PRESETS["paper"], 2)
    still.reset(None, seeds=[0, 1])
    w = still.weather.copy()
    still.step(np.zeros((2, 5, 3)))
    np.testing.assert_array_equal(still.weather, w)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_extreme_weather_never_gives_nan(preset):
    cfg = PRESETS[preset]
    core = SimulationCore(cfg, 4)
    extreme = {"fog": 1.0, "rain": 1.0, "wave_length": 100.0, "wave_amplitude": 300.0}
    calm = {"fog": 0.0, "rain": 0.0, "wave_length": 20000.0, "wave_amplitude": 0.0}
    uavs = np.tile([[0.0, 0.0, cfg.min_altitude]], (cfg.n_uavs, 1))
    core.reset(None, seeds=[0, 1, 2, 3], options=[{"weather": extreme}, {"weather": calm},
                                                   {"weather": extreme, "uav_positions": uavs}, None])
    rng = np.random.default_rng(0)
    for _ in range(40):
        core.step(rng.uniform(-1, 1, (4, cfg.n_uavs, 3)))
        obs, state = core.observe()
        for arr in (obs, state, core.detections, core.locational_probabilities, core.rewards):
            assert np.all(np.isfinite(arr))
        assert np.all(np.abs(obs) <= 1.0) and np.all(np.abs(state) <= 1.0)


# ------------------------------------------------------------------------------------ model functions
def test_visibility_models():
    assert weather.visibility(weather.total_extinction(0.0, 0.0)) == pytest.approx(20000.0)
    assert weather.rain_extinction(0.0) == pytest.approx(0.0, abs=1e-12)
    fog = weather.fog_extinction(np.linspace(0, 1, 11))
    rain = weather.rain_extinction(np.linspace(0, 1, 11))
    assert np.all(np.diff(fog) > 0) and np.all(np.diff(rain) > 0)
    assert 100.0 < weather.visibility(weather.total_extinction(0.3, 0.0)) < 200.0  # the paper's fog cap
    assert 300.0 < weather.visibility(weather.total_extinction(0.0, 1.0)) < 700.0
    assert np.all(np.diff(weather.sensed_visibility(weather.total_extinction(np.linspace(0, 1, 5), 0.0))) < 0)


def test_detector_curves():
    assert detection.ttp_probability(np.array(1.0)) == pytest.approx(0.5)
    ratios = np.linspace(0.1, 10, 50)
    assert np.all(np.diff(detection.ttp_probability(ratios)) > 0)
    assert detection.ground_sampling_distance(100.0, 90.0, 200) == pytest.approx(1.0)
    u = np.random.default_rng(0).random(200_000)
    assert detection.beta_inverse_cdf(u, 2.0, 6.0).mean() == pytest.approx(0.25, abs=0.005)


def test_ocean_models():
    # Stokes drift finite and bounded by the breaking-steepness clamp, growing with amplitude
    speeds = ocean.stokes_drift_speed(521.0, np.array([4.0, 20.0, 80.0, 300.0]))
    assert np.all(np.isfinite(speeds)) and np.all(np.diff(speeds) >= 0) and speeds[-1] < 1.0
    wind = ocean.wind_speed_from_waves(np.array([4.0, 40.0, 80.0]))
    assert np.all(np.diff(wind) > 0) and np.all(np.diff(ocean.whitecap_fraction(wind)) > 0)
    # high sun glints more than low sun into a nadir camera
    assert ocean.glint_strength(np.deg2rad(80), 5.0) > ocean.glint_strength(np.deg2rad(30), 5.0)
    # persons hide in troughs only in waves higher than their head; ships never
    phase = np.linspace(0, 2 * np.pi, 64)[None]
    is_person = np.ones(64, bool)
    assert np.all(ocean.trough_visible_fraction(phase, np.array([0.2]), is_person) == 1.0)
    rough = ocean.trough_visible_fraction(phase, np.array([1.6]), is_person)
    assert rough.min() == pytest.approx(0.1, abs=0.01) and rough.max() == 1.0
    assert np.all(ocean.trough_visible_fraction(phase, np.array([1.6]), ~is_person) == 1.0)
    assert ocean.person_sea_factor(1.5) == 0.25 and ocean.ship_sea_factor(1.5) == 0.9
