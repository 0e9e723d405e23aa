"""The greedy POS planner against the parallel sweep: probability of success (POS) at the horizon and objects
confirmed, on the same named episodes, with a concentrated prior (``sar``: the persons within 500 m of the datum) and
a uniform one (the persons anywhere in the area), where a sweep is near-optimal.

    python benchmarks/greedy_pos.py            # 2 priors x 2 action types x 64 episodes
    python benchmarks/greedy_pos.py --quick

POS at the horizon is scored by a belief map of its own (:class:`maritime_env.belief.BeliefMap`, the sensor's POD),
fed with every UAV's position at every step of the episode: the search-theory probability that the looks found a
person, whatever the policy. Writes ``benchmarks/results/greedy_pos.json``.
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
PRIORS = {"concentrated": {}, "uniform": {"person_spread": 3000.0}}  # 3 km covers the 2 km area from any datum


def score(name: str, env_kwargs: dict[str, Any], action_type: str, episodes: Any, n_envs: int) -> dict[str, float]:
    from maritime_env.belief import BeliefMap
    from maritime_env.vec_env import frames_source
    from sb3_erppo.evaluation import evaluate_episodes, reference_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    venv = maritime_vec_env(ENV_IDS[action_type], n_envs, episodes.base_seed, env_kwargs)
    cfg = venv.unwrapped.config
    n_u = cfg.n_uavs
    source = frames_source(venv)
    scorer = BeliefMap(cfg, n_envs)
    pos_at_horizon: dict[int, float] = {}
    playing = np.full(n_envs, -1)

    def on_step(_venv: Any, _obs: Any, _actions: Any, infos: Any, episode: np.ndarray) -> None:
        nonlocal playing
        current = episode[::n_u]
        if infos is None:
            scorer.reset(np.arange(n_envs), source.current_frames.datum[::n_u])
        else:
            frames = source.step_frames  # the step's looks, terminal frames included
            scorer.update(frames.pose.reshape(n_envs, n_u, 3), frames.weather[::n_u], frames.sun_elevation[::n_u])
            core = venv.unwrapped.core
            scorer.advect(frames.weather[::n_u], core.wind_direction)
            for copy in np.flatnonzero((playing >= 0) & (current != playing)):  # its scored episode just ended
                pos_at_horizon[int(playing[copy])] = float(scorer.found[copy])
        playing = current.copy()

    t0 = time.perf_counter()
    played = evaluate_episodes(reference_policy(name, venv), venv, episodes, on_step=on_step)
    venv.close()
    return {"confirmed": float(np.mean([e["confirmed"] for e in played])),
            "return": float(np.mean([e["return"] for e in played])),
            "pos_at_horizon": float(np.mean([pos_at_horizon[e["episode"]] for e in played])),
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
