"""sb3-erppo: ambiguity-aware multi-agent reinforcement learning for Stable-Baselines3.

``from sb3_erppo import ERPPO`` is a drop-in for ``stable_baselines3.PPO`` that adds the ERPPO paper's
ambiguity-gated entropy regularization; ``CentralizedCriticPolicy`` is its MAPPO-style centralized-value policy.
"""

import os

from sb3_erppo.ambiguity import ambiguity_mask, locational_entropy
from sb3_erppo.callbacks import DSACallback
from sb3_erppo.dsa import DetectionDataset, DSALearner, survey
from sb3_erppo.erppo import ERPPO
from sb3_erppo.policies import CentralizedCriticPolicy
from sb3_erppo.wrappers import AmbiguityObservation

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
