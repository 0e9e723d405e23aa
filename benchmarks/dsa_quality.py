"""DSA learner quality on the scenes a user meets: held-out ROC AUC and Brier skill against a logistic-regression
baseline, on new scenes and on the paper's fixed scene, whether M̂ rises with fog, rain, sea state and altitude
(partial dependence over held-out looks), and how often the in-flight label agrees with the survey's.

    python benchmarks/dsa_quality.py            # full run (about 15 min on 2 cores)
    python benchmarks/dsa_quality.py --quick    # smoke run

Writes ``benchmarks/results/dsa_quality.json``, the map figure ``benchmarks/results/dsa_map.png`` and the learner
fitted with the defaults ``benchmarks/results/dsa_learner_paper.pt``.

Protocols (each: fit on one survey, score on an independent survey of other seeds: other episodes, weathers, poses)

- ``new_scenes`` (the default survey, ``scene="random"``): every episode draws new objects, as training episodes do;
  the test survey has another seed, so its scenes were never seen.
- ``new_scenes_50k``: the same with a quarter of the training records (50 000) and 10 000 test records, and
  ``new_scenes_50k_without_datum`` with 0.2.0's columns (no ``datum_distance``), to show what that column adds.
- ``fixed_scene`` (``scene="fixed"``): the paper's survey of one ocean; the test survey flies over the same scene.

The target does not move with the label option: on held-out poses with at least one true object in the footprint,
whether an object went *unconfirmed* (no detection of it with its class and a confidence ≥ ``confirm_threshold``)
— the default survey label, computed from the ground truth of the test survey. A learner fitted on the paper's
literal entropy label (``label="entropy"``) is scored against the same target (``paper_label_on_target``).

Brier skill score against the baseline: 1 − Brier(MLP) / Brier(logistic regression), > 0 when the MLP is better.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import git_commit, machine_info
from sb3_erppo.common.files import atomic_write_json
from sb3_erppo.dsa import DetectionDataset, DSALearner, roc_auc, survey
from sb3_erppo.dsa.features import FEATURE_NAMES_0_2
from sb3_erppo.dsa.plotting import DEFAULT_WEATHERS, plot_ambiguity_map

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PRESET = "paper"
CALM = {"fog": 0.0, "rain": 0.0, "wave_length": 3000.0, "wave_amplitude": 10.0, "sun_elevation": 50.0}


def _brier(p: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean((p - y) ** 2))


def score(learner: DSALearner, baseline: DSALearner, train: DetectionDataset, test: DetectionDataset) -> dict:
    """ROC AUC and Brier of the learner, the logistic-regression baseline and the constant train-mean predictor."""
    y = test.labels
    p_mlp, p_log = learner.predict(test.features), baseline.predict(test.features)
    p_const = np.full(len(test), float(train.labels.mean()), dtype=np.float32)
    brier = {"mlp": _brier(p_mlp, y), "logistic_regression": _brier(p_log, y), "constant": _brier(p_const, y)}
    return {
        "train_records": len(train),
        "test_records": len(test),
        "positive_fraction_train": float(train.labels.mean()),
        "positive_fraction_test": float(y.mean()),
        "roc_auc": {"mlp": roc_auc(y, p_mlp), "logistic_regression": roc_auc(y, p_log), "constant": roc_auc(y, p_const)},
        "brier": brier,
        "brier_skill_vs_logistic": 1.0 - brier["mlp"] / brier["logistic_regression"],
        "brier_skill_vs_constant": 1.0 - brier["mlp"] / brier["constant"],
    }


def fit_pair(train: DetectionDataset, epochs: int, seed: int = 0) -> tuple[DSALearner, DSALearner, float]:
    """The default learner (the DSASettings' MLP, fitted with DSALearner.fit's defaults) and the baseline."""
    mlp = DSALearner(seed=seed)
    t0 = time.perf_counter()
    mlp.fit(train, epochs=epochs, seed=seed)
    fit_s = time.perf_counter() - t0
    logistic = DSALearner(hidden_sizes=(), seed=seed)
    logistic.fit(train, epochs=epochs, lr=1e-2, weight_decay=0.0, seed=seed)
    return mlp, logistic, fit_s


#: a step down smaller than this counts as flat: M̂ saturates near 0 or 1, where a fit wiggles by about 0.01
FLAT = 0.02


def _rises(series: list[float]) -> dict:
    steps = np.diff(series)
    return {"mhat": series, "rises": bool(series[-1] > series[0]), "monotone_within_flat": bool(np.all(steps >= -FLAT)),
            "strictly_increasing": bool(np.all(steps >= 0))}


def _near(probe: DetectionDataset, altitude: float) -> np.ndarray:
    """The looks of ``probe`` made within a factor 1.3 of ``altitude``."""
    z = probe.features[:, probe.feature_names.index("z")]
    return probe.features[np.abs(np.log(z / altitude)) < np.log(1.3)]


def directions(learner: DSALearner, probe: DetectionDataset, quick: bool = False) -> dict:
    """Each factor's direction as partial dependence (:meth:`DSALearner.partial_dependence`): mean M̂ over the
    held-out looks of ``probe`` made near the altitude in question (their own positions, times, datum distances and
    sun), with the weather set, one factor varied from calm; the weather rows of :func:`plot_ambiguity_map` at each
    altitude; and beside them the survey's own rate of the target in each row's weather (the truth the rows
    estimate), from a survey with that weather fixed."""
    sweeps = {
        "fog": ("fog", (0.0, 0.1, 0.2, 0.3)),
        "rain": ("rain", (0.0, 0.33, 0.67, 1.0)),
        "wave_amplitude": ("wave_amplitude", (4.0, 30.0, 55.0, 80.0)),
    }
    calm = {k: v for k, v in CALM.items() if k != "sun_elevation"}
    pd = learner.partial_dependence
    out: dict = {"probe_records": len(probe), "flat": FLAT, "altitude_band": "within a factor 1.3"}
    n_truth = 8_000 if quick else 40_000

    def rate(weather: dict, z: float) -> float:  # the survey's own rate of the target near z in that weather
        data = survey(n_truth, preset=PRESET, seed=3, weather=weather)
        zs = data.features[:, data.feature_names.index("z")]
        return float(data.labels[np.abs(np.log(zs / z)) < np.log(1.3)].mean())

    for z in (15.0, 30.0, 60.0):
        near = _near(probe, z)
        for name, (key, values) in sweeps.items():
            out[f"{name}@z={z:g}"] = {"values": list(values), **_rises([pd(near, **{**calm, key: v}) for v in values]),
                                      "survey_rate": [rate({**calm, key: v}, z) for v in values]}
    altitudes = [10.0, 15.0, 25.0, 40.0, 60.0, 100.0, 200.0, 400.0]
    for label, weather in (("calm", calm), ("moderate", {**calm, "fog": 0.15, "rain": 0.5, "wave_amplitude": 40.0})):
        out[f"altitude ({label})"] = {"values": altitudes,
                                      **_rises([pd(_near(probe, z), **weather) for z in altitudes])}
    row_altitudes = (20.0, 50.0, 100.0, 200.0, 400.0)
    truth_surveys = [survey(n_truth, preset=PRESET, seed=3,
                            weather={k: v for k, v in w.items() if k != "sun_elevation"})
                     for w in DEFAULT_WEATHERS.values()]
    rows = {}
    for z in row_altitudes:
        means = [pd(_near(probe, z), **{k: v for k, v in w.items() if k != "sun_elevation"})
                 for w in DEFAULT_WEATHERS.values()]
        truth = []
        for data in truth_surveys:
            zs = data.features[:, data.feature_names.index("z")]
            truth.append(float(data.labels[np.abs(np.log(zs / z)) < np.log(1.3)].mean()))
        rows[f"z={z:g}"] = {"rows": list(DEFAULT_WEATHERS), **_rises(means), "survey_rate": truth}
    out["map_rows"] = rows
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    args = parser.parse_args()
    n_train, n_test, epochs = (20_000, 5_000, 4) if args.quick else (200_000, 50_000, 20)
    os.makedirs(RESULTS, exist_ok=True)
    t_start = time.perf_counter()
    protocols: dict = {}

    # new scenes (the defaults)
    train = survey(n_train, preset=PRESET, seed=0)
    test = survey(n_test, preset=PRESET, seed=1)
    learner, baseline, fit_s = fit_pair(train, epochs)
    protocols["new_scenes"] = {**score(learner, baseline, train, test), "mlp_fit_seconds": fit_s,
                               "label_agreement": train.metadata["label_agreement"]}
    learner.save(os.path.join(RESULTS, "dsa_learner_paper.pt"))
    plot_ambiguity_map(learner, os.path.join(RESULTS, "dsa_map.png"),
                       title=f"M̂ (preset {PRESET}, new scenes, label 'unconfirmed'): rows by weather, columns by altitude")
    print("new_scenes", json.dumps(protocols["new_scenes"]["roc_auc"]), flush=True)

    # the smaller protocol (fit on 50k records of seed 0, score on 10k of seed 1), with and without the datum column
    small_train, small_test = survey(n_train // 4, preset=PRESET, seed=0), survey(n_test // 5, preset=PRESET, seed=1)
    small, small_baseline, _ = fit_pair(small_train, epochs)
    protocols["new_scenes_50k"] = score(small, small_baseline, small_train, small_test)
    old_train = survey(n_train // 4, preset=PRESET, seed=0, feature_names=FEATURE_NAMES_0_2)
    old_test = survey(n_test // 5, preset=PRESET, seed=1, feature_names=FEATURE_NAMES_0_2)
    old, old_baseline, _ = fit_pair(old_train, epochs)
    protocols["new_scenes_50k_without_datum"] = score(old, old_baseline, old_train, old_test)
    print("new_scenes_50k", json.dumps(protocols["new_scenes_50k"]["roc_auc"]),
          json.dumps(protocols["new_scenes_50k_without_datum"]["roc_auc"]), flush=True)

    # the paper's fixed scene
    fixed_train = survey(n_train, preset=PRESET, seed=0, scene="fixed")
    scene = np.asarray(fixed_train.metadata["object_positions"])
    fixed_test = survey(n_test, preset=PRESET, seed=1, scene="fixed", object_positions=scene)
    fixed, fixed_baseline, _ = fit_pair(fixed_train, epochs)
    protocols["fixed_scene"] = score(fixed, fixed_baseline, fixed_train, fixed_test)
    # a learner of the fixed scene, flown over new scenes
    protocols["fixed_scene_learner_on_new_scenes"] = score(fixed, fixed_baseline, fixed_train, test)
    print("fixed_scene", json.dumps(protocols["fixed_scene"]["roc_auc"]), flush=True)

    # the paper's literal label, scored against the same target on new scenes
    paper_train = survey(n_train, preset=PRESET, seed=0, label="entropy")
    paper, paper_baseline, _ = fit_pair(paper_train, epochs)
    protocols["paper_label_on_target"] = score(paper, paper_baseline, paper_train, test)
    print("paper_label_on_target", json.dumps(protocols["paper_label_on_target"]["roc_auc"]), flush=True)

    # the map about persons alone (the SAR target), on the easier preset where persons can be confirmed
    persons_train = survey(n_train, preset="easy", seed=0, target_classes=(0,))
    persons_test = survey(n_test, preset="easy", seed=1, target_classes=(0,))
    persons, persons_baseline, _ = fit_pair(persons_train, epochs)
    protocols["easy_persons_only"] = score(persons, persons_baseline, persons_train, persons_test)
    easy_train = survey(n_train, preset="easy", seed=0)
    easy_test = survey(n_test, preset="easy", seed=1)
    easy, easy_baseline, _ = fit_pair(easy_train, epochs)
    protocols["easy_all_classes"] = score(easy, easy_baseline, easy_train, easy_test)
    print("easy", json.dumps(protocols["easy_persons_only"]["roc_auc"]), json.dumps(protocols["easy_all_classes"]["roc_auc"]))

    result = {
        "command": "python benchmarks/dsa_quality.py" + (" --quick" if args.quick else ""),
        "machine": machine_info(),
        "commit": git_commit(),
        "preset": PRESET,
        "feature_names": list(learner.feature_names),
        "learner": f"DSALearner() defaults: MLP {list(learner.hidden_sizes)} ReLU + sigmoid, DSALearner.fit defaults, "
                   f"{epochs} epochs",
        "baselines": "logistic regression (same trainer, lr 1e-2, no penalty) and the constant train-mean predictor",
        "target": "held-out poses with >= 1 true object in the footprint: did an object go unconfirmed",
        "protocols": protocols,
        "directions": directions(learner, test, quick=args.quick),
        "wall_seconds": time.perf_counter() - t_start,
    }
    atomic_write_json(os.path.join(RESULTS, "dsa_quality.json"), result)  # never half a result file
    print(json.dumps({k: v["roc_auc"] for k, v in protocols.items()}, indent=1))


if __name__ == "__main__":
    main()
