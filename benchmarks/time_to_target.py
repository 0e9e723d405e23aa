"""Time to target: the wall-clock minutes each contestant, at its packaged YAML, needs on this machine to reach the
lawnmower's return, side by side in one session.

    python benchmarks/time_to_target.py                   # 6 contestants x 4 min on 2 cores, about 30 min
    python benchmarks/time_to_target.py --budget 120      # seconds of training per contestant
    python benchmarks/time_to_target.py --quick           # smoke run

The target is the best reference that knows no more than the agents: today the lawnmower
(``sb3_erppo.search.policies``; add better ones beside it as they come), scored on the same
evaluation episodes as the contestants
(its continuous or discrete form, as the contestant's actions). Each contestant trains with its packaged YAML on
the ``easy`` preset with the information reward (where the learners learn; the learning benchmark's task), and
every ``--eval-every`` seconds of training its greedy policy is scored on 32 evaluation episodes, the same initial
states every time (an eval env seeded ``EVAL_SEED`` afresh). Training time excludes the evaluations and the setup
(the DSA survey and fit are reported as ``setup_s``). A contestant that does not reach the target within
``--budget`` seconds is reported as not reaching it, with its best score. One ``learn`` call per contestant: the
off-policy ones learn for their YAML's ``n_timesteps`` (their exploration is scheduled over it, so they may stop
before the budget), the PPO family, whose schedules are constant, until the budget. Ratios to PPO (the IPPO of
``ppo.yml``) are of the times to target and of the training rates, measured in
this session. Writes ``benchmarks/results/time_to_target.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import machine_info, write_json
from benchmarks.yaml_efficiency import ENV_KWARGS, EVAL_SEED, evaluate_run, lawnmower_score  # the same task and episodes

EVAL_EPISODES = 32
#: the on-policy contestants' learn budget: far beyond what the wall-clock budget allows
ON_POLICY_STEPS = 10**10
#: contestant → (algo, env id)
CONTESTANTS: dict[str, tuple[str, str]] = {
    "ppo": ("ppo", "MaritimeSearch-v0"),
    "erppo": ("erppo", "MaritimeSearch-v0"),
    "mappo": ("mappo", "MaritimeSearch-v0"),
    "sac": ("sac", "MaritimeSearch-v0"),
    "erppo_discrete": ("erppo", "MaritimeSearchDiscrete-v0"),
    "ddqn": ("ddqn", "MaritimeSearchDiscrete-v0"),
}


def race(name: str, algo: str, env_id: str, target: float, budget_s: float, eval_every_s: float,
         episodes: int) -> dict[str, Any]:
    """One ``learn`` of the YAML's budget (so its schedules, e.g. DQN's exploration, are the YAML's), stopped by a
    callback when the target is reached or ``budget_s`` seconds of training have passed; the callback scores the
    policy every ``eval_every_s`` seconds of training, and its clock stops while it scores."""
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_erppo.zoo.run import RunSpec, build_run

    t0 = time.perf_counter()
    spec = RunSpec.from_config(algo, env_id, env_kwargs=ENV_KWARGS, seed=0)
    run = build_run(spec, device="cpu")
    setup_s = time.perf_counter() - t0
    model = run.model

    def score() -> float:
        return float(evaluate_run(run, episodes)["return"])

    class Race(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.train_s, self.next_eval, self.reached_s = 0.0, eval_every_s, None
            self.points = [{"wall_s": 0.0, "agent_steps": 0, "return": score()}]
            self._since = 0.0

        def _on_training_start(self) -> None:
            self._since = time.perf_counter()

        def _on_step(self) -> bool:
            now = time.perf_counter()
            self.train_s += now - self._since
            self._since = now
            if self.train_s < self.next_eval and self.train_s < budget_s:
                return True
            self.points.append({"wall_s": self.train_s, "agent_steps": int(self.num_timesteps), "return": score()})
            self.next_eval += eval_every_s
            self._since = time.perf_counter()  # the scoring is not training time
            if self.points[-1]["return"] >= target:
                self.reached_s = self.train_s
                return False
            return self.train_s < budget_s

    race_callback = Race()
    # the off-policy YAMLs' exploration is scheduled over their n_timesteps; the PPO family's schedules are
    # constant, so only the wall-clock budget (or the target) ends their race
    total = spec.n_timesteps if hasattr(model, "replay_buffer") else ON_POLICY_STEPS
    model.learn(total, callback=[*run.callbacks, race_callback])
    points, reached_s, wall = race_callback.points, race_callback.reached_s, race_callback.train_s
    print(f"{name}: {f'reached at {reached_s:.0f} s' if reached_s is not None else 'not reached'}, "
          f"best {max(p['return'] for p in points):.2f} / target {target:.2f}", flush=True)
    run.env.close()
    return {"algo": algo, "env_id": env_id, "setup_s": setup_s, "target_return": target,
            "learn_total_timesteps": total, "reached": reached_s is not None,
            "minutes_to_target": None if reached_s is None else reached_s / 60.0,
            "best_return": max(p["return"] for p in points), "train_wall_s": wall,
            "agent_steps_per_s": model.num_timesteps / wall if wall else None, "points": points}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--budget", type=float, default=240.0, help="seconds of training per contestant")
    parser.add_argument("--eval-every", type=float, default=15.0, help="seconds of training between evaluations")
    parser.add_argument("--contestants", nargs="+", default=list(CONTESTANTS), choices=list(CONTESTANTS))
    args = parser.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    budget, every, episodes = (10.0, 5.0, 8) if args.quick else (args.budget, args.eval_every, EVAL_EPISODES)
    t_start = time.perf_counter()
    env_ids = {CONTESTANTS[c][1] for c in args.contestants}
    targets = {env_id: lawnmower_score(episodes, env_id)["return"] for env_id in env_ids}
    results = {c: race(c, *CONTESTANTS[c], targets[CONTESTANTS[c][1]], budget, every, episodes)
               for c in args.contestants}
    ppo = results.get("ppo")
    for row in results.values():
        if ppo is not None:
            row["agent_steps_per_s_over_ppo"] = (row["agent_steps_per_s"] / ppo["agent_steps_per_s"]
                                                 if row["agent_steps_per_s"] and ppo["agent_steps_per_s"] else None)
            row["time_to_target_over_ppo"] = (row["minutes_to_target"] / ppo["minutes_to_target"]
                                              if row["reached"] and ppo["reached"] else None)
    result = {
        "command": "python benchmarks/time_to_target.py" + (" --quick" if args.quick else
                                                             f" --budget {args.budget:g} --eval-every {args.eval_every:g}"),
        "machine": {**machine_info(), "torch_threads": torch.get_num_threads()},
        "env_kwargs": ENV_KWARGS,
        "target": "the lawnmower's return on the same evaluation episodes (continuous or discrete, as the contestant)",
        "target_returns": targets,
        "eval": {"episodes": episodes, "seed": EVAL_SEED},
        "budget_s": budget,
        "contestants": results,
        "wall_seconds": time.perf_counter() - t_start,
    }
    print(write_json("time_to_target.json", result))
    for name, row in results.items():
        print(name, row["reached"], row["minutes_to_target"], round(row["best_return"], 2), np.round(
            row["agent_steps_per_s"] or 0))


if __name__ == "__main__":
    main()
