"""Does the fast YAML keep its sample efficiency? ERPPO with the packaged ``erppo.yml`` (256 oceans, n_steps 32,
batch 512, 1 epoch) against the settings it replaced (8 oceans, n_steps 200, batch 1000, 10 epochs), everything
else the same (the DSA block, the policy, γ, λ, learning rate, clip), on the ``easy`` preset with the information
reward (the learning benchmark's task).

    python benchmarks/yaml_efficiency.py            # 2 YAMLs x 3 seeds x 2M agent-steps, about 20 min on 2 cores
    python benchmarks/yaml_efficiency.py --quick    # smoke run

For each run: the team return and objects confirmed on the same 32 evaluation episodes (an eval env seeded
``EVAL_SEED`` afresh at every evaluation, so every evaluation and both YAMLs see the same initial states), after
every ``--eval-every`` agent-steps, with the training wall time so far (the evaluations not counted). The lawnmower's
score on those episodes is recorded for scale.

Reported: the return at equal agent-steps (each evaluation point, and the last) and at equal wall time (each YAML's
return at the new YAML's total training time: the old YAML's last evaluation before it). Writes
``benchmarks/results/yaml_efficiency.json``.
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

ENV_ID = "MaritimeSearch-v0"
PRESET = "easy"
#: the learning benchmark's task: the information reward (the team's gain in best locational probability; the
#: default detection-count reward pays a UAV for hovering over what it already found)
ENV_KWARGS = {"preset": PRESET, "reward": "information"}
EVAL_SEED = 7_000_000  # far from every training stream (copy b of seed s trains on s + b)
EVAL_EPISODES = 32
#: the settings of erppo.yml before 0.3
OLD = {"n_envs": 8, "n_steps": 200, "batch_size": 1000, "n_epochs": 10}


def evaluate_run(run: Any, episodes: int) -> dict[str, float]:
    from sb3_erppo.search.evaluation import evaluate, model_policy, summarize

    eval_env = run.make_eval_env(n_envs=episodes, seed=EVAL_SEED)
    try:
        summary = summarize(evaluate(model_policy(run.model), eval_env, episodes))
    finally:
        eval_env.close()
    return {"return": summary["return"], "confirmed": summary["confirmed"]}


def lawnmower_score(episodes: int, env_id: str = ENV_ID) -> dict[str, float]:
    """The lawnmower's return and objects confirmed on the evaluation episodes (``env_id``: its action type)."""
    from sb3_erppo.search.evaluation import evaluate, summarize
    from sb3_erppo.search.policies import lawnmower_policy
    from sb3_erppo.zoo.run import RunSpec

    spec = RunSpec.from_config("erppo", env_id, overrides={"dsa": None}, env_kwargs=ENV_KWARGS)
    venv = spec.make_vec_env(episodes, seed=EVAL_SEED, eval_env=True)
    summary = summarize(evaluate(lawnmower_policy(venv), venv, episodes))
    venv.close()
    return {"return": summary["return"], "confirmed": summary["confirmed"]}


def train_one(name: str, overrides: dict[str, Any], seed: int, budget: int, eval_every: int,
              episodes: int) -> dict[str, Any]:
    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config("erppo", ENV_ID, overrides=overrides, env_kwargs=ENV_KWARGS, seed=seed,
                               n_timesteps=budget)
    run = build_run(spec, device="cpu")
    model = run.model
    rollout = model.n_steps * run.env.num_envs
    points: list[dict[str, float]] = [{"agent_steps": 0, "wall_s": 0.0, **evaluate_run(run, episodes)}]
    wall = 0.0
    next_eval = eval_every
    while model.num_timesteps < budget:
        chunk = max(rollout, (min(next_eval, budget) - model.num_timesteps) // rollout * rollout)
        t0 = time.perf_counter()
        model.learn(chunk, callback=run.callbacks, reset_num_timesteps=model.num_timesteps == 0)
        wall += time.perf_counter() - t0
        if model.num_timesteps >= next_eval or model.num_timesteps >= budget:
            points.append({"agent_steps": int(model.num_timesteps), "wall_s": wall, **evaluate_run(run, episodes)})
            next_eval += eval_every
            print(f"{name} seed {seed}: {model.num_timesteps} steps, {wall:.0f} s, return "
                  f"{points[-1]['return']:.3f}", flush=True)
    run.env.close()
    return {"yaml": name, "seed": seed, "settings": {k: getattr(model, k) for k in ("n_steps", "batch_size", "n_epochs")}
            | {"n_envs_oceans": spec.n_envs, "num_envs": run.env.num_envs}, "points": points,
            "agent_steps_per_s": model.num_timesteps / wall}


def at_wall(points: list[dict[str, float]], wall_s: float) -> float:
    """The return of the last evaluation made by ``wall_s`` of training."""
    made = [p for p in points if p["wall_s"] <= wall_s + 1e-9]
    return made[-1]["return"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--budget", type=int, default=2_000_000, help="agent-steps per run")
    parser.add_argument("--eval-every", type=int, default=250_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    budget, eval_every, episodes = (60_000, 30_000, 8) if args.quick else (args.budget, args.eval_every, EVAL_EPISODES)
    yamls = {"new": {}, "old": dict(OLD)}
    if args.quick:
        yamls = {"new": {"n_envs": 32}, "old": dict(OLD)}
    t_start = time.perf_counter()
    runs = [train_one(name, overrides, seed, budget, eval_every, episodes)
            for seed in args.seeds for name, overrides in yamls.items()]
    by_yaml = {name: [r for r in runs if r["yaml"] == name] for name in yamls}
    summary: dict[str, Any] = {}
    for name, rs in by_yaml.items():
        summary[name] = {
            "final_return_per_seed": [r["points"][-1]["return"] for r in rs],
            "final_return_mean": float(np.mean([r["points"][-1]["return"] for r in rs])),
            "final_confirmed_mean": float(np.mean([r["points"][-1]["confirmed"] for r in rs])),
            "train_wall_s_per_seed": [r["points"][-1]["wall_s"] for r in rs],
            "agent_steps_per_s_per_seed": [r["agent_steps_per_s"] for r in rs],
        }
    new_wall = {r["seed"]: r["points"][-1]["wall_s"] for r in by_yaml["new"]}
    equal_wall = {name: [at_wall(r["points"], new_wall[r["seed"]]) for r in rs] for name, rs in by_yaml.items()}
    result = {
        "command": "python benchmarks/yaml_efficiency.py" + (" --quick" if args.quick else ""),
        "machine": machine_info(),
        "env_kwargs": ENV_KWARGS,
        "budget_agent_steps": budget,
        "eval": {"episodes": episodes, "seed": EVAL_SEED, "every_agent_steps": eval_every,
                 "note": "the same initial states at every evaluation and for both YAMLs"},
        "yamls": {"new": "the packaged erppo.yml", "old": OLD},
        "lawnmower_on_the_eval_episodes": lawnmower_score(episodes),
        "summary": summary,
        "equal_wall_time": {"wall_s_per_seed": new_wall,
                            "return_per_seed": equal_wall,
                            "return_mean": {k: float(np.mean(v)) for k, v in equal_wall.items()}},
        "runs": runs,
        "wall_seconds": time.perf_counter() - t_start,
    }
    print(write_json("yaml_efficiency.json", result))
    print({k: (v["final_return_mean"], v["final_confirmed_mean"]) for k, v in summary.items()},
          result["equal_wall_time"]["return_mean"])


if __name__ == "__main__":
    main()
