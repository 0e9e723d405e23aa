"""ERPPO: SB3's PPO with the paper's ambiguity-gated entropy regularization, its policies and rollout buffers.

This package is the algorithm alone: it imports neither the DSA learner (:mod:`sb3_erppo.dsa`), nor the workflow
(:mod:`sb3_erppo.zoo`), nor the simulator (:mod:`maritime_env`). M̂ reaches it as an observation key.
"""

from sb3_erppo.erppo.buffers import ERDictRolloutBuffer, ERRolloutBuffer
from sb3_erppo.erppo.extractors import GridCNN, MapExtractor
from sb3_erppo.erppo.erppo import ER_ENTROPIES, ER_GATINGS, ERPPO, UNKNOWN_AMBIGUITY, parse_quantile
from sb3_erppo.erppo.policies import (
    CentralizedCriticPolicy,
    CnnPolicy,
    MlpPolicy,
    MultiInputPolicy,
    StateDependentDiagGaussianDistribution,
    StateDependentStdMixin,
)

__all__ = [
    "ERPPO",
    "ER_ENTROPIES",
    "ER_GATINGS",
    "UNKNOWN_AMBIGUITY",
    "CentralizedCriticPolicy",
    "CnnPolicy",
    "ERDictRolloutBuffer",
    "ERRolloutBuffer",
    "GridCNN",
    "MapExtractor",
    "MlpPolicy",
    "MultiInputPolicy",
    "StateDependentDiagGaussianDistribution",
    "StateDependentStdMixin",
    "parse_quantile",
]
