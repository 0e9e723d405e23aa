"""maritime_env with the PettingZoo/SuperSuit ecosystem: "human" rendering (pygame) and flat observations."""

from __future__ import annotations

import functools
import importlib.util
import sys
import warnings

import numpy as np
import pytest
from gymnasium import spaces

import maritime_env

HAS_PYGAME = importlib.util.find_spec("pygame") is not None
needs_pygame = pytest.mark.skipif(not HAS_PYGAME, reason="pygame (pip install sb3-erppo[human]) not installed")
SMALL = {"preset": "easy", "max_steps": 30}


@pytest.fixture
def headless_pygame(monkeypatch):
    """pygame with SDL's dummy video driver (no display needed); every window is closed afterwards."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    yield pygame
    pygame.display.quit()


def _random_actions(env, rng: np.random.Generator) -> dict:
    return {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}


# ---------------------------------------------------------------------------------------------------- rendering
def test_human_is_a_render_mode_and_bad_modes_are_named():
    assert maritime_env.MaritimeSearchParallelEnv.metadata["render_modes"] == ["human", "rgb_array"]
    with pytest.raises(ValueError, match=r"render_mode='ansi' is unknown: allowed None, 'human', 'rgb_array'"):
        maritime_env.parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match=r"render_mode='ansi'"):
        maritime_env.make_vec_env(1, backend="batched", render_mode="ansi", **SMALL)


@needs_pygame
def test_pettingzoo_render_test_passes(headless_pygame):
    from pettingzoo.test import render_test

    render_test(functools.partial(maritime_env.env, **SMALL))  # "human" (returns None) and "rgb_array" (an image)
    assert not headless_pygame.display.get_init()  # env.close() closed the window


@needs_pygame
def test_human_window_shows_the_rgb_array_frame(headless_pygame):
    pygame = headless_pygame
    human = maritime_env.parallel_env(render_mode="human", **SMALL)
    rgb = maritime_env.parallel_env(render_mode="rgb_array", **SMALL)
    for env in (human, rgb):
        env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(2):
        actions = _random_actions(human, rng)
        human.step(actions)
        rgb.step(actions)
        assert human.render() is None
        frame = rgb.render()
        surface = pygame.display.get_surface()
        assert surface.get_size() == (frame.shape[1], frame.shape[0])  # the window has the frame's size
        np.testing.assert_array_equal(pygame.surfarray.array3d(surface).transpose(1, 0, 2), frame)
    human.close()
    assert not pygame.display.get_init()
    human.close()  # closing twice is harmless


@needs_pygame
def test_batched_vec_env_human_render(headless_pygame):
    venv = maritime_env.make_vec_env(1, seed=0, backend="batched", render_mode="human", **SMALL)
    venv.reset()
    assert venv.render() is None and headless_pygame.display.get_surface() is not None
    venv.close()
    assert not headless_pygame.display.get_init()
    rgb = maritime_env.make_vec_env(1, seed=0, backend="batched", render_mode="rgb_array", **SMALL)
    rgb.reset()
    image = rgb.render()
    assert image.ndim == 3 and image.dtype == np.uint8
    assert rgb.render(mode="human") is None  # SB3's convention: an rgb_array VecEnv can still be shown
    assert headless_pygame.display.get_surface().get_size() == (image.shape[1], image.shape[0])
    rgb.close()


def test_human_mode_without_pygame_builds_and_render_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # `import pygame` now raises ImportError
    par = maritime_env.parallel_env(render_mode="human", **SMALL)  # construction never needs pygame
    par.reset(seed=0)
    par.step(_random_actions(par, np.random.default_rng(0)))
    with pytest.raises(ImportError, match=r"pip install sb3-erppo\[human\]"):
        par.render()
    par.close()
    aec = maritime_env.env(render_mode="human", **SMALL)
    aec.reset(seed=0)
    with pytest.raises(ImportError, match=r"sb3-erppo\[human\]"):
        aec.render()
    aec.close()
    venv = maritime_env.make_vec_env(1, seed=0, backend="batched", render_mode="human", **SMALL)
    venv.reset()
    with pytest.raises(ImportError, match=r"sb3-erppo\[human\]"):
        venv.render()
    venv.close()
    # rgb_array needs no extra
    rgb = maritime_env.parallel_env(render_mode="rgb_array", **SMALL)
    rgb.reset(seed=0)
    assert rgb.render().dtype == np.uint8


# ---------------------------------------------------------------------------------------------------- flat observations
def test_flat_observations_are_the_flattened_dict():
    flat_env = maritime_env.parallel_env(observation_format="flat", **SMALL)
    dict_env = maritime_env.parallel_env(**SMALL)
    agent = flat_env.possible_agents[0]
    dict_space = dict_env.observation_space(agent)
    space = flat_env.observation_space(agent)
    assert isinstance(space, spaces.Box) and space == spaces.flatten_space(dict_space)
    assert space.shape == (sum(int(np.prod(s.shape)) for s in dict_space.spaces.values()),) and space.dtype == np.float32
    assert list(dict_space.spaces) == ["map", "map_coarse", "obs", "state"]  # gymnasium sorts the keys
    flat_obs, _ = flat_env.reset(seed=4)
    dict_obs, _ = dict_env.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(6):
        for a in flat_env.possible_agents:
            np.testing.assert_array_equal(flat_obs[a], spaces.flatten(dict_space, dict_obs[a]))
            assert space.contains(flat_obs[a])
            np.testing.assert_array_equal(spaces.unflatten(dict_space, flat_obs[a])["state"], flat_env.state())
        np.testing.assert_array_equal(flat_env.state(), dict_env.state())  # state() is the same Box either way
        actions = _random_actions(flat_env, rng)
        flat_obs, flat_rewards, *_ = flat_env.step(actions)
        dict_obs, dict_rewards, *_ = dict_env.step(actions)
        assert flat_rewards == dict_rewards


def test_bad_observation_format_is_named():
    with pytest.raises(ValueError, match=r"observation_format='box' is unknown: allowed 'dict', 'flat'"):
        maritime_env.parallel_env(observation_format="box")
    with pytest.raises(ValueError, match=r"observation_format='box'"):
        maritime_env.env(observation_format="box")


def test_flat_env_passes_the_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # parallel_api_test passes options={"options": 1}: ignored with a warning
        parallel_api_test(maritime_env.parallel_env(observation_format="flat", **SMALL), num_cycles=15)


def test_supersuit_black_death_composes_with_flat_observations():
    import supersuit

    with pytest.raises(AssertionError, match="Box"):  # the reason for the option: Box-only wrappers reject the Dict
        supersuit.black_death_v3(maritime_env.parallel_env(**SMALL)).reset(seed=0)
    env = supersuit.black_death_v3(maritime_env.parallel_env(observation_format="flat", **SMALL))
    observations, _ = env.reset(seed=0)
    space = env.observation_space(env.possible_agents[0])
    rng = np.random.default_rng(2)
    for _ in range(5):
        assert sorted(observations) == sorted(env.possible_agents)
        assert all(space.contains(o) for o in observations.values())
        observations, rewards, terminations, truncations, _ = env.step(_random_actions(env, rng))
        assert set(rewards) == set(env.possible_agents)
    assert not any(terminations.values()) and not any(truncations.values())
