"""Does ERPPO's gate open where detection really fails? ERPPO with the packaged ``erppo.yml`` (its DSA block and its
σ) trained on the ``easy`` and ``storm`` presets, as ``python -m sb3_erppo.train`` builds the run.

    python benchmarks/gate_weather.py            # 2 presets x 3 seeds, about 1.5 min on 2 cores
    python benchmarks/gate_weather.py --quick    # smoke run

For each run it records

- ``train/er_l1_fraction`` and ``train/ambiguity_threshold`` of every update (the share of known samples on the L1
  branch, and σ in force), and ``train/ambiguity_unknown_fraction``;
- after training, on the seed's named evaluation episodes (``EpisodeList.for_seed``; training copies on
  ``stream_seed(seed, "train", b)``, so the seeds share no ocean), M̂ at every UAV step and the episode's
  weather: the share of steps with M̂ ≥ σ (where the gate opens for a sample) and the mean M̂ in the clearest and
  the roughest third of the episodes, ranked by a severity index (fog, rain and wave amplitude, each scaled by the paper's
  range: fog / 0.3 + rain + wave_amplitude / 80).

- for every training sample, the M̂ the gate read, the weather's severity, the altitude and the distance to the
  datum (``training_gate``): the open share in the clearest and roughest third of the samples, also matched by
  altitude, by distance to the datum, and within the distances where the survey saw objects;
- per preset, the label's own dependence on the weather (``survey_truth``): on a held-out survey (60k looks, seed 3),
  the failure rate in the clearest and roughest third of fog, rain, wave amplitude and wave length, per altitude band.

The claim it checks: at one fixed σ the L1 fraction in ``storm`` is at least twice
that in ``easy``, and within a preset the gate opens more in rough episodes than in clear ones.
Writes ``benchmarks/results/gate_weather.json``.
"""

from __future__ import annotations

import argparse
import itertools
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


def severity_array(weather: np.ndarray) -> np.ndarray:
    """The weather's severity index, fog / 0.3 + rain + wave_amplitude / 80 (each scaled by the paper's range), of rows
    of the simulator's weather arrays (columns fog, rain, wave_length, wave_amplitude)."""
    return weather[:, 0] / 0.3 + weather[:, 1] + weather[:, 3] / 80.0


#: altitude bands [m] of the altitude-matched comparison
Z_BANDS = (0.0, 30.0, 60.0, 100.0, 150.0, np.inf)


def training_gate(samples: dict[str, np.ndarray], sigma: float, support: float | None = None) -> dict[str, Any]:
    """Where the gate opened during training: the share of known samples with M̂ ≥ σ in the clearest and the
    roughest third of the samples (by the weather's severity at the sample), overall and matched by altitude (the
    share in each altitude band, averaged with the band's sample count as weight), and the mean M̂ by distance to
    the datum. Matching by altitude separates the weather from where the team flew: altitude alone moves M̂ most.
    With ``support`` (a distance to the datum), the same for the samples within it only (``"within_support"``)."""
    known = samples["mhat"] >= 0
    if support is not None:
        inside = {k: v[samples["datum_distance"] <= support] for k, v in samples.items()}
        return {**training_gate(samples, sigma), "support_datum_distance": float(support),
                "within_support": training_gate(inside, sigma)}
    mhat, sev, z, dist = (samples[k][known] for k in ("mhat", "severity", "z", "datum_distance"))
    opened = mhat >= sigma
    low, high = np.quantile(sev, [1 / 3, 2 / 3])
    clear, rough = sev <= low, sev > high
    bands = []
    for lo, hi in itertools.pairwise(Z_BANDS):
        band = (z >= lo) & (z < hi)
        n_clear, n_rough = int((band & clear).sum()), int((band & rough).sum())
        if min(n_clear, n_rough) < 100:  # too few samples on one side to compare
            continue
        bands.append({"z": [lo, None if np.isinf(hi) else hi], "n_clear": n_clear, "n_rough": n_rough,
                      "open_clear": float(opened[band & clear].mean()), "open_rough": float(opened[band & rough].mean())})
    weight = np.array([b["n_clear"] + b["n_rough"] for b in bands], float)
    matched = {"clear": float(np.average([b["open_clear"] for b in bands], weights=weight)) if bands else float("nan"),
               "rough": float(np.average([b["open_rough"] for b in bands], weights=weight)) if bands else float("nan")}
    edges = np.quantile(dist, [0, 0.25, 0.5, 0.75, 1.0])
    by_distance = [{"datum_distance": [float(a), float(b)], "mean_mhat": float(mhat[(dist >= a) & (dist <= b)].mean()),
                    "open": float(opened[(dist >= a) & (dist <= b)].mean())} for a, b in itertools.pairwise(edges)]
    return {"samples": int(known.sum()), "unknown": int((~known).sum()), "open_all": float(opened.mean()),
            "open_clearest_third": float(opened[clear].mean()), "open_roughest_third": float(opened[rough].mean()),
            "open_altitude_matched": matched, "altitude_bands": bands,
            "severity_thirds": [float(low), float(high)], "by_datum_distance": by_distance,
            "z_quantiles": [float(q) for q in np.quantile(z, [0.1, 0.5, 0.9])]}


def run(preset: str, seed: int, timesteps: int, survey_samples: int, episodes: int,
        overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, model_policy, stream_seed
    from sb3_erppo.zoo.run import RunSpec, build_run

    spec = RunSpec.from_config("erppo", "MaritimeSearch-v0", env_kwargs={"preset": preset, "reward": "information"},
                               overrides={"dsa": {**_yaml_dsa(), "survey_samples": survey_samples}, **(overrides or {})},
                               seed=seed,
                               n_timesteps=timesteps)
    built = build_run(spec, device="cpu")
    updates: list[dict[str, float]] = []

    from maritime_env.vec_env import frames_source

    samples: dict[str, list[np.ndarray]] = {"mhat": [], "severity": [], "z": [], "datum_distance": []}

    class Record(BaseCallback):
        """Each update's logged gate values, and for every training sample the M̂ the gate read (element 0 of the
        observation the action was taken from), the weather's severity, the altitude and the distance to the datum
        at that observation."""

        def _on_training_start(self) -> None:
            self.source = frames_source(self.training_env)
            self.before = None if self.source is None else self.source.current_frames

        def _on_rollout_start(self) -> None:  # the previous update's values are still in the logger
            values = self.model.logger.name_to_value
            if "train/er_l1_fraction" in values:
                updates.append({k: float(values[k]) for k in ("train/er_l1_fraction", "train/ambiguity_threshold",
                                                              "train/ambiguity_unknown_fraction") if k in values})

        def _on_step(self) -> bool:
            if self.before is not None:
                frames = self.before  # the frames behind ``_last_obs``, the observation the action was taken from
                samples["mhat"].append(np.asarray(self.model._last_obs["ambiguity"])[:, 0].astype(np.float32))
                samples["severity"].append(severity_array(frames.weather).astype(np.float32))
                samples["z"].append(frames.pose[:, 2].astype(np.float32))
                samples["datum_distance"].append(np.hypot(*(frames.pose[:, :2] - frames.datum).T).astype(np.float32))
                self.before = self.source.current_frames
            return True

    built.env.seed(stream_seed(seed, "train", 0))  # the seed's own training stream, disjoint from the others'
    t0 = time.perf_counter()
    built.model.learn(spec.n_timesteps, callback=[*built.callbacks, Record()])
    train_s = time.perf_counter() - t0
    sigma = float(spec.hyperparams.get("ambiguity_threshold", 0.5))
    gate = training_gate({k: np.concatenate(v) for k, v in samples.items()}, sigma, survey_support(spec))
    eval_env = built.make_eval_env(4)
    per_episode: dict[int, list[float]] = {}
    weathers: dict[int, float] = {}
    source = frames_source(eval_env)

    def on_step(_venv: Any, obs: Any, _actions: Any, infos: Any, episode: np.ndarray) -> None:
        values = np.asarray(obs["ambiguity"])[:, 0]
        if infos is None:  # the batch's reset: each episode's weather at its start (the severity ranks episodes)
            for i in np.flatnonzero(episode >= 0):
                weathers.setdefault(int(episode[i]), float(severity_array(source.current_frames.weather[i:i + 1])[0]))
        for i in np.flatnonzero((episode >= 0) & (values >= 0)):
            per_episode.setdefault(int(episode[i]), []).append(float(values[i]))

    evaluate_episodes(model_policy(built.model), eval_env, EpisodeList.for_seed(seed, episodes), on_step=on_step)
    ranked = sorted((ep for ep in per_episode if ep in weathers), key=lambda ep: weathers[ep])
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
        "updates": updates, "training_gate": gate, "er_l1_fraction_mean": float(np.mean(l1)) if l1 else float("nan"),
        "gate_open_share": {"clearest_third": open_share(ranked[:third]), "roughest_third": open_share(ranked[-third:]),
                            "all": open_share(ranked)},
        "mean_mhat": {"clearest_third": mean_mhat(ranked[:third]), "roughest_third": mean_mhat(ranked[-third:]),
                      "all": mean_mhat(ranked)},
        "episodes_ranked": len(ranked),
    }


def survey_support(spec: Any) -> float:
    """How far from the datum the run's survey saw an object: the 99th percentile of ``datum_distance`` over the
    survey's records (looks with an object in view, the only ones its label is defined on). Beyond it M̂ is the
    learner's extrapolation. The same survey as the run's learner (same settings and seed)."""
    from sb3_erppo.dsa import survey
    settings = spec.dsa
    data = survey(settings.survey_samples, preset=spec.env_kwargs.get("preset", "paper"), detector=settings.detector,
                  seed=settings.survey_seed)
    return float(np.quantile(data.features[:, list(data.feature_names).index("datum_distance")], 0.99))


def survey_truth(preset: str, n_samples: int = 60_000, seed: int = 3) -> dict[str, Any]:
    """The survey label's failure rate in the clearest and the roughest third of each weather column, per altitude
    band, on a survey the learners never saw: how much the physics itself moves a look's failure with the weather."""
    from sb3_erppo.dsa import survey

    data = survey(n_samples, preset=preset, seed=seed)
    column = {n: data.features[:, i] for i, n in enumerate(data.feature_names)}
    out: dict[str, Any] = {"n_samples": n_samples, "seed": seed, "label_mean": float(data.labels.mean())}
    for name in ("fog", "rain", "wave_amplitude", "wave_length"):
        bands = []
        for lo, hi in itertools.pairwise(Z_BANDS):
            band = (column["z"] >= lo) & (column["z"] < hi)
            if band.sum() < 300:
                continue
            low, high = np.quantile(column[name][band], [1 / 3, 2 / 3])
            bands.append({"z": [lo, None if np.isinf(hi) else hi], "n": int(band.sum()),
                          "fail_clearest_third": float(data.labels[band & (column[name] <= low)].mean()),
                          "fail_roughest_third": float(data.labels[band & (column[name] > high)].mean())})
        out[name] = bands
    return out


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
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default 0 1 2)")
    parser.add_argument("--presets", nargs="+", default=["easy", "storm"],
                        help="presets to train on (default easy storm; the storm/easy claim needs both)")
    args = parser.parse_args()
    overrides: dict[str, Any] = {}
    if args.sigma is not None:
        overrides["ambiguity_threshold"] = args.sigma
    if args.gating is not None:
        overrides["er_gating"] = args.gating
    import torch

    torch.set_num_threads(1)
    timesteps, survey_samples, episodes, seeds = (60_000, 2_000, 4, (0,)) if args.quick else (200_000, 20_000, 96, (0, 1, 2))
    if args.seeds is not None:
        seeds = tuple(args.seeds)
    t0 = time.perf_counter()
    survey_samples = args.survey_samples or survey_samples
    presets = tuple(args.presets)
    runs = [run(preset, seed, timesteps, survey_samples, episodes, overrides) for preset in presets
            for seed in seeds]
    by_preset = {p: [r for r in runs if r["preset"] == p] for p in presets}
    summary = {p: {"er_l1_fraction": float(np.mean([r["er_l1_fraction_mean"] for r in rs])),
                   "gate_open_clearest_third": float(np.nanmean([r["gate_open_share"]["clearest_third"] for r in rs])),
                   "gate_open_roughest_third": float(np.nanmean([r["gate_open_share"]["roughest_third"] for r in rs])),
                   "mean_mhat_clearest_third": float(np.nanmean([r["mean_mhat"]["clearest_third"] for r in rs])),
                   "mean_mhat_roughest_third": float(np.nanmean([r["mean_mhat"]["roughest_third"] for r in rs])),
                   "train_open_clearest_third": float(np.mean([r["training_gate"]["open_clearest_third"] for r in rs])),
                   "train_open_roughest_third": float(np.mean([r["training_gate"]["open_roughest_third"] for r in rs])),
                   "train_open_matched_clear": float(np.mean([r["training_gate"]["open_altitude_matched"]["clear"]
                                                              for r in rs])),
                   "train_open_matched_rough": float(np.mean([r["training_gate"]["open_altitude_matched"]["rough"]
                                                              for r in rs])),
                   "rough_over_clear_by_seed": [r["training_gate"]["open_altitude_matched"]["rough"]
                                                > r["training_gate"]["open_altitude_matched"]["clear"] for r in rs]}
               for p, rs in by_preset.items()}
    pair = "easy" in summary and "storm" in summary
    easy = summary["easy"]["er_l1_fraction"] if pair else float("nan")
    storm = summary["storm"]["er_l1_fraction"] if pair else float("nan")
    result = {
        "command": " ".join(["python benchmarks/gate_weather.py", *sys.argv[1:]]),
        "overrides": overrides,
        "machine": machine_info(), "commit": git_commit(), "wall_s": time.perf_counter() - t0,
        "summary": summary,
        "survey_truth": {p: survey_truth(p) for p in sorted({*presets, "paper"})} if not args.quick else {},
        "storm_over_easy_l1_fraction": (storm / easy if easy > 0 else float("inf")) if pair else None,
        "claims": {"storm_l1_at_least_twice_easy": bool(storm >= 2 * easy) if pair else None,
                   "rough_episodes_open_more": {p: bool(s["gate_open_roughest_third"] > s["gate_open_clearest_third"])
                                                for p, s in summary.items()},
                   "rough_training_samples_open_more_at_matched_altitude": {
                       p: bool(s["train_open_matched_rough"] > s["train_open_matched_clear"]) for p, s in summary.items()}},
        "runs": runs,
    }
    os.makedirs(RESULTS, exist_ok=True)
    suffix = "".join(f"_{k}_{v}" for k, v in sorted(overrides.items()))
    if presets != ("easy", "storm"):
        suffix += "_" + "_".join(presets)
    name = f"gate_weather{'_quick' if args.quick else ''}{suffix}.json"
    atomic_write_json(os.path.join(RESULTS, name), result)  # never half a result file
    print(json.dumps({"summary": summary, "claims": result["claims"]}, indent=1))


if __name__ == "__main__":
    main()
