"""Kickstarting: an on-policy learner starts from a non-privileged reference policy, then learns on its own.

Before the first rollout, :class:`KickstartCallback` imitates a teacher on the training VecEnv itself, with DAgger's
mixing (Ross, Gordon and Bagnell 2011): in round r of R, each ocean is flown by the teacher with probability
β_r = 1 − r / (R − 1) and by the learner otherwise (its sampled actions), and every visited state is labelled with
the teacher's action. After each round the policy is fitted on the rounds so far (at most ``buffer_size``
agent-steps, the newest kept):

- the actor by behaviour cloning, the negative log-likelihood of the teacher's action under the policy's own
  distribution (a Gaussian's mean and log-std, or a categorical's logits);
- the critic (the centralized one of :class:`~sb3_erppo.erppo.policies.CentralizedCriticPolicy` too) on the
  discounted returns of the flown rounds, bootstrapped with its own value at each round's end, so the first PPO
  advantages are not those of a random value function.

Then the algorithm's own updates start from the kickstarted policy. The teacher's agent-steps count: they are added
to ``num_timesteps``, so a run with ``learn(total_timesteps)`` spends the same number of simulator steps whether it
kickstarts or not, and the kickstart is part of its budget.

The teacher is a name of :func:`sb3_erppo.evaluation.reference_policy` that knows no more than the agents
(``"greedy"``, ``"lawnmower"``, ``"datum"``; the oracle reads the true positions and is refused), or a callable
``teacher(venv) -> policy``. Kickstarting teaches where to start, not what is best: a learner that only imitates
scores what its teacher scores (or less: it sees the agents' observations, the teacher the team's whole map).

    from sb3_erppo import ERPPO
    from sb3_erppo.kickstart import KickstartCallback

    model = ERPPO("CentralizedCriticPolicy", venv, ...)
    model.learn(10_000_000, callback=KickstartCallback("greedy", steps=1_000_000))

In the packaged workflow, a YAML ``kickstart:`` block gives the callback's arguments (``python -m sb3_erppo.train``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import obs_as_tensor

__all__ = ["ANCHOR_SCHEDULES", "KICKSTART_TEACHERS", "KickstartCallback", "kickstart_settings"]

#: the reference policies a run may kickstart from: those that know no more than the agents
KICKSTART_TEACHERS = ("greedy", "lawnmower", "datum")

#: the keyword arguments of :class:`KickstartCallback` a YAML ``kickstart:`` block may give, with their types
_SETTINGS: dict[str, type | tuple[type, ...]] = {
    "teacher": str, "steps": (int, float), "rounds": int, "epochs": int, "batch_size": int, "buffer_size": (int, float),
    "vf_coef": (int, float), "learning_rate": (int, float, type(None)), "anchor_steps": (int, float),
    "anchor_batches": int, "max_share": (int, float), "critic_warmup_steps": (int, float), "anchor_schedule": str,
}

#: how the anchor's step size goes over its ``anchor_steps``: falling linearly from the fit's to 0, or held at the fit's
ANCHOR_SCHEDULES = ("linear", "constant")


def kickstart_settings(mapping: Mapping[str, Any], source: str = "kickstart") -> dict[str, Any]:
    """The :class:`KickstartCallback` arguments of a YAML ``kickstart:`` mapping; an unknown key or a value of the
    wrong type raises, naming it. (Values are checked again by the callback.)"""
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{source}: 'kickstart' must be a mapping with keys {sorted(_SETTINGS)}, got {mapping!r}")
    unknown = sorted(set(mapping) - set(_SETTINGS))
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {unknown} in 'kickstart'; allowed keys are {sorted(_SETTINGS)}")
    out = {}
    for key, value in mapping.items():
        if isinstance(value, bool) or not isinstance(value, _SETTINGS[key]):
            raise ValueError(f"{source}: kickstart.{key}={value!r} has the wrong type")
        out[key] = value
    if "teacher" not in out:
        raise ValueError(f"{source}: 'kickstart' needs a 'teacher': one of {list(KICKSTART_TEACHERS)}")
    KickstartCallback(**out)  # validates the values
    return out


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or value < 1:
        raise ValueError(f"{name}={value!r}: allowed an integer >= 1")
    return int(value)


def _agent_steps(name: str, value: Any) -> int:
    """A count of agent-steps, 0 allowed."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0 or value != int(value):
        raise ValueError(f"{name}={value!r}: allowed an integer >= 0 (agent-steps)")
    return int(value)


class _SampleStore:
    """The kickstart's labelled samples, preallocated once and written in place: a ring of the newest ``capacity``
    env steps (× ``n_envs`` agent-steps), oldest first when read.

    Keys that every UAV of an ocean sees alike (the critic's ``"state"`` of a maritime VecEnv) are kept once per ocean
    while that holds; a step where the rows differ (a wrapper that changes them per agent) turns the key into a
    per-agent one, copying what was stored. Nothing is concatenated when the fit reads: minibatches are gathered by
    index. The peak is therefore the store itself, about (bytes of one agent's observation − (U − 1)/U of the shared
    keys) per agent-step, where lists of per-step copies and their concatenation held two to three copies."""

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Space, capacity: int, n_envs: int,
                 n_uavs: int, shared: tuple[str, ...] = ("state",)) -> None:
        self.capacity, self.n_envs, self.n_uavs = capacity, n_envs, n_uavs
        self.n_copies = n_envs // n_uavs
        self.shared = {k for k in shared if k in observation_space.spaces}
        self.obs: dict[str, np.ndarray] = {}
        for key, space in observation_space.spaces.items():
            rows = self.n_copies if key in self.shared else n_envs
            self.obs[key] = np.zeros((capacity, rows, *space.shape), dtype=space.dtype)
        discrete = isinstance(action_space, spaces.Discrete)
        self.action = np.zeros((capacity, n_envs, *(() if discrete else action_space.shape)),
                               dtype=np.int64 if discrete else np.float32)
        self.returns = np.zeros((capacity, n_envs), dtype=np.float32)
        self.written = 0  # env steps written so far (the ring's next slot is written % capacity)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.obs.values()) + self.action.nbytes + self.returns.nbytes

    def __len__(self) -> int:
        """Agent-steps held."""
        return min(self.written, self.capacity) * self.n_envs

    def add(self, obs: Mapping[str, Any], action: np.ndarray) -> int:
        """Store one env step (returns on :meth:`set_returns`); returns its step number."""
        if set(obs) != set(self.obs):
            raise ValueError(f"observation keys {sorted(obs)} differ from the observation space's {sorted(self.obs)}")
        slot = self.written % self.capacity
        for key, value in obs.items():
            value = np.asarray(value)
            if key in self.shared:
                per_ocean = value.reshape(self.n_copies, self.n_uavs, *value.shape[1:])
                if np.array_equal(per_ocean, np.broadcast_to(per_ocean[:, :1], per_ocean.shape)):
                    self.obs[key][slot] = per_ocean[:, 0]
                    continue
                self._unshare(key)
            self.obs[key][slot] = value
        self.action[slot] = action
        self.written += 1
        return self.written - 1

    def _unshare(self, key: str) -> None:
        warnings.warn(f"kickstart: the UAVs of an ocean see different {key!r} rows, so it is stored per agent from now "
                      f"on ({self.n_uavs}x its memory)", stacklevel=3)
        self.obs[key] = np.repeat(self.obs[key], self.n_uavs, axis=1)
        self.shared.discard(key)

    def set_returns(self, first_step: int, returns: np.ndarray) -> None:
        """The returns (T, n_envs) of steps ``first_step … first_step + T − 1``; those already overwritten are
        skipped."""
        for t in range(max(first_step, self.written - self.capacity), first_step + len(returns)):
            self.returns[t % self.capacity] = returns[t - first_step]

    def batch(self, idx: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Observations, actions and returns of the agent-steps ``idx`` (0 the oldest held)."""
        held = min(self.written, self.capacity)
        oldest = self.written - held
        step, env = np.divmod(np.asarray(idx, dtype=np.int64), self.n_envs)
        slot = (oldest + step) % self.capacity
        obs = {k: (v[slot, env // self.n_uavs] if k in self.shared else v[slot, env]) for k, v in self.obs.items()}
        return obs, self.action[slot, env], self.returns[slot, env]


class KickstartCallback(BaseCallback):
    """Imitate ``teacher`` with DAgger before the first rollout (module docstring), then let the algorithm learn.

    :param teacher: a name in :data:`KICKSTART_TEACHERS`, or a callable ``teacher(venv)`` returning a policy
        ``policy(obs) -> actions`` for the VecEnv's batched observations
    :param steps: agent-steps of the kickstart, all rounds together (counted in ``num_timesteps``; at most
        ``max_share`` of the ``learn`` call's ``total_timesteps``)
    :param rounds: DAgger rounds (β falls from 1, the teacher alone, to 0, the learner alone, over them)
    :param epochs: passes over the aggregated data after each round
    :param batch_size: minibatch size of the fit
    :param buffer_size: the most agent-steps kept for the fit: the newest ``buffer_size // num_envs`` env steps
        (at least one env step of the VecEnv's sub-envs)
    :param vf_coef: weight of the critic's squared error beside the actor's negative log-likelihood
    :param learning_rate: the fit's Adam step size (None: the model's learning rate at the start)
    :param anchor_steps: after the kickstart, keep imitating the stored teacher labels for this many agent-steps of
        learning: after each update, ``anchor_batches`` behaviour-cloning minibatches, with a step size that falls
        linearly from the fit's to 0 over them (0: no anchor; the algorithm's own updates alone)
    :param anchor_batches: behaviour-cloning minibatches before each rollout while the anchor holds
    :param anchor_schedule: the anchor's step size over its ``anchor_steps``: ``"linear"`` falls from the fit's to 0,
        ``"constant"`` keeps the fit's (with ``anchor_steps`` at least the run's budget, a behaviour-cloning term
        that never fades: the updates improve on the teacher's search within reach of it)
    :param critic_warmup_steps: after the kickstart, the algorithm's updates train the critic alone for this many
        agent-steps: the actor's parameters (and a features extractor it shares with the critic) are frozen
        (``requires_grad`` off, so the optimizer skips them) until the critic has been fitted to the kickstarted
        policy's own returns; the anchor, if any, starts after it (0: the actor learns from the first update)
    :param max_share: the largest share of the ``learn`` call's budget the kickstart may take (in (0, 1])
    :param dsa_callback: the run's :class:`~sb3_erppo.dsa.DSACallback`, if any: it records the kickstart's steps too
    :param verbose: 1 prints each round's losses
    """

    def __init__(self, teacher: str | Callable[[Any], Callable[[Any], np.ndarray]], steps: int | float = 1_000_000,
                 rounds: int = 4, epochs: int = 2, batch_size: int = 2048, buffer_size: int | float = 1_000_000,
                 vf_coef: float = 0.5, learning_rate: float | None = None, anchor_steps: int | float = 0,
                 anchor_batches: int = 16, anchor_schedule: str = "linear", max_share: float = 0.5,
                 critic_warmup_steps: int | float = 0,
                 dsa_callback: Any = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(teacher, str):
            if teacher not in KICKSTART_TEACHERS:
                privileged = " (the oracle reads the true positions)" if teacher == "oracle" else ""
                raise ValueError(f"teacher={teacher!r}{privileged}: allowed {list(KICKSTART_TEACHERS)} or a callable "
                                 "teacher(venv) -> policy")
        elif not callable(teacher):
            raise ValueError(f"teacher={teacher!r}: allowed {list(KICKSTART_TEACHERS)} or a callable")
        self.teacher = teacher
        self.steps = _positive_int("steps", steps)
        self.rounds = _positive_int("rounds", rounds)
        self.epochs = _positive_int("epochs", epochs)
        self.batch_size = _positive_int("batch_size", batch_size)
        self.buffer_size = _positive_int("buffer_size", buffer_size)
        if isinstance(vf_coef, bool) or not isinstance(vf_coef, (int, float)) or not np.isfinite(vf_coef) or vf_coef < 0:
            raise ValueError(f"vf_coef={vf_coef!r}: allowed a finite number >= 0")
        self.vf_coef = float(vf_coef)
        if learning_rate is not None and (isinstance(learning_rate, bool) or not np.isfinite(learning_rate)
                                          or learning_rate <= 0):
            raise ValueError(f"learning_rate={learning_rate!r}: allowed None or a number > 0")
        self.learning_rate = learning_rate
        self.anchor_steps = _agent_steps("anchor_steps", anchor_steps)
        self.anchor_batches = _positive_int("anchor_batches", anchor_batches)
        if anchor_schedule not in ANCHOR_SCHEDULES:
            raise ValueError(f"anchor_schedule={anchor_schedule!r}: allowed {list(ANCHOR_SCHEDULES)}")
        self.anchor_schedule = anchor_schedule
        if isinstance(max_share, bool) or not isinstance(max_share, (int, float)) or not 0.0 < max_share <= 1.0:
            raise ValueError(f"max_share={max_share!r}: allowed a number in (0, 1]")
        self.max_share = float(max_share)
        self.critic_warmup_steps = _agent_steps("critic_warmup_steps", critic_warmup_steps)
        #: the agent-step count at which the critic's warm-up ends (None: no warm-up pending)
        self._warmup_end: int | None = None
        self._frozen: list[th.nn.Parameter] = []
        self._data: _SampleStore | None = None
        self._anchor_optimizer: th.optim.Optimizer | None = None
        self._anchor_start = 0
        self._anchor_lr = 0.0
        self._anchor_skip = True
        #: a :class:`~sb3_erppo.dsa.DSACallback` of the same run (the run builder sets it): the kickstart's steps
        #: feed its records as a rollout's do
        self.dsa_callback: Any = dsa_callback
        #: per rollout while the anchor holds: the step size used and the minibatches' mean actor NLL
        self.anchor_history: list[dict[str, float]] = []
        #: per round: β, agent-steps, the fit's last actor NLL and critic loss, the share of teacher-flown steps, the
        #: mean absolute gap between the learner's deterministic and the teacher's actions (continuous), or the
        #: share of equal actions (discrete), on the round's states before the fit
        self.history: list[dict[str, float]] = []
        #: the bytes of the kickstart's sample store (allocated once, at its start; 0 before)
        self.store_bytes = 0
        self.done = False

    # ------------------------------------------------------------------ SB3 hooks
    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        """The anchor: behaviour-cloning minibatches on the kickstart's labels, at a falling step size. They run
        before a rollout, after the algorithm's update, so each rollout's log-probabilities and PPO's ratios are
        those of one set of weights."""
        if self._data is None or self._anchor_optimizer is None:
            return
        if self._anchor_skip:  # the first rollout follows the kickstart itself: no update to anchor yet
            self._anchor_skip = False
            return
        if self._frozen:  # the critic's warm-up: the actor stays as kickstarted, the anchor starts after it
            return
        left = 1.0 - (self.model.num_timesteps - self._anchor_start) / self.anchor_steps
        if left <= 0.0:
            self._data, self._anchor_optimizer = None, None  # the anchor is over: free the labels
            return
        lr = self._anchor_lr * (left if self.anchor_schedule == "linear" else 1.0)
        for group in self._anchor_optimizer.param_groups:
            group["lr"] = lr
        nll, _ = self._fit(self._data, self._anchor_optimizer, batches=self.anchor_batches, critic=False)
        entry = {"timesteps": float(self.model.num_timesteps), "learning_rate": lr, "actor_nll": nll}
        self.anchor_history.append(entry)
        self.logger.record("kickstart/anchor_lr", lr)
        self.logger.record("kickstart/anchor_nll", nll)

    def _on_rollout_end(self) -> None:
        """The critic's warm-up: before each update (SB3 calls this ahead of ``train()``), the actor is frozen while
        the warm-up lasts, and thawed after it."""
        if self._warmup_end is None:
            return
        frozen = self.model.num_timesteps <= self._warmup_end
        if frozen and not self._frozen:
            self._frozen = [p for p in self._actor_parameters() if p.requires_grad]
            for p in self._frozen:
                p.requires_grad_(False)
        if not frozen:
            self._thaw()
            self._warmup_end = None
        self.logger.record("kickstart/actor_frozen", float(frozen))

    def _on_training_end(self) -> None:
        # a later learn() call, or a saved model, never inherits a frozen actor: a warm-up cut by the end of the budget
        # is over (a saved and loaded model is not kickstarted again, so it has none either)
        self._thaw()
        self._warmup_end = None

    def _thaw(self) -> None:
        for p in self._frozen:
            p.requires_grad_(True)
        self._frozen = []

    def _actor_parameters(self) -> list[th.nn.Parameter]:
        """The parameters the warm-up freezes: the policy's minus the value function's own (its features extractor,
        value layers and head). A features extractor shared by actor and critic (SB3's ``share_features_extractor``)
        is frozen too, since the actor's loss would move it: the critic warms up on its own layers alone."""
        policy = self.model.policy
        if hasattr(policy, "critic_parameters"):
            critic = policy.critic_parameters()
        else:  # SB3's ActorCriticPolicy
            modules = [policy.mlp_extractor.value_net, policy.value_net]
            if not getattr(policy, "share_features_extractor", True):
                modules.append(policy.vf_features_extractor)
            critic = [p for m in modules for p in m.parameters()]
        critic_ids = {id(p) for p in critic}
        return [p for p in policy.parameters() if id(p) not in critic_ids]

    def _on_training_start(self) -> None:
        if self.done or self.model.num_timesteps >= self.steps:  # resumed past the kickstart: nothing to do
            self.done = True
            return
        # never more than max_share of the learn call's budget: the algorithm always learns on its own too
        total = self.locals.get("total_timesteps") if isinstance(self.locals, dict) else None
        left = None if total is None else int(total) - self.model.num_timesteps
        budget = self.steps if left is None else min(self.steps, int(self.max_share * left))
        self._kickstart(max(budget, 1))
        self.done = True

    # ------------------------------------------------------------------ the kickstart
    @property
    def _discrete(self) -> bool:
        """Categorical actions (the teacher's labels are class indices), else a Box."""
        return isinstance(self.model.action_space, spaces.Discrete)

    def _teacher_policy(self, venv: Any) -> Callable[[Any], np.ndarray]:
        if callable(self.teacher):
            return self.teacher(venv)
        from sb3_erppo.evaluation import reference_policy

        return reference_policy(self.teacher, venv, seed=int(self.model.seed or 0))

    def _kickstart(self, steps: int) -> None:
        from sb3_erppo.search.policies import vec_env_config

        model, venv = self.model, self.model.get_env()
        policy = model.policy
        n_envs = venv.num_envs
        n_uavs = vec_env_config(venv).n_uavs
        n_copies = n_envs // n_uavs
        teacher = self._teacher_policy(venv)
        from stable_baselines3.common.vec_env import unwrap_vec_normalize

        normalizer = unwrap_vec_normalize(venv)  # the teacher reads the simulator's own observations

        def raw(observation: Any) -> Any:
            return observation if normalizer is None else normalizer.get_original_obs()

        rng = np.random.default_rng(int(model.seed or 0) + 7919)
        per_round = max(1, steps // (self.rounds * n_envs))  # env steps per round
        discrete = self._discrete
        gamma = float(model.gamma)
        lr = self.learning_rate if self.learning_rate is not None else float(model.lr_schedule(1.0))
        optimizer = th.optim.Adam(policy.parameters(), lr=lr)
        obs = model._last_obs
        last_done = np.asarray(model._last_episode_starts, dtype=bool)
        if self.buffer_size < n_envs:
            raise ValueError(f"buffer_size={self.buffer_size} holds less than one step of the VecEnv's {n_envs} "
                             f"sub-envs: allowed an integer >= {n_envs}")
        capacity = min(self.rounds * per_round, self.buffer_size // n_envs)  # env steps: the newest ones
        store = _SampleStore(model.observation_space, model.action_space, capacity, n_envs, n_uavs)
        self.store_bytes = store.nbytes
        self.logger.record("kickstart/store_mb", store.nbytes / 2**20)
        for r in range(self.rounds):
            beta = 1.0 - r / (self.rounds - 1) if self.rounds > 1 else 1.0
            by_teacher = np.repeat(rng.random(n_copies) < beta, n_uavs)
            rows: dict[str, list[Any]] = {"reward": [], "done": []}
            first_step = store.written
            gap: list[float] = []
            shares: list[float] = []
            for _ in range(per_round):
                label = np.asarray(teacher(raw(obs)))
                with th.no_grad():
                    own, _ = policy.predict(obs, deterministic=False)
                    mean, _ = policy.predict(obs, deterministic=True)
                gap.append(np.mean(mean == label) if discrete else np.mean(np.abs(mean - label)))
                flown = np.where(by_teacher if discrete else by_teacher[:, None], label, own)
                store.add(obs, label)
                shares.append(float(np.mean(by_teacher)))
                obs, reward, done, infos = venv.step(flown)
                last_done = np.asarray(done, dtype=bool)
                reward = self._bootstrap_truncated(np.array(reward, dtype=np.float32), last_done, infos, gamma)
                if self.dsa_callback is not None:  # the DSA learner's records, as in a rollout
                    self.dsa_callback.record(infos)
                rows["reward"].append(reward)
                rows["done"].append(np.asarray(done, dtype=bool))
                # an ocean whose episode ended is flown by a new draw of the mix
                ended = np.asarray(done).reshape(n_copies, n_uavs).all(axis=1)
                if ended.any():
                    by_teacher.reshape(n_copies, n_uavs)[ended] = (rng.random(int(ended.sum())) < beta)[:, None]
            returns = self._returns(rows, obs, gamma)
            store.set_returns(first_step, returns)
            normalizer_v = getattr(policy, "value_normalizer", None)
            if normalizer_v is not None:  # as ERPPO's train() does with each rollout's returns
                normalizer_v.update(th.as_tensor(returns.reshape(-1), device=policy.device))
            nll, mse = self._fit(store, optimizer)
            entry = {"round": r, "beta": beta, "agent_steps": per_round * n_envs, "actor_nll": nll, "critic_loss": mse,
                     "teacher_share": float(np.mean(shares)),
                     ("agreement" if discrete else "action_gap"): float(np.mean(gap))}
            self.history.append(entry)
            for key, value in entry.items():
                self.logger.record(f"kickstart/{key}", value)
            if self.verbose:
                print(f"kickstart round {r + 1}/{self.rounds}: " + ", ".join(f"{k} {v:.4g}" for k, v in entry.items()))
        model.num_timesteps += self.rounds * per_round * n_envs
        if self.anchor_steps > 0:
            self._data, self._anchor_optimizer = store, th.optim.Adam(policy.parameters(), lr=lr)
            self._anchor_start, self._anchor_lr = model.num_timesteps, lr
        if self.critic_warmup_steps > 0:
            self._warmup_end = model.num_timesteps + self.critic_warmup_steps
        model._last_obs = obs
        model._last_episode_starts = last_done
        self.logger.record("kickstart/agent_steps", self.rounds * per_round * n_envs)

    def _bootstrap_truncated(self, reward: np.ndarray, done: np.ndarray, infos: Any, gamma: float) -> np.ndarray:
        """SB3's time-limit bootstrap (``collect_rollouts``): a sub-env cut by the horizon gets γ·V(its last
        observation) added to its reward, so the critic's targets here are those PPO then regresses on."""
        cut = [i for i in np.flatnonzero(done) if infos[i].get("TimeLimit.truncated", False)
               and infos[i].get("terminal_observation") is not None]
        if not cut:
            return reward
        policy = self.model.policy
        last = {k: np.stack([infos[i]["terminal_observation"][k] for i in cut]) for k in self.model._last_obs}
        with th.no_grad():
            values = policy.predict_values(obs_as_tensor(last, policy.device)).cpu().numpy().reshape(-1)
        reward[cut] += gamma * values
        return reward

    def _returns(self, rows: dict[str, list[Any]], last_obs: Any, gamma: float) -> np.ndarray:
        """The round's discounted returns (T, n_envs), bootstrapped by the critic at the round's end."""
        policy = self.model.policy
        with th.no_grad():
            bootstrap = policy.predict_values(obs_as_tensor(last_obs, policy.device)).cpu().numpy().reshape(-1)
        rewards, dones = np.stack(rows["reward"]), np.stack(rows["done"])
        returns = np.empty_like(rewards)
        running = bootstrap.astype(np.float32)
        for t in range(len(rewards) - 1, -1, -1):
            running = rewards[t] + gamma * running * (1.0 - dones[t])
            returns[t] = running
        return returns

    def _value_error(self, returns: th.Tensor, values: th.Tensor) -> th.Tensor:
        """The critic's loss as the algorithm computes it (ERPPO's ``_value_loss``: MAPPO's value normalizer and
        Huber loss where configured), else the squared error."""
        value_loss = getattr(self.model, "_value_loss", None)
        if value_loss is not None:
            return value_loss(returns, values, getattr(self.model.policy, "value_normalizer", None))
        return th.nn.functional.mse_loss(values, returns)

    def _fit(self, store: _SampleStore, optimizer: th.optim.Optimizer, batches: int | None = None,
             critic: bool = True) -> tuple[float, float]:
        """``epochs`` passes over the samples (or ``batches`` random minibatches of them): the actor's NLL of the
        teacher's actions, plus ``vf_coef`` × the critic's squared error when ``critic``. Returns the last
        minibatch's NLL and squared error."""
        policy = self.model.policy
        discrete = self._discrete
        n = len(store)
        gen = np.random.default_rng(len(self.history) + len(self.anchor_history))
        if batches is None:
            chunks = [order[i:i + self.batch_size] for order in (gen.permutation(n) for _ in range(self.epochs))
                      for i in range(0, n, self.batch_size)]
        else:
            chunks = [gen.integers(0, n, size=min(self.batch_size, n)) for _ in range(batches)]
        policy.set_training_mode(True)
        nll = mse = float("nan")
        for idx in chunks:
            obs, actions, returns = store.batch(idx)
            batch = obs_as_tensor(obs, policy.device)
            act = th.as_tensor(actions, device=policy.device)
            act = act.long() if discrete else act.float()
            values, log_prob, _ = policy.evaluate_actions(batch, act)
            actor = -log_prob.mean()
            loss = actor
            if critic:
                target = th.as_tensor(returns, device=policy.device)
                error = self._value_error(target, values.flatten())
                loss = loss + self.vf_coef * error
                mse = error.item()
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), self.model.max_grad_norm)
            optimizer.step()
            nll = actor.item()
        policy.set_training_mode(False)
        return nll, mse
