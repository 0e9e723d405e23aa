"""Does ERPPO's gate open where detection really fails? ERPPO with the packaged ``erppo.yml`` (its DSA block and its
σ) trained on the ``easy`` and ``storm`` presets, as ``python -m sb3_erppo.train`` builds the run.

    python benchmarks/gate_weather.py            # 2 presets x 2 seeds, about 10 min on 2 cores
    python benchmarks/gate_weather.py --quick    # smoke run

For each run it records

- ``train/er_l1_fraction`` and ``train/ambiguity_threshold`` of every update (the share of known samples on the L1
  branch, and σ in force), and ``train/ambiguity_unknown_fraction``;
- after training, on evaluation episodes (seed + EVAL_SEED_OFFSET), M̂ at every UAV step and the episode's
  weather: the share of steps with M̂ ≥ σ (where the gate opens for a sample) and the mean M̂ in the clearest and
  the roughest third of the episodes, ranked by a severity index (fog, rain and wave amplitude, each scaled by the paper's
  range: fog / 0.3 + rain + wave_amplitude / 80).

The claim it checks: at one fixed σ the L1 fraction in ``storm`` is at least twice
that in ``easy``, and within a preset the gate opens more in rough episodes than in clear ones.
Writes ``benchmarks/results/gate_weather.json``.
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


def severity(weather: dict[str, float]) -> float:
    return weather["fog"] / 0.3 + weather["rain"] + weather["wave_amplitude"] / 80.0


def run(preset: str, seed: int, timesteps: int, survey_samples: int, episodes: int,
        overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_erppo.search.evaluation import evaluate, model_policy
    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", env_kwargs={"preset": preset, "reward": "information"},
                               overrides={"dsa": {**_yaml_dsa(), "survey_samples": survey_samples}, **(overrides or {})},
                               seed=seed,
                               n_timesteps=timesteps)
    built = build_run(spec, device="cpu")
    updates: list[dict[str, float]] = []

    class Record(BaseCallback):
        def _on_rollout_start(self) -> None:  # the previous update's values are still in the logger
            values = self.model.logger.name_to_value
            if "train/er_l1_fraction" in values:
                updates.append({k: float(values[k]) for k in ("train/er_l1_fraction", "train/ambiguity_threshold",
                                                              "train/ambiguity_unknown_fraction") if k in values})

        def _on_step(self) -> bool:
            return True

    t0 = time.perf_counter()
    built.model.learn(spec.n_timesteps, callback=[*built.callbacks, Record()])
    train_s = time.perf_counter() - t0
    sigma = float(spec.hyperparams.get("ambiguity_threshold", 0.5))
    eval_env = built.make_eval_env(4)
    per_episode: dict[int, list[float]] = {}
    weathers: dict[int, dict[str, float]] = {}
    episode_of = np.arange(eval_env.num_envs)  # the running episode id of each sub-env
    next_id = eval_env.num_envs

    from maritime_env.core import WEATHER_KEYS
    from maritime_env.vec_env import frames_source

    source = frames_source(eval_env)

    def on_step(_venv: Any, obs: Any, _actions: Any, infos: Any) -> None:
        nonlocal next_id
        if infos is None:  # the reset: the weather comes with the first step's frames (or infos)
            return
        values = np.asarray(obs["ambiguity"])[:, 0]
        frame_weather = None if source is None else source.step_frames.weather
        for i, info in enumerate(infos):
            ep = int(episode_of[i])
            if values[i] >= 0:
                per_episode.setdefault(ep, []).append(float(values[i]))
            if frame_weather is not None:
                weathers.setdefault(ep, dict(zip(WEATHER_KEYS, map(float, frame_weather[i]), strict=True)))
            elif "weather" in info:
                weathers.setdefault(ep, dict(info["weather"]))
            if info.get("episode") is not None or info.get("terminal_observation") is not None:
                episode_of[i] = next_id
                next_id += 1

    evaluate(model_policy(built.model), eval_env, episodes, on_step=on_step)
    ranked = sorted((ep for ep in per_episode if ep in weathers), key=lambda ep: severity(weathers[ep]))
    third = max(1, len(ranked) // 3)

    def values_of(eps: list[int]) -> np.ndarray:
        return np.concatenate([per_episode[ep] for ep in eps]) if eps else np.zeros(0)

    def open_share(eps: list[int]) -> float:
        values = values_of(eps)
        return float(np.mean(values >= sigma)) if len(values) else float("nan")

    def mean_mhat(eps: list[int]) -> float:
        values = values_of(eps)
        return float(values.mean()) if len(values) else float("nan")

    l1 = [u["train/er_l1_fraction"] for u in updates]
    return {
        "preset": preset, "seed": seed, "timesteps": int(built.model.num_timesteps), "train_s": train_s,
        "sigma": sigma, "er_gating": spec.hyperparams.get("er_gating"),
        "er_batch_statistic": getattr(built.model, "er_batch_statistic", None),
        "updates": updates, "er_l1_fraction_mean": float(np.mean(l1)) if l1 else float("nan"),
        "gate_open_share": {"clearest_third": open_share(ranked[:third]), "roughest_third": open_share(ranked[-third:]),
                            "all": open_share(ranked)},
        "mean_mhat": {"clearest_third": mean_mhat(ranked[:third]), "roughest_third": mean_mhat(ranked[-third:]),
                      "all": mean_mhat(ranked)},
        "episodes_ranked": len(ranked),
    }


def _yaml_dsa() -> dict[str, Any]:
    import yaml

    from sb3_erppo.zoo.run import HYPERPARAMS_DIR

    with open(os.path.join(HYPERPARAMS_DIR, "erppo.yml")) as handle:
        return dict(yaml.safe_load(handle)["MaritimeSearch-v0"]["dsa"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--sigma", type=float, default=None, help="ambiguity_threshold instead of the YAML's")
    parser.add_argument("--gating", default=None, help="er_gating instead of the YAML's ('batch' or 'sample')")
    parser.add_argument("--survey-samples", type=int, default=None)
    args = parser.parse_args()
    overrides: dict[str, Any] = {}
    if args.sigma is not None:
        overrides["ambiguity_threshold"] = args.sigma
    if args.gating is not None:
        overrides["er_gating"] = args.gating
    import torch

    torch.set_num_threads(1)
    timesteps, survey_samples, episodes, seeds = (60_000, 2_000, 4, (0,)) if args.quick else (200_000, 20_000, 24, (0, 1))
    t0 = time.perf_counter()
    survey_samples = args.survey_samples or survey_samples
    runs = [run(preset, seed, timesteps, survey_samples, episodes, overrides) for preset in ("easy", "storm")
            for seed in seeds]
    by_preset = {p: [r for r in runs if r["preset"] == p] for p in ("easy", "storm")}
    summary = {p: {"er_l1_fraction": float(np.mean([r["er_l1_fraction_mean"] for r in rs])),
                   "gate_open_clearest_third": float(np.nanmean([r["gate_open_share"]["clearest_third"] for r in rs])),
                   "gate_open_roughest_third": float(np.nanmean([r["gate_open_share"]["roughest_third"] for r in rs])),
                   "mean_mhat_clearest_third": float(np.nanmean([r["mean_mhat"]["clearest_third"] for r in rs])),
                   "mean_mhat_roughest_third": float(np.nanmean([r["mean_mhat"]["roughest_third"] for r in rs]))}
               for p, rs in by_preset.items()}
    easy, storm = summary["easy"]["er_l1_fraction"], summary["storm"]["er_l1_fraction"]
    result = {
        "command": " ".join(["python benchmarks/gate_weather.py", *sys.argv[1:]]),
        "overrides": overrides,
        "machine": machine_info(), "commit": git_commit(), "wall_s": time.perf_counter() - t0,
        "summary": summary,
        "storm_over_easy_l1_fraction": storm / easy if easy > 0 else float("inf"),
        "claims": {"storm_l1_at_least_twice_easy": bool(storm >= 2 * easy),
                   "rough_episodes_open_more": {p: bool(s["gate_open_roughest_third"] > s["gate_open_clearest_third"])
                                                for p, s in summary.items()}},
        "runs": runs,
    }
    os.makedirs(RESULTS, exist_ok=True)
    suffix = "".join(f"_{k}_{v}" for k, v in sorted(overrides.items()))
    name = f"gate_weather{'_quick' if args.quick else ''}{suffix}.json"
    atomic_write_json(os.path.join(RESULTS, name), result)  # never half a result file
    print(json.dumps({"summary": summary, "claims": result["claims"]}, indent=1))


if __name__ == "__main__":
    main()
