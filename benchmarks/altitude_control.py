"""Target altitude against climb rate: the same learner trained with each ``altitude_control``, played on the same
held-out episodes.

    python benchmarks/altitude_control.py             # sar, mappo, 2 seeds x 2 modes x 2M agent-steps, ~10 min
    python benchmarks/altitude_control.py --quick     # smoke run

The learner is ``--algo mappo`` with the packaged YAML (no DSA, so the run measures the action interface alone) on
``MaritimeSearch-v1`` with the ``sar`` preset and the POS reward, built by the run builder of
``python -m sb3_erppo.train``. Training copies use ``stream_seed(seed, "train", b)``; both modes of a seed are scored
on the seed's named evaluation episodes (``EpisodeList.for_seed``), deterministic and stochastic. Per run it records
objects confirmed, POS at the horizon, and where the UAVs flew: altitude quantiles over every UAV step and the mean
horizontal speed as a fraction of ``max_speed``. What it explains: under rate control the deterministic policy's
climb command must be exactly 0 to hold an altitude; any bias drives the UAVs to a wall of the altitude band.

Writes ``benchmarks/results/altitude_control.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import git_commit, machine_info
from sb3_erppo.common.files import atomic_write_json

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
MODES = ("rate", "target")


def play(model: Any, venv: Any, episodes: Any, deterministic: bool) -> dict[str, Any]:
    """Scores and flight statistics of ``model`` on ``episodes``."""
    from sb3_erppo.evaluation import evaluate_episodes
    from sb3_erppo.search.policies import vec_env_config

    cfg = vec_env_config(venv)
    span = cfg.max_altitude - cfg.min_altitude
    altitudes: list[np.ndarray] = []
    speeds: list[np.ndarray] = []
    last: dict[str, np.ndarray] = {}

    def on_step(env: Any, obs: Any, actions: Any, infos: Any, episode: np.ndarray) -> None:
        pose = np.asarray(obs["obs"][:, :3], dtype=np.float64)
        live = episode >= 0
        if actions is not None and "pose" in last:
            moved = np.abs(pose[:, :2] - last["pose"][:, :2]).max(axis=1) * cfg.area_size / 2.0
            keep = live & last["live"]
            speeds.append(moved[keep] / cfg.max_speed)
        altitudes.append((pose[live, 2] + 1.0) * span / 2.0 + cfg.min_altitude)
        last["pose"], last["live"] = pose, live

    def policy(obs: Any) -> np.ndarray:
        return model.predict(obs, deterministic=deterministic)[0]

    rows = evaluate_episodes(policy, venv, episodes, on_step=on_step)
    z = np.concatenate(altitudes)
    v = np.concatenate(speeds) if speeds else np.zeros(1)
    return {
        "episodes": len(rows),
        "confirmed": float(np.mean([r["confirmed"] for r in rows])),
        "pos_at_horizon": float(np.mean([r["pos_at_horizon"] for r in rows])),
        "altitude_quantiles_m": {str(q): float(np.percentile(z, q)) for q in (10, 50, 90)},
        "at_floor_fraction": float(np.mean(z <= cfg.min_altitude + 1.0)),
        "at_ceiling_fraction": float(np.mean(z >= cfg.max_altitude - 1.0)),
        "horizontal_speed_fraction": float(np.mean(v)),
    }


def one_run(mode: str, seed: int, timesteps: int, n_episodes: int, preset: str) -> dict[str, Any]:
    import torch

    from sb3_erppo.evaluation import EpisodeList, stream_seed
    from sb3_erppo.zoo.run import RunSpec, build_run

    torch.set_num_threads(2)
    spec = RunSpec.from_config("mappo", "MaritimeSearch-v1", overrides={"dsa": None},
                               env_kwargs={"preset": preset, "reward": "pos", "altitude_control": mode}, seed=seed,
                               n_timesteps=timesteps)
    run = build_run(spec, device="cpu", monitor=False)
    run.env.seed(stream_seed(seed, "train", 0))
    t0 = time.perf_counter()
    run.model.learn(timesteps)
    train_s = time.perf_counter() - t0
    venv = run.make_eval_env(20)
    episodes = EpisodeList.for_seed(seed, n_episodes)
    return {"mode": mode, "seed": seed, "timesteps": int(run.model.num_timesteps), "train_s": train_s,
            "episode_list": episodes.to_dict(),
            "deterministic": play(run.model, venv, episodes, True),
            "stochastic": play(run.model, venv, episodes, False)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="0,1", help="comma-separated training seeds (default 0,1)")
    parser.add_argument("--timesteps", type=float, default=2e6, help="agent-steps per run (default 2M)")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per run (default 100)")
    parser.add_argument("--preset", default="sar")
    parser.add_argument("--quick", action="store_true", help="smoke run: 1 seed, 50k agent-steps, 20 episodes")
    args = parser.parse_args()
    seeds = [0] if args.quick else [int(s) for s in args.seeds.split(",")]
    timesteps = 50_000 if args.quick else int(args.timesteps)
    n_episodes = 20 if args.quick else args.episodes
    t0 = time.perf_counter()
    runs = []
    for seed in seeds:
        for mode in MODES:
            row = one_run(mode, seed, timesteps, n_episodes, args.preset)
            d = row["deterministic"]
            print(f"seed {seed} {mode:6s}: confirmed {d['confirmed']:.2f}, POS {d['pos_at_horizon']:.3f}, altitude "
                  f"median {d['altitude_quantiles_m']['50']:.0f} m, at floor {d['at_floor_fraction']:.2f} "
                  f"(stochastic: {row['stochastic']['confirmed']:.2f})", flush=True)
            runs.append(row)
    summary = {mode: {play_mode: {key: float(np.mean([r[play_mode][key] for r in runs if r["mode"] == mode]))
                                  for key in ("confirmed", "pos_at_horizon", "at_floor_fraction",
                                              "horizontal_speed_fraction")}
                      for play_mode in ("deterministic", "stochastic")} for mode in MODES}
    result = {"benchmark": "altitude_control", "preset": args.preset, "algo": "mappo", "seeds": seeds,
              "timesteps": timesteps, "episodes": n_episodes, "runs": runs, "summary": summary,
              "machine": machine_info(), "commit": git_commit(), "wall_s": time.perf_counter() - t0}
    name = "altitude_control_quick.json" if args.quick else "altitude_control.json"
    atomic_write_json(os.path.join(RESULTS, name), result)
    print(f"wrote benchmarks/results/{name}")


if __name__ == "__main__":
    main()
