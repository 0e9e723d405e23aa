"""What the DSA learner sees of a look: the feature schema, and the one function that computes it from a UAV's pose,
the step, the weather it observes and the camera.

A detection from a pose is unreliable when the target covers few pixels (altitude, camera), when the air between
them is thick (fog, rain, slant range), when the sea hides or mimics it (wave amplitude and length), and when the sun
puts glint into a nadir camera (sun elevation). The raw columns carry all of it; two derived columns put it in the
form the physics uses, so that a small network generalizes to scenes, altitudes and weathers it has not seen:

- ``log_pixels_on_person``: ln(d_c / GSD), the pixels across a person's critical dimension d_c = √(length·width)
  at the nadir, from the camera model (:mod:`maritime_env.camera`): Johnson's criteria are logistic in it;
- ``optical_depth``: β·z, the extinction coefficient of fog and rain (Koschmieder; :mod:`maritime_env.weather`)
  times the altitude: the contrast left at the nadir is exp(−β z).

Neither is the simulator's detector: they are the textbook inputs of a sensor-performance model, computed from what
a UAV knows in flight. The position (x, y) stays a column (clutter is patchy, and a fixed-scene map is positional);
``t`` is the step index since the episode's reset.

Where a look is made matters relative to the search datum (IAMSAR's last known position, which a team is told at
launch: the env infos' ``datum``, the reference of the observation's datum offset): persons in the water spread from
it and drift with time, so how many objects a footprint holds, and with them the chance that one of them goes
unconfirmed, follows the distance to the datum and ``t``. ``datum_distance`` is that horizontal distance [m]. On new
scenes, where every episode draws a new datum, it carries what a map of absolute positions cannot.

Learners fitted before these columns existed (sb3-erppo 0.1, :data:`LEGACY_FEATURE_NAMES`) keep working: a learner
records the names of its columns, and every consumer computes exactly those.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CORE_TO_FEATURE_WEATHER",
    "FEATURE_NAMES",
    "FEATURE_NAMES_0_2",
    "LEGACY_FEATURE_NAMES",
    "NON_NEGATIVE",
    "WEATHER_KEYS",
    "camera_context",
    "check_feature_names",
    "compute_features",
    "env_config",
    "feature_names_of",
]

#: the feature columns of sb3-erppo 0.1 (position, step index, weather)
LEGACY_FEATURE_NAMES: tuple[str, ...] = ("x", "y", "z", "t", "rain", "fog", "wave_length", "wave_amplitude")
#: the default feature columns, in order
FEATURE_NAMES: tuple[str, ...] = (*LEGACY_FEATURE_NAMES, "sun_elevation", "log_pixels_on_person", "optical_depth",
                                  "datum_distance")
#: the default columns of sb3-erppo 0.2.0 (before ``datum_distance``); learners fitted with them keep working
FEATURE_NAMES_0_2: tuple[str, ...] = FEATURE_NAMES[:-1]
#: weather keys of the env infos, in feature order
WEATHER_KEYS: tuple[str, ...] = ("rain", "fog", "wave_length", "wave_amplitude")
#: the columns of the simulator's weather arrays (``maritime_env.core.WEATHER_KEYS``: fog, rain, wave_length,
#: wave_amplitude) that give :data:`WEATHER_KEYS` order
CORE_TO_FEATURE_WEATHER: list[int] = [1, 0, 2, 3]
#: columns that can never be negative
NON_NEGATIVE: tuple[str, ...] = ("z", "t", "rain", "fog", "wave_length", "wave_amplitude", "sun_elevation",
                                 "optical_depth", "datum_distance")
_KNOWN = frozenset(FEATURE_NAMES)


def check_feature_names(names: Sequence[str]) -> tuple[str, ...]:
    """The names as a tuple; an unknown or repeated name raises, naming it and what is allowed."""
    names = tuple(str(n) for n in names)
    unknown = [n for n in names if n not in _KNOWN]
    if unknown:
        raise ValueError(f"unknown DSA feature(s) {unknown}; the schema knows {list(FEATURE_NAMES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"DSA feature names repeat: {list(names)}")
    return names


def feature_names_of(metadata: Mapping[str, Any], n_features: int) -> tuple[str, ...]:
    """The column names a dataset or learner was built with: ``metadata["feature_names"]``, or for files written
    before the names were recorded, the 0.1 schema when the width matches it."""
    names = metadata.get("feature_names")
    if names is None:
        if n_features == len(LEGACY_FEATURE_NAMES):
            return LEGACY_FEATURE_NAMES
        raise ValueError(f"the features have {n_features} columns and the metadata names none ('feature_names'): "
                         "the schema is unknown")
    names = check_feature_names(names)
    if len(names) != n_features:
        raise ValueError(f"metadata 'feature_names' lists {len(names)} columns {list(names)}, the features have {n_features}")
    return names


def camera_context(config: Any) -> dict[str, float]:
    """What the derived columns need of a simulator config (a ``MaritimeSearchConfig``): the camera and a person's
    size. JSON-serializable, so a learner keeps the context of its survey."""
    length, breadth = config.person_size
    width = config.detection_image_size[0] if hasattr(config, "detection_image_size") else config.image_size[0]
    return {"camera_fov_deg": float(config.camera_fov_deg), "image_width": float(width),
            "person_critical_size": float(np.sqrt(float(length) * float(breadth)))}


def env_config(venv: Any) -> Any:
    """The simulator config of a maritime VecEnv (batched or SuperSuit, under any wrappers), or None."""
    base = getattr(venv, "unwrapped", venv)
    config = getattr(base, "config", None)
    if config is None:
        try:
            config = venv.get_attr("config", [0])[0]
        except (AttributeError, IndexError, TypeError, ValueError):
            return None
    return config if hasattr(config, "camera_fov_deg") else None


def compute_features(
    poses: np.ndarray,
    steps: np.ndarray,
    weather: np.ndarray,
    context: Mapping[str, float],
    sun_elevation: np.ndarray | None = None,
    names: Sequence[str] = FEATURE_NAMES,
    datum: np.ndarray | None = None,
) -> np.ndarray:
    """The (n, len(names)) float32 feature rows of n looks.

    :param poses: (n, 3) UAV positions [m]
    :param steps: (n,) step index since the episode's reset
    :param weather: (n, 4) in :data:`WEATHER_KEYS` order (rain, fog, wave_length, wave_amplitude), the env's units
    :param context: :func:`camera_context` of the env (or of the survey a learner was fitted on)
    :param sun_elevation: (n,) degrees; needed only when ``names`` holds ``"sun_elevation"``
    :param names: the columns, in order
    :param datum: (n, 2) or (2,) search datum [m] (the env infos' ``datum``); needed only when ``names`` holds
        ``"datum_distance"``
    """
    from maritime_env import camera
    from maritime_env import weather as atmosphere

    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = len(poses)
    weather = np.asarray(weather, dtype=np.float64).reshape(n, len(WEATHER_KEYS))
    steps = np.asarray(steps, dtype=np.float64).reshape(n)
    z = poses[:, 2]
    if "log_pixels_on_person" in names:
        missing = [k for k in ("camera_fov_deg", "image_width", "person_critical_size") if k not in context]
        if missing:
            raise ValueError(f"the feature 'log_pixels_on_person' needs the camera context {missing} "
                             "(sb3_erppo.dsa.features.camera_context of the env's config; a learner keeps its "
                             "survey's as metadata['feature_context'])")
    columns: dict[str, Any] = {"x": poses[:, 0], "y": poses[:, 1], "z": z, "t": steps,
                               **{key: weather[:, i] for i, key in enumerate(WEATHER_KEYS)}}
    out = np.empty((n, len(names)), dtype=np.float32)
    for i, name in enumerate(names):
        if name in columns:
            out[:, i] = columns[name]
        elif name == "sun_elevation":
            if sun_elevation is None:
                raise ValueError("the feature 'sun_elevation' needs the sun's elevation (the env infos' "
                                 "'sun_elevation', degrees), and none was given")
            out[:, i] = np.asarray(sun_elevation, dtype=np.float64).reshape(n)
        elif name == "log_pixels_on_person":
            gsd = camera.ground_sampling_distance(np.maximum(z, 1e-3), context["camera_fov_deg"],
                                                  int(context["image_width"]))
            out[:, i] = np.log(context["person_critical_size"] / gsd)
        elif name == "datum_distance":
            if datum is None:
                raise ValueError("the feature 'datum_distance' needs the search datum (the env infos' 'datum', metres), "
                                 "and none was given")
            d = np.broadcast_to(np.asarray(datum, dtype=np.float64), (n, 2))
            out[:, i] = np.hypot(poses[:, 0] - d[:, 0], poses[:, 1] - d[:, 1])
        elif name == "optical_depth":
            out[:, i] = atmosphere.total_extinction(columns["fog"], columns["rain"]) * z
        else:  # check_feature_names keeps this unreachable
            raise ValueError(f"unknown DSA feature {name!r}")
    return out
