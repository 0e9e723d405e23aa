"""DSA throughput: survey records/s (both detectors), DSALearner.fit seconds per epoch on 1M records, and
predict_map of the full paper map (200×200×200 at 2.5 m; target ≤ 10 s).

    python benchmarks/dsa_throughput.py            # full run
    python benchmarks/dsa_throughput.py --quick    # smoke run

All numbers come from one run on a machine shared with other work (2 cores here), so they are noisy: the survey
rates of the two detectors are measured back to back in the same run, and each timing is the best of a few repeats.
Writes benchmarks/results/dsa_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from benchmarks._machine import git_commit
from sb3_erppo.dsa import DSALearner, survey

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
WEATHER = {"fog": 0.15, "rain": 0.5, "wave_length": 3000.0, "wave_amplitude": 40.0}


def best_of(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    n_analytic, n_image, n_fit, map_resolution = (
        (20_000, 200, 100_000, 5.0) if args.quick else (500_000, 2_000, 1_000_000, 2.5)
    )
    out: dict = {
        "command": "python benchmarks/dsa_throughput.py" + (" --quick" if args.quick else ""),
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared)",
        "torch_threads": torch.get_num_threads(),
        "commit": git_commit(),
        "note": "one run on a shared machine: compare ratios within this file, not across machines",
        "load_average_at_start": list(os.getloadavg()),
    }

    # --- survey throughput, both detectors back to back (n_uavs=1 per env, the survey default)
    survey(2_000, seed=0)  # warm-up (imports, tables)
    best, times = best_of(lambda: survey(n_analytic, seed=1), 2)
    out["survey_analytic"] = {"records": n_analytic, "seconds": best, "records_per_s": n_analytic / best, "all_seconds": times}
    best, times = best_of(lambda: survey(n_image, seed=1, detector="image"), 1)
    out["survey_image"] = {"records": n_image, "seconds": best, "records_per_s": n_image / best, "all_seconds": times}
    out["survey_analytic_over_image"] = out["survey_analytic"]["records_per_s"] / out["survey_image"]["records_per_s"]
    print("survey", out["survey_analytic"]["records_per_s"], out["survey_image"]["records_per_s"])

    # --- fit time per epoch on n_fit records (the default (128, 128) MLP)
    data = survey(n_fit, seed=2)
    fit = {}
    for batch_size, epochs in ((1024, 2), (4096, 1)):
        learner = DSALearner()
        history = learner.fit(data, epochs=epochs, batch_size=batch_size, val_fraction=0.01)
        fit[f"batch_{batch_size}"] = {
            "epoch_seconds": history["epoch_time_s"],
            "best_epoch_seconds": min(history["epoch_time_s"]),
            "val_auc": history["val_auc"],
        }
    out["fit"] = {"records": n_fit, "hidden_sizes": [128, 128], **fit}
    print("fit", fit)

    # --- predict_map of the full grid: the default (float32, torch's threads) and the fast options, interleaved
    learner.predict_map(50.0, t=0, weather=WEATHER)  # warm-up
    variants = {
        "float32": {},  # the default: float32, 1 thread
        "float32_torch_threads": {"num_threads": None},
        "bfloat16": {"precision": "bfloat16"},
    }
    timings: dict[str, list[float]] = {name: [] for name in variants}
    maps = {}
    for _ in range(2):
        for name, kwargs in variants.items():
            t0 = time.perf_counter()
            maps[name] = learner.predict_map(map_resolution, t=100, weather=WEATHER, **kwargs)
            timings[name].append(time.perf_counter() - t0)
    m = maps["float32"]
    out["predict_map"] = {
        "resolution_m": map_resolution,
        "shape": list(m.shape),
        "cells": int(m.size),
        "seconds": min(timings["float32"]),
        "target_seconds": 10.0,
        "meets_target": bool(min(timings["float32"]) <= 10.0),
        "finite_in_unit_interval": bool(np.isfinite(m).all() and m.min() >= 0 and m.max() <= 1),
        "variants_seconds": timings,
        "variants_best_seconds": {name: min(v) for name, v in timings.items()},
        "bfloat16_max_abs_diff_vs_float32": float(np.abs(maps["bfloat16"] - m).max()),
    }
    print("predict_map", out["predict_map"])
    out["load_average_at_end"] = list(os.getloadavg())
    os.makedirs(RESULTS, exist_ok=True)
    name = "dsa_throughput_quick.json" if args.quick else "dsa_throughput.json"
    path = os.path.join(RESULTS, name)
    # keep earlier runs: on a shared machine one run can be several times slower than another
    runs = []
    if os.path.exists(path):
        with open(path) as f:
            previous = json.load(f)
        runs = previous.get("runs", [previous])
    runs = [*runs, out][-6:]
    summary = {
        "survey_analytic_records_per_s_best": max(r["survey_analytic"]["records_per_s"] for r in runs),
        "survey_image_records_per_s_best": max(r["survey_image"]["records_per_s"] for r in runs),
        "fit_epoch_seconds_1M_batch1024_best": min(r["fit"]["batch_1024"]["best_epoch_seconds"] for r in runs),
        "predict_map_seconds_best": min(r["predict_map"]["seconds"] for r in runs),
        "predict_map_fast_variant_seconds_latest": out["predict_map"]["variants_best_seconds"],
        "predict_map_meets_10s_target_best_run": min(r["predict_map"]["seconds"] for r in runs) <= 10.0,
        "predict_map_seconds_per_run": [r["predict_map"]["seconds"] for r in runs],
        "load_average_at_start_per_run": [r.get("load_average_at_start") for r in runs],
    }
    with open(path, "w") as f:
        json.dump({"summary": summary, "latest": out, "runs": runs}, f, indent=2)


if __name__ == "__main__":
    main()
