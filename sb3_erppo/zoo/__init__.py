"""The rl_zoo3 workflow: one run builder (:mod:`~sb3_erppo.zoo.run`) and the commands built on it.

=========================================  ======================================================================
``python -m sb3_erppo.train``              rl_zoo3's train with ERPPO, MAPPO, DDQN and the simulator (:mod:`.train`)
``python -m sb3_erppo.enjoy``              a trained team: task metrics and a video (:mod:`.enjoy`)
``python -m sb3_erppo.plot``               learning curves over seeds (:mod:`.plot`)
``python -m sb3_erppo.demo``               a short training and its pictures (:mod:`.demo`)
``python -m sb3_erppo.zoo.survey``         survey detections for the DSA learner (:mod:`.survey`)
``python -m sb3_erppo.zoo.fit_dsa``        fit the DSA learner on a survey (:mod:`.fit_dsa`)
``sb3-erppo <command>``                    all of them: train, enjoy, plot, demo, survey, fit-dsa (:mod:`.cli`)
=========================================  ======================================================================

The names of the 0.1 module ``sb3_erppo.zoo`` (``install``, ``MaritimeExperimentManager``, ``sample_erppo_params``,
...) are served from :mod:`.exp_manager` on first use, so that the commands that do not need rl_zoo3 do not import
it. Removed in 0.2 (see ``CHANGELOG.md``): ``n_uavs_of`` (:attr:`.run.RunSpec.n_uavs`), ``DSA_DEFAULTS``
(:class:`.run.DSASettings`), and the internals ``ZOO_KEYS``, ``SCHEDULE_KEYS``, ``ZOO_FALLBACK`` (in :mod:`.run`).
"""

from __future__ import annotations

from typing import Any

_EXP_MANAGER_NAMES = frozenset(
    {
        "EVAL_SEED_OFFSET",
        "HYPERPARAMS_DIR",
        "MARITIME_ENV_IDS",
        "MaritimeExperimentManager",
        "default_config",
        "install",
        "is_maritime",
        "make_maritime_vec_env",
        "register_algos",
        "register_envs",
        "sample_erppo_params",
        "validate_hyperparameters",
    }
)


def __getattr__(name: str) -> Any:
    if name in _EXP_MANAGER_NAMES:
        from sb3_erppo.zoo import exp_manager

        return getattr(exp_manager, name)
    raise AttributeError(f"module 'sb3_erppo.zoo' has no attribute {name!r}")
