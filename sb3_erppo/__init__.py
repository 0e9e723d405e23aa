"""sb3-erppo: ambiguity-aware multi-agent reinforcement learning for Stable-Baselines3.

``from sb3_erppo import ERPPO`` is a drop-in for ``stable_baselines3.PPO`` that adds the ERPPO paper's
ambiguity-gated entropy regularization; ``CentralizedCriticPolicy`` is its MAPPO-style centralized-value policy.

The layers, each a package that imports only those listed before it:

- :mod:`sb3_erppo.common`: atomic files, checkpoints, ambiguity maths, schedules;
- :mod:`sb3_erppo.erppo`: the algorithm (ERPPO, its policies and rollout buffers) and :mod:`sb3_erppo.ddqn`;
- :mod:`sb3_erppo.dsa`: the DSA learner (survey, dataset, learner, observation wrapper, callback, plots);
- :mod:`sb3_erppo.search`: reference search plans and task-level evaluation;
- :mod:`sb3_erppo.zoo`: the rl_zoo3 workflow: the run builder, train, enjoy, resume, demo, plot and the CLI.
"""

import os

from sb3_erppo import _compat
from sb3_erppo.common.ambiguity import ambiguity_mask, locational_entropy
from sb3_erppo.dsa import AmbiguityObservation, DetectionDataset, DSACallback, DSALearner, survey
from sb3_erppo.erppo import ERPPO, CentralizedCriticPolicy

_compat.install()

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

__all__ = [
    "ERPPO",
    "AmbiguityObservation",
    "CentralizedCriticPolicy",
    "DSACallback",
    "DSALearner",
    "DetectionDataset",
    "__version__",
    "ambiguity_mask",
    "locational_entropy",
    "survey",
]
