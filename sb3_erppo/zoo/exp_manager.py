"""rl_zoo3 integration: ERPPO, MAPPO and the maritime simulator inside rl-baselines3-zoo's ExperimentManager.

Nothing of rl_zoo3 is forked. The launcher (``sb3_erppo.train``):

1. registers the algorithms in ``rl_zoo3.utils.ALGOS`` (the dict that both ``rl_zoo3.train`` and the experiment
   manager read): ``erppo`` and ``mappo`` (both :class:`~sb3_erppo.ERPPO`; ``mappo`` is the term-off configuration
   with the MAPPO recipe, set in ``hyperparams/mappo.yml``) and ``ddqn`` (:class:`~sb3_erppo.baselines.DoubleDQN`);
2. registers the gymnasium ids ``MaritimeSearch-v0`` (continuous actions) and ``MaritimeSearchDiscrete-v0``
   (discrete), so that rl_zoo3's id check and ``--env`` work;
3. replaces ``rl_zoo3.train.ExperimentManager`` by :class:`MaritimeExperimentManager`, a subclass that fixes what the
   zoo cannot know about a parameter-sharing multi-agent env:

   - the VecEnv is ``maritime_env.make_vec_env`` (one sub-env per UAV, ``num_envs = n_envs × n_uavs``), wrapped in a
     ``VecMonitor`` (monitor files in the run folder, as the zoo's plots expect); the YAML/CLI ``env_kwargs`` are
     simulator config overrides, plus ``backend`` (``"batched"`` by default, or ``"supersuit"``);
   - ``--eval-freq`` / ``--save-freq`` are environment steps as SB3 counts them (``num_timesteps``), so the zoo's
     division by ``n_envs`` becomes a division by ``n_envs × n_uavs``;
   - the evaluation env gets its own seed (``seed + 10_000``), so it never replays the training episodes;
   - ``er_coef`` and ``ambiguity_threshold`` accept ``lin_<value>`` schedules like ``learning_rate``;
   - a ``dsa:`` block in the YAML sets up the DSA learner (survey + fit, or a saved learner), the ambiguity
     observation wrapper and the :class:`~sb3_erppo.dsa.DSACallback` that retrains it; the learner is saved
     in the run folder (``dsa_learner.pt``) for ``enjoy`` and for resumed runs;
   - unknown hyperparameters and values of the wrong type fail before anything is built, naming the file, the key
     and what is allowed.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from functools import partial
from typing import Any

import gymnasium as gym
from rl_zoo3 import utils as zoo_utils
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import SimpleLinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_erppo.ddqn.ddqn import DoubleDQN
from sb3_erppo.erppo.erppo import ERPPO

HYPERPARAMS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "hyperparams")

#: gymnasium id -> simulator config overrides
MARITIME_ENV_IDS: dict[str, dict[str, Any]] = {
    "MaritimeSearch-v0": {"action_type": "continuous"},
    "MaritimeSearchDiscrete-v0": {"action_type": "discrete"},
}

#: seeds of evaluation envs are offset by this, so evaluation never replays training episodes
EVAL_SEED_OFFSET = 10_000

#: hyperparameter keys that rl_zoo3 consumes itself (not constructor arguments of the algorithm)
ZOO_KEYS = frozenset(
    {
        "n_envs",
        "n_timesteps",
        "policy",
        "normalize",
        "env_wrapper",
        "vec_env_wrapper",
        "callback",
        "frame_stack",
        "monitor_kwargs",
        "env_kwargs",
        "dsa",
    }
)

#: keys of the YAML ``dsa:`` block and their defaults
DSA_DEFAULTS: dict[str, Any] = {
    "learner": None,  # path to a saved DSALearner; None: survey + fit at the start of the run
    "survey_samples": 20_000,
    "survey_seed": 0,
    "detector": "analytic",
    "hidden_sizes": (128, 128),
    "fit_epochs": 30,
    "fit_batch_size": 1024,
    "weight_decay": 1e-5,
    "neighbourhood": 10.0,
    "default_value": 0.5,
    "retrain_freq": 50_000,
    "retrain_epochs": 2,
    "buffer_size": 200_000,
    "min_records": 1_000,
}

SCHEDULE_KEYS = ("er_coef", "ambiguity_threshold")


def _not_single_agent(**kwargs: Any) -> gym.Env:
    raise ValueError(
        "MaritimeSearch-v0 / MaritimeSearchDiscrete-v0 are multi-agent (one sub-env per UAV): build them with "
        "maritime_env.make_vec_env(...) or train through `python -m sb3_erppo.train`, not gym.make()"
    )


def register_envs() -> None:
    """Register the gymnasium ids (idempotent)."""
    for env_id in MARITIME_ENV_IDS:
        if env_id not in gym.envs.registry:
            gym.register(env_id, entry_point="sb3_erppo.zoo.exp_manager:_not_single_agent")


def sample_erppo_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """rl_zoo3's PPO search space plus ERPPO's coefficient, threshold and gating (for ``-optimize``)."""
    from rl_zoo3.hyperparams_opt import sample_ppo_params

    params = sample_ppo_params(trial, n_actions, n_envs, additional_args)
    params["er_coef"] = trial.suggest_float("er_coef", 1e-3, 10.0, log=True)
    params["ambiguity_threshold"] = trial.suggest_float("ambiguity_threshold", 0.1, 0.9)
    params["er_gating"] = trial.suggest_categorical("er_gating", ["batch", "sample"])
    return params


def register_algos() -> None:
    """Add ERPPO, MAPPO and Double DQN to rl_zoo3's algorithm table (the object the zoo reads), and their
    hyperparameter samplers to the optimizer's tables (``-optimize``)."""
    from rl_zoo3 import hyperparams_opt

    zoo_utils.ALGOS["erppo"] = ERPPO
    zoo_utils.ALGOS["mappo"] = ERPPO
    zoo_utils.ALGOS["ddqn"] = DoubleDQN
    hyperparams_opt.HYPERPARAMS_SAMPLER["erppo"] = sample_erppo_params
    hyperparams_opt.HYPERPARAMS_SAMPLER["mappo"] = hyperparams_opt.HYPERPARAMS_SAMPLER["ppo"]  # term stays off
    hyperparams_opt.HYPERPARAMS_SAMPLER["ddqn"] = hyperparams_opt.HYPERPARAMS_SAMPLER["dqn"]
    for algo, like in (("erppo", "ppo"), ("mappo", "ppo"), ("ddqn", "dqn")):
        hyperparams_opt.HYPERPARAMS_CONVERTER[algo] = hyperparams_opt.HYPERPARAMS_CONVERTER[like]


def is_maritime(env_id: str) -> bool:
    return env_id in MARITIME_ENV_IDS


def n_uavs_of(env_kwargs: dict[str, Any] | None) -> int:
    """Number of UAVs (sub-envs per env) for these simulator overrides."""
    import maritime_env

    config_kwargs = {k: v for k, v in (env_kwargs or {}).items() if k != "backend"}
    preset = config_kwargs.pop("preset", "paper")
    return int(maritime_env.make_config(preset, **config_kwargs).n_uavs)


def make_maritime_vec_env(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any] | None,
    monitor_dir: str | None = None,
    monitor_name: str = "vec",
) -> VecEnv:
    """The parameter-sharing VecEnv for a registered maritime id, with a VecMonitor (``<monitor_name>.monitor.csv``)."""
    import maritime_env

    kwargs = {**MARITIME_ENV_IDS[env_id], **(env_kwargs or {})}
    backend = kwargs.pop("backend", "batched")
    venv = maritime_env.make_vec_env(n_envs, seed=seed, backend=backend, **kwargs)
    filename = None
    if monitor_dir is not None:
        os.makedirs(monitor_dir, exist_ok=True)
        filename = os.path.join(monitor_dir, monitor_name)
    return VecMonitor(venv, filename=filename)


def _allowed_type(default: Any, key: str, value: Any) -> str | None:
    """None if ``value`` fits the constructor default's type, else a description of what is allowed."""
    if default is inspect.Parameter.empty or default is None or value is None:
        return None
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "a boolean"
    if isinstance(default, int):
        return None if isinstance(value, int) and not isinstance(value, bool) else "an integer"
    if isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return None
        if isinstance(value, str) and value.startswith("lin_"):
            try:
                float(value.split("_", 1)[1])
                return None
            except ValueError:
                pass
        if callable(value):
            return None
        return "a number (or a 'lin_<number>' schedule)"
    if isinstance(default, str):
        return None if isinstance(value, str) else "a string"
    return None


def validate_hyperparameters(algo_class: type, hyperparams: dict[str, Any], source: str) -> None:
    """Raise ``ValueError`` for an unknown key or a value of the wrong type, naming the file and the key."""
    signature = inspect.signature(algo_class.__init__)
    parameters = {name: p for name, p in signature.parameters.items() if name not in ("self", "env", "_init_setup_model")}
    allowed = sorted(set(parameters) | ZOO_KEYS)
    for key, value in hyperparams.items():
        if key in ZOO_KEYS:
            continue
        if key not in parameters:
            raise ValueError(
                f"{source}: unknown hyperparameter {key!r} for {algo_class.__name__}; allowed keys are {allowed}"
            )
        problem = _allowed_type(parameters[key].default, key, value)
        if problem is not None:
            raise ValueError(f"{source}: hyperparameter {key!r}={value!r} has the wrong type; it must be {problem}")
    dsa = hyperparams.get("dsa")
    if dsa is not None:
        if not isinstance(dsa, dict):
            raise ValueError(f"{source}: 'dsa' must be a mapping with keys {sorted(DSA_DEFAULTS)}, got {dsa!r}")
        unknown = sorted(set(dsa) - set(DSA_DEFAULTS))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown} in 'dsa'; allowed keys are {sorted(DSA_DEFAULTS)}")


#: for an env id our YAMLs do not cover, ERPPO/MAPPO start from rl_zoo3's PPO entry and DDQN from its DQN entry
ZOO_FALLBACK = {"erppo": "ppo", "mappo": "ppo", "ddqn": "dqn"}


def default_config(algo: str, env_id: str) -> str | None:
    """The packaged YAML of ``algo`` if it has an entry for ``env_id``, else rl_zoo3's YAML of the algorithm ERPPO,
    MAPPO or DDQN extends (so ``--algo erppo --env CartPole-v1`` trains with the zoo's tuned PPO settings and the
    ER term on), else None (rl_zoo3's own default)."""
    import yaml
    from rl_zoo3 import exp_manager

    packaged = os.path.join(HYPERPARAMS_DIR, f"{algo}.yml")
    if os.path.exists(packaged):
        with open(packaged) as handle:
            if env_id in (yaml.safe_load(handle) or {}):
                return packaged
    if algo in ZOO_FALLBACK:
        zoo_file = os.path.join(os.path.dirname(exp_manager.__file__), "hyperparams", f"{ZOO_FALLBACK[algo]}.yml")
        if os.path.exists(zoo_file):
            return zoo_file
    return packaged if os.path.exists(packaged) else None


def _chain(first: Callable[[VecEnv], VecEnv] | None, second: Callable[[VecEnv], VecEnv]) -> Callable[[VecEnv], VecEnv]:
    if first is None:
        return second
    return lambda venv: second(first(venv))


class MaritimeExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, taught about the parameter-sharing maritime VecEnv and the DSA learner."""

    def __init__(self, args: Any, algo: str, env_id: str, *positional: Any, **kwargs: Any) -> None:
        if kwargs.get("config") is None:
            kwargs["config"] = default_config(algo, env_id)
        super().__init__(args, algo, env_id, *positional, **kwargs)
        self.dsa_settings: dict[str, Any] | None = None
        self.dsa_learner: Any = None

    @property
    def _maritime(self) -> bool:
        return is_maritime(self.env_name.gym_id)

    # --- hyperparameters ------------------------------------------------------------------------------------
    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        self.raw_hyperparams = dict(saved_hyperparams)
        validate_hyperparameters(zoo_utils.ALGOS[self.algo], hyperparams, f"{self.config} [{self.env_name.gym_id}]")
        return hyperparams, saved_hyperparams

    @staticmethod
    def _preprocess_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
        hyperparams = ExperimentManager._preprocess_schedules(hyperparams)
        for key in SCHEDULE_KEYS:
            value = hyperparams.get(key)
            if isinstance(value, str):
                kind, _, initial = value.partition("_")
                if kind != "lin":
                    raise ValueError(f"hyperparameter {key!r}={value!r}: the only schedule is 'lin_<initial value>'")
                hyperparams[key] = SimpleLinearSchedule(float(initial))
        return hyperparams

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):  # type: ignore[no-untyped-def]
        dsa = hyperparams.pop("dsa", None)
        hyperparams, env_wrapper, callbacks, vec_env_wrapper = super()._preprocess_hyperparams(hyperparams)
        if dsa is not None and self._maritime:
            self.dsa_settings = {**DSA_DEFAULTS, **dsa}
            learner = self._make_dsa_learner(self.dsa_settings)
            from sb3_erppo.dsa.callbacks import DSACallback
            from sb3_erppo.dsa.wrappers import AmbiguityObservation

            wrapper = partial(
                AmbiguityObservation,
                learner=learner,
                neighbourhood=float(self.dsa_settings["neighbourhood"]),
                default_value=float(self.dsa_settings["default_value"]),
            )
            vec_env_wrapper = _chain(vec_env_wrapper, wrapper)
            callbacks.append(
                DSACallback(
                    learner,
                    retrain_freq=int(self.dsa_settings["retrain_freq"]),
                    buffer_size=int(self.dsa_settings["buffer_size"]),
                    epochs=int(self.dsa_settings["retrain_epochs"]),
                    min_records=int(self.dsa_settings["min_records"]),
                    save_path=self.save_path,  # dsa_learner.pt and dsa_buffer.npz next to the model
                    seed=int(self.seed),
                    verbose=self.verbose,
                )
            )
        return hyperparams, env_wrapper, callbacks, vec_env_wrapper

    def _make_dsa_learner(self, settings: dict[str, Any]) -> Any:
        from sb3_erppo.dsa import DSALearner, survey

        if settings["learner"]:
            learner = DSALearner.load(settings["learner"])
            print(f"DSA: loaded learner {settings['learner']}")
        else:
            # The survey places the cameras itself: the action type does not matter to it.
            config = {k: v for k, v in (self.env_kwargs or {}).items() if k not in ("backend", "action_type")}
            preset = config.pop("preset", "paper")
            print(f"DSA: surveying {settings['survey_samples']} poses ({settings['detector']} detector)")
            dataset = survey(
                n_samples=int(settings["survey_samples"]),
                preset=preset,
                detector=settings["detector"],
                seed=int(settings["survey_seed"]),
                progress=self.verbose > 0,
                **config,
            )
            learner = DSALearner(hidden_sizes=tuple(settings["hidden_sizes"]))
            history = learner.fit(
                dataset,
                epochs=int(settings["fit_epochs"]),
                batch_size=int(settings["fit_batch_size"]),
                weight_decay=float(settings["weight_decay"]),
            )
            last = {k: v[-1] for k, v in history.items() if isinstance(v, list) and v}
            print(f"DSA: fitted on {len(dataset)} records: {last}")
        os.makedirs(self.save_path, exist_ok=True)
        learner.save(os.path.join(self.save_path, "dsa_learner.pt"))
        self.dsa_learner = learner
        return learner

    # --- environments and callbacks --------------------------------------------------------------------------
    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        if not self._maritime:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        log_dir = None if eval_env or no_log else self.save_path
        env_kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
        seed = None if self.seed is None else int(self.seed) + (EVAL_SEED_OFFSET if eval_env else 0)
        venv = make_maritime_vec_env(self.env_name.gym_id, n_envs, seed, env_kwargs, monitor_dir=log_dir)
        if self.vec_env_wrapper is not None:
            venv = self.vec_env_wrapper(venv)
        return self._maybe_normalize(venv, eval_env)

    def create_callbacks(self) -> None:
        if not self._maritime:
            return super().create_callbacks()
        # The zoo divides eval/save frequencies by n_envs; our VecEnv steps n_envs × n_uavs sub-envs at once.
        n_envs = self.n_envs
        self.n_envs = n_envs * n_uavs_of(self.env_kwargs)
        try:
            super().create_callbacks()
        finally:
            self.n_envs = n_envs
        # SB3's CheckpointCallback writes files in place; ours writes them atomically, with the DSA learner and
        # buffer and the run's configuration, and a manifest that `--resume` reads.
        from stable_baselines3.common.callbacks import CheckpointCallback

        from sb3_erppo.dsa.callbacks import DSACallback
        from sb3_erppo.common.checkpoints import AtomicCheckpointCallback

        dsa_callback = next((c for c in self.callbacks if isinstance(c, DSACallback)), None)
        for i, callback in enumerate(self.callbacks):
            if isinstance(callback, CheckpointCallback):
                self.callbacks[i] = AtomicCheckpointCallback(
                    save_freq=callback.save_freq,
                    save_path=callback.save_path,
                    name_prefix=callback.name_prefix,
                    dsa_callback=dsa_callback,
                    config=self.run_config(callback.save_freq),
                    verbose=callback.verbose,
                )
        return None

    def objective(self, trial: Any) -> float:
        if not self._maritime:
            return super().objective(trial)
        # The zoo derives the evaluation interval as n_timesteps / n_evaluations / n_envs VecEnv steps; scaling
        # n_evaluations by the UAVs per env makes it count env steps as SB3 does (see create_callbacks).
        n_evaluations = self.n_evaluations
        self.n_evaluations = int(n_evaluations) * n_uavs_of(self.env_kwargs)
        try:
            return super().objective(trial)
        finally:
            self.n_evaluations = n_evaluations

    def run_config(self, save_freq: int) -> dict[str, Any]:
        """What ``--resume`` needs to rebuild the run (JSON-serializable)."""
        return {
            "algo": self.algo,
            "env_id": self.env_name.gym_id,
            "n_envs": self.n_envs,
            "seed": self.seed,
            "n_timesteps": self.n_timesteps,
            "env_kwargs": dict(self.env_kwargs or {}),
            "hyperparams": dict(self.raw_hyperparams),
            "dsa": self.dsa_settings,
            "save_freq": save_freq,
            "tensorboard_log": self.tensorboard_log,
        }


def install() -> None:
    """Register everything and make ``rl_zoo3.train`` use :class:`MaritimeExperimentManager`."""
    import rl_zoo3.train as zoo_train

    register_envs()
    register_algos()
    zoo_train.ExperimentManager = MaritimeExperimentManager  # type: ignore[misc]


__all__ = [
    "MARITIME_ENV_IDS",
    "MaritimeExperimentManager",
    "install",
    "is_maritime",
    "make_maritime_vec_env",
    "register_algos",
    "register_envs",
    "validate_hyperparameters",
]
