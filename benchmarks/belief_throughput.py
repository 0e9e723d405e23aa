"""What the team belief map costs: the batched VecEnv's step alone, against the step plus the map's drift and Bayes
update for every env (``maritime_env.belief.BeliefMap`` with the sensor's POD), side by side in one process.

    python benchmarks/belief_throughput.py            # sar, 256 envs (the packaged YAML's), 3 repeats
    python benchmarks/belief_throughput.py --quick

The budget: the map update costs at most 30 % of the batched step at 256 envs. Writes
``benchmarks/results/belief_throughput.json``.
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


def measure(preset: str, n_envs: int, steps: int, with_map: bool, seed: int = 0) -> dict[str, float]:
    import maritime_env
    from maritime_env.belief import BeliefMap

    venv = maritime_env.make_vec_env(n_envs, seed=seed, backend="batched", preset=preset, infos="minimal")
    core = venv.core
    belief = BeliefMap(core.config, n_envs) if with_map else None
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, venv.num_envs, 3)).astype(np.float32)
    venv.reset()
    if belief is not None:
        belief.reset(np.arange(n_envs), core.ship_initial_position)
    map_s = 0.0
    t0 = time.perf_counter()
    for i in range(steps):
        venv.step(actions[i])
        if belief is not None:
            t1 = time.perf_counter()
            ended = np.flatnonzero(core.steps == 0)  # auto-reset copies start a new prior
            if ended.size:
                belief.reset(ended, core.ship_initial_position[ended])
            belief.advect(core.weather, core.wind_direction)
            belief.update(core.uav_positions, core.weather, core.sun_elevation, core.detections)
            map_s += time.perf_counter() - t1
    total = time.perf_counter() - t0
    venv.close()
    agent_steps = steps * n_envs * core.config.n_uavs
    return {"seconds": total, "map_seconds": map_s, "agent_steps_per_s": agent_steps / total,
            "cells": None if belief is None else belief.cells}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--preset", default="sar")
    parser.add_argument("--n-envs", type=int, default=256)
    args = parser.parse_args()
    steps, repeats = (20, 1) if args.quick else (300, 3)
    rows: list[dict[str, Any]] = []
    for r in range(repeats):  # alternate, so that the machine's drift hits both alike
        for with_map in (False, True):
            rows.append({"repeat": r, "with_map": with_map, **measure(args.preset, args.n_envs, steps, with_map, seed=r)})
    bare = float(np.median([x["seconds"] for x in rows if not x["with_map"]]))
    mapped = float(np.median([x["seconds"] for x in rows if x["with_map"]]))
    map_only = float(np.median([x["map_seconds"] for x in rows if x["with_map"]]))
    result = {
        "command": " ".join(["python benchmarks/belief_throughput.py", *sys.argv[1:]]), "machine": machine_info(),
        "commit": git_commit(), "preset": args.preset, "n_envs": args.n_envs, "steps": steps, "rows": rows,
        "map_update_over_step": map_only / (mapped - map_only), "step_with_map_over_step": mapped / bare,
        "budget": "map update <= 0.30 of the batched step",
        "within_budget": bool(map_only / (mapped - map_only) <= 0.30),
    }
    os.makedirs(RESULTS, exist_ok=True)
    atomic_write_json(os.path.join(RESULTS, f"belief_throughput{'_quick' if args.quick else ''}.json"), result)
    print(json.dumps({k: result[k] for k in ("map_update_over_step", "step_with_map_over_step", "within_budget")}))


if __name__ == "__main__":
    main()
