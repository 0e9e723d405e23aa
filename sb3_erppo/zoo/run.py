"""One run builder: an algorithm name, an env id and hyperparameters become the VecEnv stack, the model, the DSA
learner and the callbacks of a training run.

Every command builds its run here: ``python -m sb3_erppo.train`` (through rl_zoo3's ExperimentManager, which
delegates the maritime envs to this module), ``enjoy``, ``resume``, ``demo`` and ``benchmarks/learning.py``. So a
number in the benchmark comes from the same stack a user trains.

Meanings fixed here, once:

- ``n_envs`` counts **oceans** (independent simulated scenes), in the YAMLs, on the command line and in
  :class:`RunSpec`. Each ocean has ``n_uavs`` agents, and the VecEnv has ``n_envs × n_uavs`` sub-envs, one per UAV
  (parameter sharing); that product is SB3's ``num_envs`` (:attr:`RunSpec.num_envs`), and SB3's ``num_timesteps``
  counts agent-steps. ``--eval-freq`` and ``--save-freq`` are agent-steps, like ``-n``.
- ``--algo mappo`` is ERPPO with the entropy term off (``er_coef = 0``), whatever YAML it reads; asking it for a
  term raises.
- The stack, from the simulator up: the batched VecEnv with ``infos="minimal"`` (or SuperSuit's, with full infos) →
  :class:`~sb3_erppo.dsa.AmbiguityObservation` (directly on the simulator, whose frame arrays, or reset infos, carry
  each new episode's pose and weather) → ``VecMonitor`` →
  the YAML's ``vec_env_wrapper`` list → ``VecNormalize`` (``normalize``; M̂ is never normalized).
- The defaults of the YAML ``dsa:`` block are the defaults of the functions they feed (:class:`DSASettings`).
- Evaluation envs are seeded ``seed + EVAL_SEED_OFFSET``, so evaluation never replays training episodes.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize, sync_envs_normalization

from maritime_env.config import V0_OVERRIDES
from sb3_erppo.dsa import AmbiguityObservation, DSACallback, DSALearner, survey
from sb3_erppo.dsa.wrappers import AMBIGUITY_KEY

__all__ = [
    "EVAL_SEED_OFFSET",
    "HYPERPARAMS_DIR",
    "LEGACY_DEFAULT_AMBIGUITY",
    "MARITIME_ENV_IDS",
    "DSASettings",
    "Run",
    "RunSpec",
    "algo_class",
    "build_run",
    "check_term_off",
    "convert_schedules",
    "default_config",
    "maritime_vec_env",
    "saved_observation_space",
    "validate_hyperparameters",
]

HYPERPARAMS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "hyperparams")

#: gymnasium id -> simulator config overrides. v1 (the belief map in the observation, the POS reward) is the current
#: interface; v0 keeps the first release's observation and detection-count reward (maritime_env.config.V0_OVERRIDES),
#: so that runs saved with it load and play as they were trained.
MARITIME_ENV_IDS: dict[str, dict[str, Any]] = {
    "MaritimeSearch-v1": {"action_type": "continuous"},
    "MaritimeSearchDiscrete-v1": {"action_type": "discrete"},
    "MaritimeSearch-v0": {"action_type": "continuous", **V0_OVERRIDES},
    "MaritimeSearchDiscrete-v0": {"action_type": "discrete", **V0_OVERRIDES},
}

#: seeds of evaluation envs are offset by this, so evaluation never replays training episodes
EVAL_SEED_OFFSET = 10_000

#: what the ambiguity key held for an unknown M̂ in 0.1 (AmbiguityObservation's ``default_value``), with the key's space
#: Box(0, 1); 0.2 holds :data:`~sb3_erppo.erppo.erppo.UNKNOWN_AMBIGUITY` (−1) and Box(−1, 1). A run saved by 0.1 keeps
#: its value (:meth:`RunSpec.for_saved_model`), so that its model loads and sees what it was trained on.
LEGACY_DEFAULT_AMBIGUITY = 0.5

#: hyperparameter keys that the workflow consumes itself (not constructor arguments of the algorithm)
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
        "kickstart",
    }
)

#: ERPPO's coefficients that accept ``lin_<value>`` schedules, like ``learning_rate`` and ``clip_range`` in the zoo
SCHEDULE_KEYS = ("er_coef", "ambiguity_threshold")

#: for an env id our YAMLs do not cover, ERPPO/MAPPO start from rl_zoo3's PPO entry and DDQN from its DQN entry
ZOO_FALLBACK = {"erppo": "ppo", "mappo": "ppo", "ddqn": "dqn"}


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The class behind an ``--algo`` name: ``erppo`` and ``mappo`` (both :class:`~sb3_erppo.ERPPO`), ``ddqn``
    (:class:`~sb3_erppo.ddqn.DoubleDQN`) and rl_zoo3's own names (``ppo``, ``sac``, ``dqn``, ...)."""
    from rl_zoo3.utils import ALGOS

    from sb3_erppo.ddqn import DoubleDQN
    from sb3_erppo.erppo import ERPPO

    ours: dict[str, type[BaseAlgorithm]] = {"erppo": ERPPO, "mappo": ERPPO, "ddqn": DoubleDQN}
    if algo in ours:
        return ours[algo]
    if algo in ALGOS:
        return ALGOS[algo]
    raise ValueError(f"unknown algorithm {algo!r}; choose one of {sorted(set(ours) | set(ALGOS))}")


def is_maritime(env_id: str) -> bool:
    return env_id in MARITIME_ENV_IDS


# ---------------------------------------------------------------------------------------------------------------
# the DSA block
# ---------------------------------------------------------------------------------------------------------------
def _default(function: Callable[..., Any], name: str) -> Any:
    """The default of ``function``'s parameter ``name``: the one place that default is written."""
    return inspect.signature(function).parameters[name].default


@dataclass(frozen=True)
class DSASettings:
    """The YAML ``dsa:`` block: how the run gets its DSA learner, how the observation carries M̂, and how the learner
    is retrained. Each default is read from the function the setting is passed to, so it is written once."""

    learner: str | None = None
    """Path of a saved :class:`~sb3_erppo.DSALearner`; None: survey and fit one at the start of the run."""
    survey_samples: int = _default(survey, "n_samples")
    """Records of the initial survey (:func:`~sb3_erppo.survey`'s ``n_samples``)."""
    survey_seed: int = _default(survey, "seed")
    detector: str = _default(survey, "detector")
    """The survey's detector: ``"analytic"`` or ``"image"``."""
    hidden_sizes: tuple[int, ...] = _default(DSALearner.__init__, "hidden_sizes")
    fit_epochs: int = _default(DSALearner.fit, "epochs")
    fit_batch_size: int = _default(DSALearner.fit, "batch_size")
    """Minibatch of the initial fit and of every retraining."""
    weight_decay: float = _default(DSALearner.fit, "weight_decay")
    """The paper's λ, in the initial fit and in every retraining."""
    neighbourhood: float = _default(AmbiguityObservation.__init__, "neighbourhood")
    default_value: float | None = _default(AmbiguityObservation.__init__, "default_value")
    """What the key holds for an unknown M̂: None, −1 (masked by ERPPO); a run saved by 0.1 used 0.5."""
    retrain_freq: int = _default(DSACallback.__init__, "retrain_freq")
    """Agent-steps between retrainings."""
    retrain_epochs: int = _default(DSACallback.__init__, "epochs")
    buffer_size: int = _default(DSACallback.__init__, "buffer_size")
    min_records: int = _default(DSACallback.__init__, "min_records")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], source: str = "dsa") -> DSASettings:
        """The settings of a YAML ``dsa:`` mapping; an unknown key or a value of the wrong type raises, naming it."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f"{source}: 'dsa' must be a mapping with keys {sorted(cls.keys())}, got {mapping!r}")
        unknown = sorted(set(mapping) - set(cls.keys()))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown} in 'dsa'; allowed keys are {sorted(cls.keys())}")
        values: dict[str, Any] = {}
        for key, value in mapping.items():
            default = getattr(cls, key)
            if key == "learner":
                if value is not None and not isinstance(value, (str, os.PathLike)):
                    raise ValueError(f"{source}: dsa.learner={value!r} must be a file path or None")
                values[key] = None if value is None else os.fspath(value)
            elif key == "hidden_sizes":
                values[key] = tuple(int(h) for h in value)
            elif isinstance(default, bool) or not isinstance(default, (int, float, str)):
                values[key] = value
            elif isinstance(default, str):
                if not isinstance(value, str):
                    raise ValueError(f"{source}: dsa.{key}={value!r} must be a string")
                values[key] = value
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"{source}: dsa.{key}={value!r} must be a number")
                if isinstance(default, int) and float(value) != int(value):
                    raise ValueError(f"{source}: dsa.{key}={value!r} must be an integer")
                values[key] = type(default)(value)
        return cls(**values)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "hidden_sizes": list(self.hidden_sizes)}

    def make_learner(self, survey_config: Mapping[str, Any], progress: bool = False, verbose: int = 0,
                     device: str = "cpu") -> DSALearner:
        """Load :attr:`learner`, or survey the simulator with ``survey_config`` (a preset name under ``"preset"``
        and config overrides) and fit a new learner, on ``device`` (the run's: ``"auto"`` is CUDA when there is one;
        the survey stays on the CPU)."""
        device = learner_device(device)
        if self.learner:
            learner = DSALearner.load(self.learner, device=device)
            if verbose:
                print(f"DSA: loaded learner {self.learner}")
            return learner
        config = dict(survey_config)
        preset = config.pop("preset", "paper")
        if verbose:
            print(f"DSA: surveying {self.survey_samples} poses ({self.detector} detector)")
        dataset = survey(n_samples=self.survey_samples, preset=preset, detector=self.detector, seed=self.survey_seed,
                         progress=progress, **config)
        learner = DSALearner(hidden_sizes=self.hidden_sizes, device=device)
        history = learner.fit(dataset, epochs=self.fit_epochs, batch_size=self.fit_batch_size,
                              weight_decay=self.weight_decay, progress=progress)
        if verbose:
            last = {k: v[-1] for k, v in history.items() if isinstance(v, list) and v}
            print(f"DSA: fitted on {len(dataset)} records: {last}")
        return learner

    def wrap(self, venv: VecEnv, learner: DSALearner) -> AmbiguityObservation:
        return AmbiguityObservation(venv, learner, neighbourhood=self.neighbourhood, default_value=self.default_value)

    def callback_kwargs(self) -> dict[str, Any]:
        """The :class:`~sb3_erppo.dsa.DSACallback` arguments these settings fix (the retraining uses the fit's
        batch size and λ, as the initial fit does)."""
        return {"retrain_freq": self.retrain_freq, "buffer_size": self.buffer_size, "epochs": self.retrain_epochs,
                "min_records": self.min_records, "batch_size": self.fit_batch_size, "weight_decay": self.weight_decay}

    def make_callback(self, learner: DSALearner, save_path: str | os.PathLike | None, seed: int | None,
                      verbose: int = 0) -> DSACallback:
        return DSACallback(learner, save_path=save_path, seed=int(seed or 0), verbose=verbose, **self.callback_kwargs())

    def resume_callback(self, folder: str | os.PathLike, learner: DSALearner, seed: int | None,
                        verbose: int = 0) -> DSACallback:
        """The callback of a checkpoint folder (its record buffer and counters), with these settings."""
        kwargs = self.callback_kwargs()
        kwargs.pop("buffer_size")  # the buffer's capacity is the saved one
        return DSACallback.resume(folder, learner=learner, seed=int(seed or 0), verbose=verbose, **kwargs)


# ---------------------------------------------------------------------------------------------------------------
# hyperparameters
# ---------------------------------------------------------------------------------------------------------------
def learner_device(device: Any) -> str:
    """The DSA learner's torch device for a run on ``device`` (SB3's meaning: ``"auto"`` is CUDA when available)."""
    from stable_baselines3.common.utils import get_device

    return str(get_device(device))


def default_config(algo: str, env_id: str) -> str | None:
    """The packaged YAML of ``algo`` if it has an entry for ``env_id``, else rl_zoo3's YAML of the algorithm ERPPO,
    MAPPO or DDQN extends (so ``--algo erppo --env CartPole-v1`` trains with the zoo's tuned PPO settings and the
    ER term on, and ``--algo mappo`` with them and the term off), else None (rl_zoo3's own default)."""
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


def _allowed_type(default: Any, value: Any) -> str | None:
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


def validate_hyperparameters(cls: type, hyperparams: Mapping[str, Any], source: str) -> None:
    """Raise ``ValueError`` for an unknown key or a value of the wrong type, naming the file and the key."""
    signature = inspect.signature(cls.__init__)  # type: ignore[misc]
    parameters = {name: p for name, p in signature.parameters.items() if name not in ("self", "env", "_init_setup_model")}
    allowed = sorted(set(parameters) | ZOO_KEYS)
    for key, value in hyperparams.items():
        if key in ZOO_KEYS:
            continue
        if key not in parameters:
            raise ValueError(f"{source}: unknown hyperparameter {key!r} for {cls.__name__}; allowed keys are {allowed}")
        if key == "ambiguity_threshold" and isinstance(value, str) and value.startswith("q"):
            from sb3_erppo.erppo import parse_quantile

            parse_quantile(value)  # a quantile of M̂ ("q0.8"); raises on a bad spec
            continue
        problem = _allowed_type(parameters[key].default, value)
        if problem is not None:
            raise ValueError(f"{source}: hyperparameter {key!r}={value!r} has the wrong type; it must be {problem}")
    if hyperparams.get("dsa") is not None:
        DSASettings.from_mapping(hyperparams["dsa"], source)
    if hyperparams.get("kickstart") is not None:
        from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

        from sb3_erppo.kickstart import kickstart_settings

        if not issubclass(cls, OnPolicyAlgorithm):
            raise ValueError(f"{source}: a 'kickstart' block needs an on-policy algorithm (erppo, mappo, ppo), not "
                             f"{cls.__name__}")
        kickstart_settings(hyperparams["kickstart"], source)


def check_term_off(algo: str, hyperparams: dict[str, Any], source: str) -> None:
    """``--algo mappo`` is ERPPO with the entropy term off: set ``er_coef = 0`` where the YAML has none (e.g. rl_zoo3's
    ``ppo.yml``, whose entries know no ERPPO), and refuse a term."""
    if algo != "mappo":
        return
    er_coef = hyperparams.setdefault("er_coef", 0.0)
    if callable(er_coef) or isinstance(er_coef, str) or float(er_coef) != 0.0:
        raise ValueError(f"{source}: --algo mappo is ERPPO with the entropy term off, but er_coef={er_coef!r}; "
                         "use --algo erppo for the term")


def convert_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """rl_zoo3's schedule strings (``lin_<value>``) into schedules: the zoo's own conversion for ``learning_rate``
    and the clip ranges, and the same for ERPPO's :data:`SCHEDULE_KEYS`."""
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.utils import SimpleLinearSchedule

    hyperparams = ExperimentManager._preprocess_schedules(hyperparams)
    for key in SCHEDULE_KEYS:
        value = hyperparams.get(key)
        if key == "ambiguity_threshold" and isinstance(value, str) and value.startswith("q"):
            continue  # a quantile spec: ERPPO computes σ from the rollout's M̂
        if isinstance(value, str):
            kind, _, initial = value.partition("_")
            if kind != "lin":
                raise ValueError(f"hyperparameter {key!r}={value!r}: the only schedule is 'lin_<initial value>'")
            hyperparams[key] = SimpleLinearSchedule(float(initial))
    return hyperparams


def _evaluate(value: Any) -> Any:
    """The zoo's convention: a string ``policy_kwargs`` is Python, evaluated with ``nn``/``th`` in scope."""
    if not isinstance(value, str):
        return value
    import torch

    return eval(value, {"dict": dict, "nn": torch.nn, "th": torch, "torch": torch})


# ---------------------------------------------------------------------------------------------------------------
# environments
# ---------------------------------------------------------------------------------------------------------------
def maritime_vec_env(env_id: str, n_envs: int, seed: int | None, env_kwargs: Mapping[str, Any] | None = None) -> VecEnv:
    """The bare parameter-sharing VecEnv of a registered maritime id: ``n_envs`` oceans × ``n_uavs`` sub-envs.
    ``env_kwargs`` are simulator config overrides, plus ``backend`` (``"batched"``, default, or ``"supersuit"``) and
    ``infos`` (default ``"minimal"`` on the batched backend, whose frame arrays give the DSA wrapper, the DSA callback
    and the evaluation what they read, and ``"full"`` on SuperSuit's)."""
    import maritime_env

    if env_id not in MARITIME_ENV_IDS:
        raise ValueError(f"{env_id!r} is not a maritime env id; choose one of {sorted(MARITIME_ENV_IDS)}")
    kwargs = {**MARITIME_ENV_IDS[env_id], **(env_kwargs or {})}
    backend = kwargs.pop("backend", "batched")
    infos = kwargs.pop("infos", "minimal" if backend == "batched" else "full")
    return maritime_env.make_vec_env(int(n_envs), seed=seed, backend=backend, infos=infos, **kwargs)


def saved_observation_space(model_path: str | os.PathLike) -> Any:
    """The observation space a saved SB3 model was trained on (read from the zip's ``data``, without loading the
    weights); None when the file is missing or unreadable (loading the model then reports why)."""
    import json
    import zipfile

    from stable_baselines3.common.save_util import json_to_data

    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data").decode())
        return json_to_data(json.dumps({"observation_space": data["observation_space"]}))["observation_space"]
    except Exception:  # a missing, corrupt or foreign file: not this function's to report
        return None


@dataclass
class RunSpec:
    """What defines a run: the algorithm, the env, the hyperparameters as the YAML writes them, and the seed.

    Build it with :meth:`from_config` (a YAML entry plus overrides, as ``-params`` gives them) or :meth:`from_dict`
    (a saved run). :meth:`model_kwargs` are the algorithm's constructor arguments, :meth:`make_vec_env` the env
    stack, :attr:`dsa` the DSA learner's settings, and :func:`build_run` puts them together.
    """

    algo: str
    env_id: str
    hyperparams: dict[str, Any]
    """The YAML entry with the overrides applied, as written (schedules as ``lin_<value>`` strings, ``policy_kwargs``
    as Python text), without ``n_envs``, ``n_timesteps``, ``env_kwargs`` and ``dsa``, which are fields here."""
    n_envs: int = 1
    """Oceans (simulated scenes); the VecEnv has ``n_envs × n_uavs`` sub-envs (:attr:`num_envs`)."""
    n_timesteps: int = 0
    """The budget in agent-steps (SB3's ``num_timesteps``)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Simulator config overrides (``preset``, ``reward``, ...) and ``backend``."""
    dsa: DSASettings | None = None
    seed: int | None = 0
    source: str = ""
    """Where the hyperparameters came from (for error messages and the saved config)."""

    def __post_init__(self) -> None:
        if not is_maritime(self.env_id):
            raise ValueError(f"the run builder builds the maritime envs {sorted(MARITIME_ENV_IDS)}, got {self.env_id!r}")
        cls = algo_class(self.algo)
        validate_hyperparameters(cls, self.hyperparams, self.source or f"{self.algo} [{self.env_id}]")
        for key in ("n_envs", "n_timesteps", "env_kwargs", "dsa"):
            if key in self.hyperparams:
                raise ValueError(f"RunSpec.hyperparams must not hold {key!r}: it is a field of the RunSpec")
        for key in ("env_wrapper", "frame_stack", "monitor_kwargs"):
            if key in self.hyperparams:
                raise ValueError(
                    f"{self.source}: {key!r} is not supported on {self.env_id}: the simulator is a VecEnv (one sub-env "
                    "per UAV), so gym wrappers do not apply; use 'vec_env_wrapper'"
                )
        if "noise_type" in self.hyperparams:
            raise ValueError(f"{self.source}: action noise ('noise_type') is not supported by the run builder")
        if int(self.n_envs) < 1:
            raise ValueError(f"{self.source}: n_envs={self.n_envs!r} must be >= 1 (oceans)")
        self.n_envs = int(self.n_envs)
        self.n_timesteps = int(self.n_timesteps)
        action_type = self.env_kwargs.get("action_type", MARITIME_ENV_IDS[self.env_id]["action_type"])
        if action_type != MARITIME_ENV_IDS[self.env_id]["action_type"]:
            raise ValueError(f"{self.source}: env_kwargs action_type={action_type!r} contradicts {self.env_id}, whose "
                             f"actions are {MARITIME_ENV_IDS[self.env_id]['action_type']!r}; choose the env id instead")
        self.env_kwargs = {k: v for k, v in self.env_kwargs.items() if k != "action_type"}  # the env id says it
        check_term_off(self.algo, self.hyperparams, self.source)
        if self.dsa is not None and not issubclass(cls, _erppo_class()):
            raise ValueError(f"{self.source}: a 'dsa' block needs ERPPO (--algo erppo), not {self.algo!r}")

    # -- construction ------------------------------------------------------------------------------------------
    @classmethod
    def from_config(
        cls,
        algo: str,
        env_id: str,
        config: str | os.PathLike | None = None,
        overrides: Mapping[str, Any] | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
        seed: int | None = 0,
        n_timesteps: int | None = None,
    ) -> RunSpec:
        """The run of ``algo`` on ``env_id`` from a YAML (default: :func:`default_config`).

        :param overrides: hyperparameters that replace the YAML's (like ``-params``); ``dsa=None`` drops the block
        :param env_kwargs: simulator overrides, on top of the YAML's ``env_kwargs``
        :param n_timesteps: the budget, instead of the YAML's
        """
        path = os.fspath(config) if config is not None else default_config(algo, env_id)
        if path is None or not os.path.exists(path):
            raise ValueError(f"no hyperparameter file for {algo!r}: {path!r} does not exist")
        with open(path) as handle:
            table = yaml.safe_load(handle) or {}
        if env_id in table:
            entry = table[env_id]
        elif "default" in table:
            entry = table["default"]
        else:
            raise ValueError(f"{path} has no entry for {env_id} (entries: {sorted(table)})")
        return cls.from_hyperparams(algo, env_id, {**entry, **(overrides or {})}, env_kwargs=env_kwargs, seed=seed,
                                    n_timesteps=n_timesteps, source=f"{path} [{env_id}]")

    @classmethod
    def from_hyperparams(
        cls,
        algo: str,
        env_id: str,
        hyperparams: Mapping[str, Any],
        env_kwargs: Mapping[str, Any] | None = None,
        seed: int | None = 0,
        n_timesteps: int | None = None,
        source: str = "",
    ) -> RunSpec:
        """The run of a merged hyperparameter entry (a YAML entry with its overrides, as rl_zoo3 reads it)."""
        hp = dict(hyperparams)
        dsa = hp.pop("dsa", None)
        budget = hp.pop("n_timesteps", None)
        if n_timesteps is None or int(n_timesteps) <= 0:
            n_timesteps = int(budget or 0)  # 0: no budget (a run that is only played, e.g. by enjoy)
        return cls(
            algo=algo,
            env_id=env_id,
            hyperparams={k: v for k, v in hp.items() if k not in ("n_envs", "env_kwargs")},
            n_envs=int(hp.get("n_envs", 1)),
            n_timesteps=int(n_timesteps),
            env_kwargs={**(hp.get("env_kwargs") or {}), **(env_kwargs or {})},
            dsa=None if dsa is None else DSASettings.from_mapping(dsa, source),
            seed=seed,
            source=source,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable: what :meth:`from_dict` rebuilds the spec from (``run_config.json`` of a run)."""
        return {"algo": self.algo, "env_id": self.env_id, "hyperparams": dict(self.hyperparams), "n_envs": self.n_envs,
                "n_timesteps": self.n_timesteps, "env_kwargs": dict(self.env_kwargs),
                "dsa": None if self.dsa is None else self.dsa.to_dict(), "seed": self.seed, "source": self.source}

    @classmethod
    def from_dict(cls, payload: Mapping[str, Any]) -> RunSpec:
        missing = sorted({"algo", "env_id", "hyperparams"} - set(payload))
        if missing:
            raise ValueError(f"a saved run spec needs the keys {missing}; got {sorted(payload)}")
        dsa = payload.get("dsa")
        # a 0.1 run_config.json holds the whole YAML entry under "hyperparams", its budget and n_envs included
        fields = ("n_envs", "n_timesteps", "env_kwargs", "dsa")
        hyperparams = {k: v for k, v in payload["hyperparams"].items() if k not in fields}
        return cls(algo=payload["algo"], env_id=payload["env_id"], hyperparams=hyperparams,
                   n_envs=int(payload.get("n_envs", 1)), n_timesteps=int(payload.get("n_timesteps", 0)),
                   env_kwargs=dict(payload.get("env_kwargs") or {}),
                   dsa=None if dsa is None else DSASettings.from_mapping(dsa, "saved run"),
                   seed=payload.get("seed"), source=str(payload.get("source", "saved run")))

    def replace(self, **changes: Any) -> RunSpec:
        return dataclasses.replace(self, **changes)

    def for_saved_model(self, model_path: str | os.PathLike) -> RunSpec:
        """This spec, with the env observation space the saved model was trained on (SB3 refuses to load a model
        onto another): a model saved by 0.1 observed an unknown M̂ as 0.5, in ``Box(0, 1)``. If the model's
        ``ambiguity`` space has ``low >= 0`` and the ``dsa`` block leaves ``default_value`` unset, the run gets
        :data:`LEGACY_DEFAULT_AMBIGUITY`; otherwise (or without a readable model) the spec is returned unchanged."""
        if self.dsa is None or self.dsa.default_value is not None:
            return self
        space = saved_observation_space(model_path)
        ambiguity = getattr(space, "spaces", {}).get(AMBIGUITY_KEY) if space is not None else None
        low = getattr(ambiguity, "low", None)
        if low is None or float(np.min(low)) < 0.0:
            return self
        return self.replace(dsa=dataclasses.replace(self.dsa, default_value=LEGACY_DEFAULT_AMBIGUITY))

    # -- derived ------------------------------------------------------------------------------------------------
    @property
    def algo_class(self) -> type[BaseAlgorithm]:
        return algo_class(self.algo)

    @property
    def n_uavs(self) -> int:
        import maritime_env

        config = {k: v for k, v in self.env_kwargs.items() if k not in ("backend", "infos")}
        preset = config.pop("preset", "paper")
        return int(maritime_env.make_config(preset, **config).n_uavs)

    @property
    def num_envs(self) -> int:
        """SB3's ``num_envs``: sub-envs of the VecEnv, ``n_envs × n_uavs``."""
        return self.n_envs * self.n_uavs

    def survey_config(self) -> dict[str, Any]:
        """The simulator overrides the DSA survey uses: it places the cameras itself (no action type, altitude or
        horizontal control, speeds or backend) and reads no observation (no ``observe_weather``),
        and its detector is the ``dsa:`` block's (the env's ``detector_weights``/``detector_classes`` go along only
        when that detector reads weights, e.g. ``"onnx"``)."""
        # the survey sets the action path itself (it teleports the camera): no action type, altitude control or speeds
        dropped = {"backend", "infos", "action_type", "altitude_control", "horizontal_control", "waypoint_range",
                   "max_speed", "max_climb_speed", "detector", "observe_weather"}
        if self.dsa is None or self.dsa.detector in ("analytic", "image"):
            dropped |= {"detector_weights", "detector_classes"}
        return {k: v for k, v in self.env_kwargs.items() if k not in dropped}

    def kickstart_callback(self, verbose: int = 0) -> BaseCallback | None:
        """The :class:`~sb3_erppo.kickstart.KickstartCallback` of the YAML ``kickstart:`` block (None without one)."""
        settings = self.hyperparams.get("kickstart")
        if settings is None:
            return None
        from sb3_erppo.kickstart import KickstartCallback, kickstart_settings

        return KickstartCallback(**kickstart_settings(settings, self.source), verbose=verbose)

    def model_kwargs(self) -> dict[str, Any]:
        """The algorithm's constructor arguments (without ``env``, ``seed``, ``verbose``, ``device``): schedules,
        ``policy_kwargs`` and a dotted ``policy`` converted as rl_zoo3 converts them."""
        from rl_zoo3.utils import get_class_by_name

        kwargs = {k: v for k, v in self.hyperparams.items() if k not in ZOO_KEYS or k == "policy"}
        kwargs = convert_schedules(kwargs)
        if isinstance(kwargs.get("train_freq"), list):
            kwargs["train_freq"] = tuple(kwargs["train_freq"])
        for key in ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs"):
            if key in kwargs:
                kwargs[key] = _evaluate(kwargs[key])
        if isinstance(kwargs.get("policy"), str) and "." in kwargs["policy"]:
            kwargs["policy"] = get_class_by_name(kwargs["policy"])
        return kwargs

    def normalize_kwargs(self) -> dict[str, Any] | None:
        """``VecNormalize`` arguments of the ``normalize`` hyperparameter (None: no normalization). ``gamma`` is the
        algorithm's, and M̂ is left out of the normalized keys so that the gate still sees a probability."""
        normalize = self.hyperparams.get("normalize", False)
        if isinstance(normalize, str):
            normalize = _evaluate(normalize)
        if normalize is False or normalize is None:
            return None
        kwargs = dict(normalize) if isinstance(normalize, dict) else {}
        if "gamma" in self.hyperparams:
            kwargs["gamma"] = self.hyperparams["gamma"]
        return kwargs

    def vec_env_wrappers(self) -> list[Callable[[VecEnv], VecEnv]]:
        from rl_zoo3.utils import get_wrapper_class

        wrapper = get_wrapper_class(dict(self.hyperparams), "vec_env_wrapper")
        return [] if wrapper is None else [wrapper]

    def make_vec_env(
        self,
        n_envs: int | None = None,
        seed: int | None = None,
        learner: DSALearner | None = None,
        eval_env: bool = False,
        monitor_dir: str | os.PathLike | None = None,
        monitor_name: str = "vec",
        normalize_stats: str | os.PathLike | None = None,
    ) -> VecEnv:
        """The env stack of this run (see the module docstring for the order).

        :param n_envs: oceans (default :attr:`n_envs`)
        :param seed: default: the run's seed, plus :data:`EVAL_SEED_OFFSET` for an evaluation env
        :param learner: the DSA learner whose M̂ goes into the observation (None: no ambiguity key)
        :param eval_env: an evaluation env: VecNormalize (if any) frozen and without reward normalization
        :param monitor_dir: write ``<monitor_name>.monitor.csv`` there (None: no file)
        :param normalize_stats: load VecNormalize statistics from this file instead of starting new ones
        """
        if seed is None and self.seed is not None:
            seed = int(self.seed) + (EVAL_SEED_OFFSET if eval_env else 0)
        venv = maritime_vec_env(self.env_id, self.n_envs if n_envs is None else n_envs, seed, self.env_kwargs)
        if learner is not None:
            if self.dsa is None:
                raise ValueError("a DSA learner was given to a run without a 'dsa' block")
            venv = self.dsa.wrap(venv, learner)  # on the simulator itself: it reads its frame arrays (or reset infos)
        filename = None
        if monitor_dir is not None:
            os.makedirs(monitor_dir, exist_ok=True)
            filename = os.path.join(monitor_dir, monitor_name)
        venv = VecMonitor(venv, filename=filename)
        for wrap in self.vec_env_wrappers():
            venv = wrap(venv)
        if normalize_stats is not None:
            from sb3_erppo.common.checkpoints import load_vecnormalize

            venv = load_vecnormalize(normalize_stats, venv)
            if eval_env:
                venv.training, venv.norm_reward = False, False
        else:
            normalize = self.normalize_kwargs()
            if normalize is not None:
                if eval_env:
                    normalize.update(training=False, norm_reward=False)
                spaces = getattr(venv.observation_space, "spaces", None)
                if spaces is not None and AMBIGUITY_KEY in spaces and "norm_obs_keys" not in normalize:
                    normalize["norm_obs_keys"] = [k for k in spaces if k != AMBIGUITY_KEY]
                venv = VecNormalize(venv, **normalize)
        return venv


def _erppo_class() -> type:
    from sb3_erppo.erppo import ERPPO

    return ERPPO


# ---------------------------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class Run:
    """A built run: train it with ``run.model.learn(run.spec.n_timesteps, callback=run.callbacks)``."""

    spec: RunSpec
    env: VecEnv
    model: BaseAlgorithm
    dsa_learner: DSALearner | None = None
    callbacks: list[BaseCallback] = field(default_factory=list)

    @property
    def dsa_callback(self) -> DSACallback | None:
        return next((c for c in self.callbacks if isinstance(c, DSACallback)), None)

    def make_eval_env(self, n_envs: int | None = None, seed: int | None = None) -> VecEnv:
        """An evaluation env of the same stack, sharing the DSA learner (seed: the run's + :data:`EVAL_SEED_OFFSET`).

        Its ``VecNormalize`` (if the run normalizes) is frozen (``training=False``, no reward normalization) and starts
        from the training env's statistics; they move on while the model trains, so call SB3's
        ``sync_envs_normalization(run.env, eval_env)`` before each evaluation (as ``EvalCallback`` does)."""
        eval_env = self.spec.make_vec_env(n_envs, seed=seed, learner=self.dsa_learner, eval_env=True)
        sync_envs_normalization(self.env, eval_env)  # the training statistics, frozen (training=False) from here
        return eval_env


def build_run(
    spec: RunSpec,
    save_path: str | os.PathLike | None = None,
    learner: DSALearner | None = None,
    verbose: int = 0,
    device: str = "auto",
    tensorboard_log: str | None = None,
    monitor: bool = True,
    progress: bool = False,
    load_model: str | os.PathLike | None = None,
) -> Run:
    """The env stack, the model, the DSA learner and its callback of ``spec``.

    :param save_path: the run folder: monitor file, ``dsa_learner.pt`` (the initial learner, then each retrained
        one) and the DSA record buffer go there. None: nothing is written.
    :param learner: a DSA learner to start from instead of the one :attr:`RunSpec.dsa` loads or fits
    :param monitor: write the training monitor file into ``save_path``
    :param progress: progress bars for the survey and the fit
    :param load_model: start from this saved model (its weights and step count) instead of a new one; its random
        generators are reseeded with the spec's seed
    """
    if learner is None and spec.dsa is not None:
        learner = spec.dsa.make_learner(spec.survey_config(), progress=progress, verbose=verbose, device=device)
    if learner is not None and save_path is not None:
        learner.save(os.path.join(save_path, "dsa_learner.pt"))
    env = spec.make_vec_env(learner=learner, monitor_dir=save_path if monitor else None)
    if load_model is not None:
        model = spec.algo_class.load(load_model, env=env, device=device)
        model.set_random_seed(spec.seed)
    else:
        model = spec.algo_class(env=env, seed=spec.seed, verbose=verbose, device=device, tensorboard_log=tensorboard_log,
                                **spec.model_kwargs())
    callbacks: list[BaseCallback] = []
    if learner is not None:
        assert spec.dsa is not None  # make_vec_env raised otherwise
        callbacks.append(spec.dsa.make_callback(learner, save_path, spec.seed, verbose))
    # a loaded model has learned already: no kickstart overwrites it
    kickstart = spec.kickstart_callback(verbose) if load_model is None else None
    if kickstart is not None:
        kickstart.dsa_callback = next((c for c in callbacks if isinstance(c, DSACallback)), None)  # records its steps
        callbacks.insert(0, kickstart)  # before the first rollout, ahead of every other callback
    return Run(spec=spec, env=env, model=model, dsa_learner=learner, callbacks=callbacks)
