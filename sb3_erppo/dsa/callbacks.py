"""DSACallback: keep the DSA learner up to date with what the UAVs see during training (paper Alg. 1, line
"Estimate Spatiotemporal Ambiguity Map").

Every env step the callback turns the step's frames (the batched VecEnv's ``step_frames`` arrays; on other VecEnvs
the step infos, ``self.locals["infos"]``) into DSA records of what a UAV knows in flight: its pose, the step, the
weather and sun, and its own detections, never the ground truth
(:func:`sb3_erppo.dsa.records_from_infos` with ``label="detections"``, see :meth:`DSACallback.add_infos`), and
appends them to a
bounded ring buffer (numpy, vectorized: one slice write per step). Every ``retrain_freq`` env steps (once
``min_records`` are in the buffer) it refits the learner *in place* on the buffer, so an
:class:`~sb3_erppo.dsa.AmbiguityObservation` sharing the learner sees the new weights at the next step.

Logged (SB3 logger): ``dsa/loss`` (last epoch's training objective), ``dsa/val_loss`` (held-out squared error),
``dsa/val_auc`` (held-out ROC AUC, NaN if the held-out part has one class), ``dsa/records`` (records in the buffer),
``dsa/ambiguous_fraction`` (mean label in the buffer), ``dsa/retrains``.

Persistence: with ``save_path`` the learner (``dsa_learner.pt``) and the record buffer with the callback's counters
(``dsa_buffer.npz``, a :class:`~sb3_erppo.dsa.DetectionDataset`) are written atomically after each retrain, every
``save_freq`` calls if given (use the same ``save_freq`` and ``save_path`` as a ``CheckpointCallback`` to keep them
beside the model checkpoints; with ``save_with_steps`` a step-stamped learner copy
``dsa_learner_<steps>_steps.pt`` is kept too, matching ``rl_model_<steps>_steps.zip``) and at the end of training.
:meth:`DSACallback.resume` rebuilds the callback (learner + buffer + counters) from that folder.
"""

from __future__ import annotations

import inspect
import os
import warnings
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from maritime_env.vec_env import frames_source, require_full_infos
from sb3_erppo.dsa.dataset import DEFAULT_SIGMA, DetectionDataset, records_from_frames, records_from_infos
from sb3_erppo.dsa.features import FEATURE_NAMES, camera_context, env_config
from sb3_erppo.dsa.learner import DSALearner

__all__ = ["DSACallback", "RecordBuffer"]

LEARNER_FILE = "dsa_learner.pt"
BUFFER_FILE = "dsa_buffer.npz"


def _default(function: Any, name: str) -> Any:
    """The default of ``function``'s parameter ``name``: the one place that default is written."""
    return inspect.signature(function).parameters[name].default


class RecordBuffer:
    """A bounded FIFO ring buffer of DSA records (features, confidences, labels); the oldest are overwritten.

    :param capacity: maximum number of records kept
    """

    def __init__(self, capacity: int) -> None:
        if int(capacity) < 1:
            raise ValueError(f"buffer_size must be >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.features: np.ndarray | None = None  # allocated at the first add (the learner's feature columns)
        self.labels = np.zeros(self.capacity, dtype=np.int8)
        self.confidences: np.ndarray | None = None  # allocated at the first add (K from the data)
        self.pos = 0
        self.size = 0
        self.total_added = 0
        self.positives = 0  # labels == 1 among the stored records (kept as records come and go)

    def __len__(self) -> int:
        return self.size

    def add(self, features: np.ndarray, confidences: np.ndarray, labels: np.ndarray) -> None:
        n = len(features)
        if n == 0:
            return
        k = confidences.shape[1]
        if self.features is None:
            self.features = np.zeros((self.capacity, features.shape[1]), dtype=np.float32)
        elif features.shape[1] != self.features.shape[1]:
            raise ValueError(f"records with {features.shape[1]} feature columns cannot join a buffer of "
                             f"{self.features.shape[1]}")
        if self.confidences is None:
            self.confidences = np.zeros((self.capacity, k), dtype=np.float32)
        elif k > self.confidences.shape[1]:  # wider frames than before: widen, pad with "not seen"
            self.confidences = np.pad(self.confidences, ((0, 0), (0, k - self.confidences.shape[1])))
        if n > self.capacity:  # only the newest fit
            features, confidences, labels = features[-self.capacity :], confidences[-self.capacity :], labels[-self.capacity :]
            self.total_added += n - self.capacity
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.positives += int(np.count_nonzero(labels)) - int(np.count_nonzero(self.labels[idx]))  # unused slots hold 0
        self.features[idx] = features
        self.confidences[idx] = 0.0
        self.confidences[idx, :k] = confidences
        self.labels[idx] = labels
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)
        self.total_added += n

    @property
    def ambiguous_fraction(self) -> float:
        """Mean label of the stored records (NaN when empty)."""
        return self.positives / self.size if self.size else float("nan")

    def chronological_index(self) -> np.ndarray:
        """Indices of the stored records, oldest first."""
        if self.size < self.capacity:
            return np.arange(self.size)
        return (self.pos + np.arange(self.capacity)) % self.capacity

    def to_dataset(self, metadata: dict[str, Any] | None = None) -> DetectionDataset:
        idx = self.chronological_index()
        conf = self.confidences[idx] if self.confidences is not None else np.zeros((len(idx), 0), np.float32)
        width = len((metadata or {}).get("feature_names") or FEATURE_NAMES)
        features = self.features[idx] if self.features is not None else np.zeros((0, width), np.float32)
        return DetectionDataset(features, conf, self.labels[idx], metadata)


class DSACallback(BaseCallback):
    """Gather detection records from the step infos and retrain the DSA learner on a schedule.

    :param learner: the :class:`~sb3_erppo.dsa.DSALearner` to retrain in place (may be unfitted: the first
        retrain fits it)
    :param retrain_freq: retrain every this many env steps (``num_timesteps``, i.e. summed over sub-envs)
    :param buffer_size: capacity of the record ring buffer (records = UAV frames). 200k records take ~7 MB.
    :param epochs: epochs per retrain (continuing from the current weights, so a few suffice)
    :param min_records: no retrain before the buffer holds this many records
    :param batch_size: minibatch size of the refit (default: :meth:`DSALearner.fit`'s)
    :param weight_decay: λ of the paper's (λ/2)‖Θ‖² (default: :meth:`DSALearner.fit`'s)
    :param lr: learning rate of the refit
    :param val_fraction: held-out fraction for ``dsa/val_loss`` and ``dsa/val_auc``
    :param sigma: ambiguity threshold σ for the labels; default the learner's training σ, else
        :data:`~sb3_erppo.dsa.DEFAULT_SIGMA` (0.8)
    :param entropy_kind: ``"binary"`` (default) or ``"paper"``, see :mod:`sb3_erppo.common.ambiguity`
    :param metadata: extra dataset metadata (e.g. ``area_size``, ``max_altitude`` for an unfitted learner's map)
    :param save_path: folder for ``dsa_learner.pt`` and ``dsa_buffer.npz`` (None: no saving)
    :param save_freq: also save every this many calls (``n_calls``, like ``CheckpointCallback``); None: only
        after each retrain and at the end of training
    :param save_with_steps: keep a ``dsa_learner_<num_timesteps>_steps.pt`` copy at each save
    :param seed: seed of the refits' splits and minibatch order (offset by the retrain count)
    :param verbose: 1 prints a line per retrain
    """

    def __init__(
        self,
        learner: DSALearner,
        retrain_freq: int = 50_000,
        buffer_size: int = 200_000,
        epochs: int = 2,
        min_records: int = 1_000,
        batch_size: int = _default(DSALearner.fit, "batch_size"),
        weight_decay: float = _default(DSALearner.fit, "weight_decay"),
        lr: float = 1e-3,
        val_fraction: float = 0.1,
        sigma: float | None = None,
        entropy_kind: str = "binary",
        metadata: dict[str, Any] | None = None,
        save_path: str | os.PathLike | None = None,
        save_freq: int | None = None,
        save_with_steps: bool = False,
        seed: int = 0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if not isinstance(learner, DSALearner):
            raise ValueError(f"learner must be a DSALearner, got {type(learner).__name__}")
        for name, value, low in (("retrain_freq", retrain_freq, 1), ("epochs", epochs, 1), ("min_records", min_records, 2)):
            if int(value) < low:
                raise ValueError(f"{name} must be >= {low}, got {value!r}")
        if save_freq is not None and int(save_freq) < 1:
            raise ValueError(f"save_freq must be >= 1 or None, got {save_freq!r}")
        if learner.metadata.get("missed_in_view") and verbose:
            print(
                "DSACallback: the learner was surveyed with missed_in_view=True; step infos cannot show misses, "
                "so retraining moves it towards the paper's literal labels"
            )
        if sigma is None:
            sigma = float(learner.metadata.get("sigma", DEFAULT_SIGMA))
        if not (np.isfinite(sigma) and 0.0 <= sigma <= 1.0):
            raise ValueError(f"sigma must be in [0, 1], got {sigma!r}")
        self.learner = learner
        self.retrain_freq = int(retrain_freq)
        self.buffer = RecordBuffer(buffer_size)
        self.epochs = int(epochs)
        self.min_records = int(min_records)
        self.batch_size = int(batch_size)
        self.weight_decay = float(weight_decay)
        self.lr = float(lr)
        self.val_fraction = float(val_fraction)
        self.sigma = float(sigma)
        self.entropy_kind = entropy_kind
        self.extra_metadata = dict(metadata or {})
        self.save_path = None if save_path is None else os.fspath(save_path)
        self.save_freq = None if save_freq is None else int(save_freq)
        self.save_with_steps = bool(save_with_steps)
        self.seed = int(seed)
        self.n_retrains = 0
        self.last_retrain_timestep = 0
        self.last_history: dict[str, list[float]] = {}
        self._warned_missing = False
        self._context: dict[str, float] | None = None
        self._confirm_threshold = 0.7

    # -- records ---------------------------------------------------------------------------------------------
    @property
    def feature_names(self) -> tuple[str, ...]:
        """The columns of the records: the learner's (or the default schema for a learner not fitted yet)."""
        return self.learner.feature_names if self.learner.is_fitted else FEATURE_NAMES

    def _dataset_metadata(self) -> dict[str, Any]:
        meta = {k: v for k, v in self.learner.metadata.items() if k not in ("feature_bounds",)}
        meta.update(self.extra_metadata)
        meta.update(sigma=self.sigma, entropy_kind=self.entropy_kind, source="DSACallback", label="detections",
                    feature_names=list(self.feature_names), confirm_threshold=self._confirm_threshold)
        if self._context is not None:
            meta["feature_context"] = self._context
        return meta

    def set_env_config(self, config: Any) -> None:
        """The env whose infos are recorded: its camera (for the derived feature columns) and confirm threshold."""
        self._context = camera_context(config)
        self._confirm_threshold = float(config.confirm_threshold)

    def add_infos(self, infos: list[dict[str, Any]]) -> int:
        """Append the records of one step's infos; returns how many were added.

        The records hold only what a UAV knows in flight (label ``"detections"``,
        :func:`~sb3_erppo.dsa.dataset.records_from_arrays`): its pose, the step, the weather and sun it observes and
        its own detections (class, confidence, box). Never the true objects' locational probabilities or the
        detections' ``object_id``. A frame is ambiguous when one of its detections stayed below the confirmation
        threshold; frames without a detection are not recorded (the UAV cannot tell "nothing there" from "missed").
        The survey's label, "an object in view went unconfirmed", also counts misses; where both are defined they
        agree on the share the survey's metadata records as ``label_agreement``.
        """
        context = self._context if self._context is not None else self.learner.metadata.get("feature_context")
        features, confidences, labels = records_from_infos(
            infos, sigma=self.sigma, entropy_kind=self.entropy_kind, skip_incomplete=True, label="detections",
            confirm_threshold=self._confirm_threshold, context=context, names=self.feature_names,
        )
        required = ["pose", "step", "weather", "detections",
                    *(["sun_elevation"] if "sun_elevation" in self.feature_names else []),
                    *(["datum"] if "datum_distance" in self.feature_names else [])]
        incomplete = [k for k in required if any(k not in info for info in infos)]
        if incomplete and not self._warned_missing:
            # an env that cannot feed the learner's columns would leave online retraining without records
            warnings.warn(f"DSACallback: step infos lack the key(s) {incomplete} that the learner's records need "
                          f"({required}); those frames are not recorded", stacklevel=2)
            self._warned_missing = True
        self.buffer.add(features, confidences, labels)
        return len(features)

    def retrain(self) -> dict[str, list[float]]:
        """Refit the learner on the buffer now (in place) and log the result."""
        dataset = self.buffer.to_dataset(self._dataset_metadata())
        history = self.learner.fit(
            dataset,
            epochs=self.epochs,
            batch_size=self.batch_size,
            weight_decay=self.weight_decay,
            val_fraction=self.val_fraction,
            lr=self.lr,
            seed=self.seed + self.n_retrains,
        )
        self.n_retrains += 1
        self.last_retrain_timestep = self.num_timesteps
        self.last_history = history
        self.logger.record("dsa/loss", history["train_loss"][-1])
        self.logger.record("dsa/val_loss", history["val_loss"][-1])
        self.logger.record("dsa/val_auc", history["val_auc"][-1])
        self.logger.record("dsa/retrains", self.n_retrains)
        if self.verbose:
            print(
                f"DSACallback: retrain {self.n_retrains} at {self.num_timesteps} steps on {len(dataset)} records: "
                f"loss {history['train_loss'][-1]:.4f}, val AUC {history['val_auc'][-1]:.3f}"
            )
        return history

    def add_frames(self, frames: Any) -> int:
        """:meth:`add_infos` for the batched VecEnv's :class:`~maritime_env.core.FrameArrays` of one step (its
        ``step_frames``): the same records (the detections only, no ground truth), no dict per frame."""
        context = self._context if self._context is not None else self.learner.metadata.get("feature_context")
        features, confidences, labels = records_from_frames(
            frames, sigma=self.sigma, entropy_kind=self.entropy_kind, label="detections",
            confirm_threshold=self._confirm_threshold, context=context, names=self.feature_names,
        )
        self.buffer.add(features, confidences, labels)
        return len(features)

    # -- SB3 hooks -------------------------------------------------------------------------------------------
    def _init_callback(self) -> None:
        self._frames = frames_source(self.training_env)
        if self._frames is None:
            require_full_infos(self.training_env, "DSACallback")  # the step infos are what it reads
        config = env_config(self.training_env)
        if config is not None:
            self.set_env_config(config)

    def record(self, infos: Any = None) -> None:
        """Add the records of the env step just taken: the simulator's frame arrays where it has them, else the step
        ``infos`` (what ``_on_step`` does each rollout step; :class:`~sb3_erppo.kickstart.KickstartCallback` calls it
        for its own steps)."""
        frames = None if getattr(self, "_frames", None) is None else self._frames.step_frames
        if frames is not None:
            self.add_frames(frames)
        elif infos:
            self.add_infos(list(infos))

    def _on_step(self) -> bool:
        self.record(self.locals.get("infos"))
        self.logger.record("dsa/records", len(self.buffer))
        if len(self.buffer):
            self.logger.record("dsa/ambiguous_fraction", self.buffer.ambiguous_fraction)
        retrained = False
        if self.num_timesteps - self.last_retrain_timestep >= self.retrain_freq and len(self.buffer) >= self.min_records:
            self.retrain()
            retrained = True
        if self.save_path is not None and (retrained or (self.save_freq is not None and self.n_calls % self.save_freq == 0)):
            self.save()
        return True

    def _on_training_end(self) -> None:
        if self.save_path is not None:
            self.save()

    # -- persistence -----------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike | None = None) -> None:
        """Write ``dsa_learner.pt`` and ``dsa_buffer.npz`` (atomically) into ``path`` (default ``save_path``)."""
        folder = os.fspath(path) if path is not None else self.save_path
        if folder is None:
            raise ValueError("DSACallback.save needs a folder: pass path or construct with save_path")
        os.makedirs(folder, exist_ok=True)
        self.learner.save(os.path.join(folder, LEARNER_FILE))
        if self.save_with_steps:
            self.learner.save(os.path.join(folder, f"dsa_learner_{self.num_timesteps}_steps.pt"))
        meta = self._dataset_metadata()
        meta["callback_state"] = {
            "n_retrains": self.n_retrains,
            "last_retrain_timestep": self.last_retrain_timestep,
            "num_timesteps": self.num_timesteps,
            "buffer_capacity": self.buffer.capacity,
            "buffer_total_added": self.buffer.total_added,
        }
        self.buffer.to_dataset(meta).save(os.path.join(folder, BUFFER_FILE))

    @classmethod
    def resume(
        cls,
        save_path: str | os.PathLike,
        learner: DSALearner | None = None,
        steps: int | None = None,
        **kwargs: Any,
    ) -> DSACallback:
        """Rebuild a callback from a folder written by :meth:`save`: the learner (loaded *into* ``learner`` if
        given, so a wrapper holding that object sees it), the record buffer and the retrain counters.

        :param save_path: the folder
        :param learner: an existing learner to overwrite in place (e.g. the one an AmbiguityObservation holds)
        :param steps: load ``dsa_learner_<steps>_steps.pt`` instead of the latest (to match a model checkpoint)
        :param kwargs: the other constructor arguments (``save_path`` defaults to this folder)
        :raises FileNotFoundError: when the folder has no learner file
        """
        folder = os.fspath(save_path)
        learner_file = os.path.join(folder, LEARNER_FILE if steps is None else f"dsa_learner_{int(steps)}_steps.pt")
        loaded = DSALearner.load(learner_file, device=learner.device if isinstance(learner, DSALearner) else "cpu")
        if learner is not None:
            if not isinstance(learner, DSALearner):
                raise ValueError(f"learner must be a DSALearner, got {type(learner).__name__}")
            learner.__dict__.update(loaded.__dict__)
        else:
            learner = loaded
        kwargs.setdefault("save_path", folder)
        buffer_file = os.path.join(folder, BUFFER_FILE)
        state: dict[str, Any] = {}
        dataset = None
        if os.path.exists(buffer_file):
            dataset = DetectionDataset.load(buffer_file)
            state = dict(dataset.metadata.get("callback_state") or {})
            kwargs.setdefault("buffer_size", int(state.get("buffer_capacity", _default(cls.__init__, "buffer_size"))))
            kwargs.setdefault("sigma", dataset.metadata.get("sigma"))
            kwargs.setdefault("entropy_kind", dataset.metadata.get("entropy_kind", "binary"))
        callback = cls(learner, **kwargs)
        if dataset is not None and len(dataset):
            callback.buffer.add(dataset.features, dataset.confidences, dataset.labels)
            callback.buffer.total_added = int(state.get("buffer_total_added", len(dataset)))
        callback.n_retrains = int(state.get("n_retrains", learner.n_fits))
        callback.last_retrain_timestep = int(state.get("last_retrain_timestep", 0))
        return callback
