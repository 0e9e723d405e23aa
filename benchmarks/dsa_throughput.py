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
import subprocess
import time

import numpy as np
import torch

from sb3_erppo.dsa import DSALearner, survey

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
WEATHER = {"fog": 0.15, "rain": 0.5, "wave_length": 3000.0, "wave_amplitude": 40.0}


def commit() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "HEAD"], text=True).strip()
    except Exception:
        return "unknown"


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
        "commit": commit(),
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
    for batch_size in (1024, 4096):
        learner = DSALearner()
        history = learner.fit(data, epochs=2, batch_size=batch_size, val_fraction=0.01)
        fit[f"batch_{batch_size}"] = {
            "epoch_seconds": history["epoch_time_s"],
            "best_epoch_seconds": min(history["epoch_time_s"]),
            "val_auc": history["val_auc"],
        }
    out["fit"] = {"records": n_fit, "hidden_sizes": [128, 128], **fit}
    print("fit", fit)

    # --- predict_map of the full grid
    learner.predict_map(50.0, t=0, weather=WEATHER)  # warm-up
    best, times = best_of(lambda: learner.predict_map(map_resolution, t=100, weather=WEATHER), 3)
    m = learner.predict_map(map_resolution, t=100, weather=WEATHER)
    out["predict_map"] = {
        "resolution_m": map_resolution,
        "shape": list(m.shape),
        "cells": int(m.size),
        "seconds": best,
        "all_seconds": times,
        "cells_per_s": m.size / best,
        "target_seconds": 10.0,
        "meets_target": bool(best <= 10.0),
        "finite_in_unit_interval": bool(np.isfinite(m).all() and m.min() >= 0 and m.max() <= 1),
    }
    print("predict_map", out["predict_map"])
    out["load_average_at_end"] = list(os.getloadavg())
    os.makedirs(RESULTS, exist_ok=True)
    name = "dsa_throughput_quick.json" if args.quick else "dsa_throughput.json"
    with open(os.path.join(RESULTS, name), "w") as f:
        json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
