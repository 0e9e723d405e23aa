"""The DSA learner's ambiguity map as the belief map's probability of detection (a
:class:`maritime_env.belief.PODProvider`).

M̂(x, t, W) is the probability that a look from a pose fails to confirm what is in view (the survey's label
"unconfirmed"), so 1 − M̂ is a learned probability of detection: :class:`AmbiguityPOD` gives it to the simulator's
persons' belief map (``maritime_env.vec_env.set_pod_provider(venv, AmbiguityPOD(learner, config))``), whose part
of the ``"pos"`` reward and map observations then follows what the learner has seen, instead of the analytic sensor
model (the vessel's map keeps the vessel's sensor model). The
provider's call has only (altitude, weather, sun); the learner's other inputs are fixed: the look is at the datum
(``datum_distance`` 0) at the area's centre, at step 0. M̂ is fitted on looks at every object class in view, so on a
task where ships dominate the survey it is an optimistic POD for persons; the default provider
(:class:`maritime_env.belief.SensorPOD`) is a person's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_erppo.dsa.features import CORE_TO_FEATURE_WEATHER, camera_context, compute_features

__all__ = ["AmbiguityPOD"]


class AmbiguityPOD:
    """POD = 1 − M̂ of a fitted :class:`~sb3_erppo.dsa.DSALearner` (module docstring).

    :param learner: a fitted DSA learner
    :param config: the simulator config whose maps use it (its area and camera)
    """

    def __init__(self, learner: Any, config: Any) -> None:
        if not getattr(learner, "is_fitted", False):
            raise ValueError("AmbiguityPOD needs a fitted DSA learner (DSALearner.fit or DSALearner.load)")
        self.learner = learner
        self.config = config
        self._context = learner.metadata.get("feature_context") or camera_context(config)

    def __call__(self, altitude: np.ndarray, weather: np.ndarray, sun_elevation: np.ndarray) -> np.ndarray:
        z = np.asarray(altitude, dtype=np.float64).reshape(-1)
        n = z.size
        centre = 0.5 * float(self.config.area_size)
        poses = np.column_stack([np.full(n, centre), np.full(n, centre), z])
        features = compute_features(
            poses, np.zeros(n), np.asarray(weather, dtype=np.float64).reshape(n, 4)[:, CORE_TO_FEATURE_WEATHER],
            self._context, np.asarray(sun_elevation, dtype=np.float64).reshape(n), self.learner.feature_names,
            datum=poses[:, :2])
        return 1.0 - np.clip(self.learner.predict(features).astype(np.float64), 0.0, 1.0)
