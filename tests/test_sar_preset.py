"""The realistic search-and-rescue preset: its sensor, its speeds, its rendering and its search geometry."""

from __future__ import annotations

import numpy as np
import pytest

import maritime_env
from maritime_env import PRESETS, make_config
from maritime_env.core import SimulationCore
from sb3_erppo.search.policies import detection_profile, lawnmower_altitude

SAR = PRESETS["sar"]


def _weather(fog: float, rain: float, amplitude: float) -> dict:
    return {"fog_range": (fog, fog), "rain_range": (rain, rain), "wave_amplitude_range": (amplitude, amplitude)}


def test_the_weather_decides_from_which_altitudes_a_person_is_confirmable():
    altitudes = np.array([15.0, 40.0, 80.0, 120.0])
    clear = detection_profile(SAR.replace(**_weather(0.0, 0.0, 5.0)), altitudes, 0, n_weather=16)["p_confirm"]
    rough = detection_profile(SAR.replace(**_weather(0.25, 0.9, 75.0)), altitudes, 0, n_weather=16)["p_confirm"]
    assert clear[-1] > 0.8  # clear and calm: confirmable from the 120 m ceiling
    assert rough[1] < 0.2 and rough[0] > rough[-1]  # fog, rain and a rough sea: only low down
    assert np.all(clear >= rough - 0.05)
    ship = detection_profile(SAR.replace(**_weather(0.25, 0.9, 75.0)), altitudes, 1, n_weather=16)["p_confirm"]
    assert ship.min() > 0.9  # the vessel from anywhere


def test_the_team_reaches_a_coverage_factor_of_about_one():
    derivation = lawnmower_altitude(SAR)
    best = int(np.argmax(derivation["objective"]))
    track = SAR.n_uavs * SAR.max_speed * SAR.max_steps
    coverage_factor = track * derivation["sweep_width"][best] / (2 * SAR.person_spread) ** 2
    assert 0.8 < coverage_factor < 1.25, coverage_factor


@pytest.mark.parametrize("action_type, altitude_control, action, expected", [
    ("continuous", "rate", [[[1.0, 0.0, 1.0]]], (20.0, 0.0, 10.0)),
    ("continuous", "rate", [[[0.0, -1.0, -0.5]]], (0.0, -20.0, -5.0)),
    ("continuous", "target", [[[1.0, 0.0, 1.0]]], (20.0, 0.0, 10.0)),  # toward 120 m, at the climb speed
    ("continuous", "target", [[[0.0, -1.0, -0.5]]], (0.0, -20.0, -10.0)),  # toward 37.5 m, at the climb speed
    ("continuous", "target", [[[0.0, 0.0, 0.0]]], (0.0, 0.0, 5.0)),  # 65 m, the band's middle: reached in one step
    ("discrete", "target", [[5]], (0.0, 0.0, 10.0)),  # climb: the climb speed (discrete ignores altitude_control)
    ("discrete", "target", [[1]], (20.0, 0.0, 0.0)),  # +x: the horizontal speed
])
def test_climb_speed_limits_the_vertical_move(action_type, altitude_control, action, expected):
    cfg = SAR.replace(n_uavs=1, action_type=action_type, altitude_control=altitude_control, drift_diffusivity=0.0)
    core = SimulationCore(cfg, 1)
    core.reset(None, [0], [{"uav_positions": np.array([[1000.0, 1000.0, 60.0]])}])
    before = core.uav_positions.copy()
    core.step(np.array(action))
    moved = core.uav_positions[0, 0] - before[0, 0]
    assert np.allclose(moved, expected), (moved, expected)


def test_a_target_altitude_is_flown_to_and_held_and_bad_modes_are_named():
    cfg = SAR.replace(n_uavs=2, drift_diffusivity=0.0)
    assert cfg.altitude_control == "target" and maritime_env.config.V0_OVERRIDES["altitude_control"] == "rate"
    core = SimulationCore(cfg, 1)
    core.reset(None, [0], [{"uav_positions": np.array([[500.0, 500.0, 60.0], [900.0, 900.0, 30.0]])}])
    action = np.array([[[0.0, 0.0, 2.0 * (25.0 - 10.0) / 110.0 - 1.0], [0.0, 0.0, 5.0]]])  # 25 m; above the ceiling
    heights = []
    for _ in range(12):
        core.step(action)
        heights.append(core.uav_positions[0, :, 2].copy())
    heights = np.array(heights)
    assert np.all(np.abs(np.diff(heights, axis=0)) <= cfg.climb_speed + 1e-9)
    np.testing.assert_allclose(heights[:, 0], [50.0, 40.0, 30.0] + [25.0] * 9, atol=1e-9)  # then it holds
    np.testing.assert_allclose(heights[-1, 1], cfg.max_altitude)  # clipped to the ceiling, like any action
    with pytest.raises(ValueError, match=r"altitude_control='climb'.*'target', 'rate'"):
        make_config("sar", altitude_control="climb")


def test_a_waypoint_is_flown_to_at_full_speed_and_bad_settings_are_named():
    cfg = SAR.replace(n_uavs=1, horizontal_control="waypoint", drift_diffusivity=0.0)
    reach = cfg.waypoint_reach
    cells, _, crop = cfg.map_shape
    assert reach == pytest.approx(0.5 * crop * cfg.area_size / cells) and reach > cfg.max_speed
    core = SimulationCore(cfg, 1)
    core.reset(None, [0], [{"uav_positions": np.array([[1000.0, 1000.0, 60.0]])}])
    # a waypoint 0.1 x reach east and 0.02 x reach north: full speed east at first, north only what is left
    action = np.array([[[0.1, 0.02, 2.0 * (60.0 - 10.0) / 110.0 - 1.0]]])
    core.step(action)
    np.testing.assert_allclose(core.uav_positions[0, 0], [1000.0 + cfg.max_speed, 1000.0 + 0.02 * reach, 60.0])
    # re-issued from the new place it points further on: the waypoint moves with the UAV, as a steering command
    core.step(action)
    np.testing.assert_allclose(core.uav_positions[0, 0, :2], [1000.0 + 2 * cfg.max_speed, 1000.0 + 0.04 * reach])
    # the velocity interface moves a tenth of max_speed for the same action
    slow = SimulationCore(cfg.replace(horizontal_control="velocity"), 1)
    slow.reset(None, [0], [{"uav_positions": np.array([[1000.0, 1000.0, 60.0]])}])
    slow.step(action)
    np.testing.assert_allclose(slow.uav_positions[0, 0, :2], [1000.0 + 0.1 * cfg.max_speed, 1000.0 + 0.02 * cfg.max_speed])
    assert cfg.replace(waypoint_range=50.0).waypoint_reach == 50.0
    with pytest.raises(ValueError, match=r"horizontal_control='goal'.*'velocity', 'waypoint'"):
        make_config("sar", horizontal_control="goal")
    with pytest.raises(ValueError, match=r"waypoint_range=-1.0"):
        make_config("sar", waypoint_range=-1.0)


def test_frames_render_at_the_display_size_and_detections_follow():
    env = maritime_env.parallel_env("sar", render_mode="rgb_array", n_uavs=2)
    env.reset(seed=1)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] < 2000  # not a 12 MP camera frame per UAV
    scene = env.camera_scene("uav_0")
    assert scene.image_size == SAR.render_size
    assert SAR.detection_image_size == SAR.image_size  # the analytic detector's rows are in sensor pixels
    assert SAR.replace(detector="image").detection_image_size == SAR.render_size


@pytest.mark.parametrize("overrides, message", [
    ({"render_size": (512, 512)}, "aspect ratio"),
    ({"render_size": (8000, 6000)}, "render_size=(8000, 6000)"),
    ({"max_climb_speed": 0.0}, "max_climb_speed=0.0"),
    ({"max_climb_speed": float("nan")}, "max_climb_speed=nan"),
    ({"image_size": (5000, 2800), "render_size": None}, "set render_size"),
])
def test_bad_sensor_and_speed_settings_are_named(overrides, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_config("sar", **overrides)


def test_the_paper_keeps_one_speed_and_its_camera_and_the_realistic_presets_share_the_platform():
    cfg = PRESETS["paper"]
    assert cfg.max_climb_speed is None and cfg.climb_speed == cfg.max_speed and cfg.frame_size == cfg.image_size
    shared = ("max_altitude", "max_speed", "max_climb_speed", "step_duration_s", "camera_fov_deg", "image_size",
              "render_size", "person_size", "ship_size", "drift_diffusivity")
    for name in ("easy", "storm"):
        assert all(getattr(PRESETS[name], f) == getattr(SAR, f) for f in shared), name
    storm = PRESETS["storm"]
    assert (storm.area_size, storm.n_uavs, storm.max_steps) == (SAR.area_size, SAR.n_uavs, SAR.max_steps)
    assert storm.fog_range[1] > SAR.fog_range[1] and storm.wave_amplitude_range[1] > SAR.wave_amplitude_range[1]


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
def test_both_backends_fly_the_same_sar_trajectories(action_type):
    venvs = [maritime_env.make_vec_env(2, seed=3, backend=b, preset="sar", action_type=action_type)
             for b in ("batched", "supersuit")]
    obs = [v.reset() for v in venvs]
    rng = np.random.default_rng(0)
    for _ in range(6):
        actions = (rng.uniform(-1, 1, (venvs[0].num_envs, 3)).astype(np.float32) if action_type == "continuous"
                   else rng.integers(0, 7, venvs[0].num_envs))
        obs = [v.step(actions)[0] for v in venvs]
        assert np.array_equal(obs[0]["obs"], obs[1]["obs"])
    for v in venvs:
        v.close()
