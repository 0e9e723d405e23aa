"""rl_zoo3 integration: ERPPO, MAPPO and the maritime simulator inside rl-baselines3-zoo's ExperimentManager.

Nothing of rl_zoo3 is forked. The launcher (``sb3_erppo.train``):

1. registers the algorithms in ``rl_zoo3.utils.ALGOS`` (the dict that both ``rl_zoo3.train`` and the experiment
   manager read): ``erppo`` and ``mappo`` (both :class:`~sb3_erppo.ERPPO`; ``mappo`` is ERPPO with the term off, on
   any env) and ``ddqn`` (:class:`~sb3_erppo.ddqn.DoubleDQN`);
2. registers the gymnasium ids ``MaritimeSearch-v0`` (continuous actions) and ``MaritimeSearchDiscrete-v0``
   (discrete), so that rl_zoo3's id check and ``--env`` work;
3. replaces ``rl_zoo3.train.ExperimentManager`` by :class:`MaritimeExperimentManager`, a subclass that hands the
   maritime envs to the run builder (:mod:`sb3_erppo.zoo.run`), the one place where every command builds a run:

   - the hyperparameters become a :class:`~sb3_erppo.zoo.run.RunSpec` (``n_envs`` counts oceans; ``--algo mappo``
     means ``er_coef = 0``; unknown keys and values of the wrong type fail before anything is built, naming the
     file, the key and what is allowed), and the model's constructor arguments are the spec's;
   - the env stack is the spec's (simulator → ambiguity observation → ``VecMonitor`` → ``vec_env_wrapper`` →
     ``VecNormalize``), with monitor files in the run folder as the zoo's plots expect; evaluation envs are seeded
     ``seed + EVAL_SEED_OFFSET``;
   - a ``dsa:`` block sets up the DSA learner (survey + fit, or a saved learner; saved in the run folder as
     ``dsa_learner.pt``) and the :class:`~sb3_erppo.dsa.DSACallback` that retrains it;
   - ``--eval-freq`` / ``--save-freq`` are agent-steps as SB3 counts them (``num_timesteps``): the zoo divides them by
     its ``n_envs`` (oceans), and the callbacks here divide them by the VecEnv's sub-envs instead;
   - checkpoints are atomic and carry the DSA learner, its buffer and the run spec, for ``--resume``.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
from rl_zoo3 import utils as zoo_utils
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_erppo.ddqn import DoubleDQN
from sb3_erppo.erppo import ERPPO
from sb3_erppo.zoo.run import (
    EVAL_SEED_OFFSET,
    HYPERPARAMS_DIR,
    MARITIME_ENV_IDS,
    RunSpec,
    check_term_off,
    convert_schedules,
    default_config,
    is_maritime,
    maritime_vec_env,
    validate_hyperparameters,
)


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


def sample_fast_onpolicy_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """rl_zoo3's PPO search space with the knobs of the fast YAMLs: many sub-envs (the YAML's ``n_envs`` oceans stay),
    short rollouts and few epochs. An update pass costs about 4 µs per sample and epoch on 2 cores plus a fixed cost per
    minibatch, so ``n_epochs`` and the number of minibatches set the training rate, while the gradient steps per
    sample set how fast it learns (``benchmarks/train_throughput.py``, ``benchmarks/yaml_efficiency.py``):
    ``n_steps`` 16-128, ``batch_size`` 256-8192, ``n_epochs`` 1-5. The rest is rl_zoo3's (γ, λ, learning rate,
    entropy and clip ranges, gradient norm, net size and activation). rl_zoo3 replaces the YAML's ``policy_kwargs``
    with the sampled ones (net size, activation), so a trial runs without the YAML's other policy options."""
    from rl_zoo3.hyperparams_opt import convert_onpolicy_params

    sampled = {
        "n_steps_pow": trial.suggest_int("n_steps_pow", 4, 7),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 8, 13),
        "n_epochs": trial.suggest_int("n_epochs", 1, 5),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.0001, 0.03, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 0.0001, 0.1, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 0.002, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 2),
        "net_arch": trial.suggest_categorical("net_arch", ["tiny", "small", "medium"]),
        "activation_fn": trial.suggest_categorical("activation_fn", ["tanh", "relu"]),
    }
    trial.set_user_attr("gamma", 1 - sampled["one_minus_gamma"])
    trial.set_user_attr("n_steps", 2 ** sampled["n_steps_pow"])
    trial.set_user_attr("batch_size", 2 ** sampled["batch_size_pow"])
    return convert_onpolicy_params(sampled)


def sample_erppo_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """:func:`sample_fast_onpolicy_params` plus ERPPO's coefficient, threshold and gating (for ``-optimize``)."""
    params = sample_fast_onpolicy_params(trial, n_actions, n_envs, additional_args)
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
    hyperparams_opt.HYPERPARAMS_SAMPLER["mappo"] = sample_fast_onpolicy_params  # the term stays off
    hyperparams_opt.HYPERPARAMS_SAMPLER["ddqn"] = hyperparams_opt.HYPERPARAMS_SAMPLER["dqn"]
    for algo, like in (("erppo", "ppo"), ("mappo", "ppo"), ("ddqn", "dqn")):
        hyperparams_opt.HYPERPARAMS_CONVERTER[algo] = hyperparams_opt.HYPERPARAMS_CONVERTER[like]


def make_maritime_vec_env(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any] | None,
    monitor_dir: str | None = None,
    monitor_name: str = "vec",
) -> VecEnv:
    """The bare maritime VecEnv in a ``VecMonitor`` (the 0.1 helper; runs use :meth:`RunSpec.make_vec_env`)."""
    filename = None
    if monitor_dir is not None:
        os.makedirs(monitor_dir, exist_ok=True)
        filename = os.path.join(monitor_dir, monitor_name)
    return VecMonitor(maritime_vec_env(env_id, n_envs, seed, env_kwargs), filename=filename)


class MaritimeExperimentManager(ExperimentManager):
    """rl_zoo3's ExperimentManager, building the maritime runs with :mod:`sb3_erppo.zoo.run`."""

    def __init__(self, args: Any, algo: str, env_id: str, *positional: Any, **kwargs: Any) -> None:
        if kwargs.get("config") is None:
            kwargs["config"] = default_config(algo, env_id)
        super().__init__(args, algo, env_id, *positional, **kwargs)
        self.run_spec: RunSpec | None = None
        self.dsa_learner: Any = None

    @property
    def _maritime(self) -> bool:
        return is_maritime(self.env_name.gym_id)

    @property
    def _source(self) -> str:
        return f"{self.config} [{self.env_name.gym_id}]"

    # --- hyperparameters ------------------------------------------------------------------------------------
    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        check_term_off(self.algo, hyperparams, self._source)  # on every env: rl_zoo3's ppo.yml knows no er_coef
        validate_hyperparameters(zoo_utils.ALGOS[self.algo], hyperparams, self._source)
        if hyperparams.get("dsa") is not None and not self._maritime:
            raise ValueError(f"{self._source}: a 'dsa' block needs a maritime env ({sorted(MARITIME_ENV_IDS)})")
        return hyperparams, saved_hyperparams

    @staticmethod
    def _preprocess_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
        return convert_schedules(hyperparams)  # the zoo's, and ERPPO's coefficients too (e.g. on CartPole)

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):  # type: ignore[no-untyped-def]
        if not self._maritime:
            hyperparams.pop("dsa", None)
            if hyperparams.get("kickstart") is not None:
                raise ValueError(f"{self.env_name.gym_id}: a 'kickstart' block needs a maritime env (its teachers are the "
                                 "maritime search references)")
            hyperparams.pop("kickstart", None)
            return super()._preprocess_hyperparams(hyperparams)
        from rl_zoo3.utils import get_callback_list

        env_kwargs = {**(hyperparams.get("env_kwargs") or {}), **(self.env_kwargs or {})}
        spec = RunSpec.from_hyperparams(self.algo, self.env_name.gym_id, hyperparams, env_kwargs=env_kwargs,
                                        seed=self.seed, n_timesteps=self.n_timesteps, source=self._source)
        if self.trained_agent:  # `-i`: continue a saved model, on the observation space it was saved with (0.1's M̂)
            spec = spec.for_saved_model(self.trained_agent)
        self.run_spec = spec
        self.n_envs, self.n_timesteps, self.env_kwargs = spec.n_envs, spec.n_timesteps, spec.env_kwargs
        if getattr(self, "_eval_env_kwargs_args", None) is None:
            self.eval_env_kwargs = spec.env_kwargs
        self.normalize = spec.normalize_kwargs() is not None  # save_trained_model then saves the statistics
        if self.verbose > 0:
            print(f"Using {spec.n_envs} oceans x {spec.n_uavs} UAVs = {spec.num_envs} sub-envs")
        callbacks = get_callback_list(hyperparams)
        self.specified_callbacks = hyperparams.get("callback")
        if spec.dsa is not None:
            progress = bool(self.show_progress or self.verbose > 0)
            self.dsa_learner = spec.dsa.make_learner(spec.survey_config(), progress=progress, verbose=self.verbose,
                                                     device=self.device)
            os.makedirs(self.save_path, exist_ok=True)
            self.dsa_learner.save(os.path.join(self.save_path, "dsa_learner.pt"))
            # dsa_learner.pt and dsa_buffer.npz are then rewritten next to the model after each retraining
            callbacks.append(spec.dsa.make_callback(self.dsa_learner, self.save_path, self.seed, self.verbose))
        # a trained agent (-i) has learned already: no kickstart overwrites it
        kickstart = None if self.trained_agent else spec.kickstart_callback(self.verbose)
        if kickstart is not None:
            from sb3_erppo.dsa import DSACallback

            kickstart.dsa_callback = next((c for c in callbacks if isinstance(c, DSACallback)), None)
            callbacks.insert(0, kickstart)
        return spec.model_kwargs(), None, callbacks, None

    # --- environments and callbacks --------------------------------------------------------------------------
    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        if not self._maritime:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        assert self.run_spec is not None, "create_envs runs after the hyperparameters are read"
        spec = self.run_spec
        if eval_env and self.eval_env_kwargs != spec.env_kwargs:
            spec = spec.replace(env_kwargs=dict(self.eval_env_kwargs or {}))
        stats = os.path.join(os.path.dirname(self.trained_agent), self.env_name.gym_id, "vecnormalize.pkl")
        return spec.make_vec_env(n_envs, learner=self.dsa_learner, eval_env=eval_env,
                                 monitor_dir=None if eval_env or no_log else self.save_path,
                                 normalize_stats=stats if self.trained_agent and os.path.exists(stats) else None)

    def create_callbacks(self) -> None:
        if not self._maritime:
            return super().create_callbacks()
        from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback

        from sb3_erppo.common.checkpoints import AtomicCheckpointCallback
        from sb3_erppo.dsa import DSACallback

        assert self.run_spec is not None
        # the zoo turns the agent-step frequencies into calls by dividing by its n_envs (oceans); one call of this
        # VecEnv is num_envs = n_envs x n_uavs agent-steps, so the callbacks it made get the calls recomputed
        save_freq, eval_freq = self.save_freq, self.eval_freq
        super().create_callbacks()
        num_envs = self.run_spec.num_envs
        dsa_callback = next((c for c in self.callbacks if isinstance(c, DSACallback)), None)
        for i, callback in enumerate(self.callbacks):
            if isinstance(callback, CheckpointCallback):
                # SB3's CheckpointCallback writes files in place; ours writes them atomically, with the DSA learner
                # and buffer and the run spec, and a manifest that `--resume` reads
                calls = max(save_freq // num_envs, 1)
                self.callbacks[i] = AtomicCheckpointCallback(save_freq=calls, save_path=callback.save_path,
                                                             name_prefix=callback.name_prefix, dsa_callback=dsa_callback,
                                                             config=self.run_config(calls), verbose=callback.verbose)
            elif isinstance(callback, EvalCallback):
                callback.eval_freq = max(eval_freq // num_envs, 1)
        return None

    def objective(self, trial: Any) -> float:
        if not self._maritime:
            return super().objective(trial)
        assert self.run_spec is not None
        # rl_zoo3's objective derives its evaluation interval inside the method as n_timesteps / n_evaluations /
        # n_envs VecEnv calls, with no hook; scaling n_evaluations by the UAVs per ocean for the trial makes that
        # interval count agent-steps, as the callbacks above do
        n_evaluations = self.n_evaluations
        self.n_evaluations = int(n_evaluations) * self.run_spec.n_uavs
        try:
            return super().objective(trial)
        finally:
            self.n_evaluations = n_evaluations

    def run_config(self, save_freq: int) -> dict[str, Any]:
        """What ``--resume`` needs to rebuild the run (JSON-serializable): the run spec, the checkpoint interval in
        calls and the TensorBoard folder."""
        assert self.run_spec is not None
        return {**self.run_spec.to_dict(), "save_freq": save_freq, "tensorboard_log": self.tensorboard_log}


def install() -> None:
    """Register everything and make ``rl_zoo3.train`` use :class:`MaritimeExperimentManager`."""
    import rl_zoo3.train as zoo_train

    register_envs()
    register_algos()
    zoo_train.ExperimentManager = MaritimeExperimentManager  # type: ignore[misc]


__all__ = [
    "EVAL_SEED_OFFSET",
    "HYPERPARAMS_DIR",
    "MARITIME_ENV_IDS",
    "MaritimeExperimentManager",
    "install",
    "is_maritime",
    "make_maritime_vec_env",
    "register_algos",
    "register_envs",
    "sample_erppo_params",
    "sample_fast_onpolicy_params",
    "validate_hyperparameters",
]
