"""What the team belief map costs, against the budgets of the map policy, side by side in one process:

1. the batched VecEnv's step at 256 envs with the map (``belief_map=True``, v1) and without it (v0), and the map's
   share of the step: its update (drift and Bayes' rule, ``BeliefMap.advect`` / ``update``, of the persons' map and
   the vessel's) and the assembly of the
   observation keys ``"map"`` / ``"map_coarse"`` (``SimulationCore.observe_map``), timed inside the step;
2. end-to-end training with the packaged YAML (``erppo.yml``, its DSA block included) on ``MaritimeSearch-v1``
   against ``MaritimeSearch-v0``, in agent-steps per second of ``model.learn`` after one warm-up rollout;
3. the rollout buffer's size at the packaged YAML (every array of SB3's buffer, summed);
4. the map CNN's training cost per sample and epoch (:class:`~sb3_erppo.erppo.extractors.GridCNN` on the crop and
   the coarse view, minibatch 512): the default against two convolutions.

    python benchmarks/belief_throughput.py            # sar, 3 repeats
    python benchmarks/belief_throughput.py --quick

Budgets (the issue "search that learns"): the map update at most 30 % of the batched step at 256 envs; training
with the map policy at least 20,000 agent-steps/s on 2 cores at the packaged YAML; the buffer within 4 GB. Writes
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


def measure_step(preset: str, n_envs: int, steps: int, with_map: bool, seed: int = 0) -> dict[str, Any]:
    import maritime_env
    from maritime_env.config import V0_OVERRIDES

    overrides = {} if with_map else dict(V0_OVERRIDES)
    venv = maritime_env.make_vec_env(n_envs, seed=seed, backend="batched", preset=preset, infos="minimal", **overrides)
    core = venv.core
    spent = {"update": 0.0, "observation": 0.0}
    if with_map:  # time the map's parts inside the step (instance attributes shadow the methods)
        def timed(fn, key):
            def wrapper(*args, **kwargs):
                t = time.perf_counter()
                out = fn(*args, **kwargs)
                spent[key] += time.perf_counter() - t
                return out
            return wrapper
        for belief in (core.belief, core.vessel_belief):  # the persons' map and the vessel's (map_objects="all")
            if belief is not None:
                belief.update = timed(belief.update, "update")
                belief.advect = timed(belief.advect, "update")
        core.observe_map = timed(core.observe_map, "observation")
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, venv.num_envs, 3)).astype(np.float32)
    venv.reset()
    spent.update(update=0.0, observation=0.0)
    t0 = time.perf_counter()
    for i in range(steps):
        venv.step(actions[i])
    total = time.perf_counter() - t0
    venv.close()
    return {"seconds": total, "map_update_seconds": spent["update"], "map_observation_seconds": spent["observation"],
            "agent_steps_per_s": steps * venv.num_envs / total,
            "map_shape": list(core.config.map_shape) if with_map else None}


def measure_training(env_id: str, preset: str, rollouts: int, seed: int = 0) -> dict[str, Any]:
    """``model.learn`` of the packaged erppo YAML (DSA block included) for ``rollouts`` rollouts after a warm-up."""
    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config("erppo", env_id, env_kwargs={"preset": preset}, seed=seed)
    run = build_run(spec, device="cpu")
    model = run.model
    per_rollout = model.n_steps * model.env.num_envs
    model.learn(per_rollout, callback=run.callbacks)  # warm-up: the first rollout builds caches and tables
    start = model.num_timesteps
    t0 = time.perf_counter()
    model.learn(rollouts * per_rollout, callback=run.callbacks, reset_num_timesteps=False)
    seconds = time.perf_counter() - t0
    buffer = model.rollout_buffer
    arrays = [v for v in vars(buffer).values() if isinstance(v, np.ndarray)]
    arrays += [v for v in getattr(buffer, "observations", {}).values()] if isinstance(buffer.observations, dict) else []
    buffer_bytes = int(sum(a.nbytes for a in arrays))
    keys = sorted(model.observation_space.spaces)
    run.env.close()
    return {"env_id": env_id, "agent_steps": model.num_timesteps - start, "seconds": seconds,
            "agent_steps_per_s": (model.num_timesteps - start) / seconds, "rollout_buffer_bytes": buffer_bytes,
            "n_envs": spec.n_envs, "n_steps": model.n_steps, "batch_size": model.batch_size, "n_epochs": model.n_epochs,
            "observation_keys": keys, "actor_keys": list(getattr(model.policy, "actor_keys", []))}


def measure_cnn(preset: str, channels: tuple[int, ...], repeats: int = 20) -> dict[str, Any]:
    import torch as th

    import maritime_env
    from sb3_erppo.erppo.extractors import GridCNN

    space = maritime_env.parallel_env(preset).observation_space("uav_0")
    nets = [GridCNN(space[key], channels) for key in ("map", "map_coarse")]
    batch = [th.rand((512, *space[key].shape)) for key in ("map", "map_coarse")]
    for _ in range(3):
        sum(net(x).sum() for net, x in zip(nets, batch, strict=True)).backward()
    t0 = time.perf_counter()
    for _ in range(repeats):
        sum(net(x).sum() for net, x in zip(nets, batch, strict=True)).backward()
    seconds = (time.perf_counter() - t0) / repeats
    return {"channels": list(channels), "train_us_per_sample": seconds / 512 * 1e6,
            "parameters": int(sum(p.numel() for net in nets for p in net.parameters()))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--preset", default="sar")
    parser.add_argument("--n-envs", type=int, default=256)
    args = parser.parse_args()
    steps, repeats, rollouts = (20, 1, 1) if args.quick else (300, 3, 6)
    rows: list[dict[str, Any]] = []
    for r in range(repeats):  # alternate, so that the machine's drift hits both alike
        for with_map in (False, True):
            rows.append({"repeat": r, "with_map": with_map, **measure_step(args.preset, args.n_envs, steps, with_map, r)})
    mapped = [x for x in rows if x["with_map"]]
    step = float(np.median([x["seconds"] for x in mapped]))
    update = float(np.median([x["map_update_seconds"] for x in mapped]))
    observation = float(np.median([x["map_observation_seconds"] for x in mapped]))
    bare = float(np.median([x["seconds"] for x in rows if not x["with_map"]]))
    training = []
    for r in range(max(1, repeats - 1)):
        for env_id in ("MaritimeSearch-v0", "MaritimeSearch-v1"):
            training.append({"repeat": r, **measure_training(env_id, args.preset, rollouts, seed=r)})
    v1_rate = float(np.median([t["agent_steps_per_s"] for t in training if t["env_id"].endswith("v1")]))
    v1_buffer = max(t["rollout_buffer_bytes"] for t in training if t["env_id"].endswith("v1"))
    cnn = [measure_cnn(args.preset, c) for c in ((16,), (8, 16))]
    result = {
        "command": " ".join(["python benchmarks/belief_throughput.py", *sys.argv[1:]]), "machine": machine_info(),
        "commit": git_commit(), "preset": args.preset, "n_envs": args.n_envs, "steps": steps, "rows": rows,
        "map_update_share_of_step": update / step, "map_observation_share_of_step": observation / step,
        "step_with_map_over_step": step / bare, "training": training, "training_agent_steps_per_s_v1": v1_rate,
        "rollout_buffer_bytes_v1": v1_buffer, "cnn": cnn,
        "budgets": {"map_update_share_of_step <= 0.30": bool(update / step <= 0.30),
                    "training_agent_steps_per_s_v1 >= 20000": bool(v1_rate >= 20_000),
                    "rollout_buffer_bytes_v1 <= 4 GB": bool(v1_buffer <= 4 * 2 ** 30)},
    }
    os.makedirs(RESULTS, exist_ok=True)
    atomic_write_json(os.path.join(RESULTS, f"belief_throughput{'_quick' if args.quick else ''}.json"), result)
    print(json.dumps({k: result[k] for k in ("map_update_share_of_step", "map_observation_share_of_step",
                                             "step_with_map_over_step", "training_agent_steps_per_s_v1",
                                             "rollout_buffer_bytes_v1", "cnn", "budgets")}, indent=1))


if __name__ == "__main__":
    main()
