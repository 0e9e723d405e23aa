"""The team's belief map: where a person in the water may be (probability of containment, POC), for every env.

A grid of ``cells × cells`` over the search area, one per env of a batch, vectorized over envs × UAVs.

- **Prior** (at reset): the persons start uniformly within ``person_spread`` of the datum (IAMSAR's datum and
  probable error; the simulator's own initial draw), so the prior is uniform over the cells whose centre lies within
  that radius of the datum, and sums to 1.
- **Drift** (every step): the map moves with the drift a planner could know: the mean leeway of a person for the wind
  the sea state implies, plus the Stokes drift of the observed waves, both along the observed wind direction
  (:func:`known_drift_velocity`). The episode's hidden draws (each person's leeway offsets and crosswind side, the
  random walk) never enter: the map would leak the truth into every planner that reads it. The grid lives in the frame
  that moves with that drift (``offset``, metres), so the drift is an exact shift, with no interpolation. What a
  planner knows of the spread about that drift (the published leeway σ, the unknown crosswind side, the eddy
  diffusivity) widens the map by a Gaussian blur (:meth:`BeliefMap.advect`).
- **Search** (every step): Bayes' rule with each UAV's probability of detection (POD) over its camera footprint. A
  cell looked at without a detection keeps the share ``1 − POD · overlap`` of its probability (``overlap`` the share
  of the cell inside the footprint), so the map's unnormalized mass is the probability that the person has not been
  found yet, and ``1 − mass`` the team's cumulative probability of success (POS). A person detection with confidence
  c raises its cell by the likelihood ratio c / (1 − c) (capped), without counting as a success.
- **POD** comes from a :class:`PODProvider`: by default :class:`SensorPOD`, the analytic detector's chance to *confirm*
  a person in view at the UAV's altitude in the observed weather (pixels on target, contrast through fog and rain,
  sea state; :mod:`maritime_env.detection`). Anything with the same call signature can replace it (a learned ambiguity
  map's 1 − M̂, for instance), so that this package never imports a learner.

The map is a planner's state, not the simulator's truth: the simulator never reads it.

**The vessel** (``map_objects="all"``, the default) has a map of its own, ``BeliefMap(..., object_class=1)``: the
vessel in distress starts at the datum itself (the datum is its last known position), so its prior is the datum's
cell; it drifts with a vessel's leeway (3 % of the wind against a person's 0.96 %) and the Stokes drift its hull
feels, and spreads with a vessel's leeway σ; its POD is :class:`SensorPOD` of the vessel (never hidden by troughs).
:func:`map_weights` pools the two by count: POS = w_person · POS_person + w_vessel · POS_vessel, the expected share
of the objects found. The observation keeps them apart (a channel each, read on the persons' cells, each scaled to
its own peak). Further ships (``n_ships > 1``) start anywhere in the area and are in no map; their detections raise
the vessel's map where it holds mass.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from maritime_env import camera, detection, ocean
from maritime_env import weather as atmosphere
from maritime_env.config import MaritimeSearchConfig, default_map_cells

__all__ = ["BeliefMap", "PODProvider", "SensorPOD", "default_cells", "drift_spread_rate", "known_drift_velocity",
           "map_weights", "pooled_found", "shift_cells", "shift_onto",
           "vessel_map"]

_PHASES = (np.arange(8) + 0.5) * (2.0 * math.pi / 8)
#: cap of a detection's likelihood ratio (a confidence of 0.99 and above counts as 0.99)
MAX_LIKELIHOOD_RATIO = 99.0


class PODProvider(Protocol):
    """Per-frame probability (N,) in [0, 1] that a person inside a UAV's footprint is detected and confirmed, for N
    looks: ``altitude`` (N,) metres, ``weather`` (N, 4) in the simulator's order (fog, rain, wave_length,
    wave_amplitude), ``sun_elevation`` (N,) degrees."""

    def __call__(self, altitude: np.ndarray, weather: np.ndarray, sun_elevation: np.ndarray) -> np.ndarray: ...


class SensorPOD:
    """The analytic detector's probability of confirming a person (``object_class`` 0; the vessel: 1) in the
    footprint, per frame, from what a UAV knows: its altitude and the observed weather. Steps 2-7 of
    :mod:`maritime_env.detection`, averaged over what a planner cannot know: a person's wave phase (8 phases; troughs
    hide it, never the vessel) and the object's place in the footprint (the root-mean-square slant range).
    P = P_detect(N_eff) · (1 − P_confused) · P(confidence ≥ confirm_threshold), the last a normal tail of the
    confidence's log-odds noise."""

    def __init__(self, config: MaritimeSearchConfig, object_class: int = 0) -> None:
        _check_class(object_class)
        self.config = config
        self.object_class = int(object_class)
        self._footprint_per_metre = tuple(float(v) for v in camera.footprint_size(
            1.0, config.camera_fov_deg, config.image_size, tangent="numpy"))

    def __call__(self, altitude: np.ndarray, weather: np.ndarray, sun_elevation: np.ndarray) -> np.ndarray:
        cfg = self.config
        z = np.maximum(np.asarray(altitude, dtype=np.float64), 1e-3)
        w = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
        fog, rain, wave_amplitude = w[:, 0], w[:, 1], w[:, 3]
        gsd = camera.ground_sampling_distance(z, cfg.camera_fov_deg, cfg.image_size[0], tangent="numpy")[:, None]
        height = ocean.wave_height_m(wave_amplitude)[:, None]
        # a person's wave phase is unknown: average over it (uniform phases); the trough hides strength · max(0, −sin φ)
        person = self.object_class == 0
        strength = np.clip(height - ocean.PERSON_HEAD_HEIGHT_M, 0.0, 0.9) if person else np.zeros_like(height)
        visible = 1.0 - strength * np.maximum(0.0, -np.sin(_PHASES))[None, :]
        # the person anywhere in the footprint: the root-mean-square slant range, z √(1 + (W² + H²) / (12 z²))
        w_per_z, h_per_z = self._footprint_per_metre
        slant = z[:, None] * math.sqrt(1.0 + (w_per_z ** 2 + h_per_z ** 2) / 12.0)
        size = cfg.person_size if person else cfg.ship_size
        critical = math.sqrt(size[0] * size[1])
        sea = ocean.person_sea_factor(height) if person else ocean.ship_sea_factor(height)
        n_eff = detection.effective_pixels(critical, visible, gsd, slant, atmosphere.total_extinction(fog, rain)[:, None],
                                           detection.INHERENT_CONTRAST[self.object_class], sea,
                                           atmosphere.rain_image_factor(rain)[:, None], cfg.contrast_threshold)
        p_detect = detection.ttp_probability(n_eff / cfg.detection_n50)
        p_confused = cfg.confusion_scale * (1.0 - detection.ttp_probability(n_eff / cfg.recognition_n50))
        p_detect = p_detect * (1.0 - p_confused)  # a confused detection reports the wrong class: not a confirmation
        c_max = float(cfg.max_confidence[self.object_class])
        if cfg.confirm_threshold >= c_max:
            return np.zeros_like(z)
        needed = math.log(cfg.confirm_threshold / (c_max - cfg.confirm_threshold))  # logit the confidence must reach
        mean = cfg.confidence_slope * np.log(np.maximum(n_eff, 1e-9) / cfg.confidence_n50)
        spread = max(cfg.confidence_noise, 1e-6)
        p_confident = 0.5 * (1.0 + _erf((mean - needed) / (spread * math.sqrt(2.0))))
        return np.clip((p_detect * p_confident).mean(axis=1), 0.0, 1.0)


def _erf(x: np.ndarray) -> np.ndarray:
    from scipy.special import erf

    return erf(x)


def known_drift_velocity(config: MaritimeSearchConfig, weather: np.ndarray, wind_direction: np.ndarray,
                         object_class: int = 0) -> np.ndarray:
    """The drift (B, 2) [m/s] of a person (``object_class`` 0; the vessel: 1) that a planner can know from the
    observed weather: the class's mean downwind leeway for the wind the sea state implies (no per-object offset, the
    crosswind side unknown: its mean is 0), plus the surface Stokes drift of the dominant wave (the share a vessel's
    hull feels, :func:`maritime_env.ocean.stokes_depth_factor`), along the wind direction (B, 2)."""
    _check_class(object_class)
    w = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
    wind = ocean.wind_speed_from_waves(w[:, 3])
    stokes = ocean.stokes_drift_speed(w[:, 2], w[:, 3])
    if object_class:
        stokes = stokes * ocean.stokes_depth_factor(w[:, 2], np.array([object_class]))[:, 0]
    downwind = ocean.LEEWAY[object_class, 0] * wind + stokes
    return downwind[:, None] * np.asarray(wind_direction, dtype=np.float64).reshape(-1, 2)


def drift_spread_rate(config: MaritimeSearchConfig, weather: np.ndarray, object_class: int = 0) -> np.ndarray:
    """The variance (B,) [m²/s²] per axis of a person's (``object_class`` 0; the vessel's: 1) drift velocity about
    :func:`known_drift_velocity`, from the published leeway spread (:data:`maritime_env.ocean.LEEWAY`): the downwind
    σ, and across the wind the crosswind leeway of an unknown side plus its σ, averaged over the two axes (the map
    blurs isotropically)."""
    _check_class(object_class)
    w = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
    wind = ocean.wind_speed_from_waves(w[:, 3])
    _, down_sigma, cross, cross_sigma = ocean.LEEWAY[object_class]
    return 0.5 * (down_sigma ** 2 + (cross * wind) ** 2 + cross_sigma ** 2)


def default_cells(config: MaritimeSearchConfig) -> int:
    """Cells per side: the area divided into squares no wider than the camera footprint at the middle of the start
    altitude band (the altitudes a search flies at), so one look covers about one cell."""
    return default_map_cells(config)


def _check_class(object_class: object) -> None:
    if isinstance(object_class, bool) or object_class not in (0, 1):
        raise ValueError(f"object_class={object_class!r}: allowed 0 (person) or 1 (vessel)")


def map_weights(config: MaritimeSearchConfig) -> tuple[float, float]:
    """(w_person, w_vessel): the weights that pool the person map and the vessel's into the team's map, each class's
    share of the objects the maps model (``n_persons`` persons and, with ``map_objects="all"`` and a ship, one
    vessel); w_vessel is 0 when no map models the vessel."""
    vessel = 1 if config.map_objects == "all" and config.n_ships > 0 else 0
    total = config.n_persons + vessel
    if total == 0:
        return 1.0, 0.0
    return config.n_persons / total, vessel / total


def pooled_found(person: BeliefMap, vessel: BeliefMap | None, config: MaritimeSearchConfig) -> np.ndarray:
    """(B,) the probability of success of the persons' map pooled with the vessel's by :func:`map_weights` (the
    expected share of the objects found); the persons' alone without a vessel's map."""
    if vessel is None:
        return person.found
    w_person, w_vessel = map_weights(config)
    return w_person * person.found + w_vessel * vessel.found


def vessel_map(config: MaritimeSearchConfig, n_envs: int, cells: int | None = None) -> BeliefMap | None:
    """The vessel's map for ``n_envs`` envs (``object_class=1``, no coverage), or None when
    :func:`map_weights` gives it no weight."""
    return BeliefMap(config, n_envs, cells=cells, object_class=1) if map_weights(config)[1] > 0 else None


def shift_onto(grid: np.ndarray, shift: np.ndarray, cell: float) -> np.ndarray:
    """``grid`` (g, g) of a map whose frame lies ``shift`` (2,) metres from another's, resampled onto that other
    map's cells (nearest whole cell; what leaves the grid is dropped)."""
    cells = np.rint(np.asarray(shift, dtype=np.float64).reshape(1, 2) / cell).astype(np.int64)
    return shift_cells(np.asarray(grid)[None], cells)[0]


def shift_cells(grids: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(B, g, g) grids moved by whole cells, ``shift`` (B, 2) ints: ``out[b, i + dx, j + dy] = grids[b, i, j]``, 0
    where nothing lands (:func:`shift_onto` for a batch)."""
    g = grids.shape[1]
    if not shift.any():
        return grids.copy()
    i = np.arange(g)[None, :] - shift[:, :1]  # (B, g): the source row of each row
    j = np.arange(g)[None, :] - shift[:, 1:]
    ok_i, ok_j = (i >= 0) & (i < g), (j >= 0) & (j < g)
    rows = np.take_along_axis(grids, np.clip(i, 0, g - 1)[:, :, None], axis=1)
    out = np.take_along_axis(rows, np.clip(j, 0, g - 1)[:, None, :], axis=2)
    return out * (ok_i[:, :, None] & ok_j[:, None, :])


class BeliefMap:
    """POC grids of ``n_envs`` envs (module docstring).

    :param config: the simulator config (area, camera, objects, drift)
    :param n_envs: envs in the batch
    :param cells: cells per side (the cell size is ``area_size / cells``); None: :func:`default_cells`
    :param pod: the :class:`PODProvider`; None: :class:`SensorPOD` of ``config``
    :param coverage: also keep each UAV's and the team's coverage: per cell, the probability that the looks so far
        would have detected a person there, ``1 − Π(1 − POD · overlap)`` over the UAV's (the team's) looks, in the
        map's drifting frame (:attr:`own_coverage`, :attr:`team_coverage`)

    :param blocks: with ``coverage``, also keep the coverage pooled over ``blocks × blocks`` blocks of cells
        (:attr:`own_block_coverage`, :attr:`team_block_coverage`), updated with each look instead of summed over the
        whole map every step; ``cells`` must be a multiple of it. 0: not kept
    :param object_class: what the map is of: 0 a person (the prior uniform within ``person_spread`` of the datum,
        a person's leeway, trough hiding), 1 the vessel in distress (it starts at the datum itself: the prior is the
        datum's cell; a vessel's leeway and the Stokes drift its hull feels; never hidden by troughs). The POD
        default, the drift, the spread and the detections read (of that class) follow it
    """

    def __init__(self, config: MaritimeSearchConfig, n_envs: int, cells: int | None = None,
                 pod: PODProvider | None = None, coverage: bool = False, blocks: int = 0,
                 object_class: int = 0) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r}: allowed an integer >= 1")
        _check_class(object_class)
        self.object_class = int(object_class)
        cells = default_cells(config) if cells is None else cells
        if isinstance(cells, bool) or not isinstance(cells, (int, np.integer)) or not 1 <= cells <= 1024:
            raise ValueError(f"cells={cells!r}: allowed an integer in [1, 1024] (cells per side of the map)")
        self.config = config
        self.n_envs, self.cells = int(n_envs), int(cells)
        self.cell_size = config.area_size / self.cells
        self._pod_provider: PODProvider = SensorPOD(config, self.object_class) if pod is None else pod
        g = self.cells
        # one trash row and column (index g) take the updates of footprint cells outside the map
        self._mass = np.zeros((self.n_envs, g + 1, g + 1), dtype=np.float64)
        # the detections' evidence per cell, apart from the mass: a detection never counts as probability found
        self._evidence = np.ones((self.n_envs, g, g), dtype=np.float64)
        self.offset = np.zeros((self.n_envs, 2))
        self.found = np.zeros(self.n_envs)  # probability of success so far (1 − mass), before detections
        self._age = np.zeros(self.n_envs)  # seconds since the episode's reset
        self._velocity = np.zeros((self.n_envs, 2))  # the known drift and spread, cached per weather and wind
        self._spread = np.zeros(self.n_envs)
        self._support = np.zeros((self.n_envs, 4), dtype=np.int64)  # cells that may hold mass: x0, x1, y0, y1
        # coverage as the probability of having missed a person in the cell: (U, B, g+1, g+1) per UAV, (B, g+1, g+1);
        # the trash row and column hold 0 (outside the map counts as covered: there is nothing to find)
        self.coverage = bool(coverage)
        self._own_miss = np.ones((config.n_uavs if coverage else 0, self.n_envs, g + 1, g + 1))
        self._team_miss = np.ones((self.n_envs if coverage else 0, g + 1, g + 1))
        for miss in (self._own_miss, self._team_miss):
            miss[..., g, :] = 0.0
            miss[..., :, g] = 0.0
        if isinstance(blocks, bool) or not isinstance(blocks, (int, np.integer)) or blocks < 0 \
                or (blocks and (not coverage or g % blocks)):
            raise ValueError(f"blocks={blocks!r}: allowed 0, or with coverage=True a divisor of cells={g}")
        self.blocks = int(blocks)
        n_blocks = self.blocks ** 2 + 1  # per env: the blocks, then one for the trash cells
        self._block_size = g // self.blocks if self.blocks else 0
        # summed miss probability per block (the trash block unused): (U, B·(G²+1)) and (B·(G²+1),)
        self._own_block_miss = np.zeros((config.n_uavs if self.blocks else 0, self.n_envs * n_blocks))
        self._team_block_miss = np.zeros(self.n_envs * n_blocks if self.blocks else 0)
        self._own_block_miss[:] = self._block_size ** 2
        self._team_block_miss[:] = self._block_size ** 2
        self._drift_weather = np.full((self.n_envs, 4), np.nan)
        self._drift_wind = np.full((self.n_envs, 2), np.nan)
        self._pending = np.zeros(self.n_envs)  # variance [m²] of the spread not yet applied as a blur
        width = camera.footprint_size(config.max_altitude, config.camera_fov_deg, config.image_size, tangent="numpy")
        self._window = math.ceil(float(width.max()) / self.cell_size) + 1  # cells a footprint can touch per axis
        self._steps = np.arange(self._window)
        # the POD tables (see _pod): one row per env over a 1 m altitude grid, and the weather and sun they are for
        n_grid = max(2, math.ceil(config.max_altitude - config.min_altitude) + 1)
        self._pod_grid = np.linspace(config.min_altitude, config.max_altitude, n_grid)
        self._pod_step = float(self._pod_grid[1] - self._pod_grid[0])
        self._table = np.zeros((self.n_envs, n_grid))
        self._table_weather = np.full((self.n_envs, 4), np.nan)
        self._table_sun = np.full(self.n_envs, np.nan)
        self._last_weather = np.full((self.n_envs, 4), np.nan)
        self._last_sun = np.full(self.n_envs, np.nan)
        # the footprint's (half width, half height) per metre of altitude (camera.footprint_size / 2 / z)
        self._half_per_metre = 0.5 * camera.footprint_size(1.0, config.camera_fov_deg, config.image_size,
                                                           tangent="numpy")
        centres = (np.arange(g) + 0.5) * self.cell_size
        self._centres = centres

    @property
    def pod(self) -> PODProvider:
        """The :class:`PODProvider` in use. Assigning another one (a wrapper or the run builder may) drops the POD
        tables built from the old one."""
        return self._pod_provider

    @pod.setter
    def pod(self, provider: PODProvider) -> None:
        if not callable(provider):
            raise ValueError(f"pod={provider!r}: allowed a PODProvider, a callable (altitude, weather, sun_elevation)")
        self._pod_provider = provider
        self._table_weather[:] = np.nan
        self._table_sun[:] = np.nan

    # ---------------------------------------------------------------- views
    @property
    def mass(self) -> np.ndarray:
        """(B, cells, cells) probability that the person is in each cell and has not been found yet (x index first)."""
        return self._mass[:, :-1, :-1]

    @property
    def poc(self) -> np.ndarray:
        """(B, cells, cells) probability of containment given the search so far and the detections: ``mass`` times
        the detections' evidence, normalized per env."""
        mass = self.mass * self._evidence
        total = mass.sum(axis=(1, 2), keepdims=True)
        return np.divide(mass, total, out=np.zeros_like(mass), where=total > 0)

    @property
    def own_coverage(self) -> np.ndarray:
        """(U, B, cells, cells) each UAV's coverage of each cell (``coverage=True``)."""
        return 1.0 - self._own_miss[:, :, :-1, :-1]

    @property
    def own_block_coverage(self) -> np.ndarray:
        """(U, B, G, G) each UAV's mean coverage per block of cells (``blocks`` = G)."""
        n = self.blocks
        return 1.0 - self._own_block_miss.reshape(-1, self.n_envs, n * n + 1)[..., :-1].reshape(
            -1, self.n_envs, n, n) / self._block_size ** 2

    @property
    def team_block_coverage(self) -> np.ndarray:
        """(B, G, G) the team's mean coverage per block of cells (``blocks`` = G)."""
        n = self.blocks
        return 1.0 - self._team_block_miss.reshape(self.n_envs, n * n + 1)[:, :-1].reshape(
            self.n_envs, n, n) / self._block_size ** 2

    @property
    def team_coverage(self) -> np.ndarray:
        """(B, cells, cells) the team's coverage of each cell (``coverage=True``)."""
        return 1.0 - self._team_miss[:, :-1, :-1]

    def to_map(self, ground_xy: np.ndarray, env_index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Ground positions (..., 2) [m] in the map's frame (which moves with the known drift)."""
        return np.asarray(ground_xy, dtype=np.float64) - self.offset[env_index]

    # ---------------------------------------------------------------- dynamics
    def reset(self, env_indices: np.ndarray | list[int], datum: np.ndarray) -> None:
        """New episodes in ``env_indices``: the prior around ``datum`` (n, 2) [m], no drift yet, nothing found."""
        idx = np.asarray(env_indices, dtype=np.int64).reshape(-1)
        if datum is None:
            raise ValueError("BeliefMap.reset needs the datum (n, 2) metres: the prior is built around it")
        datum = np.asarray(datum, dtype=np.float64).reshape(-1, 2)
        if len(datum) != len(idx) or not np.isfinite(datum).all():
            raise ValueError(f"datum must be {len(idx)} finite (x, y) pairs of metres, got {datum.tolist()!r}")
        c = self._centres
        spread = self.config.person_spread if self.object_class == 0 else 0.0
        radius = max(spread, 0.5 * self.cell_size)  # at least the datum's own cell
        d2 = (c[None, :, None] - datum[:, None, None, 0]) ** 2 + (c[None, None, :] - datum[:, None, None, 1]) ** 2
        prior = (d2 <= radius * radius).astype(np.float64)
        empty = prior.sum(axis=(1, 2)) == 0
        if empty.any():  # the disc misses every centre: the datum's cell
            cell = np.clip((datum[empty] // self.cell_size).astype(np.int64), 0, self.cells - 1)
            prior[np.flatnonzero(empty), cell[:, 0], cell[:, 1]] = 1.0
        self._mass[idx] = 0.0
        self._mass[idx, :-1, :-1] = prior / prior.sum(axis=(1, 2), keepdims=True)
        along_x, along_y = prior.any(axis=2), prior.any(axis=1)  # the prior's box of cells, (x0, x1, y0, y1)
        g = self.cells
        self._support[idx] = np.stack([np.argmax(along_x, axis=1), g - 1 - np.argmax(along_x[:, ::-1], axis=1),
                                       np.argmax(along_y, axis=1), g - 1 - np.argmax(along_y[:, ::-1], axis=1)], axis=1)
        self._evidence[idx] = 1.0
        # a new episode's first looks ask the provider (the table is for weather that stays): the map of an episode
        # then depends on nothing before its reset
        self._last_weather[idx] = np.nan
        self._last_sun[idx] = np.nan
        self._table_weather[idx] = np.nan
        self._table_sun[idx] = np.nan
        if self.coverage:
            g = self.cells
            self._own_miss[:, idx, :g, :g] = 1.0
            self._team_miss[idx, :g, :g] = 1.0
        if self.blocks:
            n_blocks = self.blocks ** 2 + 1
            at = (idx[:, None] * n_blocks + np.arange(n_blocks)).reshape(-1)
            self._own_block_miss[:, at] = self._block_size ** 2
            self._team_block_miss[at] = self._block_size ** 2
        self.offset[idx] = 0.0
        self.found[idx] = 0.0
        self._age[idx] = 0.0
        self._pending[idx] = 0.0

    def advect(self, weather: np.ndarray, wind_direction: np.ndarray, env_indices: np.ndarray | None = None) -> None:
        """One step of the known drift (:func:`known_drift_velocity`) for every env (or the envs ``env_indices``;
        ``weather`` (B, 4) and ``wind_direction`` (B, 2) are always the whole batch's), and of the spread a planner
        knows but cannot resolve (:func:`drift_spread_rate`): each person's own leeway deviates from the mean by a
        constant velocity of the published spread, so the map's variance grows as σ_v² t², plus the eddy diffusion
        2 K t. The spread is applied as a Gaussian blur (mass-conserving, reflecting at the area's edges) each time
        an env's accumulated variance reaches a quarter cell squared."""
        dt = self.config.step_duration_s
        rows = np.arange(self.n_envs) if env_indices is None else np.asarray(env_indices, dtype=np.int64).reshape(-1)
        weather = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
        wind_direction = np.asarray(wind_direction, dtype=np.float64).reshape(-1, 2)
        if env_indices is not None:
            weather, wind_direction = weather[rows], wind_direction[rows]
        stale = np.flatnonzero(~(np.all(weather == self._drift_weather[rows], axis=1)
                                 & np.all(wind_direction == self._drift_wind[rows], axis=1)))
        if stale.size:  # the drift changes only with the weather and the wind
            envs = rows[stale]
            self._velocity[envs] = known_drift_velocity(self.config, weather[stale], wind_direction[stale],
                                                        self.object_class)
            self._spread[envs] = drift_spread_rate(self.config, weather[stale], self.object_class)
            self._drift_weather[envs] = weather[stale]
            self._drift_wind[envs] = wind_direction[stale]
        if env_indices is None:
            self.offset += self._velocity * dt
            self._age += dt
            age = self._age
            self._pending += self._spread * (age ** 2 - (age - dt) ** 2) + 2.0 * self.config.drift_diffusivity * dt
            pending = self._pending
        else:
            self.offset[rows] += self._velocity[rows] * dt
            self._age[rows] += dt
            age = self._age[rows]
            self._pending[rows] += (self._spread[rows] * (age ** 2 - (age - dt) ** 2)
                                    + 2.0 * self.config.drift_diffusivity * dt)
            pending = self._pending[rows]
        quantum = (0.5 * self.cell_size) ** 2
        due_at = np.flatnonzero(pending >= quantum)
        if due_at.size:
            from scipy.ndimage import gaussian_filter

            g = self.cells
            due = rows[due_at]
            steps = np.floor(pending[due_at] / quantum)
            for n in np.unique(steps):  # the envs that owe the same blur, at once
                envs = due[steps == n]
                sigma = math.sqrt(n * quantum) / self.cell_size
                self._mass[envs, :g, :g] = gaussian_filter(self._mass[envs, :g, :g], sigma=(0.0, sigma, sigma),
                                                           mode="reflect", truncate=3.0)
                reach = int(3.0 * sigma + 0.5)  # scipy's kernel radius at truncate=3
                self._support[envs, 0::2] = np.maximum(self._support[envs, 0::2] - reach, 0)
                self._support[envs, 1::2] = np.minimum(self._support[envs, 1::2] + reach, g - 1)
                self._evidence[envs] = 1.0 + gaussian_filter(self._evidence[envs] - 1.0, sigma=(0.0, sigma, sigma),
                                                             mode="reflect", truncate=3.0)
                self._pending[envs] -= n * quantum

    def update(self, uav_positions: np.ndarray, weather: np.ndarray, sun_elevation: np.ndarray,
               detections: np.ndarray | None = None, env_indices: np.ndarray | None = None) -> np.ndarray:
        """Bayes' rule for one step of looks: ``uav_positions`` (B, U, 3), ``weather`` (B, 4) (simulator order),
        ``sun_elevation`` (B,), ``detections`` (B, U, k, 7) rows ``class_id, confidence, u, v, w, h, object_id``
        (the object id is never read) in the detector's pixels. With ``env_indices`` (n,) only those envs look (the
        arrays are still the whole batch's). Returns the probability of success gained (B,), or (n,) for a subset.

        The vessel's map (``object_class`` 1) holds its mass in a few cells: a look of the whole batch visits only
        the envs where some footprint meets the cells that hold mass (the others would remove nothing)."""
        if self.object_class == 1 and env_indices is None and not self.coverage:
            pos = np.asarray(uav_positions, dtype=np.float64)
            if pos.shape[0] != self.n_envs or pos.ndim != 3:
                raise ValueError(f"uav_positions has shape {pos.shape}: allowed ({self.n_envs}, n_uavs, 3)")
            near = self._near(pos)
            if near.size < self.n_envs:
                gained = np.zeros(self.n_envs)
                if near.size:
                    gained[near] = self._update(pos, weather, sun_elevation, None, near)
                far = np.setdiff1d(np.arange(self.n_envs), near, assume_unique=True)
                # the far envs' POD bookkeeping (weather and sun seen, tables built) as if they had looked, so that
                # a later look reads the POD the whole-batch path would
                w = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
                sun = np.asarray(sun_elevation, dtype=np.float64).reshape(-1)
                self._pod(pos[far, :, 2], w[far], sun[far], far, False)
                if detections is not None:
                    self._raise_detections(pos, np.asarray(detections), np.arange(self.n_envs))
                return gained
        return self._update(uav_positions, weather, sun_elevation, detections, env_indices)

    def _near(self, pos: np.ndarray) -> np.ndarray:
        """Envs (n,) where some UAV's footprint meets the box of cells that may hold mass (``_support``: the prior's
        cells, widened by every blur's reach; looks only remove mass)."""
        c = self.cell_size
        low, high = self._support[:, None, 0::2] * c, (self._support[:, None, 1::2] + 1) * c  # (B, 1, 2) metres
        half = pos[..., 2:3] * self._half_per_metre  # (B, U, 2)
        centre = pos[..., :2] - self.offset[:, None, :]
        meets = np.all((centre + half > low) & (centre - half < high), axis=-1)  # (B, U)
        return np.flatnonzero(meets.any(axis=1))

    def _update(self, uav_positions: np.ndarray, weather: np.ndarray, sun_elevation: np.ndarray,
                detections: np.ndarray | None, env_indices: np.ndarray | None) -> np.ndarray:
        pos = np.asarray(uav_positions, dtype=np.float64)
        n_all, n_u = pos.shape[:2]
        if n_all != self.n_envs:
            raise ValueError(f"uav_positions holds {n_all} envs, the map {self.n_envs}")
        weather = np.asarray(weather, dtype=np.float64).reshape(-1, 4)
        sun = np.asarray(sun_elevation, dtype=np.float64).reshape(-1)
        if env_indices is None:
            rows = np.arange(n_all)
        else:
            rows = np.asarray(env_indices, dtype=np.int64).reshape(-1)
            pos, weather, sun = pos[rows], weather[rows], sun[rows]
            if detections is not None:
                detections = np.asarray(detections)[rows]
        n_b = rows.size
        z = pos[..., 2]
        pod = self._pod(z, weather, sun, rows, env_indices is None)
        half = z[..., None] * self._half_per_metre  # (B, U, 2): the footprint's half width and half height
        centre = pos[..., :2] - self.offset[rows, None, :]
        low, high = centre - half, centre + half  # (B, U, 2) footprint in the map frame
        c, g = self.cell_size, self.cells
        # cells a footprint of this step can touch per axis: from the highest UAV now (at most self._window)
        k = min(self._window, math.ceil(2.0 * float(half.max()) / c) + 1) if n_b else 1
        first = np.floor(low * (1.0 / c)).astype(np.int64)  # (B, U, 2)
        index = first[..., None] + self._steps[:k]  # (B, U, 2, k)
        edges = index * c
        overlap = np.minimum(high[..., None], edges + c)
        overlap -= np.maximum(low[..., None], edges)
        np.clip(overlap, 0.0, c, out=overlap)
        outside = (index < 0) | (index >= g)
        overlap[outside] = 0.0
        index[outside] = g  # the trash row / column
        overlap *= 1.0 / c
        side = g + 1
        flat_x = (rows[:, None, None] * side + index[:, :, 0]) * side  # (B, U, k)
        flat = flat_x[..., :, None] + index[:, :, 1][..., None, :]  # (B, U, k, k) into the flattened mass
        q = pod[..., None, None] * overlap[:, :, 0][..., :, None] * overlap[:, :, 1][..., None, :]  # (B, U, k, k)
        mass = self._mass.reshape(-1)
        flat = np.ascontiguousarray(flat.transpose(1, 0, 2, 3).reshape(n_u, n_b, -1))  # (U, B, k²)
        q = np.ascontiguousarray(q.transpose(1, 0, 2, 3).reshape(n_u, n_b, -1))
        gained = np.zeros(n_b)
        if self.coverage and n_u != self._own_miss.shape[0]:
            raise ValueError(f"uav_positions holds {n_u} UAVs, the map's coverage {self._own_miss.shape[0]}")
        team = self._team_miss.reshape(-1)
        if self.blocks:  # each window cell's block, (U, B, k²), the trash cells in the env's last block
            n_blocks, f = self.blocks ** 2 + 1, self._block_size
            bx, by = index[:, :, 0] // f, index[:, :, 1] // f  # (B, U, k); the trash index g gives blocks
            local = (bx[..., :, None] * self.blocks + by[..., None, :])
            local[(bx == self.blocks)[..., :, None] | (by == self.blocks)[..., None, :]] = n_blocks - 1
            block = local + (rows * n_blocks)[:, None, None, None]
            block = np.ascontiguousarray(block.transpose(1, 0, 2, 3).reshape(n_u, n_b, -1))
            n_all_blocks = self.n_envs * n_blocks
        for u in range(n_u):  # one UAV's window holds distinct cells (the trash cells have q = 0): safe fancy indexing
            cells = flat[u]
            values = mass[cells]
            removed = values * q[u]
            mass[cells] = values - removed
            # a sequential sum: the window's width follows the highest UAV of the batch, and zeros added in order
            # change nothing, so an env's gain does not depend on the other envs (a pairwise sum would regroup)
            gained += np.cumsum(removed, axis=1)[:, -1] if removed.shape[1] else 0.0
            if self.coverage:
                own = self._own_miss[u].reshape(-1)
                seen = own[cells]
                lost = seen * q[u]
                own[cells] = seen - lost
                seen_team = team[cells]
                lost_team = seen_team * q[u]
                team[cells] = seen_team - lost_team
                if self.blocks:
                    self._own_block_miss[u] -= np.bincount(block[u].reshape(-1), lost.reshape(-1), n_all_blocks)
                    self._team_block_miss -= np.bincount(block[u].reshape(-1), lost_team.reshape(-1), n_all_blocks)
        self.found[rows] = np.clip(self.found[rows] + gained, 0.0, 1.0)
        if detections is not None:  # evidence for a cell, after the search's accounting: a detection is no success
            self._raise_detections(pos, np.asarray(detections), rows)
        return gained

    def _pod(self, z: np.ndarray, weather: np.ndarray, sun: np.ndarray, rows: np.ndarray, whole: bool) -> np.ndarray:
        """POD (B, U) of every look. The provider is a function of (altitude, weather, sun): an env whose weather and
        sun did not change since the previous step reads its POD from a table over a 1 m altitude grid (linear
        interpolation), built once per weather; an env whose weather changes every step (``weather_change_std``)
        asks the provider for each look."""
        n_u = z.shape[1]
        steady = np.all(weather == self._last_weather[rows], axis=1) & (sun == self._last_sun[rows])
        self._last_weather[rows] = weather
        self._last_sun[rows] = sun
        valid = np.all(weather == self._table_weather[rows], axis=1) & (sun == self._table_sun[rows])
        grid = self._pod_grid
        build = np.flatnonzero(steady & ~valid)
        if build.size:
            table = self.pod(np.tile(grid, build.size), np.repeat(weather[build], grid.size, axis=0),
                             np.repeat(sun[build], grid.size))
            envs = rows[build]
            self._table[envs] = np.clip(np.asarray(table, dtype=np.float64).reshape(build.size, grid.size), 0.0, 1.0)
            self._table_weather[envs] = weather[build]
            self._table_sun[envs] = sun[build]
            valid[build] = True
        position = np.clip((z - grid[0]) / self._pod_step, 0.0, grid.size - 1.0)
        low = np.minimum(position.astype(np.int64), grid.size - 2)
        frac = position - low
        table = self._table if whole else self._table[rows]
        lower = np.take_along_axis(table, low, axis=1)
        upper = np.take_along_axis(table, low + 1, axis=1)
        pod = lower + frac * (upper - lower)
        direct = np.flatnonzero(~valid)
        if direct.size:
            asked = self.pod(z[direct].reshape(-1), np.repeat(weather[direct], n_u, axis=0), np.repeat(sun[direct], n_u))
            pod[direct] = np.clip(np.asarray(asked, dtype=np.float64).reshape(direct.size, n_u), 0.0, 1.0)
        return pod

    def raise_at(self, env_index: np.ndarray, ground_xy: np.ndarray, confidence: np.ndarray) -> None:
        """Detections (n,) of the map's class of confidence ``confidence`` at ground positions ``ground_xy`` (n, 2)
        [m] in envs ``env_index``: each multiplies its cell's evidence by the likelihood ratio c / (1 − c) (capped at
        :data:`MAX_LIKELIHOOD_RATIO`), and a confirmation (c ≥ ``confirm_threshold``) sets it to 0: that person is
        found, and the map describes the ones not found yet; the vessel's map (one object) then reads 0 everywhere,
        if the confirmation lies in a cell that holds its mass. Outside the map they are ignored."""
        env_index = np.asarray(env_index, dtype=np.int64).reshape(-1)
        if env_index.size == 0:
            return
        cell = np.floor(self.to_map(np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2), env_index)
                        / self.cell_size).astype(np.int64)
        ok = ((cell >= 0) & (cell < self.cells)).all(axis=-1)
        c = np.clip(np.asarray(confidence, dtype=np.float64).reshape(-1), 0.0, 1.0)
        ratio = np.minimum(c / np.maximum(1.0 - c, 1e-9), MAX_LIKELIHOOD_RATIO)
        # a confirmation (c ≥ confirm_threshold) finds the person there: the map then describes the ones not found
        confirmed = c >= self.config.confirm_threshold
        ratio = np.where(confirmed, 0.0, ratio)
        np.multiply.at(self._evidence, (env_index[ok], cell[ok, 0], cell[ok, 1]), ratio[ok])
        # the vessel's map is of one object: confirmed where it may be (a cell that holds mass), it is found; a
        # confirmation elsewhere (clutter, or another ship) does not clear it
        where = confirmed & ok
        if self.object_class == 1 and where.any():
            held = self._mass[env_index[where], cell[where, 0], cell[where, 1]] > 0.0
            self._evidence[np.unique(env_index[where][held])] = 0.0

    def _raise_detections(self, pos: np.ndarray, detections: np.ndarray, rows: np.ndarray) -> None:
        cfg = self.config
        width, height = cfg.detection_image_size
        person = (detections[..., 0] == self.object_class) & (detections[..., 1] > 0)  # (B, U, k): this map's class
        if not person.any():
            return
        b, u, s = np.nonzero(person)
        gsd = camera.ground_sampling_distance(pos[b, u, 2], cfg.camera_fov_deg, width, tangent="numpy")
        ground = pos[b, u, :2] + np.stack([(detections[b, u, s, 2] - width / 2.0) * gsd,
                                           (detections[b, u, s, 3] - height / 2.0) * gsd], axis=-1)
        self.raise_at(rows[b], ground, detections[b, u, s, 1])
