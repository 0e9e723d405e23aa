"""Maritime Search (``maritime_search_v1``): multi-UAV search for persons in the water and a ship.

=================== ==========================================================================
Import              ``import maritime_env; env = maritime_env.parallel_env()``
Actions             continuous ``Box(-1, 1, (3,))`` or discrete ``Discrete(7)``
Parallel API        yes (``maritime_env.env()`` is the AEC version)
Manual control      no
Agents              ``agents = ["uav_0", …, "uav_{n_uavs-1}"]`` (5 in the paper preset)
Observation shape   ``Dict(map=Box(5, L, L), map_coarse=Box(6, G, G), obs=Box(obs_dim,), state=Box(state_dim,))``;
                    paper preset: L = 7, G = 8, 59 and 233; ``belief_map=False`` (v0): ``obs`` and ``state`` (41)
                    only; ``observation_format="flat"``: one Box of all keys flattened
Observation values  ``obs``, ``state`` in [-1, 1]; ``map``, ``map_coarse`` in [0, 1]
Render modes        ``"human"`` (pygame window, optional extra), ``"rgb_array"``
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

``obs`` (``3 + 1 + 2 + 3(U-1) + 5k + 1`` elements, 6 more with ``observe_weather=True``):

==================  ===========================================================================
index               meaning
==================  ===========================================================================
0, 1, 2             own pose: 2x/A - 1, 2y/A - 1, z_n
3                   time left: (max_steps - step) / max_steps
4, 5                initial ship position relative to the UAV: (x_s - x)/A, (y_s - y)/A
6 … 6+3(U-1)        every other UAV (in agent order) relative: Δx/A, Δy/A, Δz/(altitude span)
next 5k             k detection slots sorted by confidence: is_person, is_ship, confidence,
                    ΔX/A, ΔY/A (ground offset of the box centre from the UAV); empty slot = zeros
next 6              with ``observe_weather=True`` only: the observed weather as in ``state`` (fog, rain,
                    wave_length/20000, wave_amplitude/300, wind direction cos, sin)
last                sensed visibility, log scale: 0 ↔ 50 m, 1 ↔ 20 km
==================  ===========================================================================

``state`` (``3U + 6O + 8 + 3G²`` elements): every UAV pose (as above, 3 each); every object (persons first, then
ships): 2x/A - 1, 2y/A - 1, is_person, is_ship, confirmed, team's best locational probability so far; weather: fog,
rain (sliders), wave_length/20000, wave_amplitude/300; wind direction (cos, sin); sensed visibility;
elapsed time step/max_steps; with the belief map, a person's POC per block of the pooled map (scaled to the largest
block), the team's mean coverage per block, then the vessel's POC per block (G² each, x-major).

``map`` (5, L, L) and ``map_coarse`` (6, G, G), with the belief map (``belief_map=True``, the v1 default): the team's
probability of containment of a person (:mod:`maritime_env.belief`) around the UAV (L = ``map_crop`` cells; channels
POC scaled to the map's peak, own coverage, team coverage, teammates / (U - 1), the vessel's POC scaled to its peak;
outside the map POC 0, coverage 1) and over the whole map in G × G blocks (G = ``map_coarse``; channels POC per block
scaled to the largest block, own and team coverage, teammates / (U - 1), the UAV's own block, the vessel's POC per
block). Coverage is 1 - Π(1 - POD · overlap) of the looks. The vessel's channels read 0 once it is confirmed, and
always with ``map_objects="persons"``.

Flat observations (``observation_format="flat"``): each agent's observation is one float32 Box of every key
flattened in the Dict space's (sorted) key order: exactly ``gymnasium.spaces.flatten(dict_space, observation)`` of
the Dict above, with ``observation_space(agent) == gymnasium.spaces.flatten_space(dict_space)``, the same order at
every step (undo it with ``gymnasium.spaces.unflatten``). Use it for wrappers that take Box observations only, such
as SuperSuit's ``black_death_v3`` or ``pad_observations_v0``; the numbers are the Dict format's, and ``state()`` is
the same Box either way. The SB3 VecEnvs (:func:`maritime_env.make_vec_env`) always use the Dict, which the
centralized critic needs.

Actions
-------
- ``action_type="continuous"``: ``Box(-1, 1, (3,))``: a horizontal command and an altitude command. With
  ``horizontal_control="velocity"`` (default) (vx, vy) is a velocity × ``max_speed`` m/step; with ``"waypoint"`` it is
  a waypoint (vx, vy) × ``waypoint_range`` m from the UAV, flown to at up to ``max_speed`` m/step per axis. With
  ``altitude_control="target"`` (v1 default) the third component is a target altitude, −1 … 1 ↦ ``min_altitude``
  … ``max_altitude``, flown to at up to ``climb_speed`` m/step; with ``"rate"`` (v0) it is a climb rate ×
  ``climb_speed`` (``climb_speed`` is ``max_climb_speed``, else ``max_speed``). Finite values outside [-1, 1] are
  clipped, NaN/inf raise ``ValueError``.
- ``action_type="discrete"``: ``Discrete(7)``: 0 hover, 1 +x, 2 -x, 3 +y, 4 -y (each ``max_speed`` m), 5 climb,
  6 descend (each ``climb_speed`` m); other values raise ``ValueError``.
Positions are clipped to the area and the altitude to ``[min_altitude, max_altitude]`` (walls are physics).

Rewards
-------
- ``reward="pos"`` (default): a team reward, ``confirm_bonus`` per object confirmed for the first time, minus
  ``false_confirm_penalty`` per detection at or above ``confirm_threshold`` that is clutter or of the wrong class,
  plus ``pos_reward_scale · (shaping_gamma · POS' - POS)`` with POS the team's probability of success on its belief
  map (POS' = 0 once the episode terminates): potential-based shaping, which leaves the optimal policy of the
  bonus-and-penalty task unchanged when ``shaping_gamma`` is the learner's discount (Ng, Harada and Russell 1999).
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
``step`` int; ``locational_probabilities`` (O,) float32 (0 when not seen, or seen with the wrong class; ground
truth: nothing that runs in flight may read it, nor ``object_id``); ``n_false_positives`` int; ``sun_elevation``
float degrees (the episode's sun, which a UAV knows from the time and its position: it sets the glint); ``datum``
(2,) float64 metres, the search datum (the ship's initial position, the reference of the observation's datum offset),
which a search team is told at launch.

Rendering
---------
``render_mode="rgb_array"``: ``render()`` returns the mission map (footprints, objects, detections) beside every
UAV's annotated camera frame, RGB uint8. ``render_mode="human"``: ``render()`` shows that picture in a pygame window
(opened at the first ``render()``, sized to the frame, ``metadata["render_fps"]`` frames per second), returns None,
and ``close()`` closes the window. pygame is an optional extra (``pip install sb3-erppo[human]``; OpenCV here is
the headless build): the env is built without it, and ``render()`` then raises ``ImportError`` naming the extra.
Headless machines: ``SDL_VIDEODRIVER=dummy``.

Arguments
---------
``maritime_env.parallel_env(preset="paper", render_mode=None, observation_format="dict", **overrides)``:
``preset`` one of ``maritime_env.PRESETS`` ("paper", "sar", "easy", "storm") or a ``MaritimeSearchConfig``;
``render_mode`` None, "human" or "rgb_array"; ``observation_format`` "dict" or "flat" (see Observations);
``overrides`` any config field (see ``MaritimeSearchConfig``); ``maritime_env.env(...)`` takes the same
arguments. ``reset(seed=None, options=None)`` with options
``{"weather": {"fog", "rain", "wave_length", "wave_amplitude"}, "uav_positions": (U, 3), "object_positions": (O, 2)}``,
each optional; values outside their scales or the area raise ``ValueError``.

Version history
---------------
- v1: the team belief map in every env (``map``, ``map_coarse``, the pooled map in ``state``) and the ``"pos"``
  reward as the default, and the continuous action's third component a target altitude (``altitude_control="target"``;
  v0's climb rate is ``"rate"``); ``horizontal_control="waypoint"`` is an option. The physics is v0's.
  ``parallel_env(**maritime_env.config.V0_OVERRIDES)`` is the v0 env, trajectories included. Before release, v1
  gained the vessel's own map (``map_objects="all"``, the default: a fifth ``map`` channel, a sixth ``map_coarse``
  one, G² more ``state`` elements, and POS pooled over the persons and the vessel); ``map_objects="persons"`` keeps
  the earlier map and POS.
- v0: initial release. Later v0 changes kept trajectories bit-identical for the same seeds and actions (faster
  reset, observation and info assembly; ``make_vec_env(..., infos="minimal")`` for VecEnvs that need only SB3's
  info keys); ``render_mode="human"`` and ``observation_format="flat"`` (interface only, same numbers); the info
  keys ``sun_elevation`` and ``datum`` (same trajectories).
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from maritime_env import camera
from maritime_env.config import MaritimeSearchConfig, make_config
from maritime_env.belief import shift_onto
from maritime_env.core import MAP_CHANNELS, MAP_COARSE_CHANNELS, SimulationCore
from maritime_env.viewer import HumanViewer, import_pygame

__all__ = ["OBSERVATION_FORMATS", "MaritimeSearchParallelEnv", "build_spaces", "parallel_env"]

#: Allowed values of ``observation_format``: each agent's observation as ``Dict(obs=…, state=…)`` or one flat Box.
OBSERVATION_FORMATS = ("dict", "flat")


def build_spaces(cfg: MaritimeSearchConfig, core: SimulationCore) -> tuple[spaces.Dict, spaces.Space]:
    """The per-agent observation and action spaces of a config (shared by the ParallelEnv and the VecEnvs)."""
    keys: dict[str, spaces.Space] = {
        "obs": spaces.Box(-1.0, 1.0, (core.obs_dim,), dtype=np.float32),
        "state": spaces.Box(-1.0, 1.0, (core.state_dim,), dtype=np.float32),
    }
    if core.belief is not None:
        crop, coarse = core.map_crop, core.map_coarse
        keys["map"] = spaces.Box(0.0, 1.0, (len(MAP_CHANNELS), crop, crop), dtype=np.float32)
        keys["map_coarse"] = spaces.Box(0.0, 1.0, (len(MAP_COARSE_CHANNELS), coarse, coarse), dtype=np.float32)
    observation_space = spaces.Dict(keys)
    if cfg.action_type == "continuous":
        action_space: spaces.Space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    else:
        action_space = spaces.Discrete(7)
    return observation_space, action_space


class MaritimeSearchParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv over :class:`~maritime_env.core.SimulationCore` with a batch of one."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "maritime_search_v1", "render_modes": ["human", "rgb_array"], "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(self, config: MaritimeSearchConfig, render_mode: str | None = None,
                 observation_format: str = "dict") -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            allowed = ", ".join(map(repr, self.metadata["render_modes"]))
            raise ValueError(f"render_mode={render_mode!r} is unknown: allowed None, {allowed}")
        if observation_format not in OBSERVATION_FORMATS:
            raise ValueError(f"observation_format={observation_format!r} is unknown: allowed "
                             f"{', '.join(map(repr, OBSERVATION_FORMATS))}")
        self.config = config
        self.render_mode = render_mode
        self.observation_format = observation_format
        self.core = SimulationCore(config, 1)
        self.possible_agents = [f"uav_{i}" for i in range(config.n_uavs)]
        self.agents: list[str] = []
        self._dict_observation_space, self._action_space = build_spaces(config, self.core)
        self._observation_space: spaces.Space = (
            spaces.flatten_space(self._dict_observation_space) if observation_format == "flat"
            else self._dict_observation_space
        )
        self._viewer: HumanViewer | None = None  # the "human" window, opened at the first render()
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
        """``"rgb_array"``: the mission map beside every UAV's annotated camera frame (RGB uint8 (H, W, 3)).
        ``"human"``: the same picture in a pygame window (opened now if needed, ticking at ``render_fps``); returns
        None. Without pygame, ``"human"`` raises ``ImportError`` naming the extra (``pip install sb3-erppo[human]``).
        ``None``: returns None."""
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            if self._viewer is None:
                import_pygame()  # fail before drawing a frame nobody can see
                self._viewer = HumanViewer(self.metadata["name"], self.metadata["render_fps"])
            self._viewer.show(render_rgb(self.core, 0))
            return None
        return render_rgb(self.core, 0)

    def close(self) -> None:
        """Close the ``"human"`` window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # ------------------------------------------------------------------ helpers
    def camera_scene(self, agent: str):
        """The :class:`~maritime_env.rendering.CameraScene` of ``agent`` at the current step."""
        return self.core.camera_scene(0, self.possible_agents.index(agent))

    def _observations(self) -> dict[str, Any]:
        arrays = self.core.observation_arrays()
        n = len(self.possible_agents)
        state = arrays["state"]
        if self.observation_format == "flat":  # the Dict's parts in the Dict space's order, as spaces.flatten does
            parts = {"obs": arrays["obs"][0], "state": np.broadcast_to(state[0], (n, state.shape[1]))}
            for key in ("map", "map_coarse"):
                if key in arrays:
                    parts[key] = arrays[key][0].reshape(n, -1)
            flat = np.concatenate([parts[key] for key in self._dict_observation_space.spaces], axis=1)
            return dict(zip(self.possible_agents, flat, strict=True))
        maps = [key for key in ("map", "map_coarse") if key in arrays]
        out = {}
        for i, a in enumerate(self.possible_agents):
            entry = {"obs": arrays["obs"][0, i], "state": state[0].copy()}
            for key in maps:
                entry[key] = arrays[key][0, i].copy()
            out[a] = entry
        return out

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
    frames = core.camera_frames[b] if cfg.detector != "analytic" else None
    if frames is None or len(frames) != core.n_uavs:
        frames = [rendering.render_camera_frame(core.camera_scene(b, u), core.display_rng(b, u))
                  for u in range(core.n_uavs)]
    detections = [detections_on_frame(cfg, core.detections[b, u], cfg.frame_size) for u in range(core.n_uavs)]
    annotated = [rendering.annotate_frame(f.copy(), detections[u], cfg.confirm_threshold)
                 for u, f in enumerate(frames)]
    height = cfg.frame_size[1]
    footprints = camera.footprint_size(core.uav_positions[b, :, 2], cfg.camera_fov_deg, cfg.image_size, tangent="numpy")
    belief = {}
    if core.belief is not None:  # the team's belief map under the UAVs, and their tracks
        g = core.map_cells
        pooled = core._pooled()
        poc = pooled["poc"][b, :g, :g]
        if core.vessel_belief is not None:  # the vessel's map on the persons' cells, each scaled to its own peak
            poc = np.maximum(poc, shift_onto(pooled["vessel"][b, :g, :g],
                                             core.vessel_belief.offset[b] - core.belief.offset[b], core.belief.cell_size))
        belief = {"poc": poc, "poc_offset": core.belief.offset[b],
                  "tracks": core.tracks[b, :int(core.steps[b]) + 1]}
    mission = rendering.render_mission_map(
        cfg.area_size, core.uav_positions[b], footprints, core.object_positions[b], core.object_classes,
        core.confirmed[b], detections, 2 * height * 2,
        fov_deg=cfg.camera_fov_deg, image_size=cfg.frame_size, threshold=cfg.confirm_threshold, **belief,
    )
    return rendering.compose_render(mission, annotated)


def detections_on_frame(cfg: MaritimeSearchConfig, rows: np.ndarray, frame_size: tuple[int, int]) -> np.ndarray:
    """A copy of detection rows (k, 7) with their boxes (u, v, w, h) moved from the detector's pixel grid
    (``cfg.detection_image_size``) onto a frame of ``frame_size`` (width, height) pixels."""
    out = np.array(rows, dtype=np.float32)
    width, height = cfg.detection_image_size
    out[:, [2, 4]] *= frame_size[0] / width
    out[:, [3, 5]] *= frame_size[1] / height
    return out


def parallel_env(preset: str | MaritimeSearchConfig = "paper", render_mode: str | None = None,
                 observation_format: str = "dict", **overrides: Any) -> MaritimeSearchParallelEnv:
    """Create the ParallelEnv of a preset (``maritime_env.PRESETS``) with config ``overrides``.

    :param render_mode: None, ``"human"`` (a pygame window: ``pip install sb3-erppo[human]``) or ``"rgb_array"``.
    :param observation_format: ``"dict"`` (default) or ``"flat"`` (one Box per agent; module docstring).
    """
    return MaritimeSearchParallelEnv(make_config(preset, **overrides), render_mode=render_mode,
                                     observation_format=observation_format)
