"""Non-learning search references for :func:`sb3_erppo.evaluation.evaluate_episodes`: a lawnmower search, a datum
rule (:func:`datum_policy`: fly to the datum and hold) and an oracle.

Both are callables ``obs -> actions`` for *every* sub-env of a maritime parameter-sharing VecEnv (sub-env ``i`` is
UAV ``i % n_uavs`` of copy ``i // n_uavs``), for continuous and discrete actions. They read only the observation
(the lawnmower: ``obs["obs"]``; the oracle also ``obs["state"]``, i.e. the true object positions), keep a plan per
copy, and re-plan when a copy starts a new episode (time left ``obs[3] == 1``).

Lawnmower (parallel sweep), and the altitude search theory recommends
----------------------------------------------------------------------
The datum is the shared initial ship position (``obs[4:6]``); persons start within ``person_spread`` of it, so the
search box is the square of side ``2·person_spread`` centred on the datum (clipped to the area). The box is cut into
``n_uavs`` strips along x; each UAV (assigned to strips by a minimum-transit assignment) flies to the nearer end of
its strip and sweeps it in boustrophedon lanes along y, with track spacing S equal to the footprint width.

The altitude comes from the simulator itself (:func:`detection_profile`): UAVs are placed with reset options above
a person (uniform offsets inside the footprint, weather drawn from the config's ranges) and the per-frame
probability p(z) that the person is *confirmed* (a correct-class detection with confidence ≥ ``confirm_threshold``)
is measured at each altitude z. A target passing under the camera stays in view for n(z) = L(z)/v frames
(L the along-track footprint length, v = max_speed m/step), so the lateral range curve is a step of height
1 − (1 − p)^n across the footprint width w(z), and the sweep width is W(z) = w(z)·(1 − (1 − p(z))^n(z)).
With S = w(z) the probability of detection of one pass is POD(z) = 1 − exp(−W/S) (random-search formula, DESIGN §4).
Coverage is what the step budget allows: C(z) = min(1, Σ_u v·(T − t_u(z))·S / A_box), with T = max_steps and t_u the
transit time of UAV u to the box and to altitude z (Monte Carlo over the config's initial draws: Chebyshev
distance for continuous actions, which move every axis at once, Manhattan for discrete ones). The lawnmower flies
at z* = argmax_z C(z)·POD(z) (:func:`lawnmower_altitude`, the derivation is returned with it).

Oracle
------
Knows every object's true position and whether it is confirmed (from the global state). Each step, UAVs are assigned
to objects by minimum transit time: every object gets one UAV where there are enough (a UAV over a confirmed object
keeps earning the detection reward), the remaining UAVs go to unconfirmed objects. Each UAV flies over its object at
the altitude closest to the middle of the start band among those whose confirmation probability per frame is within
5 % of the best for that class (:func:`oracle_altitude`). It is the
reference for normalized returns, not a proven upper bound: the episode terminates once every object is confirmed,
so a policy that delays the last confirmation can earn a larger (detection-count) return.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from maritime_env import camera
from maritime_env.config import MaritimeSearchConfig
from maritime_env.core import SimulationCore

__all__ = [
    "AIMS",
    "datum_policy",
    "detection_profile",
    "greedy_pos_policy",
    "lawnmower_altitude",
    "lawnmower_policy",
    "oracle_altitude",
    "oracle_policy",
    "search_altitude",
    "vec_env_config",
]

Policy = Callable[[Any], np.ndarray]

#: discrete action ids (maritime_env card): 0 hover, 1 +x, 2 -x, 3 +y, 4 -y, 5 climb, 6 descend
_DISCRETE_AXIS_ACTIONS = np.array([[1, 2], [3, 4], [5, 6]])


def vec_env_config(venv: Any) -> MaritimeSearchConfig:
    """The simulator config of a (wrapped) maritime VecEnv."""
    inner = venv.unwrapped if hasattr(venv, "unwrapped") else venv
    if hasattr(inner, "config"):
        return inner.config
    return venv.get_attr("config", [0])[0]


# ====================================================================== probing the simulator
def _altitude_grid(cfg: MaritimeSearchConfig, n: int = 40) -> np.ndarray:
    # fine (1 m) where persons are resolvable (the first 60 m above the floor), coarse above
    fine = np.arange(cfg.min_altitude, min(cfg.max_altitude, cfg.min_altitude + 60.0), 1.0)
    return np.unique(np.concatenate([fine, np.linspace(cfg.min_altitude, cfg.max_altitude, n)]))


@functools.lru_cache(maxsize=32)
def _detection_profile_cached(cfg: MaritimeSearchConfig, object_class: int, altitudes: tuple[float, ...],
                              n_weather: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n_o, n_u, a = cfg.n_objects, cfg.n_uavs, cfg.area_size
    target = 0 if object_class == 0 else cfg.n_persons
    if object_class == 0 and cfg.n_persons == 0:
        raise ValueError("the config has no person to probe (n_persons=0)")
    altitudes_arr = np.asarray(altitudes)
    n_b = len(altitudes_arr) * n_weather
    core = SimulationCore(cfg, n_b)
    rng = np.random.default_rng(seed)
    centre = np.array([a / 2.0, a / 2.0])
    # the other objects far from the probed one (corners), so they never share its frames' top-k slots
    corners = np.array([[0.0, 0.0], [a, 0.0], [0.0, a], [a, a]])
    tan_half = camera.tan_half_fov(cfg.camera_fov_deg, tangent="numpy")
    width, height = cfg.image_size
    options, seeds = [], []
    for i, z in enumerate(np.repeat(altitudes_arr, n_weather)):
        objects = np.array([corners[j % 4] for j in range(n_o)], dtype=np.float64)
        objects[target] = centre
        half_w = min(z * tan_half, 0.49 * a) * 0.98
        half_h = min(z * tan_half * height / width, 0.49 * a) * 0.98
        offsets = rng.uniform(-1.0, 1.0, (n_u, 2)) * np.array([half_w, half_h])
        uavs = np.column_stack([centre - offsets, np.full(n_u, z)])
        options.append({"object_positions": objects, "uav_positions": uavs})
        seeds.append(int(seed * 1_000_003 + i))
    core.reset(None, seeds, options)
    confirmed = core.locational_probabilities[:, :, target] >= cfg.confirm_threshold  # (B, U)
    detected = core.correct[:, :, target]
    p_confirm = confirmed.reshape(len(altitudes_arr), -1).mean(axis=1)
    p_detect = detected.reshape(len(altitudes_arr), -1).mean(axis=1)
    return p_confirm, p_detect


def detection_profile(config: MaritimeSearchConfig, altitudes: np.ndarray | None = None, object_class: int = 0,
                      n_weather: int = 64, seed: int = 0) -> dict[str, np.ndarray]:
    """Per-frame probability that an object in view is confirmed (and detected), measured in the simulator.

    UAVs are placed by reset options at each altitude with uniform offsets inside the footprint of an object of
    ``object_class`` (0 person, 1 ship); the weather is drawn from the config's ranges (``n_weather`` draws per
    altitude, ``n_uavs`` looks each). The result is cached per config.

    :return: ``{"altitude", "p_confirm", "p_detect"}`` arrays over the altitude grid.
    """
    if object_class not in (0, 1):
        raise ValueError(f"object_class={object_class!r}: allowed 0 (person) or 1 (ship)")
    if n_weather < 1:
        raise ValueError(f"n_weather={n_weather!r}: allowed an integer >= 1")
    grid = _altitude_grid(config) if altitudes is None else np.asarray(altitudes, dtype=np.float64).reshape(-1)
    if grid.size == 0 or np.any(grid < config.min_altitude) or np.any(grid > config.max_altitude):
        raise ValueError(f"altitudes must lie in [{config.min_altitude}, {config.max_altitude}] m, got {grid!r}")
    p_confirm, p_detect = _detection_profile_cached(config, int(object_class), tuple(grid.tolist()), int(n_weather),
                                                    int(seed))
    return {"altitude": grid, "p_confirm": p_confirm.copy(), "p_detect": p_detect.copy()}


def _search_box(cfg: MaritimeSearchConfig, datum: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners of the square of side 2·person_spread around the datum, clipped to the area."""
    half = max(cfg.person_spread, 0.5 * cfg.max_speed)
    low = np.clip(datum - half, 0.0, cfg.area_size)
    high = np.clip(datum + half, 0.0, cfg.area_size)
    return low, high


def lawnmower_altitude(config: MaritimeSearchConfig, n_samples: int = 256, seed: int = 0) -> dict[str, Any]:
    """The parallel-sweep altitude z* = argmax_z coverage(z)·POD(z) for this config, with its derivation.

    See the module docstring. Returns the altitude grid and every intermediate curve (footprint width, frames per
    pass, per-frame confirmation probability, sweep width, POD, transit, coverage, objective) and ``altitude``.
    """
    cfg = config
    profile = detection_profile(cfg)
    z = profile["altitude"]
    p = profile["p_confirm"]
    width, height = cfg.image_size
    tan_half = camera.tan_half_fov(cfg.camera_fov_deg, tangent="numpy")
    footprint_w = 2.0 * z * tan_half
    footprint_l = footprint_w * height / width
    frames = np.maximum(footprint_l / cfg.max_speed, 1.0)
    sweep_width = footprint_w * (1.0 - (1.0 - p) ** frames)
    spacing = footprint_w
    pod = 1.0 - np.exp(-sweep_width / spacing)

    # transit to the box and to the altitude, Monte Carlo over the config's initial draws (ship uniform in the
    # central 80 % of the area, UAVs uniform, start altitudes uniform in initial_altitude_range)
    rng = np.random.default_rng(seed)
    a = cfg.area_size
    datum = 0.1 * a + 0.8 * a * rng.random((n_samples, 2))
    starts = a * rng.random((n_samples, cfg.n_uavs, 2))
    z0 = rng.uniform(*cfg.initial_altitude_range, (n_samples, cfg.n_uavs))
    half = max(cfg.person_spread, 0.5 * cfg.max_speed)
    low = np.clip(datum - half, 0.0, a)[:, None, :]
    high = np.clip(datum + half, 0.0, a)[:, None, :]
    gap = np.maximum(np.maximum(low - starts, starts - high), 0.0)  # (N, U, 2) distance to the box per axis
    box_area = np.prod(high - low, axis=-1)[:, 0]  # (N,)
    vertical = np.abs(z[:, None, None] - z0[None])  # (Z, N, U)
    if cfg.action_type == "continuous":
        transit = np.maximum(gap.max(axis=-1)[None] / cfg.max_speed, vertical / cfg.climb_speed)
    else:
        transit = gap.sum(axis=-1)[None] / cfg.max_speed + vertical / cfg.climb_speed
    track = cfg.max_speed * np.maximum(cfg.max_steps - transit, 0.0).sum(axis=-1)  # (Z, N) metres of lanes
    coverage = np.minimum(1.0, track * spacing[:, None] / box_area[None]).mean(axis=1)
    objective = coverage * pod
    best = int(np.argmax(objective))
    return {
        "altitude": float(z[best]),
        "altitudes": z,
        "footprint_width": footprint_w,
        "frames_per_pass": frames,
        "p_confirm": p,
        "sweep_width": sweep_width,
        "pod": pod,
        "coverage": coverage,
        "objective": objective,
    }


def oracle_altitude(config: MaritimeSearchConfig, object_class: int, tolerance: float = 0.05) -> float:
    """Among the altitudes whose per-frame confirmation probability is within ``tolerance`` of the class's best, the
    one closest to the middle of the start altitude band (the least climbing)."""
    profile = detection_profile(config, object_class=object_class)
    p = profile["p_confirm"]
    good = np.flatnonzero(p >= (1.0 - tolerance) * p.max())
    # among the near-best altitudes prefer the one closest to the middle of the start band (less climbing)
    start = float(np.mean(config.initial_altitude_range))
    candidates = profile["altitude"][good]
    return float(candidates[np.argmin(np.abs(candidates - start))])


# ====================================================================== shared control
def _decode(cfg: MaritimeSearchConfig, obs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    local = np.asarray(obs["obs"] if isinstance(obs, dict) else obs, dtype=np.float64)
    state = np.asarray(obs["state"], dtype=np.float64) if isinstance(obs, dict) and "state" in obs else None
    a, span = cfg.area_size, cfg.max_altitude - cfg.min_altitude
    pose = np.empty((local.shape[0], 3))
    pose[:, :2] = (local[:, :2] + 1.0) * a / 2.0
    pose[:, 2] = (local[:, 2] + 1.0) * span / 2.0 + cfg.min_altitude
    return local, pose, state


def _steer(cfg: MaritimeSearchConfig, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Actions that move each pose (N, 3) toward its target (N, 3) as fast as the action type allows."""
    error = target - pose
    if cfg.action_type == "continuous":
        if cfg.max_climb_speed is None:
            actions = np.clip(error / cfg.max_speed, -1.0, 1.0)
        else:
            actions = np.clip(error / np.asarray(cfg.speed_limits), -1.0, 1.0)
        if cfg.horizontal_control == "waypoint":  # the waypoint itself (the target, or as far toward it as reaches)
            actions[:, :2] = np.clip(error[:, :2] / cfg.waypoint_reach, -1.0, 1.0)
        if cfg.altitude_control == "target":  # the target altitude itself, on the action's −1 … 1 scale
            span = cfg.max_altitude - cfg.min_altitude
            actions[:, 2] = np.clip(2.0 * (target[:, 2] - cfg.min_altitude) / span - 1.0, -1.0, 1.0)
        return actions.astype(np.float32)
    # discrete: one axis per step, the one with the most steps left (the largest error in moves); hover when within
    # half a move everywhere
    moves = np.abs(error) if cfg.max_climb_speed is None else np.abs(error) / np.asarray(cfg.speed_limits) * cfg.max_speed
    axis = np.argmax(moves, axis=1)
    largest = moves[np.arange(len(error)), axis]
    direction = (error[np.arange(len(error)), axis] < 0).astype(np.int64)
    actions = _DISCRETE_AXIS_ACTIONS[axis, direction]
    return np.where(largest < 0.5 * cfg.max_speed, 0, actions).astype(np.int64)


def _transit_cost(cfg: MaritimeSearchConfig, pose_xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    delta = np.abs(pose_xy[:, None, :] - points[None, :, :])
    return delta.max(axis=-1) if cfg.action_type == "continuous" else delta.sum(axis=-1)


# ====================================================================== lawnmower
def _strip_waypoints(low: np.ndarray, high: np.ndarray, spacing: float, start_xy: np.ndarray) -> np.ndarray:
    """Boustrophedon lanes along y over the box [low, high], x spacing ``spacing``, starting at the nearer corner."""
    width = high[0] - low[0]
    n_lanes = max(1, int(np.ceil(width / max(spacing, 1e-9) - 1e-9)))
    lane_x = low[0] + (np.arange(n_lanes) + 0.5) * width / n_lanes
    if abs(start_xy[0] - lane_x[-1]) < abs(start_xy[0] - lane_x[0]):
        lane_x = lane_x[::-1]
    ends = [low[1], high[1]]
    if abs(start_xy[1] - high[1]) < abs(start_xy[1] - low[1]):
        ends = ends[::-1]
    points = []
    for i, x in enumerate(lane_x):
        first, second = (ends if i % 2 == 0 else ends[::-1])
        points.extend([(x, first), (x, second)])
    return np.array(points)


def lawnmower_policy(venv: Any, altitude: float | None = None) -> Policy:
    """Parallel-sweep search around the datum at the recommended altitude (module docstring).

    :param venv: the maritime VecEnv (its config sets the geometry; its obs may be the Dict or the ``"obs"`` array).
    :param altitude: sweep altitude [m]; ``None``: :func:`lawnmower_altitude` (derived from the simulator).
    """
    cfg = vec_env_config(venv)
    n_u = cfg.n_uavs
    if venv.num_envs % n_u:
        raise ValueError(f"num_envs={venv.num_envs} is not a multiple of n_uavs={n_u}: not a maritime VecEnv")
    n_copies = venv.num_envs // n_u
    z_sweep = float(lawnmower_altitude(cfg)["altitude"] if altitude is None else altitude)
    if not cfg.min_altitude <= z_sweep <= cfg.max_altitude:
        raise ValueError(f"altitude={z_sweep!r}: allowed [{cfg.min_altitude}, {cfg.max_altitude}] m")
    spacing = camera.footprint_width(z_sweep, cfg.camera_fov_deg, tangent="numpy")
    plans: list[list[np.ndarray]] = [[] for _ in range(n_copies)]
    progress = np.zeros((n_copies, n_u), dtype=np.int64)

    def plan(copy: int, local: np.ndarray, pose: np.ndarray) -> None:
        datum = pose[0, :2] + local[0, 4:6] * cfg.area_size
        low, high = _search_box(cfg, datum)
        edges = np.linspace(low[0], high[0], n_u + 1)
        strip_centres = np.column_stack([(edges[:-1] + edges[1:]) / 2.0, np.full(n_u, (low[1] + high[1]) / 2.0)])
        rows, cols = linear_sum_assignment(_transit_cost(cfg, pose[:, :2], strip_centres))
        strips = np.empty(n_u, dtype=np.int64)
        strips[rows] = cols
        plans[copy] = [
            _strip_waypoints(np.array([edges[s], low[1]]), np.array([edges[s + 1], high[1]]), spacing, pose[u, :2])
            for u, s in enumerate(strips)
        ]
        progress[copy] = 0

    def act(obs: Any) -> np.ndarray:
        local, pose, _ = _decode(cfg, obs)
        targets = np.empty((venv.num_envs, 3))
        for copy in range(n_copies):
            rows = slice(copy * n_u, (copy + 1) * n_u)
            if not plans[copy] or local[copy * n_u, 3] >= 1.0:
                plan(copy, local[rows], pose[rows])
            for u in range(n_u):
                waypoints = plans[copy][u]
                i = progress[copy, u]
                here = pose[copy * n_u + u, :2]
                if np.max(np.abs(waypoints[i % len(waypoints)] - here)) < 0.5 * cfg.max_speed:
                    i += 1  # reached: next waypoint (the sweep repeats once the strip is done)
                    progress[copy, u] = i
                targets[copy * n_u + u, :2] = waypoints[i % len(waypoints)]
        targets[:, 2] = z_sweep
        return _steer(cfg, pose, targets)

    act.altitude = z_sweep  # type: ignore[attr-defined]
    return act


# ====================================================================== datum rule
def datum_policy(venv: Any, altitude: float | None = None) -> Policy:
    """Every UAV flies straight to the search datum and holds over it: the simplest plan a team told only the last
    known position would fly. It reads only each UAV's own observation (its position ``obs[0:3]`` and the datum offset
    ``obs[4:6]``), nothing of the episode's truth.

    :param venv: the maritime VecEnv (its config sets the geometry)
    :param altitude: holding altitude [m]; ``None``: :func:`oracle_altitude` for a person, the altitude closest to the
        middle of the start band among those whose per-frame confirmation probability is within 5 % of the best
        (measured on the simulator as the lawnmower's altitude is: what the sensor can do, not where the objects are)
    """
    cfg = vec_env_config(venv)
    if venv.num_envs % cfg.n_uavs:
        raise ValueError(f"num_envs={venv.num_envs} is not a multiple of n_uavs={cfg.n_uavs}: not a maritime VecEnv")
    z_hold = float((oracle_altitude(cfg, 0) if cfg.n_persons else oracle_altitude(cfg, 1)) if altitude is None
                   else altitude)
    if not cfg.min_altitude <= z_hold <= cfg.max_altitude:
        raise ValueError(f"altitude={z_hold!r}: allowed [{cfg.min_altitude}, {cfg.max_altitude}] m")

    def act(obs: Any) -> np.ndarray:
        local, pose, _ = _decode(cfg, obs)
        targets = np.empty_like(pose)
        targets[:, :2] = pose[:, :2] + local[:, 4:6] * cfg.area_size
        targets[:, 2] = z_hold
        return _steer(cfg, pose, targets)

    act.altitude = z_hold  # type: ignore[attr-defined]
    return act


# ====================================================================== greedy POS planner
def search_altitude(config: MaritimeSearchConfig, weather: np.ndarray, pod: Any = None) -> np.ndarray:
    """Per env (weather (B, 4), simulator order), the altitude of the altitude grid that maximizes the probability
    swept per look, POD(z) · footprint area(z) (a wider footprint at a lower POD, or the reverse); ``pod`` a
    :class:`maritime_env.belief.PODProvider` (default the sensor's)."""
    from maritime_env.belief import SensorPOD

    pod = SensorPOD(config) if pod is None else pod
    w = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
    grid = _altitude_grid(config)
    z = np.repeat(grid[None], len(w), axis=0)  # (B, Z)
    p = np.asarray(pod(z.reshape(-1), np.repeat(w, len(grid), axis=0), np.full(z.size, 45.0))).reshape(z.shape)
    area = np.prod(camera.footprint_size(grid, config.camera_fov_deg, config.image_size, tangent="numpy"), axis=-1)
    return grid[np.argmax(p * area[None], axis=1)]


#: where the greedy planner aims inside its target cell (:func:`greedy_pos_policy`)
AIMS = ("spread", "centre")


def greedy_pos_policy(venv: Any, cells: int | None = None, replan_every: int = 1, aim: str = "spread") -> Policy:
    """A greedy planner on the team's belief map: the search-theory reference (in the spirit of SAROPS). It knows
    what a team can know and nothing of the truth: the agents' observations, plus the observed weather and wind
    direction (the weather columns of ``"state"``; the agents' ``"obs"`` holds them with ``observe_weather=True``,
    else only as the sensed visibility).

    - **Belief**: one :class:`maritime_env.belief.BeliefMap` per env copy, reset from the datum in the observation
      (``obs[4:6]``) when a copy starts an episode, updated every step with the team's looks (each UAV's position from
      its own observation, the sensor's POD for the observed weather) and the person detections in the observations,
      and drifted with the known drift of the observed weather and wind direction (the weather part of ``"state"``;
      never the objects' part). With ``map_objects="all"`` (the default) a second map tracks the vessel the same
      way (its prior the datum's cell, its own drift and POD, the ship detections), and the two are pooled by count
      (:func:`maritime_env.belief.map_weights`), as in the env's own map and POS.
    - **Altitude**: :func:`search_altitude` for the copy's weather, the altitude that sweeps the most probability per
      look.
    - **Score** of a target cell for a UAV: the probability a look centred there would remove, Σ w · POC · POD ·
      overlap over the footprint at the search altitude, summed over the maps (w their pooling weights, each map's
      POD its class's), per step of travel plus the look (Chebyshev distance for continuous actions, which move every
      axis at once, Manhattan for discrete ones, at ``max_speed``).
    - **Aim** (``aim="spread"``): the target is a point of the chosen cell, not its centre: the R2 low-discrepancy
      sequence (Roberts 2018) indexed by the copy's step and the UAV, deterministic and the same in any batch. The
      map's update spreads a look over the cells it overlaps (each look removes POD · overlap of a cell's
      probability, as if the object were anywhere in the cell: random search within a cell); a footprint narrower
      than a cell (low altitudes, in rough seas) that returned to the cell's centre would look at the same patch
      again and again while the map counted new ground (``aim="centre"``, kept for that comparison:
      ``benchmarks/object_misses.py``).
    - **Horizon**: one target per UAV, re-planned every ``replan_every`` steps (greedy, one look ahead).
    - **Deconfliction**: UAVs choose in agent order; each chosen look is applied to a copy of the map (its footprint
      keeps 1 − POD · overlap of its POC) before the next UAV of the copy chooses, so two UAVs never count the same
      probability twice.

    :param venv: the maritime VecEnv; its observations must be the Dict (``"obs"``, and ``"state"`` for the weather)
    :param cells: the map's cells per side (None: :func:`maritime_env.belief.default_cells`)
    :param replan_every: steps between re-plans (≥ 1)
    :param aim: ``"spread"`` (default) or ``"centre"`` (see **Aim**)
    """
    from maritime_env.belief import BeliefMap, map_weights, shift_onto, vessel_map

    cfg = vec_env_config(venv)
    n_u, n_o = cfg.n_uavs, cfg.n_objects
    if venv.num_envs % n_u:
        raise ValueError(f"num_envs={venv.num_envs} is not a multiple of n_uavs={n_u}: not a maritime VecEnv")
    if isinstance(replan_every, bool) or not isinstance(replan_every, int) or replan_every < 1:
        raise ValueError(f"replan_every={replan_every!r}: allowed an integer >= 1")
    if aim not in AIMS:
        raise ValueError(f"aim={aim!r}: allowed {list(AIMS)}")
    n_copies = venv.num_envs // n_u
    belief = BeliefMap(cfg, n_copies, cells=cells)
    vessel = vessel_map(cfg, n_copies, cells=belief.cells)
    maps = [(w, m) for w, m in zip(map_weights(cfg), (belief, vessel), strict=True) if m is not None and w > 0]
    g, c, a = belief.cells, belief.cell_size, cfg.area_size
    k = cfg.max_detections
    from maritime_env.config import WEATHER_SCALES

    scale = np.array([WEATHER_SCALES[k][1] for k in ("fog", "rain", "wave_length", "wave_amplitude")])  # state → units
    w0 = 3 * n_u + 6 * n_o  # where the weather starts in the state
    targets = np.zeros((n_copies, n_u, 3))
    since = np.full(n_copies, replan_every, dtype=np.int64)
    started = np.zeros(n_copies, dtype=bool)
    centres = (np.arange(g) + 0.5) * c
    age = np.zeros(n_copies, dtype=np.int64)  # steps since the copy's reset (the aim sequence's index)

    def act(obs: Any) -> np.ndarray:
        local, pose, state = _decode(cfg, obs)
        if state is None:
            raise ValueError("greedy_pos_policy needs the Dict observation with 'state' (for the weather)")
        pose_c = pose.reshape(n_copies, n_u, 3)
        lead = local.reshape(n_copies, n_u, -1)[:, 0]
        weather = state.reshape(n_copies, n_u, -1)[:, 0, w0:w0 + 4] * scale
        wind = state.reshape(n_copies, n_u, -1)[:, 0, w0 + 4:w0 + 6]
        new = ~started | (lead[:, 3] >= 1.0)
        if new.any():
            copies = np.flatnonzero(new)
            for _, m in maps:
                m.reset(copies, pose_c[copies, 0, :2] + lead[copies, 4:6] * a)
            started[copies] = True
            since[copies] = replan_every
            age[copies] = 0
        slots = local.reshape(n_copies, n_u, -1)[..., 6 + 3 * (n_u - 1):6 + 3 * (n_u - 1) + 5 * k].reshape(
            n_copies, n_u, k, 5)
        for _, m in maps:
            m.update(pose_c, weather, np.full(n_copies, 45.0))
            of_class = (slots[..., m.object_class] > 0.5) & (slots[..., 2] > 0)  # is-person, is-ship slots
            if of_class.any():
                b, u, s_ = np.nonzero(of_class)
                ground = pose_c[b, u, :2] + slots[b, u, s_, 3:5] * a
                m.raise_at(b, ground, slots[b, u, s_, 2])
            m.advect(weather, wind)  # where the map will be when the actions land
        plan = np.flatnonzero(since >= replan_every)
        if plan.size:
            z_star = search_altitude(cfg, weather[plan])
            # per map: its weight times the probability that its object is in a cell and not found yet (POC times the
            # mass left); the vessel's frame drifts on its own, so its grid is shifted onto the persons' below
            pocs = [w * m.poc[plan] * m.mass[plan].sum(axis=(1, 2))[:, None, None] for w, m in maps]
            pods = [m.pod(z_star, weather[plan], np.full(plan.size, 45.0)) for _, m in maps]
            for j, b in enumerate(plan.tolist()):
                size = camera.footprint_size(z_star[j], cfg.camera_fov_deg, cfg.image_size, tangent="numpy")
                kx, ky = _overlap_kernel(size[0], c), _overlap_kernel(size[1], c)
                rx, ry = len(kx) // 2, len(ky) // 2
                # the POC the UAVs before this one leave after their looks, each map's on the persons' grid
                lefts = [shift_onto(pocs[i][j], maps[i][1].offset[b] - belief.offset[b], c) for i in range(len(maps))]
                here = belief.to_map(pose_c[b, :, :2], b)  # (U, 2) in the map frame
                for u in range(n_u):
                    value = sum(pods[i][j] * _separable_sum(lefts[i], kx, ky) for i in range(len(maps)))
                    dx = np.abs(centres[:, None] - here[u, 0])
                    dy = np.abs(centres[None, :] - here[u, 1])
                    travel = (np.maximum(dx, dy) if cfg.action_type == "continuous" else dx + dy) / cfg.max_speed
                    score = value / (travel + 1.0)
                    i, jj = np.unravel_index(int(np.argmax(score)), score.shape)
                    # the aim inside the cell: the R2 low-discrepancy sequence over the copy's steps and UAVs
                    inside = np.modf(0.5 + (age[b] * n_u + u) * _R2)[0] if aim == "spread" else 0.5
                    targets[b, u, :2] = (np.array([i, jj]) + inside) * c + belief.offset[b]
                    targets[b, u, 2] = z_star[j]
                    # claim: the chosen look's footprint removes its share for the UAVs after this one
                    x0, x1, y0, y1 = max(i - rx, 0), min(i + rx + 1, g), max(jj - ry, 0), min(jj + ry + 1, g)
                    kernel = np.outer(kx[x0 - (i - rx):len(kx) - (i + rx + 1 - x1)],
                                      ky[y0 - (jj - ry):len(ky) - (jj + ry + 1 - y1)])
                    for m_i, left in enumerate(lefts):
                        left[x0:x1, y0:y1] *= 1.0 - pods[m_i][j] * kernel
            since[plan] = 0
        since[:] += 1
        age[:] += 1
        return _steer(cfg, pose, targets.reshape(-1, 3))

    act.belief = belief  # type: ignore[attr-defined]
    act.vessel_belief = vessel  # type: ignore[attr-defined]
    return act


#: the R2 sequence's step (1/φ, 1/φ²) with φ the plastic number, the real root of x³ = x + 1
_PLASTIC = 1.324717957244746
_R2 = np.array([1.0 / _PLASTIC, 1.0 / _PLASTIC ** 2])


def _overlap_kernel(width: float, cell: float) -> np.ndarray:
    """The share of each cell (offsets −D … D from the centre cell) inside an interval of ``width`` centred on the
    centre cell's centre."""
    reach = int(np.ceil(width / (2.0 * cell) + 0.5))
    d = np.arange(-reach, reach + 1) * cell
    overlap = np.minimum(d + cell / 2.0, width / 2.0) - np.maximum(d - cell / 2.0, -width / 2.0)
    return np.clip(overlap, 0.0, cell) / cell


def _separable_sum(grid: np.ndarray, kx: np.ndarray, ky: np.ndarray) -> np.ndarray:
    """Σ over offsets of grid[i + a, j + b] · kx[a] · ky[b] (zero outside the grid): what a footprint of the
    kernels' shape centred on every cell covers."""
    from scipy.ndimage import correlate1d

    out = correlate1d(grid, kx, axis=0, mode="constant", cval=0.0)
    return correlate1d(out, ky, axis=1, mode="constant", cval=0.0)


# ====================================================================== oracle
def oracle_policy(venv: Any) -> Policy:
    """Flies the UAVs to the true object positions (from ``obs["state"]``) at a good detection altitude.

    :param venv: the maritime VecEnv; its observations must be the Dict with ``"state"``.
    """
    cfg = vec_env_config(venv)
    n_u, n_o = cfg.n_uavs, cfg.n_objects
    if venv.num_envs % n_u:
        raise ValueError(f"num_envs={venv.num_envs} is not a multiple of n_uavs={n_u}: not a maritime VecEnv")
    n_copies = venv.num_envs // n_u
    classes = np.array([0] * cfg.n_persons + [1] * cfg.n_ships)
    z_class = np.array([oracle_altitude(cfg, 0) if cfg.n_persons else cfg.min_altitude, oracle_altitude(cfg, 1)])
    a = cfg.area_size

    def act(obs: Any) -> np.ndarray:
        _, pose, state = _decode(cfg, obs)
        if state is None:
            raise ValueError("oracle_policy needs the Dict observation with the global 'state' (true positions)")
        targets = np.empty((venv.num_envs, 3))
        for copy in range(n_copies):
            rows = slice(copy * n_u, (copy + 1) * n_u)
            objects = state[copy * n_u, 3 * n_u:3 * n_u + 6 * n_o].reshape(n_o, 6)
            xy = (objects[:, :2] + 1.0) * a / 2.0
            unconfirmed = np.flatnonzero(objects[:, 4] < 0.5)
            # columns: every object once (strong bonus, so each gets a UAV), then extra copies of unconfirmed ones
            pool = unconfirmed if unconfirmed.size else np.arange(n_o)
            extra = np.resize(pool, max(n_u - n_o, 0))
            columns = np.concatenate([np.arange(n_o), extra]).astype(np.int64)
            cost = _transit_cost(cfg, pose[rows, :2], xy[columns])
            bonus = np.where(np.arange(len(columns)) < n_o, -1e6, 0.0)
            bonus[:n_o] -= np.where(objects[:, 4] < 0.5, 1e6, 0.0)  # unconfirmed objects first
            r, c = linear_sum_assignment(cost + bonus[None, :])
            chosen = np.empty(n_u, dtype=np.int64)
            chosen[r] = columns[c]
            targets[rows, :2] = xy[chosen]
            targets[rows, 2] = z_class[classes[chosen]]
        return _steer(cfg, pose, targets)

    act.altitudes = {"person": float(z_class[0]), "ship": float(z_class[1])}  # type: ignore[attr-defined]
    return act
