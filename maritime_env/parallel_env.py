"""Maritime Search (``maritime_search_v0``): multi-UAV search for persons in the water and a ship.

=================== ==========================================================================
Import              ``import maritime_env; env = maritime_env.parallel_env()``
Actions             continuous ``Box(-1, 1, (3,))`` or discrete ``Discrete(7)``
Parallel API        yes (``maritime_env.env()`` is the AEC version)
Manual control      no
Agents              ``agents = ["uav_0", …, "uav_{n_uavs-1}"]`` (5 in the paper preset)
Observation shape   ``Dict(obs=Box(obs_dim,), state=Box(state_dim,))``; 59 and 41 with the paper preset
Observation values  [-1, 1]
State shape         ``(state_dim,)`` (``state()``, identical to every agent's ``obs["state"]``)
=================== ==========================================================================

A team of UAVs searches a square patch of sea (``area_size`` m, altitude band ``[min_altitude, max_altitude]``)
for ``n_persons`` persons in the water and ``n_ships`` ships that drift with the wind, the waves and a random walk.
Each UAV carries a nadir camera; a detector (analytic physics model, or an OpenCV renderer + image detector) turns
what the camera sees into detections with confidences: the paper's locational probabilities p(o, x, t). Fog, rain,
sea state, altitude, wave-trough hiding, glint and whitecaps make those confidences ambiguous; the initial position
of the (first) ship is known to every UAV. Physics and sources: ``docs/maritime_env.md``.

Observations
------------
Each agent gets ``{"obs": local view, "state": global state}`` (float32, every element in [-1, 1]).
With ``U = n_uavs``, ``O = n_persons + n_ships``, ``k = max_detections``, A = ``area_size``,
``z_n = 2 (z - min_altitude)/(max_altitude - min_altitude) - 1``:

``obs`` (``3 + 1 + 2 + 3(U-1) + 5k + 1`` elements):

==================  ===========================================================================
index               meaning
==================  ===========================================================================
0, 1, 2             own pose: 2x/A - 1, 2y/A - 1, z_n
3                   time left: (max_steps - step) / max_steps
4, 5                initial ship position relative to the UAV: (x_s - x)/A, (y_s - y)/A
6 … 6+3(U-1)        every other UAV (in agent order) relative: Δx/A, Δy/A, Δz/(altitude span)
next 5k             k detection slots sorted by confidence: is_person, is_ship, confidence,
                    ΔX/A, ΔY/A (ground offset of the box centre from the UAV); empty slot = zeros
last                sensed visibility, log scale: 0 ↔ 50 m, 1 ↔ 20 km
==================  ===========================================================================

``state`` (``3U + 6O + 8`` elements): every UAV pose (as above, 3 each); every object (persons first, then ships):
2x/A - 1, 2y/A - 1, is_person, is_ship, confirmed, team's best locational probability so far; weather: fog,
rain (sliders), wave_length/20000, wave_amplitude/300; wind direction (cos, sin); sensed visibility;
elapsed time step/max_steps.

Actions
-------
- ``action_type="continuous"``: ``Box(-1, 1, (3,))``, a velocity (vx, vy, vz) × ``max_speed`` m/step; finite values
  outside [-1, 1] are clipped, NaN/inf raise ``ValueError``.
- ``action_type="discrete"``: ``Discrete(7)``: 0 hover, 1 +x, 2 -x, 3 +y, 4 -y, 5 climb, 6 descend (each
  ``max_speed`` m); other values raise ``ValueError``.
Positions are clipped to the area and the altitude to ``[min_altitude, max_altitude]`` (walls are physics).

Rewards
-------
- ``reward="detections"`` (paper, supplement Eq. R_t): the number of ground-truth objects detected with the right
  class. ``team_reward=True`` (default): every UAV gets the number of *distinct* objects detected by the team this
  step (cooperative credit, no reward for piling onto the same target, predictable from the global state);
  ``team_reward=False``: each UAV counts the objects in its own image.
- ``reward="information"`` (paper Eq. (value), I(t+1) - I(t)): the increase of the team's best locational
  probability per object, summed over objects, shared by all UAVs.

An object is *confirmed* once some UAV's locational probability for it reaches ``confirm_threshold``; the episode
*terminates* when all objects are confirmed and is *truncated* after ``max_steps`` steps.

Infos (per agent)
-----------------
``detections`` (k, 7) float32 rows ``class_id, confidence, u, v, w, h, object_id`` (confidence 0 = empty slot,
object_id -1 = false positive); ``pose`` (3,) float64 metres; ``weather`` {fog, rain, wave_length, wave_amplitude};
``step`` int; ``locational_probabilities`` (O,) float32 (0 when not seen, or seen with the wrong class);
``n_false_positives`` int.

Arguments
---------
``maritime_env.parallel_env(preset="paper", render_mode=None, **overrides)``: ``preset`` one of
``maritime_env.PRESETS`` ("paper", "easy", "storm") or a ``MaritimeSearchConfig``; ``overrides`` any config field
(see ``MaritimeSearchConfig``). ``reset(seed=None, options=None)`` with options
``{"weather": {"fog", "rain", "wave_length", "wave_amplitude"}, "uav_positions": (U, 3), "object_positions": (O, 2)}``,
each optional; values outside their scales or the area raise ``ValueError``.

Version history
---------------
- v0: initial release. Later v0 changes kept trajectories bit-identical for the same seeds and actions (faster
  reset, observation and info assembly; ``make_vec_env(..., infos="minimal")`` for VecEnvs that need only SB3's
  info keys).
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from maritime_env.config import MaritimeSearchConfig, make_config
from maritime_env.core import SimulationCore

__all__ = ["MaritimeSearchParallelEnv", "build_spaces", "parallel_env"]


def build_spaces(cfg: MaritimeSearchConfig, core: SimulationCore) -> tuple[spaces.Dict, spaces.Space]:
    """The per-agent observation and action spaces of a config (shared by the ParallelEnv and the VecEnvs)."""
    observation_space = spaces.Dict({
        "obs": spaces.Box(-1.0, 1.0, (core.obs_dim,), dtype=np.float32),
        "state": spaces.Box(-1.0, 1.0, (core.state_dim,), dtype=np.float32),
    })
    if cfg.action_type == "continuous":
        action_space: spaces.Space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    else:
        action_space = spaces.Discrete(7)
    return observation_space, action_space


class MaritimeSearchParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv over :class:`~maritime_env.core.SimulationCore` with a batch of one."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "maritime_search_v0", "render_modes": ["rgb_array"], "is_parallelizable": True, "render_fps": 10,
    }

    def __init__(self, config: MaritimeSearchConfig, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: allowed None or 'rgb_array'")
        self.config = config
        self.render_mode = render_mode
        self.core = SimulationCore(config, 1)
        self.possible_agents = [f"uav_{i}" for i in range(config.n_uavs)]
        self.agents: list[str] = []
        self._observation_space, self._action_space = build_spaces(config, self.core)
        self._has_reset = False

    @functools.cache  # noqa: B019 (spaces are cached per agent name, PettingZoo convention)
    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        return self._action_space

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        self.core.reset([0], [seed], [options])
        self.agents = list(self.possible_agents)
        self._has_reset = True
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]):
        if not self._has_reset or not self.agents:
            raise RuntimeError("step() called before reset() or after the episode ended: call reset()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.possible_agents]
        if missing or unknown:
            raise ValueError(f"actions must have one entry per agent: missing {missing}, unknown {unknown}")
        if self.config.action_type == "continuous":
            batch = np.stack([np.asarray(actions[a], dtype=np.float64).reshape(-1) for a in self.agents])[None]
        else:
            values = [np.asarray(actions[a]) for a in self.agents]
            bad = [a for a, v in zip(self.agents, values, strict=True) if v.size != 1]
            if bad:
                raise ValueError(f"discrete actions of {bad} are not single integers in [0, 6]")
            batch = np.array([v.reshape(()) for v in values])[None]
        self.core.step(batch)
        core = self.core
        observations = self._observations()
        rewards = {a: float(r) for a, r in zip(self.agents, core.rewards[0].tolist(), strict=True)}
        term, trunc = bool(core.terminated[0]), bool(core.truncated[0])
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        infos = self._infos()
        if term or trunc:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self.core.observe()[1][0]

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return render_rgb(self.core, 0)

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ helpers
    def camera_scene(self, agent: str):
        """The :class:`~maritime_env.rendering.CameraScene` of ``agent`` at the current step."""
        return self.core.camera_scene(0, self.possible_agents.index(agent))

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        obs, state = self.core.observe()
        return {a: {"obs": obs[0, i], "state": state[0].copy()} for i, a in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        return dict(zip(self.possible_agents, self.core.agent_infos(), strict=True))


def render_rgb(core: SimulationCore, env_index: int) -> np.ndarray:
    """Mission map beside every UAV's annotated camera frame, for env ``env_index`` of a core."""
    try:
        from maritime_env import rendering
    except ImportError as exc:
        raise RuntimeError(f"render_mode='rgb_array' needs maritime_env.rendering (opencv): {exc}") from exc
    cfg = core.config
    b = env_index
    frames = core.camera_frames[b] if cfg.detector == "image" else None
    if frames is None or len(frames) != core.n_uavs:
        frames = [rendering.render_camera_frame(core.camera_scene(b, u), core.display_rng(b, u))
                  for u in range(core.n_uavs)]
    annotated = [rendering.annotate_frame(f.copy(), core.detections[b, u], cfg.confirm_threshold)
                 for u, f in enumerate(frames)]
    width, height = cfg.image_size
    gsd = 2.0 * core.uav_positions[b, :, 2] * np.tan(np.deg2rad(cfg.camera_fov_deg) / 2.0) / width
    footprints = np.stack([gsd * width, gsd * height], axis=1)
    mission = rendering.render_mission_map(
        cfg.area_size, core.uav_positions[b], footprints, core.object_positions[b], core.object_classes,
        core.confirmed[b], [core.detections[b, u] for u in range(core.n_uavs)], 2 * height * 2,
        fov_deg=cfg.camera_fov_deg, image_size=cfg.image_size, threshold=cfg.confirm_threshold,
    )
    return rendering.compose_render(mission, annotated)


def parallel_env(preset: str | MaritimeSearchConfig = "paper", render_mode: str | None = None,
                 **overrides: Any) -> MaritimeSearchParallelEnv:
    """Create the ParallelEnv of a preset (``maritime_env.PRESETS``) with config ``overrides``."""
    return MaritimeSearchParallelEnv(make_config(preset, **overrides), render_mode=render_mode)
