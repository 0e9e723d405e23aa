"""The greedy POS planner against the parallel sweep and the datum rule on ``sar``: probability of success (POS) at
the horizon and objects confirmed, on the same named episodes.

    python benchmarks/greedy_pos.py            # 2 action types x 64 episodes
    python benchmarks/greedy_pos.py --quick

POS at the horizon is ``evaluate_episodes``' ``pos_at_horizon``: the team's looks at every step scored on a belief
map of its own (:class:`maritime_env.belief.BeliefMap`, the sensor's POD), the same for every policy. A comparison on
a uniform prior (where a sweep is near-optimal) needs the simulator to draw the persons uniformly over the area, which
it does not (they start within ``person_spread`` of the datum, clipped to the area), so it is not made here.
Writes ``benchmarks/results/greedy_pos.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import git_commit, machine_info
from sb3_erppo.common.files import atomic_write_json

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
ENV_IDS = {"continuous": "MaritimeSearch-v0", "discrete": "MaritimeSearchDiscrete-v0"}
PRIORS = {"concentrated": {}}  # sar: the persons within 500 m of the datum


def score(name: str, env_kwargs: dict[str, Any], action_type: str, episodes: Any, n_envs: int) -> dict[str, float]:
    from sb3_erppo.evaluation import evaluate_episodes, reference_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    venv = maritime_vec_env(ENV_IDS[action_type], n_envs, episodes.base_seed, env_kwargs)
    t0 = time.perf_counter()
    played = evaluate_episodes(reference_policy(name, venv), venv, episodes)
    venv.close()
    return {"confirmed": float(np.mean([e["confirmed"] for e in played])),
            "return": float(np.mean([e["return"] for e in played])),
            "pos_at_horizon": float(np.mean([e["pos_at_horizon"] for e in played])),
            "wall_s": time.perf_counter() - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    from sb3_erppo.evaluation import EpisodeList

    episodes = EpisodeList.for_seed(0, 8 if args.quick else 64)
    t0 = time.perf_counter()
    results: dict[str, Any] = {}
    for prior, overrides in PRIORS.items():
        for action_type in ENV_IDS:
            kwargs = {"preset": "sar", "reward": "information", **overrides}
            results[f"{prior}/{action_type}"] = {name: score(name, kwargs, action_type, episodes, 8)
                                                 for name in ("lawnmower", "greedy", "datum")}
    checks = {key: {"greedy_over_sweep_pos": r["greedy"]["pos_at_horizon"] / r["lawnmower"]["pos_at_horizon"]}
              for key, r in results.items()}
    result = {"command": " ".join(["python benchmarks/greedy_pos.py", *sys.argv[1:]]), "machine": machine_info(),
              "commit": git_commit(), "wall_s": time.perf_counter() - t0, "episode_list": episodes.to_dict(),
              "priors": PRIORS, "results": results, "checks": checks}
    os.makedirs(RESULTS, exist_ok=True)
    atomic_write_json(os.path.join(RESULTS, f"greedy_pos{'_quick' if args.quick else ''}.json"), result)
    print(json.dumps({"results": results, "checks": checks}, indent=1))


if __name__ == "__main__":
    main()
