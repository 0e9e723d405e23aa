"""Off-policy training at useful speed: SAC and Double DQN against their bare gradient-step rate, at the packaged
YAMLs' update-to-data ratio, and against the settings they replaced, measured side by side in one run.

    python benchmarks/offpolicy_throughput.py            # about 4 min on 2 cores
    python benchmarks/offpolicy_throughput.py --quick    # smoke run

The update-to-data ratio (UTD) is gradient steps per agent-step: ``gradient_steps / (n_envs × n_uavs)`` for
``train_freq: 1``. It is the YAML's to set; both settings of each algorithm here have the same UTD (SAC 0.2, DDQN
0.1), so they learn from the same number of updates per sample, and the new one only collects from many more
sub-envs per call (64 oceans × 5 UAVs instead of 4 × 5). Per algorithm and setting, on the run that
``python -m sb3_erppo.train`` builds:

- ``bare_gradient_steps_per_s``: ``model.train(gradient_steps, batch_size)`` alone, on a replay buffer filled past
  ``learning_starts``;
- ``learn_agent_steps_per_s``: ``model.learn`` past ``learning_starts`` (SB3's ``fps``), and the gradient steps
  per second it achieves (``× UTD``), whose ratio to the bare rate says what the collection costs;
- the bound ``bare rate / UTD`` agent-steps/s: a gradient step of SAC (batch 256, MLP [128, 128]) costs about 3-4
  ms here and one of DQN about 1.5 ms, so at these ratios the training rate cannot pass a few thousand agent-steps/s
  whatever the env does. Only a lower UTD, which the YAML would have to change, raises it.

Writes ``benchmarks/results/offpolicy_throughput.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import machine_info, write_json

#: algorithm → (env id, the settings the packaged YAML replaced in 0.3)
ALGOS: dict[str, tuple[str, dict[str, Any]]] = {
    "sac": ("MaritimeSearch-v0", {"n_envs": 4, "gradient_steps": 4}),
    "ddqn": ("MaritimeSearchDiscrete-v0", {"n_envs": 4, "gradient_steps": 2}),
}
TARGET_RATIO = 0.8


def measure(algo: str, env_id: str, overrides: dict[str, Any], learn_steps: int, bare_steps: int) -> dict[str, Any]:
    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config(algo, env_id, overrides=overrides, seed=0)
    run = build_run(spec, device="cpu")
    model = run.model
    num_envs = run.env.num_envs
    utd = model.gradient_steps / (num_envs * model.train_freq.frequency)
    # fill the replay buffer past learning_starts (the model's own collection: random actions until then)
    start_steps = int(model.learning_starts) + num_envs
    model.learn(start_steps, callback=run.callbacks)
    # the bare gradient-step rate on that buffer
    model.train(gradient_steps=min(8, bare_steps), batch_size=model.batch_size)  # warm-up
    t0 = time.perf_counter()
    model.train(gradient_steps=bare_steps, batch_size=model.batch_size)
    bare = bare_steps / (time.perf_counter() - t0)
    # end to end, past learning_starts
    calls = max(1, learn_steps // num_envs)
    t0 = time.perf_counter()
    model.learn(calls * num_envs, callback=run.callbacks, reset_num_timesteps=False)
    learn_s = time.perf_counter() - t0
    fps = calls * num_envs / learn_s
    run.env.close()
    return {
        "settings": {"n_envs_oceans": spec.n_envs, "num_envs": num_envs, "train_freq": model.train_freq.frequency,
                     "gradient_steps": model.gradient_steps, "batch_size": model.batch_size,
                     "learning_starts": model.learning_starts},
        "utd_gradient_steps_per_agent_step": utd,
        "bare_gradient_steps_per_s": bare,
        "bound_agent_steps_per_s": bare / utd,
        "learn_agent_steps": calls * num_envs,
        "learn_agent_steps_per_s": fps,
        "learn_gradient_steps_per_s": fps * utd,
        "ratio_to_bare": fps * utd / bare,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    t_start = time.perf_counter()
    out: dict[str, Any] = {}
    for algo, (env_id, old) in ALGOS.items():
        settings = {"packaged": {}, "before_0_3": dict(old)}
        if args.quick:
            settings = {"packaged": {"n_envs": 8, "gradient_steps": 8 if algo == "sac" else 4,
                                     "learning_starts": 500},
                        "before_0_3": {**old, "learning_starts": 500}}
        rows = {}
        for name, overrides in settings.items():
            learn_steps = 2_000 if args.quick else (20_000 if algo == "sac" else 40_000)
            rows[name] = measure(algo, env_id, overrides, learn_steps, 16 if args.quick else 200)
            print(algo, name, {k: v for k, v in rows[name].items() if k != "settings"}, flush=True)
        out[algo] = {"env_id": env_id, **rows,
                     "speedup_over_before_0_3": rows["packaged"]["learn_agent_steps_per_s"]
                     / rows["before_0_3"]["learn_agent_steps_per_s"]}
    result = {
        "command": "python benchmarks/offpolicy_throughput.py" + (" --quick" if args.quick else ""),
        "machine": {**machine_info(), "torch_threads": torch.get_num_threads()},
        "target_ratio_to_bare": TARGET_RATIO,
        "algos": out,
        "wall_seconds": time.perf_counter() - t_start,
    }
    print(write_json("offpolicy_throughput.json", result))


if __name__ == "__main__":
    main()
