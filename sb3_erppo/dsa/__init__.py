"""The Distributional Spatiotemporal Ambiguity (DSA) learner (paper Sec. "DSA Learner") and what it plugs into.

- :func:`survey` (:mod:`~sb3_erppo.dsa.surveying`): run the simulator over UAV poses × time × weather and label
  each camera frame with the ambiguity mask M (paper Eq. (amb)).
- :class:`DetectionDataset` (:mod:`~sb3_erppo.dsa.dataset`): those records, saved and loaded with a schema.
- :class:`DSALearner` (:mod:`~sb3_erppo.dsa.learner`): the MLP ``q_Θ(x, t, W)`` that predicts M̂.
- :class:`AmbiguityObservation` (:mod:`~sb3_erppo.dsa.wrappers`): a VecEnv wrapper that adds M̂ to every
  observation, which is how ERPPO sees it.
- :class:`DSACallback` (:mod:`~sb3_erppo.dsa.callbacks`): retrains the learner from the detections of training.
- :mod:`~sb3_erppo.dsa.plotting`: the ambiguity map and the fit history as figures.
"""

from __future__ import annotations

from typing import Any

from sb3_erppo.dsa.callbacks import DSACallback, RecordBuffer
from sb3_erppo.dsa.dataset import (
    DATASET_SCHEMA,
    DATASET_SCHEMA_VERSION,
    DEFAULT_SIGMA,
    FEATURE_NAMES,
    LEARNER_SCHEMA,
    LEARNER_SCHEMA_VERSION,
    LABELS,
    LEGACY_FEATURE_NAMES,
    WEATHER_KEYS,
    DetectionDataset,
    records_from_arrays,
    records_from_infos,
    roc_auc,
)
from sb3_erppo.dsa.learner import DSALearner
from sb3_erppo.dsa.pod import AmbiguityPOD
from sb3_erppo.dsa.surveying import SURVEY_MODES, SURVEY_SCENES, survey
from sb3_erppo.dsa.wrappers import AMBIGUITY_KEY, AmbiguityObservation

__all__ = [
    "AMBIGUITY_KEY",
    "DATASET_SCHEMA",
    "DATASET_SCHEMA_VERSION",
    "DEFAULT_SIGMA",
    "FEATURE_NAMES",
    "LABELS",
    "LEARNER_SCHEMA",
    "LEARNER_SCHEMA_VERSION",
    "LEGACY_FEATURE_NAMES",
    "SURVEY_MODES",
    "SURVEY_SCENES",
    "WEATHER_KEYS",
    "AmbiguityObservation",
    "AmbiguityPOD",
    "DSACallback",
    "DSALearner",
    "DetectionDataset",
    "RecordBuffer",
    "records_from_arrays",
    "records_from_infos",
    "roc_auc",
    "survey",
]


def __getattr__(name: str) -> Any:
    # 0.1 exported the file helper from this module; it lives in sb3_erppo.common.files now (CHANGELOG 0.2.0)
    if name == "atomic_write":
        from sb3_erppo.common.files import atomic_write

        return atomic_write
    raise AttributeError(f"module 'sb3_erppo.dsa' has no attribute {name!r}")
