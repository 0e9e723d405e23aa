"""Writes the saved files of ``tests/data/legacy_<version>/`` with the code of that version.

Run it once on the commit *before* a change that moves classes (their pickled paths are what the files hold), commit
the folder, and let ``tests/test_saved_files.py`` load them forever after::

    python tests/data/make_legacy_artifacts.py tests/data/legacy_0.x

It writes ``model.zip`` (ERPPO, CentralizedCriticPolicy, ERDictRolloutBuffer, on two UAVs of the ``easy`` preset with
the ambiguity observation), ``dsa_learner.pt``, a checkpoint folder ``checkpoint/`` (manifest, model, DSA learner and
buffer, run config) and ``expected.npz``: observations and the deterministic actions and M̂ the saving code gave.

``zoo_run/erppo/MaritimeSearch-v0_1/`` is a whole run folder of 0.1's rl_zoo3 workflow (model, checkpoints at 80 and
160 steps with their DSA learners and buffers, run config, the zoo's ``config.yml``/``args.yml``, monitor file; no
TensorBoard files), trained with the 0.1 code checked out in ``/tmp/old`` (``PYTHONPATH`` makes it import that
checkout's ``sb3_erppo`` and ``maritime_env``: check ``sb3_erppo.__file__``), from ``/tmp`` as the working directory::

    PYTHONPATH=/tmp/old python -m sb3_erppo.train --algo erppo --env MaritimeSearch-v0 -n 160 --seed 0 \
        -f <out> --eval-freq -1 --save-freq 80 --verbose 0 --env-kwargs max_steps:20 \
        -params n_envs:1 n_steps:16 batch_size:40 \
        "dsa:dict(survey_samples=400,fit_epochs=1,retrain_freq=80,min_records=20,buffer_size=2000,hidden_sizes=(8,))" \
        "policy_kwargs:dict(net_arch=dict(pi=[8],vf=[8]))"
    cp -r <out>/erppo/MaritimeSearch-v0_1 tests/data/legacy_0.x/zoo_run/erppo/
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch as th


def main(out: str) -> None:
    import maritime_env
    from sb3_erppo import ERPPO, DSACallback, DSALearner, AmbiguityObservation, survey
    from sb3_erppo.checkpoints import AtomicCheckpointCallback

    th.set_num_threads(1)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    dataset = survey(n_samples=400, preset="easy", seed=0, n_uavs=2)
    learner = DSALearner(hidden_sizes=(8,), seed=0)
    learner.fit(dataset, epochs=2)
    learner.save(folder / "dsa_learner.pt")

    def make_env(seed: int):
        return AmbiguityObservation(maritime_env.make_vec_env(1, seed=seed, preset="easy", n_uavs=2, max_steps=16),
                                    learner)

    venv = make_env(0)
    model = ERPPO("CentralizedCriticPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu",
                  policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}})
    callback = DSACallback(learner, retrain_freq=10_000, min_records=2, buffer_size=64)
    checkpoint = AtomicCheckpointCallback(save_freq=16, save_path=folder / "checkpoint", dsa_callback=callback,
                                          config={"algo": "erppo", "note": "legacy test checkpoint"})
    model.learn(32, callback=[callback, checkpoint])
    model.save(folder / "model.zip")

    probe = make_env(123)
    obs = probe.reset()
    observations = {key: [] for key in obs}
    for _ in range(4):
        for key, value in obs.items():
            observations[key].append(np.asarray(value))
        obs, *_ = probe.step(model.predict(obs, deterministic=True)[0])
    stacked = {f"obs_{k}": np.concatenate(v) for k, v in observations.items()}
    actions = model.predict({k[4:]: v for k, v in stacked.items()}, deterministic=True)[0]
    features = dataset.features[:32]
    np.savez(folder / "expected.npz", actions=actions, dsa_features=features, dsa_predictions=learner.predict(features),
             **stacked)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/data/legacy_0.x")
