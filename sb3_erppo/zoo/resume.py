"""Resume a training run from its last complete checkpoint (``python -m sb3_erppo.train --resume RUN_DIR``).

A run trained with ``--save-freq`` keeps, next to its model checkpoints, a manifest of the last complete one
(:mod:`sb3_erppo.common.checkpoints`). Resuming restores, from that checkpoint, the model with its step count, update
count, hyperparameters and schedules (their progress continues where it stopped), the VecNormalize statistics,
and the DSA learner with its record buffer and retrain counters; then it trains up to the run's total budget
(or ``-n``), writing checkpoints into the same folder, and at the end the model (``<env_id>.zip``) and, for a
normalized env, its final statistics (``<env_id>/vecnormalize.pkl``), both atomically, as training does.

The curves join: episodes the interrupted run logged after the checkpoint are dropped from its monitor file, and
the resumed run logs into a new monitor file in the same folder, so ``sb3_erppo.plot`` draws one curve. The
simulator's episode state at the checkpoint is not restored (a checkpoint falls mid-episode): the resumed run
starts fresh episodes, seeded from the run's seed and the checkpoint's step count.
"""

from __future__ import annotations

import glob
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_erppo.common.checkpoints import (
    AtomicCheckpointCallback,
    atomic_save_model,
    atomic_save_vecnormalize,
    check_model_file,
    read_manifest,
)
from sb3_erppo.common.files import atomic_write
from sb3_erppo.zoo.run import RunSpec


def _trim_monitor_files(run_dir: Path, num_timesteps: int) -> None:
    """Drop the episodes logged after ``num_timesteps`` environment steps (they belong to the lost tail)."""
    for path in glob.glob(str(run_dir / "*.monitor.csv")):
        with open(path) as handle:
            header = handle.readline()
        frame = pd.read_csv(path, skiprows=1)
        if frame.empty:
            continue
        keep = frame[np.cumsum(frame["l"].to_numpy()) <= num_timesteps]
        if len(keep) == len(frame):
            continue

        text = header + keep.to_csv(index=False)
        atomic_write(path, lambda handle, text=text: handle.write(text.encode()))


def resume_training(run_dir: str | os.PathLike, total_timesteps: int | None = None, verbose: int = 1) -> Any:
    """Continue the run in ``run_dir`` from its last complete checkpoint; returns the trained model."""
    from sb3_erppo.dsa import DSALearner
    from sb3_erppo.zoo.exp_manager import install

    install()
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    files = manifest["files"]
    if "config" not in files:
        raise ValueError(f"checkpoint in {run_dir} has no run configuration: it was not written by the sb3-erppo trainer")
    config_path = run_dir / files["config"]
    try:
        config = json.loads(config_path.read_text())
        spec = RunSpec.from_dict(config)
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
        raise ValueError(f"run configuration {config_path} is unreadable or corrupt: {error}") from error
    steps = int(manifest["num_timesteps"])
    total = int(total_timesteps if total_timesteps is not None else spec.n_timesteps)
    if total <= steps:
        raise ValueError(f"the checkpoint in {run_dir} is at {steps} steps: nothing to do for a total of {total}")

    _trim_monitor_files(run_dir, steps)
    # new episodes, seeded from the run's seed and the checkpoint's step count
    seed = None if spec.seed is None else int(spec.seed) + steps
    learner = None
    dsa_callback = None
    callbacks: list[Any] = []
    if "dsa" in files:
        if spec.dsa is None:
            raise ValueError(f"the checkpoint in {run_dir} has a DSA learner but its run configuration no 'dsa' block")
        folder = run_dir / files["dsa"]
        learner = DSALearner.load(folder / "dsa_learner.pt")
        dsa_callback = spec.dsa.resume_callback(folder, learner, spec.seed, verbose)
        dsa_callback.save_path = str(run_dir)  # the latest learner lives next to the model, as in the first run
        callbacks.append(dsa_callback)
    model_file = check_model_file(run_dir / files["model"])
    spec = spec.for_saved_model(model_file)  # a 0.1 model observed an unknown M̂ as 0.5, in Box(0, 1)
    stats = run_dir / files["vecnormalize"] if "vecnormalize" in files else None
    venv = spec.make_vec_env(seed=seed, learner=learner, monitor_dir=str(run_dir), monitor_name=f"resumed_{steps}",
                             normalize_stats=stats)
    model = spec.algo_class.load(model_file, env=venv, device="cpu")
    if model.num_timesteps != steps:
        raise ValueError(f"{model_file} holds {model.num_timesteps} steps but the manifest says {steps}")
    callbacks.append(AtomicCheckpointCallback(int(config["save_freq"]), run_dir, dsa_callback=dsa_callback,
                                              config=config, verbose=verbose))
    if verbose:
        print(f"Resuming {spec.algo} on {spec.env_id} from {steps} steps to {total} ({run_dir})")
    model.learn(total - steps, callback=callbacks, reset_num_timesteps=False)
    atomic_save_model(model, run_dir / f"{spec.env_id}.zip")
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:  # the final statistics, beside the final model (as the zoo's training saves them)
        atomic_save_vecnormalize(vec_normalize, run_dir / spec.env_id / "vecnormalize.pkl")
    return model


__all__ = ["resume_training"]
