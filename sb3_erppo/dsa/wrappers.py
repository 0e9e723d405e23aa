"""VecEnv wrapper that gives every UAV the learned ambiguity map M̂ as an observation (the paper's inductive bias).

:class:`AmbiguityObservation` adds the key ``"ambiguity"`` to each sub-env's Dict observation: element 0 is
M̂ = q_Θ(x, t, W) at the UAV's own pose (the value ERPPO gates its L1/L2 term on), the next elements M̂ at a few
offsets around it (by default ±``neighbourhood`` metres along x, y and z: 7 values), so the actor can see in which
direction ambiguity falls. Poses, step index and weather come from the batched simulator's frame arrays
(``current_frames``, ``step_frames``: no per-sub-env dicts, so any ``infos`` mode works), else from the step infos (and
``venv.reset_infos`` after a reset: SB3's ``VecEnv.reset`` returns no infos); all sub-envs are predicted in one
batched call in the main process, and ``infos[i]["terminal_observation"]`` gets the key too (from the terminal
step's own info).

It may sit anywhere in a stack of VecEnv wrappers: SB3's wrappers do not forward ``reset_infos``, so the first
pose of an episode is read from the simulator underneath when the wrapped env's reset infos lack it. The run builder
(:mod:`sb3_erppo.zoo.run`) puts it directly on the simulator, under ``VecMonitor`` and ``VecNormalize``; if you
normalize observations yourself, leave ``"ambiguity"`` out of ``norm_obs_keys`` so the gate still sees M̂.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from maritime_env.core import FrameArrays
from maritime_env.vec_env import frames_source, require_full_infos, reset_infos_with_pose
from sb3_erppo.dsa.features import CORE_TO_FEATURE_WEATHER, WEATHER_KEYS, camera_context, compute_features, env_config
from sb3_erppo.erppo.erppo import DEFAULT_AMBIGUITY_KEY, UNKNOWN_AMBIGUITY
from sb3_erppo.dsa.learner import DSALearner

__all__ = ["AMBIGUITY_KEY", "AmbiguityObservation", "neighbourhood_offsets"]

AMBIGUITY_KEY = DEFAULT_AMBIGUITY_KEY  # the key ERPPO reads M̂ from by default


def neighbourhood_offsets(neighbourhood: float) -> np.ndarray:
    """Offsets (m, 3) in metres: the centre first, then ±``neighbourhood`` along x, y and z (m = 7);
    ``neighbourhood = 0`` gives the centre alone (m = 1)."""
    if not np.isfinite(neighbourhood) or neighbourhood < 0:
        raise ValueError(f"neighbourhood must be a finite distance >= 0 in metres, got {neighbourhood!r}")
    if neighbourhood == 0:
        return np.zeros((1, 3))
    d = float(neighbourhood)
    return np.array([[0, 0, 0], [d, 0, 0], [-d, 0, 0], [0, d, 0], [0, -d, 0], [0, 0, d], [0, 0, -d]], dtype=np.float64)


class AmbiguityObservation(VecEnvWrapper):
    """Add ``"ambiguity"`` = M̂ at the UAV's pose and its neighbourhood to every Dict observation.

    :param venv: a VecEnv with Dict observations whose infos carry ``"pose"``, ``"step"`` and ``"weather"``
        (the simulator's VecEnvs do, per sub-env, and in ``reset_infos``)
    :param learner: the :class:`~sb3_erppo.dsa.DSALearner` (shared with a :class:`~sb3_erppo.dsa.DSACallback`
        that retrains it in place: the wrapper always uses its current weights). Until it is fitted the key holds
        ``default_value``.
    :param neighbourhood: distance [m] of the ±x, ±y, ±z neighbours (default 10 m, ten steps at the paper's
        1 m/step: where the UAV can be soon). Ignored when ``offsets`` is given.
    :param offsets: explicit (m, 3) offsets in metres; row 0 should be (0, 0, 0) (element 0 is what ERPPO reads)
    :param default_value: what the key holds while the learner is not fitted or a sub-env's info lacks its pose.
        None (default): :data:`~sb3_erppo.erppo.erppo.UNKNOWN_AMBIGUITY` (−1), which ERPPO masks out of its entropy
        term (neither L1 nor L2, counted in ``train/ambiguity_unknown_fraction``), so an unknown M̂ never falls
        silently on a branch. A number in [0, 1] is reported as M̂ instead (0.1 used 0.5: with the default σ = 0.5
        that put every unknown sample on the L1 branch).
    :param bounds: ``{"x": (lo, hi), "y": ..., "z": ...}``: neighbour positions are clipped into these; default
        from the learner's training metadata (area and altitude band), else no clipping
    """

    def __init__(
        self,
        venv: VecEnv,
        learner: DSALearner,
        neighbourhood: float = 10.0,
        offsets: np.ndarray | Sequence[Sequence[float]] | None = None,
        default_value: float | None = None,
        bounds: Mapping[str, Sequence[float]] | None = None,
    ) -> None:
        if not isinstance(venv.observation_space, spaces.Dict):
            raise ValueError(
                f"AmbiguityObservation needs a Dict observation space, got {type(venv.observation_space).__name__}"
            )
        if frames_source(venv) is None:
            require_full_infos(venv, "AmbiguityObservation")  # the infos are what it reads
        if AMBIGUITY_KEY in venv.observation_space.spaces:
            raise ValueError(f"the observation space already has a key {AMBIGUITY_KEY!r}")
        if not isinstance(learner, DSALearner):
            raise ValueError(f"learner must be a DSALearner, got {type(learner).__name__}")
        if default_value is not None and not (np.isfinite(default_value) and 0.0 <= default_value <= 1.0):
            raise ValueError(f"default_value must be None (unknown, masked by ERPPO) or in [0, 1], got {default_value!r}")
        if offsets is None:
            self.offsets = neighbourhood_offsets(neighbourhood)
        else:
            self.offsets = np.asarray(offsets, dtype=np.float64)
            shape_ok = self.offsets.ndim == 2 and self.offsets.shape[1] == 3 and len(self.offsets) >= 1
            if not shape_ok or not np.isfinite(self.offsets).all():
                raise ValueError(f"offsets must be a finite (m >= 1, 3) array of metres, got shape {self.offsets.shape}")
        self.learner = learner
        self.default_value = UNKNOWN_AMBIGUITY if default_value is None else float(default_value)
        config = env_config(venv)
        self._context = None if config is None else camera_context(config)
        self._bounds = None if bounds is None else {k: tuple(map(float, v)) for k, v in bounds.items()}
        low = min(0.0, self.default_value)
        ambiguity_space = spaces.Box(low, 1.0, (len(self.offsets),), dtype=np.float32)
        observation_space = spaces.Dict({**venv.observation_space.spaces, AMBIGUITY_KEY: ambiguity_space})
        super().__init__(venv, observation_space=observation_space)

    # -- helpers ---------------------------------------------------------------------------------------------
    @property
    def n_values(self) -> int:
        return len(self.offsets)

    def _clip_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        bounds = self._bounds
        if bounds is None:
            meta = self.learner.metadata
            fb = meta.get("feature_bounds") or {}
            area, alt = meta.get("area_size"), meta.get("max_altitude")
            bounds = {
                "x": tuple(fb.get("x", (0.0, area) if area is not None else (-np.inf, np.inf))),
                "y": tuple(fb.get("y", (0.0, area) if area is not None else (-np.inf, np.inf))),
                "z": tuple(fb.get("z", (0.0, alt) if alt is not None else (0.0, np.inf))),
            }
        lo = np.array([bounds[k][0] for k in ("x", "y", "z")], dtype=np.float64)
        hi = np.array([bounds[k][1] for k in ("x", "y", "z")], dtype=np.float64)
        return lo, hi

    def ambiguity_from_infos(self, infos: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """(len(infos), m) float32 M̂ values for a list of per-sub-env infos, one batched ``predict`` call."""
        n = len(infos)
        out = np.full((n, self.n_values), self.default_value, dtype=np.float32)
        if not self.learner.is_fitted or n == 0:
            return out
        rows = [i for i, info in enumerate(infos) if info is not None and "pose" in info and "weather" in info]
        if not rows:
            return out
        pose = np.asarray([infos[i]["pose"] for i in rows], dtype=np.float64).reshape(len(rows), 3)
        step = np.asarray([infos[i].get("step", 0) for i in rows], dtype=np.float64)
        weather = np.asarray([[float(infos[i]["weather"][k]) for k in WEATHER_KEYS] for i in rows], dtype=np.float64)
        names = self.learner.feature_names
        sun = datum = None
        if "sun_elevation" in names:
            try:
                sun = np.asarray([infos[i]["sun_elevation"] for i in rows], dtype=np.float64)
            except KeyError:
                raise ValueError("the DSA learner reads the sun ('sun_elevation'), but the env infos lack it: the "
                                 "learner's feature schema does not match this env") from None
        if "datum_distance" in names:
            try:
                datum = np.asarray([infos[i]["datum"] for i in rows], dtype=np.float64).reshape(len(rows), 2)
            except KeyError:
                raise ValueError("the DSA learner reads the distance to the search datum ('datum_distance'), but the "
                                 "env infos lack 'datum': the learner's feature schema does not match this env") from None
        out[rows] = self._predict(pose, step, weather, sun, datum)
        return out

    def ambiguity_from_frames(self, frames: FrameArrays, rows: np.ndarray | None = None) -> np.ndarray:
        """(n, m) float32 M̂ values of the frames' rows ``rows`` (all by default): the batched env's
        :class:`~maritime_env.core.FrameArrays`, no per-sub-env dicts."""
        pick = slice(None) if rows is None else np.asarray(rows, dtype=np.int64)
        pose = frames.pose[pick]
        if not self.learner.is_fitted or len(pose) == 0:
            return np.full((len(pose), self.n_values), self.default_value, dtype=np.float32)
        weather = frames.weather[pick][:, CORE_TO_FEATURE_WEATHER]
        return self._predict(pose, frames.step[pick], weather, frames.sun_elevation[pick], frames.datum[pick])

    def _predict(self, pose: np.ndarray, step: np.ndarray, weather: np.ndarray, sun: np.ndarray | None,
                 datum: np.ndarray | None) -> np.ndarray:
        """M̂ at the poses and their offsets, (r, m), one ``predict`` call; ``weather`` (r, 4) in feature order."""
        lo, hi = self._clip_bounds()
        points = np.clip(np.asarray(pose, dtype=np.float64)[:, None, :] + self.offsets[None, :, :], lo, hi)  # (r, m, 3)
        m, r = self.n_values, len(points)
        context = self._context if self._context is not None else self.learner.metadata.get("feature_context") or {}
        names = self.learner.feature_names
        features = compute_features(points.reshape(-1, 3), np.repeat(step, m), np.repeat(weather, m, axis=0), context,
                                    None if sun is None or "sun_elevation" not in names else np.repeat(sun, m), names,
                                    datum=None if datum is None or "datum_distance" not in names
                                    else np.repeat(datum, m, axis=0))
        return np.clip(self.learner.predict(features).reshape(r, m), 0.0, 1.0)

    def _augment(self, obs: VecEnvObs, infos: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
        return self._with_ambiguity(obs, self.ambiguity_from_infos(infos))

    def _with_ambiguity(self, obs: VecEnvObs, values: np.ndarray) -> dict[str, np.ndarray]:
        if not isinstance(obs, dict):
            raise ValueError(f"expected Dict observations from the wrapped VecEnv, got {type(obs).__name__}")
        out = dict(obs)
        out[AMBIGUITY_KEY] = values
        return out

    def _reset_infos(self) -> list[dict[str, Any]]:
        """The infos of each sub-env's latest reset. SB3's ``VecEnvWrapper`` (``VecMonitor``, ``VecNormalize``, ...)
        keeps reset infos of its own that stay empty, so when the wrapped env's lack the pose they are read from the
        simulator underneath: the wrapper sees each episode's own first pose wherever it sits in the stack."""
        infos = reset_infos_with_pose(self.venv)
        if infos is not None:
            return infos
        return list(getattr(self.venv, "reset_infos", None) or [{} for _ in range(self.num_envs)])

    # -- VecEnv API ------------------------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        source = frames_source(self.venv)
        if source is not None:
            self.reset_infos = self._reset_infos()
            return self._with_ambiguity(obs, self.ambiguity_from_frames(source.current_frames))
        self.reset_infos = self._reset_infos()
        return self._augment(obs, self.reset_infos)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        source = frames_source(self.venv)
        if source is not None:  # the batched simulator: arrays, whatever its infos mode
            obs = self._with_ambiguity(obs, self.ambiguity_from_frames(source.current_frames))
            done_idx = np.flatnonzero(dones)
            done_idx = np.asarray([i for i in done_idx.tolist()
                                   if isinstance(infos[i].get("terminal_observation"), dict)], dtype=np.int64)
            terminal_values = self.ambiguity_from_frames(source.step_frames, done_idx) if done_idx.size else None
            if done_idx.size:  # SB3's wrappers keep reset infos of their own: forward the simulator's
                self.reset_infos = self._reset_infos()
        else:
            reset_infos = self._reset_infos()
            # the observation of a finished sub-env is already the next episode's first: its pose is in
            # reset_infos (fall back to the step info where the venv does not fill reset_infos)
            current = [
                reset_infos[i] if dones[i] and i < len(reset_infos) and "pose" in reset_infos[i] else infos[i]
                for i in range(self.num_envs)
            ]
            obs = self._augment(obs, current)
            done_idx = np.asarray([i for i in range(self.num_envs)
                                   if dones[i] and isinstance(infos[i].get("terminal_observation"), dict)], dtype=np.int64)
            terminal_values = self.ambiguity_from_infos([infos[i] for i in done_idx.tolist()]) if done_idx.size else None
            self.reset_infos = reset_infos
        if terminal_values is not None:
            for row, i in enumerate(done_idx.tolist()):
                terminal = dict(infos[i]["terminal_observation"])
                terminal[AMBIGUITY_KEY] = terminal_values[row]
                infos[i]["terminal_observation"] = terminal
        return obs, rewards, dones, infos
