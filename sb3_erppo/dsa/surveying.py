"""The survey: run the simulator (``maritime_env``) over UAV poses × time × weather and label each frame
(the data the DSA learner is fitted on, paper Sec. "DSA Learner")."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from maritime_env import camera
from sb3_erppo.common.ambiguity import ENTROPY_KINDS
from sb3_erppo.dsa.dataset import LABELS, DEFAULT_SIGMA, WEATHER_KEYS, DetectionDataset, records_from_arrays
from sb3_erppo.dsa.features import FEATURE_NAMES, camera_context, check_feature_names

# ----------------------------------------------------------------------------------------------------------------
# survey
# ----------------------------------------------------------------------------------------------------------------
__all__ = [
    "SURVEY_MODES",
    "SURVEY_SCENES",
    "survey",
]

SURVEY_MODES = ("random", "grid")
SURVEY_SCENES = ("fixed", "random")


def _survey_config(preset: Any, detector: str, config: Mapping[str, Any]) -> Any:
    """The env config of a survey: the user's, plus the two changes that make a survey possible through the
    simulator's own action path: ``max_speed`` large enough that one continuous action reaches any pose (so
    every step visits a fresh, independent pose) and ``confirm_threshold = 1`` (no early termination when all
    objects are confirmed, so every step index 0 … max_steps is covered)."""
    try:
        import maritime_env
    except ImportError as exc:  # pragma: no cover - maritime_env ships with this package
        raise RuntimeError(f"survey needs the maritime_env simulator: {exc}") from exc
    overrides = dict(config)
    for key in ("action_type", "max_speed", "max_climb_speed", "altitude_control", "horizontal_control",
                "waypoint_range"):
        if key in overrides:
            raise ValueError(f"survey sets {key!r} itself (it teleports the camera with continuous actions); remove it")
    # one camera per simulated env unless asked otherwise: UAVs do not interact in the physics, and each episode
    # has one weather, so one UAV per env gives n_uavs times more weathers for the same number of records
    overrides.setdefault("n_uavs", 1)
    base = maritime_env.make_config(preset, detector=detector, **overrides)
    reach = float(max(base.area_size, base.max_altitude))
    # the survey records detections only: no belief map to keep (nor the reward that reads it)
    return (base.replace(action_type="continuous", altitude_control="rate", horizontal_control="velocity",
                         max_speed=reach, max_climb_speed=None, waypoint_range=None,
                         confirm_threshold=1.0,
                         belief_map=False, reward="detections"),
            base.confirm_threshold)


def _grid_poses(cfg: Any, resolution: float) -> np.ndarray:
    """Cell centres (n, 3) of the survey grid: x, y over [0, area] and z over [0, max_altitude] at
    ``resolution``, keeping the altitude cells inside the UAVs' band [min_altitude, max_altitude]."""
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    axes = []
    for name, extent in (("x", cfg.area_size), ("y", cfg.area_size), ("z", cfg.max_altitude)):
        cells = extent / resolution
        n_cells = round(cells)
        if n_cells < 1 or abs(cells - n_cells) > 1e-6 * max(1.0, cells):
            raise ValueError(f"resolution {resolution} m does not divide the {name} extent {extent} m ({cells:.6g} cells)")
        axes.append((np.arange(n_cells) + 0.5) * resolution)
    axes[2] = axes[2][(axes[2] >= cfg.min_altitude) & (axes[2] <= cfg.max_altitude)]
    if len(axes[2]) == 0:
        raise ValueError(f"no altitude cell of {resolution} m lies in the band [{cfg.min_altitude}, {cfg.max_altitude}]")
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)


def _sample_poses(
    rng: np.random.Generator, cfg: Any, object_positions: np.ndarray, n_b: int, n_u: int, near_fraction: float
) -> np.ndarray:
    """(B, U, 3) random survey poses. Altitude: half uniform over the band, half log-uniform (more low poses,
    where persons are resolvable). Horizontal: a ``near_fraction`` share put inside the camera footprint of a
    random object (so the frame sees it), the rest uniform over the area (mostly empty sea: false positives)."""
    lo, hi = cfg.min_altitude, cfg.max_altitude
    uniform_z = rng.uniform(lo, hi, (n_b, n_u))
    log_z = np.exp(rng.uniform(np.log(lo), np.log(hi), (n_b, n_u)))
    z = np.where(rng.random((n_b, n_u)) < 0.5, uniform_z, log_z)
    xy = rng.uniform(0.0, cfg.area_size, (n_b, n_u, 2))
    near = rng.random((n_b, n_u)) < near_fraction
    n_o = object_positions.shape[1]
    if n_o and near.any():
        which = rng.integers(0, n_o, (n_b, n_u))
        target = np.take_along_axis(object_positions, which[..., None], axis=1)  # (B, U, 2)
        half_w = camera.footprint_half_width(z, cfg.camera_fov_deg)
        half = np.stack([half_w, half_w * cfg.image_size[1] / cfg.image_size[0]], axis=-1)
        offset = rng.uniform(-1.0, 1.0, (n_b, n_u, 2)) * half
        xy = np.where(near[..., None], target + offset, xy)
    xy = np.clip(xy, 0.0, cfg.area_size)
    return np.concatenate([xy, z[..., None]], axis=-1)


def _check_survey_arguments(
    detector: str, mode: str, scene: str, entropy_kind: str, sigma: float, near_fraction: float, n_envs: int
) -> None:
    from maritime_env.detectors import registered_detectors

    if detector not in registered_detectors():
        raise ValueError(f"detector={detector!r} is not registered: registered "
                         f"{', '.join(map(repr, registered_detectors()))} (maritime_env.detectors.register_detector)")
    if mode not in SURVEY_MODES:
        raise ValueError(f"mode must be one of {SURVEY_MODES}, got {mode!r}")
    if scene not in SURVEY_SCENES:
        raise ValueError(f"scene must be one of {SURVEY_SCENES}, got {scene!r}")
    if entropy_kind not in ENTROPY_KINDS:
        raise ValueError(f"entropy_kind must be one of {ENTROPY_KINDS}, got {entropy_kind!r}")
    if not (isinstance(sigma, (int, float)) and 0.0 <= sigma <= 1.0):
        raise ValueError(f"sigma must be a number in [0, 1], got {sigma!r}")
    if not 0.0 <= near_fraction <= 1.0:
        raise ValueError(f"near_fraction must be in [0, 1], got {near_fraction!r}")
    if int(n_envs) < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")


def _survey_metadata(
    cfg: Any,
    *,
    sigma: float,
    entropy_kind: str,
    missed_in_view: bool,
    detector: str,
    preset: Any,
    config: Mapping[str, Any],
    seed: int,
    mode: str,
    resolution: float | None,
    scene: str,
    scene_positions: np.ndarray | None,
    near_fraction: float,
    weather: Mapping[str, float] | None,
) -> dict[str, Any]:
    low = {
        "fog": cfg.fog_range[0],
        "rain": cfg.rain_range[0],
        "wave_length": cfg.wave_length_range[0],
        "wave_amplitude": cfg.wave_amplitude_range[0],
    }
    high = {
        "fog": cfg.fog_range[1],
        "rain": cfg.rain_range[1],
        "wave_length": cfg.wave_length_range[1],
        "wave_amplitude": cfg.wave_amplitude_range[1],
    }
    metadata = {
        "sigma": float(sigma),
        "entropy_kind": entropy_kind,
        "missed_in_view": bool(missed_in_view),
        "detector": detector,
        "preset": preset if isinstance(preset, str) else "custom",
        "config_overrides": {k: v for k, v in config.items()},
        "seed": int(seed),
        "mode": mode,
        "resolution": resolution,
        "scene": scene,
        "object_positions": None if scene_positions is None else scene_positions.tolist(),
        "object_classes": [0] * cfg.n_persons + [1] * cfg.n_ships,
        "near_fraction": float(near_fraction),
        "weather": None if weather is None else {k: float(v) for k, v in weather.items()},
        "area_size": float(cfg.area_size),
        "min_altitude": float(cfg.min_altitude),
        "max_altitude": float(cfg.max_altitude),
        "max_steps": int(cfg.max_steps),
        "time_unit": "step",
        "confidence_columns": f"{cfg.n_objects} objects (persons then ships) + {cfg.max_detections} detection slots",
        "feature_bounds": {
            "x": [0.0, float(cfg.area_size)],
            "y": [0.0, float(cfg.area_size)],
            "z": [float(cfg.min_altitude), float(cfg.max_altitude)],
            "t": [0.0, float(cfg.max_steps)],
            **{k: [float(low[k]), float(high[k])] for k in WEATHER_KEYS},
        },
    }
    return metadata


def survey(  # noqa: C901  (one pass over the options, the poses and the episodes)
    n_samples: int | None = 10_000,
    preset: Any = "paper",
    detector: str = "analytic",
    seed: int = 0,
    progress: bool = False,
    mode: str = "random",
    resolution: float = 2.5,
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    missed_in_view: bool = False,
    scene: str = "random",
    object_positions: np.ndarray | None = None,
    near_fraction: float = 0.5,
    n_envs: int = 256,
    poses: np.ndarray | None = None,
    weather: Mapping[str, float] | None = None,
    label: str = "unconfirmed",
    feature_names: Sequence[str] = FEATURE_NAMES,
    target_classes: Sequence[int] | None = None,
    **config: Any,
) -> DetectionDataset:
    """Survey the simulator: camera frames over poses × time × weather, labelled with the ambiguity mask
    (paper Sec. "DSA Learner": "a systematic survey of the search area … at given positions, time and weather").

    It drives :class:`maritime_env.SimulationCore` (the one physics core behind the ParallelEnv and the batched
    VecEnv) with ``n_envs`` environments at once, through its ordinary reset options and continuous actions: the
    config gets ``max_speed`` = the area size (one action reaches any pose: every step a fresh pose) and
    ``confirm_threshold`` = 1 (no early termination). Each episode draws its weather from the config's ranges
    (the env's own draw); every step 0 … ``max_steps`` of the episode is recorded, so ``t`` (the step index)
    covers the episode and the objects drift as in training. One record per (env, UAV, step); by default each
    env flies one UAV (``n_uavs=1``), so every 201 records (one episode) get a fresh weather.

    :param n_samples: number of records (default 10 000). In ``mode="grid"`` None means one record per grid cell.
    :param preset: a ``maritime_env.PRESETS`` name or a ``MaritimeSearchConfig``
    :param detector: ``"analytic"`` (vectorized), ``"image"`` (render + OpenCV detector per frame; slow), ``"onnx"``
        (render + a YOLOv8 / YOLO-World ONNX file through OpenCV's DNN module: pass ``detector_weights=path`` and
        optionally ``detector_classes={model class: 0 | 1}`` with the config overrides) or a name registered with
        :func:`maritime_env.detectors.register_detector`
    :param seed: seed of everything (episodes, poses, the scene): the same seed gives the same dataset
    :param progress: tqdm progress bar over env steps
    :param mode: ``"random"``: poses sampled (see ``near_fraction``); ``"grid"``: the cell centres of a
        systematic grid at ``resolution`` metres (the paper's 2.5 m), visited in a seeded random order so time and
        weather vary across cells; the altitude cells inside the UAV band are kept
    :param resolution: grid spacing [m] for ``mode="grid"`` (must divide the area and the altitude)
    :param label: how a frame is labelled (:func:`~sb3_erppo.dsa.dataset.records_from_arrays`): ``"unconfirmed"``
        (default): among frames with a true object in view, ambiguous when one of them went unconfirmed (missed,
        confused or below the config's ``confirm_threshold``), the frames without one dropped; ``"entropy"``: the
        paper's literal mask (binary entropy of the confidences ≥ σ), not the default because a missed object has
        p = 0 and entropy 0, so a storm reads as clear; ``"detections"``: what a UAV knows in flight (a seen
        detection below the threshold), the label of online retraining. Whatever the label, the metadata's
        ``label_agreement`` says how often ``"detections"`` agrees with ``"unconfirmed"`` on the frames where both
        are defined.
    :param feature_names: the feature columns (:mod:`sb3_erppo.dsa.features`)
    :param target_classes: for ``label="unconfirmed"``: the object classes the map is about (0 persons, 1 ships);
        None: every class. The map does not know which class is in view, so mixing a ship that is easy to confirm
        with a person that is not caps how well M̂ can rank frames (``benchmarks/dsa_quality.py`` reports both)
    :param sigma: ambiguity threshold σ of the ``"entropy"`` labels. Default 0.8 bits of binary entropy ⇔ ambiguous when some
        confidence lies in [0.24, 0.76]: with σ = 0.5 (⇔ [0.11, 0.89]) a person, whose confidence saturates at the
        simulator's ``max_confidence`` 0.92, would count as ambiguous even seen from 10 m in clear air, so no
        viewpoint could ever resolve it and the map would only say "something is in view"
    :param entropy_kind: ``"binary"`` or ``"paper"`` (see :mod:`sb3_erppo.common.ambiguity`)
    :param missed_in_view: for ``label="entropy"``: a true object inside the camera footprint that was not reported
        with its class also makes the frame ambiguous. Default False (the paper's literal mask)
    :param scene: ``"random"`` (default): each episode draws new objects, as training episodes do, so M̂ learns what
        pose, time and weather imply for a scene it has not seen; ``"fixed"`` (the paper's survey of one scenario):
        every episode starts from the same object positions (``object_positions``, else drawn once from ``seed`` by
        the env's own rule), so M is a function of (x, t, W) that a map of that one ocean can hold
    :param object_positions: (n_objects, 2) initial positions of the fixed scene (persons first, then ships)
    :param near_fraction: share of random poses placed so that a (random) object is in the camera footprint
    :param n_envs: batch size of the simulation core
    :param poses: optional explicit (n, 3) poses (overrides ``mode``); ``n_samples`` defaults to ``len(poses)``
        and the poses are visited in order (used to label the same poses with two detectors)
    :param weather: fix (some of) ``fog``, ``rain``, ``wave_length``, ``wave_amplitude`` for every episode
        (reset option ``"weather"``); the others are still drawn from the config's ranges
    :param config: ``MaritimeSearchConfig`` overrides (e.g. ``n_uavs``, ``fog_range``)
    :return: the :class:`DetectionDataset` with metadata (sigma, detector, preset, seed, mode, scene, the
        scene's object positions, area, altitude band, feature bounds)
    """
    import maritime_env

    _check_survey_arguments(detector, mode, scene, entropy_kind, sigma, near_fraction, n_envs)
    if label not in LABELS:
        raise ValueError(f"label={label!r}: allowed {list(LABELS)}")
    if missed_in_view and label != "entropy":
        raise ValueError(f"missed_in_view=True changes the 'entropy' label only; label={label!r} already counts misses"
                         if label == "unconfirmed" else f"missed_in_view=True needs label='entropy', not {label!r}")
    feature_names = check_feature_names(feature_names)
    cfg, confirm_threshold = _survey_config(preset, detector, config)
    context = camera_context(cfg)
    object_classes = np.array([0] * cfg.n_persons + [1] * cfg.n_ships)
    if target_classes is not None:
        target_classes = [int(c) for c in target_classes]
        if label != "unconfirmed" or not target_classes or not set(target_classes) <= {0, 1}:
            raise ValueError(f"target_classes={target_classes!r}: a non-empty subset of (0 persons, 1 ships), "
                             f"for label='unconfirmed' (got label={label!r})")
    agreement = np.zeros(2, dtype=np.int64)  # frames where both labels are defined, frames where they agree
    n_u = cfg.n_uavs
    visit: np.ndarray | None = None
    if poses is not None:
        visit = np.asarray(poses, dtype=np.float64)
        if visit.ndim != 2 or visit.shape[1] != 3 or not np.isfinite(visit).all():
            raise ValueError(f"poses must be a finite (n, 3) array of metres, got shape {visit.shape}")
        n_samples = len(visit) if n_samples is None else n_samples
    elif mode == "grid":
        grid = _grid_poses(cfg, resolution)
        visit = grid[np.random.default_rng([seed, 1]).permutation(len(grid))]
        n_samples = len(grid) if n_samples is None else n_samples
    if n_samples is None or int(n_samples) < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    n_samples = int(n_samples)
    if visit is not None:
        visit = np.resize(visit, (n_samples, 3))  # cycle through the poses if more samples than poses
        visit[:, :2] = np.clip(visit[:, :2], 0.0, cfg.area_size)
        visit[:, 2] = np.clip(visit[:, 2], cfg.min_altitude, cfg.max_altitude)

    rng = np.random.default_rng([seed, 0])
    scene_positions: np.ndarray | None = None
    if scene == "fixed":
        if object_positions is not None:
            scene_positions = np.asarray(object_positions, dtype=np.float64)
            maritime_env.core.validate_reset_options({"object_positions": scene_positions}, cfg)
        else:
            frameless = cfg.replace(detector="analytic", detector_weights=None, detector_classes=None)
            probe = maritime_env.SimulationCore(frameless, 1)
            probe.reset([0], [int(np.random.default_rng([seed, 2]).integers(2**31))])
            scene_positions = probe.object_positions[0].copy()
    elif object_positions is not None:
        raise ValueError("object_positions is only used with scene='fixed'")
    base_options: dict[str, Any] = {}
    if scene_positions is not None:
        base_options["object_positions"] = scene_positions
    if weather is not None:
        base_options["weather"] = dict(weather)
        maritime_env.core.validate_reset_options({"weather": base_options["weather"]}, cfg)

    steps_per_episode = cfg.max_steps + 1  # the reset frame (t = 0) and steps 1 … max_steps
    per_round = n_u * steps_per_episode
    n_b = int(min(n_envs, max(1, math.ceil(n_samples / per_round))))
    core = maritime_env.SimulationCore(cfg, n_b)
    reach = cfg.max_speed
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    collected = 0
    cursor = 0  # into ``visit``
    episode_seeds = np.random.default_rng([seed, 3])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_samples, desc=f"DSA survey ({detector})", unit="rec")

    def next_poses() -> np.ndarray:
        nonlocal cursor
        if visit is None:
            return _sample_poses(rng, cfg, core.object_positions, n_b, n_u, near_fraction)
        take = np.arange(cursor, cursor + n_b * n_u) % len(visit)
        cursor += n_b * n_u
        return visit[take].reshape(n_b, n_u, 3)

    def record() -> None:
        nonlocal collected
        weather_rows = core.weather[:, [1, 0, 2, 3]]  # core order fog, rain, … → feature order rain, fog, …
        pos = core.uav_positions
        n_frames = n_b * n_u
        in_view = None
        if core.n_objects:
            width, height = cfg.image_size
            gsd = camera.ground_sampling_distance(pos[..., 2], cfg.camera_fov_deg, width)[..., None]
            u_px = width / 2.0 + (core.object_positions[:, None, :, 0] - pos[..., 0:1]) / gsd
            v_px = height / 2.0 + (core.object_positions[:, None, :, 1] - pos[..., 1:2]) / gsd
            in_view = ((u_px >= 0) & (u_px < width) & (v_px >= 0) & (v_px < height)).reshape(n_frames, -1)  # (F, O)
            if target_classes is not None:  # the map is about these classes: the others never count as in view
                in_view &= np.isin(object_classes, target_classes)[None, :]
        arrays = (pos.reshape(-1, 3), np.repeat(core.steps, n_u), np.repeat(weather_rows, n_u, axis=0),
                  core.locational_probabilities.reshape(n_frames, -1),
                  core.detections.reshape(n_frames, *core.detections.shape[2:]))
        common = {"confirm_threshold": confirm_threshold, "sun_elevation": np.repeat(np.rad2deg(core.sun_elevation), n_u),
                  "context": context, "names": feature_names,
                  "datum": np.repeat(core.ship_initial_position, n_u, axis=0)}
        f, c, lab = records_from_arrays(*arrays, sigma, entropy_kind, label=label, in_view=in_view, **common)
        if label == "entropy" and missed_in_view and in_view is not None:
            missed = (in_view & (core.locational_probabilities.reshape(n_frames, -1) <= 0)).any(axis=-1)
            lab = np.maximum(lab, missed.astype(np.int8))
        if in_view is not None:  # how often the in-flight label agrees with the survey's, where both exist
            seen = core.detections.reshape(n_frames, -1, 7)[..., 1]
            both = in_view.any(axis=1) & (seen > 0).any(axis=1)
            unconfirmed = (in_view & (arrays[3] < confirm_threshold)).any(axis=1)
            in_flight = ((seen > 0) & (seen < confirm_threshold)).any(axis=1)
            agreement[:] += [int(both.sum()), int((both & (unconfirmed == in_flight)).sum())]
        keep = min(len(f), n_samples - collected)
        chunks.append((f[:keep], c[:keep], lab[:keep]))
        collected += keep
        if bar is not None:
            bar.update(keep)

    try:
        while collected < n_samples:
            first = next_poses()
            options = [{"uav_positions": first[b], **base_options} for b in range(n_b)]
            seeds = [int(s) for s in episode_seeds.integers(0, 2**31, n_b)]
            core.reset(None, seeds, options)
            record()
            for _ in range(cfg.max_steps):
                if collected >= n_samples:
                    break
                target = next_poses()
                core.step((target - core.uav_positions) / reach)
                record()
                if np.any(core.terminated | core.truncated) and core.steps.max() < cfg.max_steps:
                    break  # an env ended early (e.g. confirm_threshold given by the user): start new episodes
    finally:
        if bar is not None:
            bar.close()

    features = np.concatenate([ch[0] for ch in chunks])
    confidences = np.concatenate([ch[1] for ch in chunks])
    labels = np.concatenate([ch[2] for ch in chunks])
    metadata = _survey_metadata(
        cfg,
        sigma=sigma,
        entropy_kind=entropy_kind,
        missed_in_view=missed_in_view,
        detector=detector,
        preset=preset,
        config=config,
        seed=seed,
        mode="poses" if poses is not None else mode,
        resolution=float(resolution) if mode == "grid" and poses is None else None,
        scene=scene,
        scene_positions=scene_positions,
        near_fraction=near_fraction,
        weather=weather,
    )
    metadata.update({
        "label": label,
        "target_classes": target_classes,
        "confirm_threshold": float(confirm_threshold),
        "feature_names": list(feature_names),
        "feature_context": context,
        "label_agreement": {"frames_with_both_labels": int(agreement[0]),
                            "detections_agrees_with_unconfirmed": float(agreement[1] / agreement[0]) if agreement[0]
                            else None},
    })
    return DetectionDataset(features, confidences, labels, metadata)

