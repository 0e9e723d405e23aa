"""SB3 vector environments with parameter sharing: one sub-env per UAV, ``num_envs = n_envs · n_uavs``.

Sub-env ``i`` is UAV ``i % n_uavs`` of environment copy ``i // n_uavs`` in both backends, and copy ``b`` is seeded
with ``seed + b`` at the first reset, so the two backends produce the same observations, rewards and dones for
the same seed and actions (tested).

``backend="supersuit"``
    PettingZoo → SuperSuit (``pettingzoo_env_to_vec_env_v1`` + the concat constructor behind
    ``concat_vec_envs_v1``) → :class:`SuperSuitVecEnv`, which fixes what SuperSuit 3.11 gets wrong for SB3
    (read in its source):

    * ``SB3VecEnvWrapper.step_wait`` folds truncation into ``dones`` and never sets ``TimeLimit.truncated``, so SB3
      would never bootstrap at the time limit. We take terminations and truncations from the concat env and set
      ``infos[i]["TimeLimit.truncated"] = truncated and not terminated`` (SB3's own convention, every step);
      ``terminal_observation`` is kept from ``MarkovVectorEnv``.
    * ``seed()`` fails (``ConcatVecEnv`` has no ``seed``) and ``reset(seed=s)`` before wrapping gives every
      cloudpickled copy the same RNG. Here ``seed(s)`` works (SB3 semantics: used at the next ``reset()``), and
      with ``seed=None`` a fresh base seed is drawn, so copies always get distinct seeds ``s + b``.
    * With ``num_cpus >= 2``, ``ProcConcatVec`` sends ``s + process`` to each process, whose ``ConcatVecEnv`` adds
      the local copy index: seeds overlap across processes. Each copy knows its global index and corrects this.
    * ``MarkovVectorEnv`` merges the auto-reset's infos *over* the final step's infos (same keys here), which would
      replace the terminal step's detections by the next episode's. Each copy nests its reset infos under a
      private key; we move them to ``reset_infos`` (SB3 convention) and the step infos stay those of the step.

``backend="batched"``
    :class:`BatchedMaritimeVecEnv`: a real SB3 ``VecEnv`` that drives one
    :class:`~maritime_env.core.SimulationCore` with B = n_envs (auto-reset, ``terminal_observation``,
    ``TimeLimit.truncated``, ``reset_infos``, ``seed()``). No per-env Python objects in the step; much faster.

``infos="full" | "minimal"``
    ``"full"`` (default): every sub-env's info carries the simulator's keys (``detections``, ``pose``, ``weather``,
    ``step``, ``locational_probabilities``, ``n_false_positives``, ``sun_elevation``, ``datum``) plus SB3's.
    ``"minimal"``: only what SB3 reads,
    ``TimeLimit.truncated`` (and ``terminal_observation`` when the episode ended); ``reset_infos`` are empty dicts.
    In the batched backend, building one dict of nine entries per sub-env and step costs about as much as the
    physics at n_envs = 1024, and plain PPO/MAPPO training needs none of them (the SuperSuit backend builds the full
    infos anyway and only filters them). What reads the simulator's keys
    (:class:`~sb3_erppo.dsa.AmbiguityObservation`, :class:`~sb3_erppo.dsa.DSACallback`,
    :func:`~sb3_erppo.search.evaluation.evaluate`) reads the batched backend's frame arrays (below) in either mode,
    and refuses a ``"minimal"`` VecEnv without them (SuperSuit's) by its ``infos_mode`` attribute.

Frame arrays (batched backend)
    ``venv.step_frames`` and ``venv.current_frames`` are :class:`~maritime_env.core.FrameArrays`: the simulator's
    info keys of every sub-env as arrays, whatever ``infos`` says, so that what reads detections, poses and weather
    (the DSA wrapper and callback, the evaluation) runs at minimal-info speed. ``step_frames``: the frames of the
    last step, what its infos hold (for an episode that ended, its terminal frame). ``current_frames``: the frames
    the observations just returned were made from (after the auto-reset; equal to ``step_frames`` except in the rows
    of an episode that ended, and after ``reset()`` the reset frames, which ``reset_infos`` hold). Wrappers forward
    the attributes (SB3's ``VecEnvWrapper.__getattr__``).

Arrays handed out
    Observations, states and the infos' arrays stay as they were for as long as anything holds them (the array, a
    view of it, a tensor made from it, a weak reference); the simulator writes a step's results either into fresh
    memory or into arrays of earlier steps that nothing refers to any more (:mod:`maritime_env._buffers`), which
    saves the page faults of fresh megabyte-sized arrays. Infos' arrays are read-only. A raw pointer taken from an
    array (``arr.ctypes.data``) holds no reference and, as with any freed array, must not outlive it.
"""

from __future__ import annotations

import functools
import gc
import warnings
from collections.abc import Sequence
from typing import Any

import cloudpickle
import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from maritime_env._buffers import BufferRing
from maritime_env.config import MaritimeSearchConfig, make_config
from maritime_env.core import FrameArrays, SimulationCore
from maritime_env.parallel_env import MaritimeSearchParallelEnv, build_spaces, render_rgb
from maritime_env.viewer import HumanViewer, import_pygame

__all__ = ["BACKENDS", "INFO_MODES", "BatchedMaritimeVecEnv", "SuperSuitVecEnv", "frames_source", "make_vec_env",
           "require_full_infos", "reset_infos_with_pose", "set_pod_provider"]

BACKENDS = ("supersuit", "batched")
INFO_MODES = ("full", "minimal")
_SB3_INFO_KEYS = ("TimeLimit.truncated", "terminal_observation")
_RESET_INFO_KEY = "_maritime_reset_info"


def _fresh_seed() -> int:
    return int(np.random.SeedSequence().generate_state(1)[0])


def _check_seed(seed: Any) -> int | None:
    if seed is None:
        return None
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed={seed!r}: allowed None or an integer >= 0")
    return int(seed)


def _check_infos_mode(infos: Any) -> str:
    if infos not in INFO_MODES:
        raise ValueError(f"infos={infos!r} is unknown: allowed {', '.join(map(repr, INFO_MODES))}")
    return infos


def require_full_infos(venv: Any, user: str) -> None:
    """Raise ``ValueError`` when ``venv`` (or a VecEnv it wraps) was built with ``infos="minimal"``: ``user`` reads
    the simulator's info keys, which such a VecEnv does not produce."""
    mode = getattr(venv, "infos_mode", "full")
    if mode != "full":
        raise ValueError(f"{user} reads the simulator's info keys (detections, pose, weather, step, "
                         "locational_probabilities): build the VecEnv with maritime_env.make_vec_env(..., infos='full'), "
                         f"got infos={mode!r}")


def frames_source(venv: Any) -> Any:
    """The VecEnv down a stack of VecEnv wrappers that hands out :class:`~maritime_env.core.FrameArrays`
    (``step_frames``, ``current_frames``: the batched backend; module docs), else None (read the infos then)."""
    env = venv
    while env is not None:
        if "step_frames" in vars(env):
            return env
        env = vars(env).get("venv")
    return None


def set_pod_provider(venv: Any, pod: Any) -> int:
    """Give every persons' belief map of a maritime VecEnv (batched or SuperSuit, under any VecEnv wrappers) the POD
    provider ``pod`` (:class:`maritime_env.belief.PODProvider`, a person's POD); returns how many oceans' maps it
    reached. The maps' POD tables are rebuilt from it. The vessel's map (``map_objects="all"``) keeps the vessel's
    :class:`~maritime_env.belief.SensorPOD`. Raises ``ValueError`` when the env keeps no belief map
    (``belief_map=False``)."""
    env = venv
    while env is not None and not hasattr(env, "core") and not hasattr(env, "_copies"):
        env = getattr(env, "venv", None)
    try:
        cores = [] if env is None else ([env.core] if hasattr(env, "core") else [c.core for c in env._copies()])
    except AttributeError as exc:  # SuperSuit copies in other processes
        raise ValueError(f"set_pod_provider: {exc}") from None
    maps = [core.belief for core in cores if core.belief is not None]
    if not maps:
        raise ValueError("set_pod_provider: this VecEnv keeps no belief map (belief_map=False, or not a maritime env)")
    for belief in maps:
        belief.pod = pod
    return sum(belief.n_envs for belief in maps)


def reset_infos_with_pose(venv: Any) -> list[dict[str, Any]] | None:
    """The latest reset infos of the first env down a stack of VecEnv wrappers whose reset infos carry each
    sub-env's ``"pose"`` (SB3's wrappers keep reset infos of their own that stay empty), else None."""
    env = venv
    while env is not None:
        infos = getattr(env, "reset_infos", None)
        if infos and len(infos) == venv.num_envs and all("pose" in info for info in infos):
            return list(infos)
        env = getattr(env, "venv", None)
    return None


def _indices(indices: VecEnvIndices, n: int) -> list[int]:
    if indices is None:
        return list(range(n))
    if isinstance(indices, (int, np.integer)):
        return [int(indices)]
    return [int(i) for i in indices]


# ====================================================================== batched backend
class _SubEnvView:
    """What ``env_method``/``get_attr`` see for one sub-env (UAV ``uav`` of copy ``env``) of the batched VecEnv."""

    def __init__(self, core: SimulationCore, env: int, uav: int) -> None:
        self.core, self.env_index, self.uav_index = core, env, uav
        self.config = core.config
        self.agent = f"uav_{uav}"

    def state(self) -> np.ndarray:
        return self.core.observe()[1][self.env_index]

    def camera_scene(self):
        return self.core.camera_scene(self.env_index, self.uav_index)

    def render(self) -> np.ndarray:
        return render_rgb(self.core, self.env_index)


class BatchedMaritimeVecEnv(VecEnv):
    """SB3 VecEnv running ``n_envs`` copies of the search in one vectorized core (parameter sharing over UAVs).

    :param config: the environment configuration.
    :param n_envs: number of environment copies B; ``num_envs = n_envs · n_uavs``.
    :param seed: base seed (copy b gets ``seed + b`` at the first reset); None draws one from OS entropy.
    :param render_mode: None, ``"rgb_array"`` or ``"human"`` (copy 0's picture in a pygame window; needs
        ``pip install sb3-erppo[human]`` at the first ``render()``, not here).
    :param infos: ``"full"`` (the simulator's keys in every info) or ``"minimal"`` (SB3's keys only; module docs).
    """

    def __init__(self, config: MaritimeSearchConfig, n_envs: int, seed: int | None = None,
                 render_mode: str | None = None, infos: str = "full") -> None:
        modes = MaritimeSearchParallelEnv.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode={render_mode!r} is unknown: allowed None, {', '.join(map(repr, modes))}")
        self._viewer: HumanViewer | None = None
        self.infos_mode = _check_infos_mode(infos)
        self.config = config
        self.core = SimulationCore(config, n_envs)
        self._state_ring = BufferRing()
        self.n_copies = n_envs
        self.n_uavs = config.n_uavs
        self._render_mode = render_mode
        observation_space, action_space = build_spaces(config, self.core)
        super().__init__(n_envs * config.n_uavs, observation_space, action_space)
        self._env_seeds: list[int | None] = [None] * n_envs
        self.seed(_fresh_seed() if seed is None else _check_seed(seed))
        self._actions: np.ndarray | None = None
        self._views = [_SubEnvView(self.core, i // self.n_uavs, i % self.n_uavs) for i in range(self.num_envs)]
        self.step_frames: FrameArrays | None = None  # module docs: "Frame arrays"
        self.current_frames: FrameArrays | None = None

    # ------------------------------------------------------------------ seeding / reset
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy b with ``seed + b`` at the next ``reset()``; returns the seed of every sub-env."""
        seed = _fresh_seed() if seed is None else _check_seed(seed)
        self._env_seeds = [seed + b for b in range(self.n_copies)]
        self._seeds = [seed + i // self.n_uavs for i in range(self.num_envs)]
        return list(self._seeds)

    def reset(self) -> VecEnvObs:
        options = [self._options[b * self.n_uavs] or None for b in range(self.n_copies)]
        self.core.reset(None, self._env_seeds, options)
        self._env_seeds = [None] * self.n_copies
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._infos(None)
        self.step_frames = self.current_frames = self.core.frame_arrays()
        return self._flatten(self.core.observation_arrays())

    def _flatten(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        # np.repeat(state, n_uavs, axis=0), written into an earlier step's array that nothing holds any more
        state = arrays["state"]
        states = self._state_ring.take((self.num_envs, state.shape[-1]), state.dtype)
        np.copyto(states.reshape(self.n_copies, self.n_uavs, -1), state[:, None, :])
        out = {"obs": arrays["obs"].reshape(self.num_envs, -1), "state": states}
        for key in ("map", "map_coarse"):
            if key in arrays:
                out[key] = arrays[key].reshape(self.num_envs, *arrays[key].shape[2:])
        return out

    # ------------------------------------------------------------------ step
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        # the step allocates thousands of short-lived, acyclic objects (info dicts, views): keep the cyclic GC from
        # scanning the whole heap (torch, SB3 …) in the middle of it; reference counting frees them as usual
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            return self._step_wait()
        finally:
            if gc_was_enabled:
                gc.enable()

    def _step_wait(self) -> VecEnvStepReturn:
        core, n_u = self.core, self.n_uavs
        if self.config.action_type == "continuous":
            actions = np.asarray(self._actions, dtype=np.float64).reshape(self.n_copies, n_u, 3)
        else:
            actions = np.asarray(self._actions).reshape(self.n_copies, n_u)
        self._actions = None
        core.step(actions)
        terminated, truncated = core.terminated, core.truncated
        done_envs = np.flatnonzero(terminated | truncated)
        infos = self._infos(None, truncated)
        self.step_frames = self.current_frames = core.frame_arrays()
        rewards = core.rewards.reshape(-1).copy()
        dones = np.repeat(terminated | truncated, n_u)
        arrays = core.observation_arrays()
        if done_envs.size:
            maps = [key for key in ("map", "map_coarse") if key in arrays]
            for b in done_envs.tolist():
                for u in range(n_u):
                    terminal = {"obs": arrays["obs"][b, u].copy(), "state": arrays["state"][b].copy()}
                    for key in maps:
                        terminal[key] = arrays[key][b, u].copy()
                    infos[b * n_u + u]["terminal_observation"] = terminal
            core.reset(done_envs)
            reset_infos = self._infos(done_envs)
            for j, b in enumerate(done_envs.tolist()):
                self.reset_infos[b * n_u:(b + 1) * n_u] = reset_infos[j * n_u:(j + 1) * n_u]
            self.current_frames = core.frame_arrays()
            arrays = core.observation_arrays()
        return self._flatten(arrays), rewards, dones, infos

    def _infos(self, env_indices: np.ndarray | None, time_limit_truncated: np.ndarray | None = None
               ) -> list[dict[str, Any]]:
        """Per-sub-env infos of the copies ``env_indices`` (all: None); with ``time_limit_truncated`` (B,) step
        infos, else reset infos."""
        if self.infos_mode == "full":
            return self.core.agent_infos(env_indices=env_indices, time_limit_truncated=time_limit_truncated)
        n = self.num_envs if env_indices is None else len(env_indices) * self.n_uavs
        if time_limit_truncated is None:
            return [{} for _ in range(n)]
        infos = list(map(dict.copy, [{"TimeLimit.truncated": False}] * n))
        for i in np.flatnonzero(np.repeat(np.asarray(time_limit_truncated, dtype=bool), self.n_uavs)).tolist():
            infos[i]["TimeLimit.truncated"] = True
        return infos

    # ------------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    @property
    def render_mode(self) -> str | None:  # type: ignore[override]
        return self._render_mode

    @render_mode.setter
    def render_mode(self, value: str | None) -> None:
        self._render_mode = value

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        idx = _indices(indices, self.num_envs)
        if attr_name == "render_mode":
            return [self._render_mode for _ in idx]
        views = self._views if hasattr(self, "_views") else None
        if views is not None and hasattr(views[0], attr_name):
            return [getattr(views[i], attr_name) for i in idx]
        if hasattr(self.config, attr_name):
            return [getattr(self.config, attr_name) for _ in idx]
        raise AttributeError(f"sub-envs have no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"cannot set {attr_name!r}: the batched sub-envs share one core; build a new env with the config you want"
        )

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        idx = _indices(indices, self.num_envs)
        if not hasattr(self._views[0], method_name):
            raise AttributeError(f"sub-envs have no method {method_name!r}: allowed state, camera_scene, render")
        return [getattr(self._views[i], method_name)(*method_args, **method_kwargs) for i in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in _indices(indices, self.num_envs)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [render_rgb(self.core, 0)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Copy 0's picture (mission map and camera frames): returned as RGB uint8 in ``"rgb_array"`` mode, shown in a
        pygame window in ``"human"`` mode (returns None). ``mode`` overrides ``render_mode`` for this call (SB3's
        ``render(mode="human")`` on an ``"rgb_array"`` env shows the frame, as SB3 does with OpenCV)."""
        if self._render_mode is None and mode is None:
            return None
        mode = mode or self._render_mode
        modes = MaritimeSearchParallelEnv.metadata["render_modes"]
        if mode not in modes:
            raise ValueError(f"mode={mode!r} is unknown: allowed None, {', '.join(map(repr, modes))}")
        if mode == "human":
            if self._viewer is None:
                import_pygame()  # fail before drawing a frame nobody can see
                self._viewer = HumanViewer(MaritimeSearchParallelEnv.metadata["name"],
                                           MaritimeSearchParallelEnv.metadata["render_fps"])
            self._viewer.show(render_rgb(self.core, 0))
            return None
        return render_rgb(self.core, 0)


# ====================================================================== SuperSuit backend
class _NestedResetInfos(BaseParallelWrapper):
    """Per-copy ParallelEnv wrapper: nests reset infos (see module docstring) and corrects the copy's seed."""

    def __init__(self, env: MaritimeSearchParallelEnv, seed_correction: int = 0) -> None:
        super().__init__(env)
        self.seed_correction = seed_correction

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            seed = seed + self.seed_correction
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {agent: {_RESET_INFO_KEY: info} for agent, info in infos.items()}

    def step(self, actions):
        return self.env.step(actions)

    def state(self) -> np.ndarray:
        return self.env.state()


def _make_copy(blob: bytes, seed_correction: int):
    import supersuit

    return supersuit.pettingzoo_env_to_vec_env_v1(_NestedResetInfos(cloudpickle.loads(blob), seed_correction))


class SuperSuitVecEnv(VecEnvWrapper):
    """The SuperSuit parameter-sharing VecEnv with SB3's time-limit, seeding and reset-info conventions fixed.

    Build it with :func:`make_vec_env` (``backend="supersuit"``).
    """

    def __init__(self, venv, n_copies: int, config: MaritimeSearchConfig, seed: int | None, in_process: bool,
                 infos: str = "full") -> None:
        self.infos_mode = _check_infos_mode(infos)
        self._render_mode_value = venv.render_mode
        self.config = config
        self.n_copies = n_copies
        self.n_uavs = config.n_uavs
        self._in_process = in_process
        super().__init__(venv)
        self._base_seed: int | None = None
        self.seed(seed)

    @property
    def _inner(self):  # the gymnasium-style concat env below SuperSuit's SB3 wrapper (5-tuple step)
        return self.venv.venv

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy b with ``seed + b`` at the next ``reset()``; returns the seed of every sub-env."""
        seed = _fresh_seed() if seed is None else _check_seed(seed)
        self._base_seed = seed
        self._seeds = [seed + i // self.n_uavs for i in range(self.num_envs)]
        return list(self._seeds)

    def reset(self) -> VecEnvObs:
        options = self._options[0] or None
        obs, infos = self._inner.reset(seed=self._base_seed, options=options)
        self._base_seed = None
        self._reset_seeds()
        self._reset_options()
        if hasattr(self._inner, "idx_starts"):  # ProcConcatVec returns its reset infos compressed, per process
            from supersuit.vector.multiproc_vec import decompress_info

            infos = decompress_info(self.num_envs, self._inner.idx_starts, infos)
        self.reset_infos = [info.get(_RESET_INFO_KEY, info) for info in infos]
        if self.infos_mode == "minimal":
            self.reset_infos = [{} for _ in self.reset_infos]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._inner.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminations, truncations, infos = self._inner.step_wait()
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        dones = terminations | truncations
        for i, info in enumerate(infos):
            reset_info = info.pop(_RESET_INFO_KEY, None)
            if reset_info is not None:
                self.reset_infos[i] = reset_info if self.infos_mode == "full" else {}
            info["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
        if self.infos_mode == "minimal":
            infos = [{k: info[k] for k in _SB3_INFO_KEYS if k in info} for info in infos]
        return obs, np.asarray(rewards, dtype=np.float32), dones, list(infos)

    # ------------------------------------------------------------------ plumbing
    def _copies(self) -> list[MaritimeSearchParallelEnv]:
        if not self._in_process:
            raise AttributeError("sub-env attributes are only reachable with num_cpus <= 1 (in-process copies)")
        return [markov.par_env.env for markov in self._inner.vec_envs]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        idx = _indices(indices, self.num_envs)
        if attr_name == "render_mode":
            return [self._render_mode_value for _ in idx]
        if hasattr(self.config, attr_name):
            return [getattr(self.config, attr_name) for _ in idx]
        copies = self._copies()
        return [getattr(copies[i // self.n_uavs], attr_name) for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        copies = self._copies()
        for b in sorted({i // self.n_uavs for i in _indices(indices, self.num_envs)}):
            setattr(copies[b], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        copies = self._copies()
        out = []
        for i in _indices(indices, self.num_envs):
            env = copies[i // self.n_uavs]
            if method_name == "camera_scene":
                out.append(env.camera_scene(env.possible_agents[i % self.n_uavs]))
            else:
                out.append(getattr(env, method_name)(*method_args, **method_kwargs))
        return out

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in _indices(indices, self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        return self._inner.render()

    def close(self) -> None:
        self._inner.close()


def _supersuit_vec_env(config: MaritimeSearchConfig, n_envs: int, seed: int | None, num_cpus: int,
                       render_mode: str | None, infos: str = "full") -> SuperSuitVecEnv:
    from supersuit.vector import MakeCPUAsyncConstructor
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    par_env = MaritimeSearchParallelEnv(config, render_mode=render_mode)
    blob = cloudpickle.dumps(par_env)
    n_cpus = min(num_cpus, n_envs)
    if n_cpus <= 1:
        corrections = [0] * n_envs
    else:  # ProcConcatVec gives process p seed s+p, and its ConcatVecEnv adds the local index j
        per_cpu = (n_envs + n_cpus - 1) // n_cpus
        corrections = [g - (g // per_cpu) - (g % per_cpu) for g in range(n_envs)]
    env_fns = [functools.partial(_make_copy, blob, c) for c in corrections]
    observation_space = par_env.observation_space(par_env.possible_agents[0])
    action_space = par_env.action_space(par_env.possible_agents[0])
    concat = MakeCPUAsyncConstructor(n_cpus)(env_fns, observation_space, action_space)
    return SuperSuitVecEnv(SB3VecEnvWrapper(concat), n_envs, config, seed, in_process=n_cpus <= 1, infos=infos)


def make_vec_env(n_envs: int, seed: int | None = None, backend: str = "supersuit", num_cpus: int = 0,
                 infos: str = "full", **config: Any) -> VecEnv:
    """An SB3 VecEnv with one sub-env per UAV of ``n_envs`` environment copies (parameter sharing).

    :param n_envs: environment copies; ``num_envs = n_envs · n_uavs``.
    :param seed: base seed, copy b gets ``seed + b`` at the first reset (None: drawn from OS entropy, still
        distinct per copy).
    :param backend: ``"supersuit"`` (PettingZoo + SuperSuit, fixed for SB3) or ``"batched"`` (one vectorized core).
    :param num_cpus: SuperSuit worker processes (0/1 = in process); the batched backend is single-process.
    :param infos: ``"full"`` (default: the simulator's keys in every sub-env's info) or ``"minimal"`` (only SB3's
        ``TimeLimit.truncated`` / ``terminal_observation``: with ``backend="batched"`` the fast choice for plain
        PPO/MAPPO training).
    :param config: ``preset=`` (name or config, default "paper"), ``render_mode=``, and any
        :class:`~maritime_env.config.MaritimeSearchConfig` field.
    """
    if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
        raise ValueError(f"n_envs={n_envs!r}: allowed an integer >= 1")
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown: allowed {', '.join(map(repr, BACKENDS))}")
    if not isinstance(num_cpus, (int, np.integer)) or isinstance(num_cpus, bool) or num_cpus < 0:
        raise ValueError(f"num_cpus={num_cpus!r}: allowed an integer >= 0")
    seed = _check_seed(seed)
    _check_infos_mode(infos)
    preset = config.pop("preset", "paper")
    render_mode = config.pop("render_mode", None)
    cfg = make_config(preset, **config)
    if backend == "batched":
        if num_cpus > 1:
            warnings.warn(f"num_cpus={num_cpus} is ignored by backend='batched' (single process, vectorized)",
                          stacklevel=2)
        return BatchedMaritimeVecEnv(cfg, int(n_envs), seed=seed, render_mode=render_mode, infos=infos)
    return _supersuit_vec_env(cfg, int(n_envs), seed, int(num_cpus), render_mode, infos)

