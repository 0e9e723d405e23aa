"""The simulation core: one multi-UAV maritime search, vectorized over a batch of B independent environments.

Every state quantity is an array with a leading env axis (B, …); the step has no per-agent Python loop.
The ParallelEnv is this core with B = 1; the batched VecEnv drives it with B = n_envs. There is no second copy of
the physics anywhere.

Randomness and reproducibility
------------------------------
Each env b owns a ``numpy.random.Generator`` (PCG64 seeded from its own seed). At reset the env draws its episode
(weather, objects, UAVs) from it; during the episode it draws its per-step noise in chunks of ``RNG_CHUNK`` steps
(one uniform and one normal block per chunk). Which numbers an env sees depends only on its seed and its own
history, never on B or on the other envs, so env b of a batch reproduces a ParallelEnv seeded with the same seed
exactly (the SuperSuit ≡ batched test relies on this). ``reset(seed=None)`` continues the env's generator (a new
episode, not a replay); an env never seeded draws fresh OS entropy.
"""

from __future__ import annotations

import gc
import warnings
from typing import Any, NamedTuple

import numpy as np

from maritime_env import camera, detection, ocean, weather
from maritime_env._buffers import BufferRing
from maritime_env.belief import BeliefMap, pooled_found, shift_cells, vessel_map
from maritime_env.config import WEATHER_SCALES, MaritimeSearchConfig

__all__ = ["DISCRETE_MOVES", "MAP_CHANNELS", "MAP_COARSE_CHANNELS", "RNG_CHUNK", "WEATHER_KEYS", "FrameArrays",
           "SimulationCore", "validate_reset_options"]

RNG_CHUNK = 32
N_CLUTTER_MODES = 3
WEATHER_KEYS = ("fog", "rain", "wave_length", "wave_amplitude")
#: Discrete(7) actions → unit displacement: 0 hover, 1 +x, 2 -x, 3 +y, 4 -y, 5 +z (climb), 6 -z (descend).
DISCRETE_MOVES = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
_RESET_OPTION_KEYS = ("weather", "uav_positions", "object_positions")
#: POC values below this fraction of the map's peak are observed as 0 (module constant of :meth:`SimulationCore.observe_map`)
MAP_FLOOR = 1e-6
#: Channels of the observation key ``"map"`` (the egocentric crop); outside the map a cell reads POC 0, coverage 1.
MAP_CHANNELS = ("poc", "own_coverage", "team_coverage", "teammates", "vessel")
#: Channels of ``"map_coarse"`` (the whole map in blocks).
MAP_COARSE_CHANNELS = ("poc", "own_coverage", "team_coverage", "teammates", "self", "vessel")


class FrameArrays(NamedTuple):
    """What the per-agent infos say about N camera frames, as arrays (no per-frame Python objects).

    Row ``i`` is sub-env ``i`` of a parameter-sharing VecEnv (UAV ``i % n_uavs`` of copy ``i // n_uavs``), the order of
    :meth:`SimulationCore.agent_infos`; every field is the info key of the same name. The arrays are fresh or
    read-only views of result arrays the simulator never writes again: they stay valid after later steps.
    """

    #: (N, 3) float64 UAV positions [m]
    pose: np.ndarray
    #: (N,) int64 step index since the episode's reset
    step: np.ndarray
    #: (N, 4) float64 weather, columns in :data:`WEATHER_KEYS` order (fog, rain, wave_length, wave_amplitude)
    weather: np.ndarray
    #: (N,) float64 sun elevation [degrees]
    sun_elevation: np.ndarray
    #: (N, 2) float64 search datum [m]
    datum: np.ndarray
    #: (N, k, 7) float32 detection rows ``class_id, confidence, u, v, w, h, object_id``
    detections: np.ndarray
    #: (N, O) float32 ground truth: nothing that runs in flight may read it (nor ``object_id``)
    locational_probabilities: np.ndarray
    #: (N,) int64 false positives in the frame
    n_false_positives: np.ndarray


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def validate_reset_options(options: Any, cfg: MaritimeSearchConfig) -> dict[str, Any]:
    """Check ``reset(options=…)`` and return it normalized (arrays as float64); raise ``ValueError`` otherwise."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options={options!r}: allowed None or a dict with keys {_RESET_OPTION_KEYS}")
    unknown = sorted(map(str, set(options) - set(_RESET_OPTION_KEYS)))
    if unknown:
        # PettingZoo's API tests pass options={"options": 1}: unknown keys are ignored (with a warning) as the
        # PettingZoo convention expects; known keys with bad values raise.
        warnings.warn(f"reset options {unknown} are ignored: known keys {list(_RESET_OPTION_KEYS)}", stacklevel=3)
    out: dict[str, Any] = {}
    if options.get("weather") is not None:
        w = options["weather"]
        if not isinstance(w, dict):
            raise ValueError(f"options['weather']={w!r}: allowed a dict with keys {list(WEATHER_KEYS)}")
        bad = sorted(set(w) - set(WEATHER_KEYS))
        if bad:
            raise ValueError(f"options['weather'] has unknown key(s) {bad}: allowed {list(WEATHER_KEYS)}")
        clean = {}
        for key, value in w.items():
            low, high = WEATHER_SCALES[key]
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"options['weather']['{key}']={value!r}: allowed a number in [{low}, {high}]") from None
            if not (np.isfinite(value) and low <= value <= high):
                raise ValueError(f"options['weather']['{key}']={value!r}: allowed a number in [{low}, {high}]")
            clean[key] = value
        out["weather"] = clean
    a = cfg.area_size
    for key, shape, bounds in (
        ("uav_positions", (cfg.n_uavs, 3), [(0.0, a), (0.0, a), (cfg.min_altitude, cfg.max_altitude)]),
        ("object_positions", (cfg.n_objects, 2), [(0.0, a), (0.0, a)]),
    ):
        if options.get(key) is None:
            continue
        try:
            arr = np.asarray(options[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"options['{key}'] is not numeric: allowed a {shape} array") from None
        if arr.shape != shape:
            raise ValueError(f"options['{key}'] has shape {arr.shape}: allowed {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"options['{key}'] contains NaN or inf: allowed finite values")
        for axis, (low, high) in enumerate(bounds):
            col = arr[:, axis]
            if np.any(col < low) or np.any(col > high):
                raise ValueError(
                    f"options['{key}'][:, {axis}] has values in [{col.min()}, {col.max()}]: allowed [{low}, {high}] "
                    f"(area [0, {a}] m, altitude band [{cfg.min_altitude}, {cfg.max_altitude}] m)"
                )
        out[key] = arr.copy()
    return out


class SimulationCore:
    """State and physics of B environments that share one config.

    :param config: the validated configuration.
    :param n_envs: batch size B.

    Public arrays (read them, do not write them): ``uav_positions`` (B, U, 3), ``object_positions`` (B, O, 2),
    ``object_classes`` (O,), ``weather`` (B, 4) in :data:`WEATHER_KEYS` order, ``steps`` (B,), ``best_probability``
    (B, O), ``confirmed`` (B, O), and after every sensing pass ``detections`` (B, U, k, 7) float32,
    ``locational_probabilities`` (B, U, O) float32, ``n_false_positives`` (B, U), ``rewards`` (B, U) float32,
    ``terminated``/``truncated`` (B,) bool. Result arrays and ``uav_positions`` are replaced (not overwritten) by
    each step and reset, so views handed out in infos stay valid.
    """

    def __init__(self, config: MaritimeSearchConfig, n_envs: int) -> None:
        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r}: allowed an integer >= 1")
        self.config = cfg = config
        self.n_envs = n_b = int(n_envs)
        self.n_uavs = n_u = cfg.n_uavs
        self.n_objects = n_o = cfg.n_objects
        self.n_fp = n_f = cfg.max_false_positives
        self.object_classes = np.array([0] * cfg.n_persons + [1] * cfg.n_ships, dtype=np.int64)
        self._is_person = self.object_classes == 0
        sizes = np.array([cfg.person_size, cfg.ship_size])[self.object_classes]
        self.object_sizes = sizes  # (O, 2) length, width [m]

        # --- state
        self.uav_positions = np.zeros((n_b, n_u, 3))
        self.object_positions = np.zeros((n_b, n_o, 2))
        self.object_headings = np.zeros((n_b, n_o))
        self.wave_phase_offsets = np.zeros((n_b, n_o))
        self.leeway_offsets = np.zeros((n_b, n_o, 2))
        self.crosswind_sign = np.ones((n_b, n_o))
        self.weather = np.zeros((n_b, 4))
        self.weather_low = np.zeros((n_b, 4))
        self.weather_high = np.zeros((n_b, 4))
        self.wind_direction = np.zeros((n_b, 2))
        self.sun_elevation = np.zeros(n_b)
        self.sun_azimuth = np.zeros(n_b)
        self.ship_initial_position = np.zeros((n_b, 2))
        self.steps = np.zeros(n_b, dtype=np.int64)
        self.episodes = np.zeros(n_b, dtype=np.int64)
        self.best_probability = np.zeros((n_b, n_o), dtype=np.float32)
        self.confirmed = np.zeros((n_b, n_o), dtype=bool)
        self.visible_fraction = np.ones((n_b, n_o))
        # --- results of the last sensing pass
        self.detections = np.zeros((n_b, n_u, cfg.max_detections, 7), dtype=np.float32)
        self.detections[..., 6] = -1.0
        self.locational_probabilities = np.zeros((n_b, n_u, n_o), dtype=np.float32)
        self.n_false_positives = np.zeros((n_b, n_u), dtype=np.int64)
        self.correct = np.zeros((n_b, n_u, n_o), dtype=bool)
        self.rewards = np.zeros((n_b, n_u), dtype=np.float32)
        self.terminated = np.zeros(n_b, dtype=bool)
        self.truncated = np.zeros(n_b, dtype=bool)
        self.camera_frames: list[list[np.ndarray] | None] = [None] * n_b  # filled by the frame detectors
        # the config's frame detector (maritime_env.detectors), built now so that a missing weights file fails here
        self._frame_detector: Any = None
        if cfg.detector not in ("analytic", "image"):
            from maritime_env.detectors import make_detector

            self._frame_detector = make_detector(cfg)
        # large per-step results are written into arrays of earlier steps that nothing refers to any more
        self._rings = {"obs": BufferRing(), "state": BufferRing(), "detections": BufferRing()}
        self._weather_cache: list[dict[str, float]] = []
        # weather-derived quantities are cached until the weather (or an episode) changes
        self._weather_version = 0
        self._drift_cache: tuple[int, np.ndarray | None] = (-1, None)
        self._derived_cache: tuple[int, dict[str, np.ndarray] | None] = (-1, None)
        self._weather_cache_key: np.ndarray | None = None

        # --- random streams
        self._rngs: list[np.random.Generator | None] = [None] * n_b
        self._render_rngs: list[np.random.Generator | None] = [None] * n_b
        self._render_keys = np.zeros(n_b, dtype=np.uint64)
        self._n_uniforms = n_u * n_o + n_u * (1 + detection.N_FP_UNIFORMS * n_f)
        self._n_normals = 3 * n_u * n_o + 2 * n_o + 4
        self._uniforms = np.zeros((n_b, RNG_CHUNK, self._n_uniforms), dtype=np.float32)
        self._normals = np.zeros((n_b, RNG_CHUNK, self._n_normals), dtype=np.float32)
        self._n_reset_uniforms = 7 + 2 * cfg.n_ships + 2 * cfg.n_persons + 3 * n_o + 3 * n_u + 3 * N_CLUTTER_MODES
        self.clutter_wavevectors = np.zeros((n_b, N_CLUTTER_MODES, 2))
        self.clutter_phases = np.zeros((n_b, N_CLUTTER_MODES))

        # --- constants for observations
        self._other_index = np.array([[j for j in range(n_u) if j != i] for i in range(n_u)], dtype=np.int64)
        self._range_low = np.array([cfg.fog_range[0], cfg.rain_range[0], cfg.wave_length_range[0],
                                    cfg.wave_amplitude_range[0]])
        self._range_high = np.array([cfg.fog_range[1], cfg.rain_range[1], cfg.wave_length_range[1],
                                     cfg.wave_amplitude_range[1]])
        self._weather_scale_high = np.array([WEATHER_SCALES[k][1] for k in WEATHER_KEYS])
        self.obs_dim = 3 + 1 + 2 + 3 * (n_u - 1) + 5 * cfg.max_detections + (6 if cfg.observe_weather else 0) + 1
        self.state_dim = 3 * n_u + 6 * n_o + 8

        # --- the team's belief map (config.belief_map): planner state that the observations and the "pos" reward read
        self.belief: BeliefMap | None = None
        #: with ``map_objects="all"``: the vessel's map (:func:`maritime_env.belief.vessel_map`): its own observation
        #: channels, and pooled with the persons' (``belief``) into the POS (:meth:`map_found`)
        self.vessel_belief: BeliefMap | None = None
        if cfg.belief_map:
            self.map_cells, self.map_coarse, self.map_crop = cfg.map_shape
            self.belief = BeliefMap(cfg, n_b, cells=self.map_cells, coverage=True, blocks=self.map_coarse)
            self.vessel_belief = vessel_map(cfg, n_b, cells=self.map_cells)
            self.state_dim += 3 * self.map_coarse ** 2
            self._rings["map"] = BufferRing()
            self._rings["map_coarse"] = BufferRing()
        self._map_version = 0  # bumped by every step and reset: the pooled map is computed once per version
        self._map_cache: tuple[int, Any] = (-1, None)
        #: with the belief map: every UAV's ground position since the reset, (B, max_steps + 1, U, 2) float32
        self.tracks = np.zeros((n_b, cfg.max_steps + 1, n_u, 2) if cfg.belief_map else (n_b, 0, n_u, 2), np.float32)
        #: the team's probability of success on its belief map after the last step (the "pos" reward's potential)
        self.pos = np.zeros(n_b)
        #: detections at or above confirm_threshold that were clutter or of the wrong class, in the last step (B,)
        self.false_confirmations = np.zeros(n_b, dtype=np.int64)

    # ================================================================== reset
    def seed_env(self, env_index: int, seed: int | None) -> None:
        """(Re)create env ``env_index``'s generators from ``seed`` (None: fresh OS entropy)."""
        if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0):
            raise ValueError(f"seed={seed!r}: allowed None or an integer >= 0")
        seq = np.random.SeedSequence(None if seed is None else int(seed))
        render_seq = seq.spawn(1)[0]
        self._rngs[env_index] = np.random.Generator(np.random.PCG64(seq))
        self._render_rngs[env_index] = np.random.Generator(np.random.PCG64(render_seq))
        self._render_keys[env_index] = np.uint64(render_seq.generate_state(1, dtype=np.uint64)[0])

    def reset(self, env_indices: np.ndarray | list[int] | None = None, seeds: list[int | None] | None = None,
              options: list[dict[str, Any] | None] | None = None) -> None:
        """Start a new episode in the given envs (all by default) and sense from the initial poses."""
        cfg = self.config
        idx = np.arange(self.n_envs) if env_indices is None else np.asarray(env_indices, dtype=np.int64).reshape(-1)
        out_of_range = idx.size and (idx.min() < -self.n_envs or idx.max() >= self.n_envs)
        if out_of_range or len(np.unique(idx % self.n_envs)) != len(idx):
            raise ValueError(f"env_indices={idx.tolist()!r}: allowed distinct indices in [0, {self.n_envs}) "
                             f"(negative ones count from the end)")
        idx = idx % self.n_envs
        seeds = [None] * len(idx) if seeds is None else list(seeds)
        options = [None] * len(idx) if options is None else list(options)
        if len(seeds) != len(idx) or len(options) != len(idx):
            raise ValueError(f"got {len(seeds)} seeds and {len(options)} options for {len(idx)} envs")
        clean_options = [validate_reset_options(o, cfg) for o in options]  # fail before touching any state
        a = cfg.area_size
        n_o, n_u, n_s, n_p = self.n_objects, self.n_uavs, cfg.n_ships, cfg.n_persons
        n = len(idx)
        u = np.empty((n, self._n_reset_uniforms))
        normals = np.empty((n, 2 * n_o))
        for j, (b, seed) in enumerate(zip(idx.tolist(), seeds, strict=True)):  # the draws, per env's own stream
            if seed is not None or self._rngs[b] is None:
                self.seed_env(b, seed)
            rng = self._rngs[b]
            u[j] = rng.random(self._n_reset_uniforms)
            normals[j] = rng.standard_normal(2 * n_o)
        # the episode from the draws, vectorized over the envs being reset
        w = self._range_low + u[:, 0:4] * (self._range_high - self._range_low)
        wind_angle = 2.0 * np.pi * u[:, 4]
        self.wind_direction[idx] = np.stack([np.cos(wind_angle), np.sin(wind_angle)], axis=-1)
        self.sun_elevation[idx] = np.deg2rad(cfg.sun_elevation_range[0] + u[:, 5] * (cfg.sun_elevation_range[1]
                                                                                    - cfg.sun_elevation_range[0]))
        self.sun_azimuth[idx] = 2.0 * np.pi * u[:, 6]
        o = 7
        ships = 0.1 * a + 0.8 * a * u[:, o:o + 2 * n_s].reshape(n, n_s, 2)
        o += 2 * n_s
        radius = cfg.person_spread * np.sqrt(u[:, o:o + n_p])
        angle = 2.0 * np.pi * u[:, o + n_p:o + 2 * n_p]
        o += 2 * n_p
        persons = ships[:, 0:1] + np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
        objects = np.clip(np.concatenate([persons, ships], axis=1), 0.0, a)
        self.object_headings[idx] = 2.0 * np.pi * u[:, o:o + n_o]
        self.wave_phase_offsets[idx] = 2.0 * np.pi * u[:, o + n_o:o + 2 * n_o]
        self.crosswind_sign[idx] = np.where(u[:, o + 2 * n_o:o + 3 * n_o] < 0.5, -1.0, 1.0)
        o += 3 * n_o
        uav_xy = a * u[:, o:o + 2 * n_u].reshape(n, n_u, 2)
        low, high = cfg.initial_altitude_range
        uav_z = low + (high - low) * u[:, o + 2 * n_u:o + 3 * n_u]
        o += 3 * n_u
        # whitecap/clutter patchiness: a few plane waves of 60-200 m wavelength (wind rows, breaking patches)
        modes = u[:, o:o + 3 * N_CLUTTER_MODES].reshape(n, 3, N_CLUTTER_MODES)
        k = 2.0 * np.pi / (60.0 + 140.0 * modes[:, 0])
        angle = 2.0 * np.pi * modes[:, 1]
        self.clutter_wavevectors[idx] = np.stack([k * np.cos(angle), k * np.sin(angle)], axis=-1)
        self.clutter_phases[idx] = 2.0 * np.pi * modes[:, 2]
        self.leeway_offsets[idx] = normals.reshape(n, n_o, 2)
        uavs = np.concatenate([uav_xy, uav_z[..., None]], axis=-1)
        # reset options override the draws (drawn anyway, so the stream does not depend on the options)
        for j, opts in enumerate(clean_options):
            for key, value in opts.get("weather", {}).items():
                w[j, WEATHER_KEYS.index(key)] = value
            if "object_positions" in opts:
                objects[j] = opts["object_positions"]
            if "uav_positions" in opts:
                uavs[j] = opts["uav_positions"]
        self.weather[idx] = w
        self.weather_low[idx] = np.minimum(self._range_low, w)
        self.weather_high[idx] = np.maximum(self._range_high, w)
        # the pose and object arrays are replaced, not written: views handed out earlier keep their values
        self.object_positions = self.object_positions.copy()
        self.object_positions[idx] = objects
        self.uav_positions = self.uav_positions.copy()
        self.uav_positions[idx] = uavs
        self.ship_initial_position[idx] = objects[:, n_p]
        self.episodes[idx] += 1
        self._weather_version += 1  # new episodes: new weather, wind, sun, leeway draws
        self.steps[idx] = 0
        self.best_probability[idx] = 0.0
        self.confirmed[idx] = False
        self._refill(idx)
        self._copy_results_before_partial_write()
        self._sense(idx)
        self.rewards[idx] = 0.0
        self.terminated[idx] = False
        self.truncated[idx] = False
        self._update_confirmation(idx)
        self.false_confirmations[idx] = 0
        if self.belief is not None:
            self._reset_map(idx)
        self._map_version += 1
        self._freeze_shared()

    def _reset_map(self, idx: np.ndarray) -> None:
        """The belief map of new episodes: the prior around the datum, the first looks, one step of known drift."""
        self.tracks[idx] = 0.0
        self.tracks[idx, 0] = self.uav_positions[idx, :, :2]
        belief = self.belief
        belief.reset(idx, self.ship_initial_position[idx])
        belief.update(self.uav_positions, self.weather, np.rad2deg(self.sun_elevation), self.detections, env_indices=idx)
        belief.advect(self.weather, self.wind_direction, env_indices=idx)
        vessel = self.vessel_belief
        if vessel is not None:
            vessel.reset(idx, self.ship_initial_position[idx])
            vessel.update(self.uav_positions, self.weather, np.rad2deg(self.sun_elevation), self.detections,
                          env_indices=idx)
            vessel.advect(self.weather, self.wind_direction, env_indices=idx)
        self.pos[idx] = self.map_found()[idx]

    def map_found(self) -> np.ndarray:
        """(B,) the team's probability of success on its belief map: the persons' map's, pooled with the vessel's
        (``map_objects="all"``) by :func:`maritime_env.belief.map_weights`, the expected share of the objects found."""
        return pooled_found(self.belief, self.vessel_belief, self.config)

    # ================================================================== step
    def actions_to_velocity(self, actions: np.ndarray) -> np.ndarray:
        """Validate a (B, U, 3) continuous or (B, U) discrete action batch and turn it into displacements [m]."""
        cfg = self.config
        n_b, n_u = self.n_envs, self.n_uavs
        if cfg.action_type == "continuous":
            try:
                act = np.asarray(actions, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"actions are not numeric: allowed a ({n_b}, {n_u}, 3) float array") from None
            if act.size != n_b * n_u * 3:
                raise ValueError(f"actions have shape {act.shape}: allowed {(n_b, n_u, 3)} (one 3-vector per UAV)")
            act = act.reshape(n_b, n_u, 3)
            if not np.all(np.isfinite(act)):
                raise ValueError("actions contain NaN or inf: allowed finite values in [-1, 1] (larger are clipped)")
            move = np.clip(act, -1.0, 1.0) * np.asarray(cfg.speed_limits)
            if cfg.horizontal_control == "waypoint":  # a waypoint (vx, vy) × reach away, flown to at up to max_speed
                offset = np.clip(act[..., :2], -1.0, 1.0) * cfg.waypoint_reach
                move[..., :2] = np.clip(offset, -cfg.max_speed, cfg.max_speed)
            if cfg.altitude_control == "target":  # −1 … 1 ↦ the altitude band, flown to at up to climb_speed
                half_band = 0.5 * (cfg.max_altitude - cfg.min_altitude)
                target = cfg.min_altitude + (np.clip(act[..., 2], -1.0, 1.0) + 1.0) * half_band
                move[..., 2] = np.clip(target - self.uav_positions[..., 2], -cfg.climb_speed, cfg.climb_speed)
            return move
        act = np.asarray(actions)
        if act.size != n_b * n_u:
            raise ValueError(f"actions have shape {act.shape}: allowed {(n_b, n_u)} integers in [0, 6]")
        act = act.reshape(n_b, n_u)
        if act.dtype.kind not in "iu":
            try:
                as_float = act.astype(np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"discrete actions {act!r} are not integers in [0, 6]") from None
            if not np.all(np.isfinite(as_float)) or not np.all(as_float == np.round(as_float)):
                raise ValueError(f"discrete actions {act.reshape(-1)!r} are not integers in [0, 6]")
            act = as_float.astype(np.int64)
        if act.min() < 0 or act.max() > 6:
            raise ValueError(f"discrete actions {act.reshape(-1)!r} out of range: allowed integers in [0, 6]")
        if cfg.max_climb_speed is None:
            return DISCRETE_MOVES[act] * cfg.max_speed
        return DISCRETE_MOVES[act] * np.asarray(cfg.speed_limits)

    def step(self, actions: np.ndarray) -> None:
        """Advance every env by one step (moves, drift, weather, sensing, reward, termination)."""
        cfg = self.config
        velocity = self.actions_to_velocity(actions)
        pos = self.uav_positions + velocity
        np.clip(pos[..., :2], 0.0, cfg.area_size, out=pos[..., :2])
        np.clip(pos[..., 2], cfg.min_altitude, cfg.max_altitude, out=pos[..., 2])
        self.uav_positions = pos
        self.steps += 1
        self._refill(np.flatnonzero(self.steps % RNG_CHUNK == 0))
        normals = self._current_row(self._normals)
        n_o = self.n_objects
        base = 3 * self.n_uavs * n_o
        self._drift(normals[:, base:base + 2 * n_o].reshape(self.n_envs, n_o, 2))
        if cfg.weather_change_std > 0.0:
            self._change_weather(normals[:, base + 2 * n_o:base + 2 * n_o + 4])
        previous_best = self.best_probability
        previous_confirmed = self.confirmed
        self._sense(slice(None))
        self._update_confirmation(slice(None))
        self.false_confirmations = self._count_false_confirmations()
        if self.belief is not None:
            self.tracks[np.arange(self.n_envs), np.minimum(self.steps, cfg.max_steps)] = self.uav_positions[..., :2]
            self.belief.update(self.uav_positions, self.weather, np.rad2deg(self.sun_elevation), self.detections)
            self.belief.advect(self.weather, self.wind_direction)
            if self.vessel_belief is not None:
                self.vessel_belief.update(self.uav_positions, self.weather, np.rad2deg(self.sun_elevation),
                                          self.detections)
                self.vessel_belief.advect(self.weather, self.wind_direction)
            found = self.map_found().copy()  # the potential after this step's looks
        terminated = np.all(self.confirmed, axis=1)
        correct = self.correct
        if cfg.reward == "pos":
            # potential-based shaping γΦ(s') − Φ(s), Φ = POS, with Φ = 0 once the episode terminates (Ng et al. 1999)
            shaping = cfg.shaping_gamma * np.where(terminated, 0.0, found) - self.pos
            newly = (self.confirmed & ~previous_confirmed).sum(axis=1)
            team = (cfg.confirm_bonus * newly - cfg.false_confirm_penalty * self.false_confirmations
                    + cfg.pos_reward_scale * shaping).astype(np.float32)
            rewards = np.repeat(team[:, None], self.n_uavs, axis=1)
        elif cfg.reward == "detections":
            if cfg.team_reward:
                seen = correct[:, 0].copy()
                for u in range(1, self.n_uavs):  # any over UAVs, one (B, O) pass each
                    np.logical_or(seen, correct[:, u], out=seen)
                team = seen.sum(axis=1).astype(np.float32)
                rewards = np.repeat(team[:, None], self.n_uavs, axis=1)
            else:
                rewards = correct.sum(axis=2).astype(np.float32)
        else:
            gain = (self.best_probability - previous_best).sum(axis=1).astype(np.float32)
            rewards = np.repeat(gain[:, None], self.n_uavs, axis=1)
        self.rewards = rewards
        if self.belief is not None:
            self.pos = found
        self._map_version += 1
        self.terminated = terminated
        self.truncated = (self.steps >= cfg.max_steps) & ~self.terminated
        self._freeze_shared()

    def _count_false_confirmations(self) -> np.ndarray:
        """(B,) detections this step at or above ``confirm_threshold`` that are clutter or of the wrong class."""
        det = self.detections
        sure = det[..., 1] >= self.config.confirm_threshold
        if not sure.any():
            return np.zeros(self.n_envs, dtype=np.int64)
        oid = det[..., 6].astype(np.int64)
        right = (oid >= 0) & (det[..., 0].astype(np.int64) == self.object_classes[np.maximum(oid, 0)])
        return (sure & ~right).sum(axis=(1, 2))

    def _freeze_shared(self) -> None:
        """Make the arrays whose views infos hand out read-only: they are replaced, never written in place, so a
        write through an info would otherwise change the simulation (or an earlier step's info) silently."""
        for arr in (self.uav_positions, self.detections, self.locational_probabilities):
            arr.flags.writeable = False

    # ================================================================== physics pieces
    def _refill(self, idx: np.ndarray) -> None:
        for b in idx:
            rng = self._rngs[b]
            rng.random(dtype=np.float32, out=self._uniforms[b])
            rng.standard_normal(dtype=np.float32, out=self._normals[b])

    def _current_row(self, buffer: np.ndarray, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        rows = self.steps[idx] % RNG_CHUNK
        if isinstance(idx, slice) and rows.size and np.all(rows == rows[0]):
            return buffer[idx, rows[0]]
        env = np.arange(self.n_envs)[idx]
        return buffer[env, rows]

    def _drift(self, normals: np.ndarray) -> None:
        cfg = self.config
        if self._drift_cache[0] != self._weather_version:  # the drift velocity changes only with the weather
            wl, wa = self.weather[:, 2], self.weather[:, 3]
            wind = ocean.wind_speed_from_waves(wa)
            leeway = ocean.leeway_velocity(wind, self.wind_direction, self.leeway_offsets, self.crosswind_sign,
                                           self.object_classes)
            stokes = ocean.stokes_drift_speed(wl, wa)[:, None] * ocean.stokes_depth_factor(wl, self.object_classes)
            self._drift_cache = (self._weather_version, leeway + stokes[..., None] * self.wind_direction[:, None, :])
        velocity = self._drift_cache[1]
        walk = np.sqrt(2.0 * cfg.drift_diffusivity * cfg.step_duration_s) * normals
        pos = self.object_positions + velocity * cfg.step_duration_s + walk
        self.object_positions = np.clip(pos, 0.0, cfg.area_size)

    def _change_weather(self, normals: np.ndarray) -> None:
        width = self.weather_high - self.weather_low
        w = self.weather + self.config.weather_change_std * (self._range_high - self._range_low) * normals
        y = np.mod(w - self.weather_low, np.where(width > 0, 2.0 * width, 1.0))
        y = np.where(y > width, 2.0 * width - y, y)
        self.weather = np.where(width > 0, self.weather_low + y, self.weather)
        self._weather_version += 1

    def derived_weather(self, idx: np.ndarray | slice = slice(None)) -> dict[str, np.ndarray]:
        """Physical quantities of the current weather: extinction [1/m], wave height [m], wind [m/s], …"""
        full = isinstance(idx, slice) and idx == slice(None)
        if full and self._derived_cache[0] == self._weather_version:
            return self._derived_cache[1]
        derived = self._derived_weather(idx)
        if full:
            self._derived_cache = (self._weather_version, derived)
        return derived

    def _derived_weather(self, idx: np.ndarray | slice) -> dict[str, np.ndarray]:
        w = self.weather[idx]
        fog, rain, wl, wa = w[:, 0], w[:, 1], w[:, 2], w[:, 3]
        wind = ocean.wind_speed_from_waves(wa)
        return {
            "extinction": weather.total_extinction(fog, rain),
            "rain": rain,
            "wave_length": wl,
            "wave_height": ocean.wave_height_m(wa),
            "wind_speed": wind,
            "whitecap": ocean.whitecap_fraction(wind),
            "glint": ocean.glint_strength(self.sun_elevation[idx], wind),
        }

    def clutter_field(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Spatial multiplier (B, U) of the clutter (false-positive) rate at each UAV's ground position.

        Whitecaps and breaking patches are not uniform: they line up in wind rows and patches tens to hundreds of
        metres across. Modelled as exp(κ·Σ cos(k_i·x + φ_i)/√N)/E[…] (κ = ``clutter_patchiness``) with a few
        random modes per episode, so a
        survey sees where the sea is cluttered, and ambiguity from false positives has a spatial structure.
        """
        pos = self.uav_positions[idx]
        x, y = pos[..., 0], pos[..., 1]  # (B, U)
        kv, phases = self.clutter_wavevectors[idx], self.clutter_phases[idx]  # (B, M, 2), (B, M)
        c = np.cos(x * kv[:, 0, 0:1] + y * kv[:, 0, 1:2] + phases[:, 0:1])
        for m in range(1, N_CLUTTER_MODES):
            c = c + np.cos(x * kv[:, m, 0:1] + y * kv[:, m, 1:2] + phases[:, m:m + 1])
        c = c / np.sqrt(N_CLUTTER_MODES)
        kappa = self.config.clutter_patchiness
        return np.exp(kappa * c - kappa * kappa / 4.0)

    def _visible_fraction(self, idx: np.ndarray | slice) -> np.ndarray:
        cfg = self.config
        phase = ocean.wave_phase(self.object_positions[idx], self.wind_direction[idx], self.weather[idx, 2],
                                 self.steps[idx] * cfg.step_duration_s, self.wave_phase_offsets[idx])
        return ocean.trough_visible_fraction(phase, ocean.wave_height_m(self.weather[idx, 3]), self._is_person)

    def _copy_results_before_partial_write(self) -> None:
        # views of these arrays may be held by the caller (infos of the previous step): never write into them
        self.detections = self.detections.copy()
        self.locational_probabilities = self.locational_probabilities.copy()
        self.n_false_positives = self.n_false_positives.copy()
        self.rewards = self.rewards.copy()
        self.terminated = self.terminated.copy()
        self.truncated = self.truncated.copy()
        self.correct = self.correct.copy()

    def _sense(self, idx: np.ndarray | slice) -> None:
        """Detections of every UAV in envs ``idx`` at the current step (analytic, or a frame detector on rendered frames)."""
        cfg = self.config
        n_u, n_o = self.n_uavs, self.n_objects
        visible = self._visible_fraction(idx)
        self.visible_fraction[idx] = visible
        if cfg.detector != "analytic":
            result = self._sense_image(np.arange(self.n_envs)[idx])
        else:
            d = self.derived_weather(idx)
            uniforms = self._current_row(self._uniforms, idx)
            normals = self._current_row(self._normals, idx)
            n_b = uniforms.shape[0]
            result = detection.analytic_detect(
                cfg, self.uav_positions[idx], self.object_positions[idx], self.object_classes,
                self.object_headings[idx], visible, d["extinction"], d["rain"], d["wave_height"], d["whitecap"],
                d["glint"], self.clutter_field(idx),
                uniforms[:, :n_u * n_o].reshape(n_b, n_u, n_o),
                normals[:, :3 * n_u * n_o].reshape(n_b, n_u, n_o, 3),
                uniforms[:, n_u * n_o:].reshape(n_b, n_u, -1),
                out=self._rings["detections"].take((n_b * n_u, cfg.max_detections, 7), np.float32)
                if isinstance(idx, slice) else None,
            )
        if isinstance(idx, slice):
            self.detections, self.locational_probabilities, self.correct, self.n_false_positives = result
        else:
            self.detections[idx] = result.detections
            self.locational_probabilities[idx] = result.locational_probabilities
            self.correct[idx] = result.correct
            self.n_false_positives[idx] = result.n_false_positives

    def _sense_image(self, envs: np.ndarray) -> detection.DetectionResult:
        """Render every UAV's camera frame in envs ``envs`` and run the config's frame detector on the batch
        (:mod:`maritime_env.detectors`); the ``object_id`` column comes from matching each box to the true objects
        (:func:`~maritime_env.image_detector.assign_object_ids`), bookkeeping for evaluation and surveys only."""
        cfg = self.config
        render_camera_frame, detect_objects = _image_pipeline()
        n_u, n_o, k = self.n_uavs, self.n_objects, cfg.max_detections
        dets = np.zeros((len(envs), n_u, k, 7), dtype=np.float32)
        dets[..., 6] = -1.0
        scenes = [[self.camera_scene(int(b), u) for u in range(n_u)] for b in envs]
        all_frames = [[render_camera_frame(scene, self._render_rngs[b]) for scene in row]
                      for b, row in zip(envs, scenes, strict=True)]
        if cfg.detector == "image":  # the classical detector labels its own boxes (bit for bit as it always did)
            for i, (frames, row) in enumerate(zip(all_frames, scenes, strict=True)):
                for u, (frame, scene) in enumerate(zip(frames, row, strict=True)):
                    out = np.asarray(detect_objects(frame, scene, k), dtype=np.float32).reshape(-1, 7)[:k]
                    dets[i, u, :len(out)] = out
        else:
            flat_frames = [f for frames in all_frames for f in frames]
            flat_scenes = [s for row in scenes for s in row]
            results = list(self._frame_detector.detect(flat_frames, flat_scenes))
            if len(results) != len(flat_frames):
                raise ValueError(f"detector {cfg.detector!r} returned {len(results)} results for {len(flat_frames)} frames")
            for j, (rows, scene) in enumerate(zip(results, flat_scenes, strict=True)):
                dets[j // n_u, j % n_u] = _label_rows(rows, scene, k, cfg.detector)
        for b, frames in zip(envs, all_frames, strict=True):
            self.camera_frames[b] = frames
        ids = dets[..., 6].astype(np.int64)
        conf = dets[..., 1]
        valid = (ids >= 0) & (ids < n_o) & (conf > 0)
        safe_ids = np.where(valid, ids, 0)
        right_class = dets[..., 0].astype(np.int64) == self.object_classes[safe_ids]
        hit = valid & right_class
        lp = np.zeros((len(envs), n_u, n_o), dtype=np.float32)
        bb, uu, ss = np.nonzero(hit)
        np.maximum.at(lp, (bb, uu, safe_ids[bb, uu, ss]), conf[bb, uu, ss])
        n_fp = np.sum((ids == -1) & (conf > 0), axis=-1).astype(np.int64)
        return detection.DetectionResult(dets, lp, lp > 0, n_fp)

    def _update_confirmation(self, idx: np.ndarray | slice) -> None:
        lp = self.locational_probabilities[idx]
        best = np.maximum(self.best_probability[idx], lp[:, 0])
        for u in range(1, self.n_uavs):  # the max over UAVs, one (B, O) pass each: faster than .max(axis=1)
            np.maximum(best, lp[:, u], out=best)
        if isinstance(idx, slice):
            self.best_probability = best
            self.confirmed = self.confirmed | (best >= self.config.confirm_threshold)
        else:
            self.best_probability[idx] = best
            self.confirmed[idx] |= best >= self.config.confirm_threshold

    # ================================================================== observations
    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Local observations (B, U, obs_dim) and global states (B, state_dim), float32 in [-1, 1]."""
        cfg = self.config
        n_b, n_u, n_o, k = self.n_envs, self.n_uavs, self.n_objects, cfg.max_detections
        a = cfg.area_size
        alt_span = cfg.max_altitude - cfg.min_altitude
        pos = self.uav_positions
        pose_norm = np.empty_like(pos)
        pose_norm[..., :2] = 2.0 * pos[..., :2] / a - 1.0
        pose_norm[..., 2] = 2.0 * (pos[..., 2] - cfg.min_altitude) / alt_span - 1.0
        time_fraction = self.steps / cfg.max_steps
        extinction = weather.total_extinction(self.weather[:, 0], self.weather[:, 1])
        vis = weather.sensed_visibility(extinction)

        # values are computed in float64 and cast once, when written into the float32 observation
        obs = self._rings["obs"].take((n_b, n_u, self.obs_dim), np.float32)  # every column is written below
        obs[..., 0:3] = pose_norm
        obs[..., 3] = (1.0 - time_fraction)[:, None]
        obs[..., 4:6] = (self.ship_initial_position[:, None, :] - pos[..., :2]) / a
        o = 6
        if n_u > 1:  # other UAVs relative: Δx/A, Δy/A, Δz/(altitude span), in ascending UAV order
            # with the env axis innermost (U, 3, B) the broadcast difference runs on long contiguous rows
            scaled = np.ascontiguousarray((pos / np.array([a, a, alt_span])).transpose(1, 2, 0))
            diff = scaled[None] - scaled[:, None]  # (i, j, 3, B): UAV j relative to UAV i
            # drop the diagonal j == i: the (U·U) flat matrix without its first entry, as (U-1, U+1), lacks the
            # diagonal in its last column
            off = diff.reshape(n_u * n_u, 3, n_b)[1:].reshape(n_u - 1, n_u + 1, 3, n_b)[:, :n_u]
            target = obs[..., o:o + 3 * (n_u - 1)].reshape(n_b, n_u, n_u - 1, 3)  # a view (last axis split)
            target[...] = off.reshape(n_u, n_u - 1, 3, n_b).transpose(3, 0, 1, 2)
            o += 3 * (n_u - 1)
        # written in place through a view: (B·U, D) rows, the slot columns, the last axis split into (k, 5)
        self._detection_slots(pos, obs.reshape(n_b * n_u, self.obs_dim)[:, o:o + 5 * k].reshape(n_b * n_u, k, 5))
        if cfg.observe_weather:  # the state's weather block (config.observe_weather)
            o += 5 * k
            obs[..., o:o + 4] = (self.weather / self._weather_scale_high)[:, None, :]
            obs[..., o + 4:o + 6] = self.wind_direction[:, None, :]
        obs[..., -1] = vis[:, None]

        state = self._rings["state"].take((n_b, self.state_dim), np.float32)
        state[:, :3 * n_u] = pose_norm.reshape(n_b, -1)
        objects = np.empty((n_b, n_o, 6))
        objects[..., :2] = 2.0 * self.object_positions / a - 1.0
        objects[..., 2] = self._is_person
        objects[..., 3] = ~self._is_person
        objects[..., 4] = self.confirmed
        objects[..., 5] = self.best_probability
        o = 3 * n_u
        state[:, o:o + 6 * n_o] = objects.reshape(n_b, -1)
        o += 6 * n_o
        state[:, o:o + 4] = self.weather / self._weather_scale_high
        state[:, o + 4:o + 6] = self.wind_direction
        state[:, o + 6] = vis
        state[:, o + 7] = time_fraction
        if self.belief is not None:  # the pooled team map: POC blocks, team-coverage blocks, the vessel's POC blocks
            pooled = self._pooled()
            poc, team = pooled["poc_blocks"], pooled["team_blocks"]
            o += 8
            n_c = self.map_coarse ** 2
            state[:, o:o + n_c] = poc.reshape(n_b, -1)
            state[:, o + n_c:o + 2 * n_c] = team.reshape(n_b, -1)
            state[:, o + 2 * n_c:o + 3 * n_c] = pooled["vessel_blocks"].reshape(n_b, -1)
        return obs, state

    def observation_arrays(self) -> dict[str, np.ndarray]:
        """Every observation key of every agent, batched: ``"obs"`` (B, U, obs_dim), ``"state"`` (B, state_dim),
        and with the belief map ``"map"`` and ``"map_coarse"`` (:meth:`observe_map`)."""
        obs, state = self.observe()
        arrays = {"obs": obs, "state": state}
        if self.belief is not None:
            arrays.update(self.observe_map())
        return arrays

    def _pooled(self) -> dict[str, np.ndarray]:
        """The belief map now, computed once per step or reset: ``poc_blocks`` (B, G, G) POC per block scaled to the
        largest block, ``team_blocks`` (B, G, G) the team's mean coverage per block, ``poc`` (B, g+1, g+1) POC per cell
        scaled to the largest cell (0 in the trash row and column), and ``cells`` (B, U, 2) the UAVs' cells in the map
        (may lie outside it)."""
        if self._map_cache[0] == self._map_version:
            return self._map_cache[1]
        belief = self.belief
        poc, poc_blocks = self._scaled(belief._mass, belief._evidence)
        vessel = self.vessel_belief
        if vessel is None:
            vessel_poc, vessel_blocks = np.zeros_like(poc), np.zeros_like(poc_blocks)
        else:  # the vessel's map drifts in a frame of its own: read on the persons' cells, which the UAVs' cells index
            g = self.map_cells
            shift = np.rint((vessel.offset - belief.offset) / belief.cell_size).astype(np.int64)  # (B, 2) cells
            mass = shift_cells(vessel._mass[:, :g, :g], shift)
            evidence = shift_cells(vessel._evidence, shift)
            vessel_poc, vessel_blocks = self._scaled(np.pad(mass, ((0, 0), (0, 1), (0, 1))), evidence)
        team_blocks = belief.team_block_coverage
        cells = np.floor((self.uav_positions[..., :2] - belief.offset[:, None, :]) / belief.cell_size).astype(np.int64)
        pooled = {"poc_blocks": poc_blocks, "team_blocks": team_blocks, "poc": poc, "cells": cells,
                  "vessel": vessel_poc, "vessel_blocks": vessel_blocks}
        self._map_cache = (self._map_version, pooled)
        return pooled

    def _scaled(self, map_mass: np.ndarray, map_evidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A map's POC (its mass (B, g+1, g+1) times its evidence (B, g, g)) per cell (B, g+1, g+1) scaled to its
        largest cell (0 in the trash row and column) and per block (B, G, G) scaled to its largest block."""
        g = self.map_cells
        mass = np.zeros_like(map_mass)
        np.multiply(map_mass[:, :g, :g], map_evidence, out=mass[:, :g, :g])
        peak = mass.reshape(self.n_envs, -1).max(axis=1)[:, None, None]
        poc = mass / np.where(peak > 0, peak, 1.0)
        # below a millionth of the peak a cell reads 0: the blur leaves values that would be float32 denormals,
        # which slow every network that reads them by several times on x86
        poc[poc < MAP_FLOOR] = 0.0
        blocks = self._block_sums(mass)
        peak = blocks.reshape(self.n_envs, -1).max(axis=1)[:, None, None]
        poc_blocks = np.divide(blocks, peak, out=np.zeros_like(blocks), where=peak > 0)
        poc_blocks[poc_blocks < MAP_FLOOR] = 0.0
        return poc, poc_blocks

    def _block_sums(self, grids: np.ndarray) -> np.ndarray:
        """(N, g+1, g+1) → (N, G, G) sums over blocks of f × f cells (the trash row and column left out), by strided
        additions. Not a matrix product: the BLAS threads it would wake keep spinning after the call and take the
        cores from the learner's threads (a 2-3× slower training step on 2 cores)."""
        n, g, n_c = grids.shape[0], self.map_cells, self.map_coarse
        f = g // n_c
        cells = grids[:, :g, :g].reshape(n, g, n_c, f)
        by_y = cells[..., 0].copy()
        for i in range(1, f):
            by_y += cells[..., i]
        rows = by_y.reshape(n, n_c, f, n_c)
        out = rows[:, :, 0].copy()
        for i in range(1, f):
            out += rows[:, :, i]
        return out

    def observe_map(self) -> dict[str, np.ndarray]:
        """The belief map's observation keys of every agent (``config.belief_map``): ``"map"`` (B, U, 5, L, L), the
        L × L cells around the UAV's own cell (:data:`MAP_CHANNELS`: a person's POC scaled to the map's largest cell,
        the UAV's own coverage, the team's, the number of teammates in the cell over U − 1, and the vessel's POC
        scaled to its largest cell, 0 everywhere once it is confirmed or with ``map_objects="persons"``; outside the
        map POC 0 and coverage 1), and ``"map_coarse"`` (B, U, 6, G, G), the whole map in G × G blocks
        (:data:`MAP_COARSE_CHANNELS`: a person's POC per block scaled to the largest block, mean own and team
        coverage, teammates per block over U − 1, the block the UAV is in, and the vessel's POC per block). float32 in
        [0, 1]; x is the first spatial axis."""
        if self.belief is None:
            raise RuntimeError("observe_map() needs the belief map: the config has belief_map=False")
        belief = self.belief
        n_b, n_u = self.n_envs, self.n_uavs
        g, n_c, side = self.map_cells, self.map_coarse, self.map_crop
        r, f, g1 = side // 2, g // n_c, g + 1
        pooled = self._pooled()
        cells = pooled["cells"]
        inside = np.all((cells >= 0) & (cells < g), axis=-1)  # (B, U)
        env_of = np.broadcast_to(np.arange(n_b)[:, None], (n_b, n_u))
        # flat indices into (B, g+1, g+1) arrays; cells outside the map read the trash row or column (POC 0, coverage 1)
        ix = cells[..., 0, None] + np.arange(-r, r + 1)  # (B, U, L)
        iy = cells[..., 1, None] + np.arange(-r, r + 1)
        ix[(ix < 0) | (ix >= g)] = g
        iy[(iy < 0) | (iy >= g)] = g
        row = (np.arange(n_b)[:, None, None] * g1 + ix) * g1  # (B, U, L)
        flat = row[..., :, None] + iy[..., None, :]  # (B, U, L, L); the trash row and column hold the outside values
        mates = 1.0 / max(1, n_u - 1)
        crop = self._rings["map"].take((n_b, n_u, len(MAP_CHANNELS), side, side), np.float32)
        crop[:, :, 0] = pooled["poc"].reshape(-1)[flat]
        own_flat = flat + (np.arange(n_u) * (n_b * g1 * g1))[None, :, None, None]
        crop[:, :, 1] = 1.0 - belief._own_miss.reshape(-1)[own_flat]
        crop[:, :, 2] = 1.0 - belief._team_miss.reshape(-1)[flat]
        # teammates: UAV j in UAV i's crop at (cell_j − cell_i + r), for j ≠ i
        offset = cells[:, None, :, :] - cells[:, :, None, :]  # (B, i, j, 2)
        near = np.all(np.abs(offset) <= r, axis=-1) & ~np.eye(n_u, dtype=bool)[None]
        b_i, i_i, j_i = np.nonzero(near)
        mates_crop = np.zeros((n_b, n_u, side, side), dtype=np.float32)
        np.add.at(mates_crop, (b_i, i_i, offset[b_i, i_i, j_i, 0] + r, offset[b_i, i_i, j_i, 1] + r), mates)
        crop[:, :, 3] = mates_crop
        crop[:, :, 4] = pooled["vessel"].reshape(-1)[flat]
        coarse = self._rings["map_coarse"].take((n_b, n_u, len(MAP_COARSE_CHANNELS), n_c, n_c), np.float32)
        coarse[:, :, 0] = pooled["poc_blocks"][:, None]
        coarse[:, :, 1] = belief.own_block_coverage.transpose(1, 0, 2, 3)
        coarse[:, :, 2] = pooled["team_blocks"][:, None]
        block = ((env_of * n_c + cells[..., 0] // f) * n_c + cells[..., 1] // f)  # (B, U) flat block index
        block_counts = np.bincount(block[inside], minlength=n_b * n_c * n_c).reshape(n_b, n_c, n_c)
        mine = np.zeros((n_b, n_u, n_c, n_c), dtype=np.float32)
        bu = np.nonzero(inside)
        mine[bu[0], bu[1], cells[..., 0][inside] // f, cells[..., 1][inside] // f] = 1.0
        coarse[:, :, 3] = (block_counts[:, None] - mine) * mates
        coarse[:, :, 4] = mine
        coarse[:, :, 5] = pooled["vessel_blocks"][:, None]
        return {"map": crop, "map_coarse": coarse}

    def _detection_slots(self, pos: np.ndarray, slots: np.ndarray) -> None:
        """Write the observation's detection slots into ``slots`` (B·U, k, 5) float32 (a view of the observation):
        is-person, is-ship, confidence, ground offset Δx/A and Δy/A of the box centre; zeros for empty slots,
        computed only for frames with a detection."""
        cfg = self.config
        n_bu, k = self.n_envs * self.n_uavs, cfg.max_detections
        det = self.detections.reshape(n_bu, k, 7)
        slots[...] = 0.0
        busy = np.flatnonzero(det[:, 0, 1] > 0)
        if busy.size:
            d = det[busy]
            filled = d[..., 1] > 0
            width, height = cfg.detection_image_size
            gsd = camera.ground_sampling_distance(pos[..., 2].reshape(-1)[busy], cfg.camera_fov_deg,
                                                  width, tangent="numpy")[:, None]
            s = np.empty((busy.size, k, 5), dtype=np.float32)
            s[..., 0] = filled & (d[..., 0] == 0)
            s[..., 1] = filled & (d[..., 0] == 1)
            s[..., 2] = d[..., 1]
            a = cfg.area_size
            s[..., 3] = np.where(filled, np.clip((d[..., 2] - width / 2.0) * gsd / a, -1, 1), 0.0)
            s[..., 4] = np.where(filled, np.clip((d[..., 3] - height / 2.0) * gsd / a, -1, 1), 0.0)
            slots[busy] = s

    # ================================================================== infos
    def weather_dicts(self, idx: np.ndarray | slice = slice(None)) -> list[dict[str, float]]:
        """The infos' weather dict of each env. Rebuilt only when the weather changed (reset or in-episode
        change), otherwise the same dict objects are handed out again: treat infos as read-only."""
        if self._weather_cache_key is None or not np.array_equal(self._weather_cache_key, self.weather):
            self._weather_cache = [dict(zip(WEATHER_KEYS, row, strict=True)) for row in self.weather.tolist()]
            self._weather_cache_key = self.weather.copy()
        if isinstance(idx, slice):
            return self._weather_cache[idx]
        return [self._weather_cache[b] for b in np.asarray(idx).tolist()]

    def frame_arrays(self) -> FrameArrays:
        """:class:`FrameArrays` of every (env, UAV) now, env-major (index b·U + u): the content of
        :meth:`agent_infos` without building a dict per frame."""
        n_u = self.n_uavs
        return FrameArrays(
            pose=_read_only(self.uav_positions.reshape(-1, 3)),
            step=np.repeat(self.steps, n_u),
            weather=np.repeat(self.weather, n_u, axis=0),
            sun_elevation=np.repeat(np.rad2deg(self.sun_elevation), n_u),
            datum=np.repeat(self.ship_initial_position, n_u, axis=0),
            detections=_read_only(self.detections.reshape(-1, *self.detections.shape[2:])),
            locational_probabilities=_read_only(self.locational_probabilities.reshape(-1, self.n_objects)),
            n_false_positives=np.asarray(self.n_false_positives).reshape(-1).astype(np.int64),
        )

    def agent_infos(self, env_indices: np.ndarray | None = None,
                    time_limit_truncated: np.ndarray | None = None) -> list[dict[str, Any]]:
        """One info dict per (env, UAV), flattened env-major (index b·U + u), with the shared interface's keys.

        Built from views of this step's (fresh) result arrays, so it is cheap and stays valid after later steps.
        ``time_limit_truncated`` (B,) adds SB3's ``"TimeLimit.truncated"`` key (VecEnv use).
        """
        n_u = self.n_uavs
        idx = slice(None) if env_indices is None else np.asarray(env_indices, dtype=np.int64)
        weathers = self.weather_dicts(idx)
        per_agent_weather: list[Any] = [None] * (len(weathers) * n_u)
        for u in range(n_u):  # env b's dict at b·U + u, by C-level slice assignment
            per_agent_weather[u::n_u] = weathers
        steps = np.repeat(self.steps[idx], n_u).tolist()
        det = self.detections[idx]
        # list(array) makes the per-agent views in C; the result arrays are fresh every step, so they stay valid
        dets = list(det.reshape(-1, *det.shape[2:]))
        poses = list(self.uav_positions[idx].reshape(-1, 3))
        lps = list(self.locational_probabilities[idx].reshape(-1, self.n_objects))
        n_fp = self.n_false_positives[idx].reshape(-1).tolist()
        sun = np.repeat(np.rad2deg(self.sun_elevation[idx]), n_u).tolist()  # degrees: what a UAV knows of the sun
        # the search datum (the ship's initial position, the reference of obs[4:6]): what a UAV is told at launch
        datum = list(_read_only(np.repeat(self.ship_initial_position[idx], n_u, axis=0)))
        gc_was_enabled = gc.isenabled()
        gc.disable()  # thousands of short-lived dicts: a collection here would scan the whole heap for nothing
        try:
            if time_limit_truncated is None:
                return [
                    {"detections": d, "pose": p, "weather": w, "step": s, "locational_probabilities": lp,
                     "n_false_positives": n, "sun_elevation": e, "datum": dt}
                    for d, p, w, s, lp, n, e, dt in zip(dets, poses, per_agent_weather, steps, lps, n_fp, sun, datum,
                                                        strict=True)
                ]
            truncated = np.repeat(np.asarray(time_limit_truncated, dtype=bool)[idx], n_u).tolist()
            return [
                {"detections": d, "pose": p, "weather": w, "step": s, "locational_probabilities": lp,
                 "n_false_positives": n, "sun_elevation": e, "datum": dt, "TimeLimit.truncated": t}
                for d, p, w, s, lp, n, e, dt, t in zip(dets, poses, per_agent_weather, steps, lps, n_fp, sun, datum,
                                                       truncated, strict=True)
            ]
        finally:
            if gc_was_enabled:
                gc.enable()

    # ================================================================== camera scenes
    def camera_scene(self, env_index: int, uav_index: int):
        """The :class:`maritime_env.rendering.CameraScene` seen by UAV ``uav_index`` of env ``env_index`` now."""
        from maritime_env.rendering import CameraScene

        cfg = self.config
        b = env_index
        d = self.derived_weather(slice(b, b + 1))
        return CameraScene(
            uav_position=self.uav_positions[b, uav_index].copy(),
            fov_deg=float(cfg.camera_fov_deg),
            image_size=tuple(cfg.frame_size),
            object_positions=self.object_positions[b].copy(),
            object_classes=self.object_classes.copy(),
            object_sizes=self.object_sizes.copy(),
            object_headings=self.object_headings[b].copy(),
            object_visible_fraction=self.visible_fraction[b].copy(),
            wave_length=float(self.weather[b, 2]),
            wave_amplitude=float(self.weather[b, 3]),
            time_s=float(self.steps[b] * cfg.step_duration_s),
            extinction_per_m=float(d["extinction"][0]),
            rain=float(self.weather[b, 1]),
            whitecap_fraction=float(d["whitecap"][0]),
            glint_strength=float(d["glint"][0]),
            sun_azimuth=float(self.sun_azimuth[b]),
            sun_elevation=float(self.sun_elevation[b]),
            wave_direction=float(np.arctan2(self.wind_direction[b, 1], self.wind_direction[b, 0])),
        )

    def display_rng(self, env_index: int, uav_index: int) -> np.random.Generator:
        """A generator for display-only rendering that never perturbs the simulation's streams."""
        b = env_index
        return np.random.default_rng([int(self._render_keys[b]), int(self.episodes[b]), int(self.steps[b]), uav_index])


def _label_rows(rows: Any, scene: Any, k: int, name: str) -> np.ndarray:
    """A frame detector's rows ``(n, 6)`` as the env's ``(k, 7)`` detections: by confidence, at most ``k``, the
    ``object_id`` column from matching the boxes to the true objects (1 px margin, objects of the box's class first)."""
    from maritime_env.image_detector import assign_object_ids, empty_detections

    rows = np.asarray(rows, dtype=np.float64)
    if rows.size == 0:
        return empty_detections(k)
    if rows.ndim != 2 or rows.shape[1] != 6 or not np.isfinite(rows).all():
        raise ValueError(f"detector {name!r} returned rows of shape {rows.shape}: expected finite (n, 6) "
                         "class_id, confidence, u, v, w, h")
    if not np.isin(rows[:, 0], (0.0, 1.0)).all():
        raise ValueError(f"detector {name!r} returned class ids {np.unique(rows[:, 0]).tolist()}: "
                         "allowed 0 (person), 1 (ship)")
    if (rows[:, 1] < 0).any() or (rows[:, 1] > 1).any():
        raise ValueError(f"detector {name!r} returned confidences in [{rows[:, 1].min():.6g}, {rows[:, 1].max():.6g}]: "
                         "allowed [0, 1]")
    rows = rows[rows[:, 1] > 0]
    rows = rows[np.argsort(-rows[:, 1], kind="stable")][:k]
    out = empty_detections(k)
    n = len(rows)
    if n:
        out[:n, :6] = rows
        out[:n, 6] = assign_object_ids(rows[:, 2], rows[:, 3], rows[:, 4], rows[:, 5], scene,
                                       class_ids=rows[:, 0].astype(np.int64))
    return out


def _image_pipeline():
    try:
        from maritime_env.image_detector import detect_objects
        from maritime_env.rendering import render_camera_frame
    except ImportError as exc:  # the rendering module is optional at import time of the core
        raise RuntimeError(
            "detector='image' needs maritime_env.rendering and maritime_env.image_detector (opencv-python-headless); "
            f"import failed: {exc}"
        ) from exc
    return render_camera_frame, detect_objects
