"""What keeps a kickstarted search through PPO's updates: one seed of the sar learning benchmark's discrete MAPPO run
under variants of its kickstart, scored on the same named episodes as the greedy POS planner, its teacher.

    python benchmarks/kickstart_variants.py                     # the committed result: seed 1, 3M agent-steps
    python benchmarks/kickstart_variants.py --variants base,anchor --seed 2 --timesteps 2000000

Every variant is the sar profile's ``mappo`` contestant (mappo.yml's ``MaritimeSearchDiscrete-v1`` entry, the
learning benchmark's own run code, ``benchmarks.learning._run``) with some hyperparameters replaced:

- ``base``: the entry as the sar benchmark ran it before the anchor (1M agent-steps of DAgger from the greedy planner,
  then PPO at 1e-4);
- ``anchor``: a behaviour-cloning anchor that never fades (``anchor_schedule="constant"``, 16 minibatches of the
  stored teacher labels after each update, at the fit's step size);
- ``anchor4``: the same anchor with 4 minibatches;
- ``warmup``: no anchor; the first 500k agent-steps of updates train the critic alone (``critic_warmup_steps``);
- ``gamma995``: no anchor; γ = 0.995 instead of 0.99 (a longer horizon for the discounted objective);
- ``anchor_lr3e4``: the anchor, and PPO at 3e-4.

Per variant it records the curve (the first 32 episodes of the seed's list, each tenth of the budget), the final
deterministic and stochastic scores on the seed's 100 episodes, and beside them the greedy planner's and the
parallel sweep's scores on the same 100 episodes. The run folders go to ``benchmarks/results/kickstart_variants/``;
the summary to ``benchmarks/results/kickstart_variants.json``. Two variants run at once (one core each).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import git_commit, machine_info
from sb3_erppo.common.files import atomic_write_json

RESULTS = Path(__file__).resolve().parent / "results"
_KICK = {"teacher": "greedy", "steps": 1_000_000, "rounds": 4, "epochs": 2, "learning_rate": 5e-4}
_ANCHOR = {"anchor_steps": 10**9, "anchor_batches": 16, "anchor_schedule": "constant"}
#: the hyperparameters each variant replaces in the sar mappo contestant's discrete entry
VARIANTS: dict[str, dict[str, Any]] = {
    "base": {"learning_rate": 1e-4, "kickstart": _KICK},
    "anchor": {"learning_rate": 1e-4, "kickstart": {**_KICK, **_ANCHOR}},
    "anchor4": {"learning_rate": 1e-4, "kickstart": {**_KICK, **_ANCHOR, "anchor_batches": 4}},
    "warmup": {"learning_rate": 1e-4, "kickstart": {**_KICK, "critic_warmup_steps": 500_000}},
    "gamma995": {"learning_rate": 1e-4, "gamma": 0.995, "kickstart": _KICK},
    "anchor_lr3e4": {"learning_rate": 3e-4, "kickstart": {**_KICK, **_ANCHOR}},
}
REFERENCES = ("greedy", "lawnmower")


def run_variant(variant: str, seed: int, timesteps: int, out_root: str) -> dict[str, Any]:
    """Train one variant (the learning benchmark's run code) and return its curve and final scores."""
    import torch

    import benchmarks.learning as L

    torch.set_num_threads(1)
    name = f"mappo_{variant}"
    L.CONTESTANTS[name] = {**L.CONTESTANTS["mappo"], "overrides": {**L.CONTESTANTS["mappo"]["overrides"],
                                                                   **VARIANTS[variant]}}
    out = Path(out_root) / f"{variant}_seed_{seed}"
    out.mkdir(parents=True, exist_ok=True)
    task = {"profile": "sar", "contestant": name, "action_type": "discrete", "seed": seed, "dir": str(out),
            "timesteps": timesteps}
    start = time.perf_counter()
    result = L._run(task, out, start)
    curve = []
    with open(out / "curve.csv") as handle:
        for row in csv.DictReader(handle):
            curve.append({k: float(row[k]) for k in ("timesteps", "confirmed", "return", "pos_at_horizon")})
    kick = result.get("kickstart") or {}
    return {"variant": variant, "overrides": VARIANTS[variant], "seed": seed, "timesteps": result["timesteps"],
            "wall_s": time.perf_counter() - start, "summary": result["summary"],
            "summary_stochastic": result["summary_stochastic"], "curve": curve,
            "per_episode_confirmed": [e["confirmed"] for e in result["episodes"]],
            "kickstart_rounds": kick.get("rounds"), "anchor_updates": len(kick.get("anchor") or [])}


def run_reference(name: str, seed: int) -> dict[str, Any]:
    """A reference on the same 100 episodes, through the learning benchmark's reference code."""
    import benchmarks.learning as L
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, reference_policy, summarize

    profile = L.PROFILES["sar"]
    config = L.env_config(profile, "discrete")
    episode_list = EpisodeList.for_seed(seed, profile.eval_episodes)
    venv = L.make_env(config, profile.eval_envs, episode_list.base_seed)
    episodes = evaluate_episodes(reference_policy(name, venv, seed=seed), venv, episode_list)
    return {"summary": summarize(episodes), "per_episode_confirmed": [e["confirmed"] for e in episodes]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {list(VARIANTS)}")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timesteps", type=int, default=3_000_000)
    parser.add_argument("--max-concurrent", type=int, default=2)
    parser.add_argument("--out", default=str(RESULTS / "kickstart_variants.json"))
    args = parser.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"--variants: unknown {unknown}; allowed {list(VARIANTS)}")
    if args.timesteps < 1_000_000 * 2:
        parser.error(f"--timesteps={args.timesteps}: allowed >= 2000000 (the kickstart takes 1M, at most half)")
    commit = git_commit()
    runs_root = str(RESULTS / "kickstart_variants")
    with ProcessPoolExecutor(max_workers=args.max_concurrent) as pool:
        futures = {v: pool.submit(run_variant, v, args.seed, args.timesteps, runs_root) for v in variants}
        references = {name: run_reference(name, args.seed) for name in REFERENCES}
        results = {v: f.result() for v, f in futures.items()}
    greedy = np.asarray(references["greedy"]["per_episode_confirmed"])
    for entry in results.values():
        mine = np.asarray(entry["per_episode_confirmed"])
        # paired on the same episodes: the mean difference to the teacher and its standard error
        diff = mine - greedy
        entry["minus_greedy"] = {"mean": float(diff.mean()), "se": float(diff.std(ddof=1) / np.sqrt(len(diff)))}
    payload = {"benchmark": "kickstart_variants", "git_commit": commit, "machine": machine_info(),
               "profile": "sar", "action_type": "discrete", "seed": args.seed, "timesteps": args.timesteps,
               "eval_episodes": len(greedy), "references": references, "variants": results}
    atomic_write_json(args.out, payload)
    print(f"{'variant':<14} {'confirmed':>9} {'stoch':>6} {'return':>7} {'POS':>6} {'- greedy':>16}")
    for name, ref in references.items():
        s = ref["summary"]
        print(f"{name:<14} {s['confirmed']:9.2f} {'':>6} {s['return']:7.2f} {s['pos_at_horizon']:6.3f}")
    for v, entry in results.items():
        s, d = entry["summary"], entry["minus_greedy"]
        print(f"{v:<14} {s['confirmed']:9.2f} {entry['summary_stochastic']['confirmed']:6.2f} {s['return']:7.2f} "
              f"{s['pos_at_horizon']:6.3f} {d['mean']:+8.2f} ± {d['se']:.2f}")
    print(json.dumps({"written": args.out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
