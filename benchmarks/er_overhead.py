"""What ERPPO's machinery costs: training throughput of ERPPO's variants against SB3's PPO on the same environment and
settings (the bound of the whole training path is ``benchmarks/train_throughput.py``).

Frames per second of ``learn()`` (environment steps collected and trained on, per wall-clock second) for:

- ``ppo``: SB3's PPO with SB3's ``MultiInputPolicy``;
- ``erppo_off``: ERPPO with ``er_coef=0`` (the drop-in: must cost nothing);
- ``erppo_policy``: ERPPO with ``er_entropy="policy"`` (one extra actor forward pass over the rollout per update);
- ``erppo_detection``: ERPPO with ``er_entropy="detection"``;
- ``erppo_cc``: ERPPO with ``CentralizedCriticPolicy`` (MAPPO-style routing).

The contestants run interleaved, in a rotating order, ``--repeats`` times each, so that drifts of the machine's
speed hit all of them alike; the report gives the median frames/s and the median of the per-round ratios to PPO.

The environment is ``maritime_env.make_vec_env`` (batched backend, paper preset) wrapped with the DSA ambiguity
observation of a learner fitted on a small survey, for every contestant; ``--env dict`` uses a small synthetic
Dict env instead (tests/dict_envs.py).

Run: ``python benchmarks/er_overhead.py`` (writes ``benchmarks/results/er_overhead.json``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from benchmarks._machine import machine_info, write_json
from sb3_erppo import ERPPO


_LEARNER = None


def _fitted_learner():
    """A DSA learner fitted once on a small survey (the same object for every contestant)."""
    global _LEARNER
    if _LEARNER is None:
        from sb3_erppo.dsa import DSALearner, survey

        _LEARNER = DSALearner()
        _LEARNER.fit(survey(n_samples=4_000, seed=0), epochs=3)
    return _LEARNER


def make_env(kind: str, n_envs: int, seed: int) -> tuple[VecEnv, str]:
    """The benchmark env: every contestant sees the same observations (with the key ``"ambiguity"``)."""
    if kind == "maritime":
        import maritime_env

        from sb3_erppo.dsa.wrappers import AmbiguityObservation

        venv = AmbiguityObservation(maritime_env.make_vec_env(n_envs, seed=seed, backend="batched"), _fitted_learner())
        return venv, (
            f"AmbiguityObservation(maritime_env.make_vec_env({n_envs}, backend='batched')), paper preset, "
            f"{venv.num_envs} sub-envs"
        )
    from stable_baselines3.common.env_util import make_vec_env

    from tests.dict_envs import AmbiguityDictEnv

    return make_vec_env(AmbiguityDictEnv, n_envs=n_envs, seed=seed, env_kwargs={"ambiguity_value": None}), (
        f"tests.dict_envs.AmbiguityDictEnv x {n_envs} (DummyVecEnv)"
    )


CONTESTANTS: dict[str, tuple[type, str, dict[str, Any]]] = {
    "ppo": (PPO, "MultiInputPolicy", {}),
    "erppo_off": (ERPPO, "MultiInputPolicy", {"er_coef": 0.0}),
    "erppo_policy": (ERPPO, "MultiInputPolicy", {"er_coef": 1.0, "er_entropy": "policy"}),
    "erppo_detection": (ERPPO, "MultiInputPolicy", {"er_coef": 1.0, "er_entropy": "detection"}),
    "erppo_cc": (ERPPO, "CentralizedCriticPolicy", {"er_coef": 1.0}),
}


def time_one(
    name: str, venv: VecEnv, timesteps: int, n_steps: int, batch_size: int, n_epochs: int, seed: int
) -> tuple[float, float]:
    """(frames per wall-clock second, frames per CPU second of this process)."""
    cls, policy, extra = CONTESTANTS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = cls(policy, venv, n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs, seed=seed, device="cpu",
                    **extra)
        model.learn(n_steps * venv.num_envs)  # warm-up: first rollout, allocations
        start, start_cpu = time.perf_counter(), time.process_time()
        model.learn(timesteps, reset_num_timesteps=False)
        elapsed, elapsed_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    return timesteps / elapsed, timesteps / elapsed_cpu


def update_costs(venv: VecEnv, contestants: list[str], n_steps: int, batch_size: int, n_epochs: int,
                 repeats: int) -> dict[str, dict[str, float]]:
    """CPU seconds of one rollout and of one ``train()`` on it, per contestant.

    End-to-end frames/s mix the algorithm's cost with the environment's, and the environment costs more when
    the policy flies where there is more to detect, so contestants that learn differently pay different env
    costs. Here every contestant collects one rollout from the same seed (their untrained policies act
    alike), then ``train()`` runs ``repeats`` times on a fresh copy of that rollout, interleaved across
    contestants: the ratio of these times is the algorithm's own overhead.
    """
    import copy

    models, rollouts, collect = {}, {}, {}
    for name in contestants:
        cls, policy, extra = CONTESTANTS[name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = cls(policy, venv, n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs, seed=0, device="cpu",
                        **extra)
        _, callback = model._setup_learn(n_steps * venv.num_envs, None, True, "bench", False)
        start = time.process_time()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=n_steps)
        collect[name] = time.process_time() - start
        models[name], rollouts[name] = model, copy.deepcopy(model.rollout_buffer)
    train_times: dict[str, list[float]] = {name: [] for name in contestants}
    for _ in range(repeats):
        for name, model in models.items():
            model.rollout_buffer = copy.deepcopy(rollouts[name])
            start = time.process_time()
            model.train()
            train_times[name].append(time.process_time() - start)
    out = {}
    for name in contestants:
        train = statistics.median(train_times[name])
        out[name] = {"collect_cpu_s": collect[name], "train_cpu_s_median": train, "train_cpu_s_all": train_times[name]}
    if "ppo" in out:
        base_collect, base_train = out["ppo"]["collect_cpu_s"], out["ppo"]["train_cpu_s_median"]
        for entry in out.values():
            entry["train_ratio_to_ppo"] = base_train / entry["train_cpu_s_median"]
            # a whole update = the same rollout code (PPO's collect_rollouts) + this algorithm's train()
            entry["update_ratio_to_ppo"] = (base_collect + base_train) / (base_collect + entry["train_cpu_s_median"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=["maritime", "dict"], default="maritime")
    parser.add_argument("--n-envs", type=int, default=8, help="vectorized environments (maritime: x n_uavs sub-envs)")
    parser.add_argument("--n-steps", type=int, default=200, help="as in erppo.yml before 0.3")
    parser.add_argument("--batch-size", type=int, default=1000, help="as in erppo.yml before 0.3")
    parser.add_argument("--n-epochs", type=int, default=10, help="as in erppo.yml before 0.3")
    parser.add_argument("--updates", type=int, default=4, help="timed PPO updates per contestant and round")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--contestants", nargs="+", default=list(CONTESTANTS), choices=list(CONTESTANTS))
    parser.add_argument("--train-repeats", type=int, default=10, help="train() repetitions on a fixed rollout")
    parser.add_argument("--output", default="er_overhead.json")
    args = parser.parse_args()

    th.set_num_threads(1)  # the same for every contestant; the env and torch share the machine's cores
    fps: dict[str, list[float]] = {name: [] for name in args.contestants}
    cpu_fps: dict[str, list[float]] = {name: [] for name in args.contestants}
    ratios: dict[str, list[float]] = {name: [] for name in args.contestants if name != "ppo"}
    cpu_ratios: dict[str, list[float]] = {name: [] for name in args.contestants if name != "ppo"}
    description = ""
    for round_index in range(args.repeats):
        shift = round_index % len(args.contestants)
        order = args.contestants[shift:] + args.contestants[:shift]
        this_round = {}
        for name in order:
            venv, description = make_env(args.env, args.n_envs, seed=round_index)
            timesteps = args.updates * args.n_steps * venv.num_envs
            this_round[name] = time_one(name, venv, timesteps, args.n_steps, args.batch_size, args.n_epochs, seed=round_index)
            venv.close()
            wall, cpu = this_round[name]
            print(f"round {round_index} {name:16s} {wall:10.0f} frames/s wall {cpu:10.0f} frames/CPU-s", flush=True)
        for name, (wall, cpu) in this_round.items():
            fps[name].append(wall)
            cpu_fps[name].append(cpu)
            if name != "ppo" and "ppo" in this_round:
                ratios[name].append(wall / this_round["ppo"][0])
                cpu_ratios[name].append(cpu / this_round["ppo"][1])

    summary = {}
    for name, values in fps.items():
        entry: dict[str, Any] = {
            "median_fps": statistics.median(values),
            "all_fps": values,
            "median_cpu_fps": statistics.median(cpu_fps[name]),
            "all_cpu_fps": cpu_fps[name],
        }
        if ratios.get(name):
            entry |= {
                "median_ratio_to_ppo": statistics.median(ratios[name]),
                "all_ratios_to_ppo": ratios[name],
                "median_cpu_ratio_to_ppo": statistics.median(cpu_ratios[name]),
                "all_cpu_ratios_to_ppo": cpu_ratios[name],
            }
        summary[name] = entry
    venv, _ = make_env(args.env, args.n_envs, seed=0)
    costs = update_costs(venv, args.contestants, args.n_steps, args.batch_size, args.n_epochs, args.train_repeats)
    venv.close()
    payload = {
        "benchmark": "er_overhead",
        "update_costs": costs,
        "env": description,
        "settings": vars(args) | {"torch_threads": 1},
        "results": summary,
        "target": "erppo_policy frames/s >= 0.95 x PPO's (update_costs.erppo_policy.update_ratio_to_ppo is the "
        "noise-free estimate; results.*.median_ratio_to_ppo the end-to-end one)",
        "note": (
            "fps = frames per wall-clock second; cpu_fps = frames per CPU second of the (single-threaded) process, "
            "which other processes on a shared machine disturb much less. Ratios are per round, contestants interleaved."
        ),
        "machine": machine_info(),
    }
    path = write_json(args.output, payload)
    for name, entry in summary.items():
        ratio, cpu_ratio = entry.get("median_ratio_to_ppo"), entry.get("median_cpu_ratio_to_ppo")
        print(f"{name:16s} median {entry['median_fps']:8.0f} frames/s, {entry['median_cpu_fps']:8.0f} frames/CPU-s"
              + (f"   ratio to PPO {ratio:.3f} (wall) {cpu_ratio:.3f} (CPU)" if ratio else ""))
    for name, entry in costs.items():
        print(f"{name:16s} collect {entry['collect_cpu_s']:6.3f} s, train {entry['train_cpu_s_median']:6.3f} s"
              + (f", update ratio to PPO {entry['update_ratio_to_ppo']:.3f}" if "update_ratio_to_ppo" in entry else ""))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
