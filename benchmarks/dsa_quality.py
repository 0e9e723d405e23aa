"""DSA learner quality: held-out ROC AUC against baselines, whether M̂ moves the right way with weather and
altitude over a person, and how far the analytic and image detectors' labels agree on the same poses.

    python benchmarks/dsa_quality.py            # full run (~5-10 min on 2 busy cores)
    python benchmarks/dsa_quality.py --quick    # smoke run

Writes benchmarks/results/dsa_quality.json, the map figure benchmarks/results/dsa_map.png and the fitted learner
benchmarks/results/dsa_learner_paper.pt (preset "paper", fixed scene, sigma 0.8).

The held-out set is an independent survey of the same scene (other seed: other episodes, weathers, poses), not a
split of the training survey, so it also tests generalization over weather.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from benchmarks._machine import git_commit
from sb3_erppo.dsa import DetectionDataset, DSALearner, roc_auc, survey
from sb3_erppo.dsa.plotting import plot_ambiguity_map

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
CALM = {"fog": 0.0, "rain": 0.0, "wave_length": 3000.0, "wave_amplitude": 10.0}


def evaluate(train: DetectionDataset, test: DetectionDataset, epochs: int, seed: int = 0) -> tuple[dict, DSALearner]:
    mlp = DSALearner(hidden_sizes=(128, 128), seed=seed)
    t0 = time.perf_counter()
    history = mlp.fit(train, epochs=epochs, batch_size=1024, lr=2e-3, weight_decay=1e-6, val_fraction=0.05, seed=seed)
    fit_s = time.perf_counter() - t0
    logistic = DSALearner(hidden_sizes=(), seed=seed)
    logistic.fit(train, epochs=epochs, batch_size=1024, lr=1e-2, weight_decay=0.0, val_fraction=0.05, seed=seed)
    p_mlp, p_log = mlp.predict(test.features), logistic.predict(test.features)
    p_const = np.full(len(test), float(train.labels.mean()), dtype=np.float32)
    y = test.labels

    def brier(p):
        return float(np.mean((p - y) ** 2))

    out = {
        "train_records": len(train),
        "test_records": len(test),
        "ambiguous_fraction_train": float(train.labels.mean()),
        "ambiguous_fraction_test": float(y.mean()),
        "roc_auc": {"mlp": roc_auc(y, p_mlp), "logistic_regression": roc_auc(y, p_log), "constant": roc_auc(y, p_const)},
        "brier": {"mlp": brier(p_mlp), "logistic_regression": brier(p_log), "constant": brier(p_const)},
        "mlp_fit_seconds": fit_s,
        "mlp_val_auc_per_epoch": history["val_auc"],
    }
    return out, mlp


def direction(learner: DSALearner, scene: np.ndarray, sigma: float, missed_in_view: bool, n_repeats: int) -> dict:
    """M̂ and the surveyed label rate at poses directly over person 0 (t = 0) while one factor varies."""
    person = scene[0]

    def probe(z: float, weather: dict) -> tuple[float, float]:
        """(M̂, surveyed ambiguous-label rate) over the person at altitude z in this weather."""
        features = np.array([[person[0], person[1], z, 0.0, weather["rain"], weather["fog"], weather["wave_length"],
                              weather["wave_amplitude"]]])
        ds = survey(n_repeats, seed=11, poses=np.tile([person[0], person[1], z], (n_repeats, 1)), weather=weather,
                    object_positions=scene, max_steps=1, sigma=sigma, missed_in_view=missed_in_view, n_envs=n_repeats)
        return float(learner.predict(features)[0]), float(ds.labels.mean())

    sweeps = {
        "fog": [dict(CALM, fog=v) for v in (0.0, 0.1, 0.2, 0.3)],
        "rain": [dict(CALM, rain=v) for v in (0.0, 0.33, 0.67, 1.0)],
        "wave_amplitude": [dict(CALM, wave_amplitude=v) for v in (4.0, 30.0, 55.0, 80.0)],
    }
    out: dict = {}
    for z in (15.0, 40.0):
        for factor, weathers in sweeps.items():
            mhat, rate = (list(v) for v in zip(*(probe(z, w) for w in weathers), strict=True))
            out[f"{factor}@z={z:g}"] = {
                "values": [w[factor] for w in weathers],
                "mhat": mhat,
                "label_rate": rate,
                "mhat_increasing": bool(np.all(np.diff(mhat) > 0)),
            }
    alts = [10.0, 15.0, 25.0, 40.0, 60.0, 90.0, 150.0]
    mhat, rate = (list(v) for v in zip(*(probe(z, CALM) for z in alts), strict=True))
    out["altitude (calm)"] = {"values": alts, "mhat": mhat, "label_rate": rate}
    return out


def detector_agreement(scene: np.ndarray, n: int, sigma: float) -> dict:
    poses = survey(n, seed=21, object_positions=scene).features[:, :3]
    t0 = time.perf_counter()
    image = survey(n, seed=21, detector="image", poses=poses, object_positions=scene, sigma=sigma)
    image_s = time.perf_counter() - t0
    analytic = survey(n, seed=21, detector="analytic", poses=poses, object_positions=scene, sigma=sigma)
    from sb3_erppo.common.ambiguity import ambiguity_mask

    n_obj = len(scene)
    a_obj = ambiguity_mask(analytic.confidences[:, :n_obj], sigma)
    i_obj = ambiguity_mask(image.confidences[:, :n_obj], sigma)

    def kappa(a, b):
        po = float(np.mean(a == b))
        pe = float(a.mean() * b.mean() + (1 - a.mean()) * (1 - b.mean()))
        return (po - pe) / (1 - pe) if pe < 1 else float("nan")

    return {
        "records": n,
        "same_world": bool(np.array_equal(analytic.features, image.features)),
        "label_agreement": float(np.mean(analytic.labels == image.labels)),
        "label_kappa": kappa(analytic.labels, image.labels),
        "ambiguous_fraction": {"analytic": float(analytic.labels.mean()), "image": float(image.labels.mean())},
        "true_objects_only_label_agreement": float(np.mean(a_obj == i_obj)),
        "true_objects_only_kappa": kappa(a_obj, i_obj),
        "detected_agreement_per_object": ((analytic.confidences[:, :n_obj] > 0) == (image.confidences[:, :n_obj] > 0))
        .mean(axis=0)
        .tolist(),
        "detection_rate_per_object": {
            "analytic": (analytic.confidences[:, :n_obj] > 0).mean(axis=0).tolist(),
            "image": (image.confidences[:, :n_obj] > 0).mean(axis=0).tolist(),
        },
        "extra_detections_per_frame": {
            "analytic": float((analytic.confidences[:, n_obj:] > 0).sum(axis=1).mean()),
            "image": float((image.confidences[:, n_obj:] > 0).sum(axis=1).mean()),
        },
        "image_survey_records_per_s": n / image_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    args = parser.parse_args()
    n_train, n_test, n_var, epochs, n_rep, n_img = (
        (30_000, 10_000, 20_000, 4, 200, 200) if args.quick else (300_000, 60_000, 150_000, 20, 1000, 2000)
    )
    os.makedirs(RESULTS, exist_ok=True)
    t_start = time.perf_counter()
    sigma = 0.8
    train = survey(n_train, seed=0, sigma=sigma)
    scene = np.asarray(train.metadata["object_positions"])
    test = survey(n_test, seed=1, sigma=sigma, object_positions=scene)
    main_result, learner = evaluate(train, test, epochs)
    learner.save(os.path.join(RESULTS, "dsa_learner_paper.pt"))
    plot_ambiguity_map(
        learner,
        os.path.join(RESULTS, "dsa_map.png"),
        object_positions=scene,
        title="M̂ (preset paper, fixed scene, σ = 0.8 bits; circles: initial object positions)",
    )
    print("main", json.dumps(main_result["roc_auc"]))

    variants = {}
    for name, kwargs in {
        "sigma=0.5": {"sigma": 0.5},
        "missed_in_view": {"sigma": sigma, "missed_in_view": True},
        "scene=random": {"sigma": sigma, "scene": "random"},
    }.items():
        tr = survey(n_var, seed=2, **kwargs) if "scene" in kwargs else survey(n_var, seed=2, object_positions=scene, **kwargs)
        te = (
            survey(n_var // 4, seed=3, **kwargs)
            if "scene" in kwargs
            else survey(n_var // 4, seed=3, object_positions=scene, **kwargs)
        )
        variants[name], var_learner = evaluate(tr, te, max(2, epochs // 2))
        if name == "missed_in_view":
            variants[name]["direction"] = direction(var_learner, scene, sigma, True, n_rep)
        print(name, json.dumps(variants[name]["roc_auc"]))

    result = {
        "command": "python benchmarks/dsa_quality.py" + (" --quick" if args.quick else ""),
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared)",
        "commit": git_commit(),
        "preset": "paper",
        "scene_object_positions": scene.tolist(),
        "sigma": sigma,
        "entropy_kind": "binary",
        "learner": "MLP (128, 128) ReLU + sigmoid, Adam lr 2e-3, lambda 1e-6, batch 1024",
        "baselines": "logistic regression (same trainer, lr 1e-2) and the constant train-mean predictor",
        "main": main_result,
        "direction_over_person": direction(learner, scene, sigma, False, n_rep),
        "variants": variants,
        "detector_agreement": detector_agreement(scene, n_img, sigma),
        "wall_seconds": time.perf_counter() - t_start,
    }
    with open(os.path.join(RESULTS, "dsa_quality.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps({k: result[k] for k in ("main", "detector_agreement")}, indent=1)[:3000])


if __name__ == "__main__":
    main()
