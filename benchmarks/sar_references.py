"""The references on the ``sar`` preset, on named episode lists: what a team that does not learn achieves there.

    python benchmarks/sar_references.py            # 3 seeds x 100 episodes, both action types (a few minutes)
    python benchmarks/sar_references.py --quick    # 1 seed x 16 episodes

Every reference (random, the parallel sweep, the datum rule, the greedy POS planner, and the privileged oracle) is
scored on the same episodes (``EpisodeList.for_seed(seed, episodes)``), with the information reward. Per reference it
records the mean return, objects confirmed, the share of episodes that confirm nothing, the mean step of a
confirmation, the probability of success at the horizon (the team's looks scored on a belief map), and the
parallel sweep's derivation: its altitude, sweep width W, track spacing and the coverage factor C = W·L/A of the
search area A = (2 · person_spread)² with L the team's track over the horizon. Writes
``benchmarks/results/sar_references.json``.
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
REFERENCES = ("random", "lawnmower", "datum", "greedy", "oracle")


def sweep_derivation(action_type: str) -> dict[str, float]:
    from maritime_env import PRESETS
    from sb3_erppo.search.policies import lawnmower_altitude

    cfg = PRESETS["sar"].replace(action_type=action_type)
    d = lawnmower_altitude(cfg)
    best = int(np.argmax(d["objective"]))
    track = cfg.n_uavs * cfg.max_speed * cfg.max_steps
    area = (2 * cfg.person_spread) ** 2
    return {"altitude_m": float(d["altitude"]), "sweep_width_m": float(d["sweep_width"][best]),
            "track_spacing_m": float(d["footprint_width"][best]), "team_track_m": float(track),
            "search_area_m2": float(area), "coverage_factor": float(track * d["sweep_width"][best] / area),
            "pod_per_pass": float(d["pod"][best])}


def run(action_type: str, seed: int, episodes: int, n_envs: int) -> dict[str, Any]:
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, reference_policy
    from sb3_erppo.zoo.run import maritime_vec_env

    episode_list = EpisodeList.for_seed(seed, episodes)
    venv = maritime_vec_env(ENV_IDS[action_type], n_envs, episode_list.base_seed, {"preset": "sar", "reward": "information"})
    out: dict[str, Any] = {"action_type": action_type, "seed": seed, "episode_list": episode_list.to_dict()}
    digests = None
    for name in REFERENCES:
        t0 = time.perf_counter()
        played = evaluate_episodes(reference_policy(name, venv, seed=seed), venv, episode_list)
        states = [e["initial_state"] for e in played]
        assert digests is None or states == digests, "the references must see the same episodes"
        digests = states
        confirmed = np.array([e["confirmed"] for e in played], float)
        times = np.array([e["time_to_confirm"] for e in played], float)
        out[name] = {"return": float(np.mean([e["return"] for e in played])), "confirmed": float(confirmed.mean()),
                     "pos_at_horizon": float(np.mean([e["pos_at_horizon"] for e in played])),
                     "confirmed_nothing": float(np.mean(confirmed == 0)),
                     "time_to_confirm": float(np.nanmean(times)) if np.isfinite(times).any() else float("nan"),
                     "wall_s": time.perf_counter() - t0}
    venv.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    seeds, episodes = ((0,), 16) if args.quick else ((0, 1, 2), 100)
    t0 = time.perf_counter()
    runs = [run(a, s, episodes, 8) for a in ENV_IDS for s in seeds]
    summary = {a: {name: {k: float(np.mean([r[name][k] for r in runs if r["action_type"] == a]))
                          for k in ("return", "confirmed", "confirmed_nothing", "time_to_confirm", "pos_at_horizon")}
                   for name in REFERENCES} for a in ENV_IDS}
    result = {"command": " ".join(["python benchmarks/sar_references.py", *sys.argv[1:]]), "machine": machine_info(),
              "commit": git_commit(), "wall_s": time.perf_counter() - t0, "reward": "information",
              "episodes_per_seed": episodes, "seeds": list(seeds),
              "sweep": {a: sweep_derivation(a) for a in ENV_IDS}, "summary": summary, "runs": runs}
    os.makedirs(RESULTS, exist_ok=True)
    atomic_write_json(os.path.join(RESULTS, f"sar_references{'_quick' if args.quick else ''}.json"), result)
    print(json.dumps({"sweep": result["sweep"], "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
