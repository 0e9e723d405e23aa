"""The Distributional Spatiotemporal Ambiguity (DSA) learner (paper Sec. "DSA Learner").

Three parts:

- :class:`DetectionDataset`: survey records. Each record is one camera frame seen from one UAV pose: its
  features ``(x, y, z, t, rain, fog, wave_length, wave_amplitude)`` (:data:`FEATURE_NAMES`), the frame's
  confidences (the locational probability of every true object followed by the confidences of the frame's false
  positive detections; 0 = not seen / empty slot) and the ambiguity label ``M`` (paper Eq. (amb), computed with
  :func:`sb3_erppo.ambiguity.ambiguity_mask`). ``t`` is the **step index** (steps since the episode's reset, the
  ``"step"`` key of the env infos), *not* seconds and not normalized: the learner normalizes its inputs anyway, and
  the step is what the env reports at training time. Weather is in the env config's units (fog 0–0.3 slider,
  rain 0–1 slider, wave length / amplitude in cm).
- :class:`DSALearner`: the surrogate ``q_Θ(x, t, W)`` (paper Eq. for ``\\hat M``), an MLP with a sigmoid output,
  trained with the paper's loss: squared error + (λ/2)‖Θ‖², the penalty written explicitly (all parameters,
  biases included, as ``|Θ|²`` in the paper) and the squared error averaged over the minibatch (the paper writes
  the L2 norm ‖M − q‖₂; its square averaged over records is the Brier score, whose minimizer is the calibrated
  probability P(M = 1 | x, t, W)).
- :func:`survey`: run the simulator (``maritime_env``) over poses × time × weather and label each frame.

Also :func:`roc_auc` (rank-based, ties get the average rank), used for validation without scikit-learn.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_erppo.ambiguity import ENTROPY_KINDS, ambiguity_mask

__all__ = [
    "DATASET_SCHEMA",
    "DATASET_SCHEMA_VERSION",
    "DEFAULT_SIGMA",
    "FEATURE_NAMES",
    "LEARNER_SCHEMA",
    "LEARNER_SCHEMA_VERSION",
    "WEATHER_KEYS",
    "DSALearner",
    "DetectionDataset",
    "atomic_write",
    "records_from_arrays",
    "records_from_infos",
    "roc_auc",
    "survey",
]

#: feature columns, in order (``t`` is the step index since reset)
FEATURE_NAMES: tuple[str, ...] = ("x", "y", "z", "t", "rain", "fog", "wave_length", "wave_amplitude")
#: weather keys of the env infos, in feature order
WEATHER_KEYS: tuple[str, ...] = ("rain", "fog", "wave_length", "wave_amplitude")
#: columns that can never be negative
_NON_NEGATIVE = ("z", "t", "rain", "fog", "wave_length", "wave_amplitude")

DATASET_SCHEMA = "sb3_erppo.DetectionDataset"
DATASET_SCHEMA_VERSION = 1
LEARNER_SCHEMA = "sb3_erppo.DSALearner"
LEARNER_SCHEMA_VERSION = 1
#: default ambiguity threshold σ (binary entropy in bits): ambiguous ⇔ some confidence in [0.24, 0.76]; see survey
DEFAULT_SIGMA = 0.8


# ----------------------------------------------------------------------------------------------------------------
# small utilities
# ----------------------------------------------------------------------------------------------------------------
def atomic_write(path: str | os.PathLike, write: Callable[[io.BufferedWriter], None]) -> None:
    """Write a file atomically: ``write(f)`` into a temporary file in the same directory, flush, fsync, then
    ``os.replace`` it over ``path``. If anything fails, the temporary file is removed and ``path`` (if it existed)
    is left untouched, so a failed save never replaces a good file."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates 0600 files: give the result the mode a plain open() would (or the replaced file's)
        try:
            mode = os.stat(path).st_mode & 0o7777
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # make the rename itself durable (best effort: not every platform can open a directory)
    with contextlib.suppress(OSError):
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve, rank-based (Mann–Whitney U); tied scores get their average rank, so a constant
    predictor scores exactly 0.5. Returns NaN when only one class is present."""
    labels = np.asarray(labels).reshape(-1).astype(bool)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if labels.shape != scores.shape:
        raise ValueError(f"labels and scores must have the same length, got {labels.shape[0]} and {scores.shape[0]}")
    n_pos = int(labels.sum())
    n_neg = labels.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    sorted_scores = scores[order]
    # average rank (1-based) of each tie group
    boundaries = np.flatnonzero(np.diff(sorted_scores)) + 1
    starts = np.concatenate(([0], boundaries))
    ends = np.concatenate((boundaries, [scores.size]))
    avg_rank = (starts + ends + 1) / 2.0  # mean of ranks start+1 .. end
    ranks = np.empty(scores.size, dtype=np.float64)
    ranks[order] = np.repeat(avg_rank, ends - starts)
    u = ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def _json_safe(value: Any) -> Any:
    """Convert numpy scalars/arrays and tuples in metadata into JSON types."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise ValueError(f"metadata value {value!r} of type {type(value).__name__} is not JSON-serializable")


# ----------------------------------------------------------------------------------------------------------------
# records from env infos
# ----------------------------------------------------------------------------------------------------------------
def records_from_infos(
    infos: Sequence[Mapping[str, Any]],
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    skip_incomplete: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn per-UAV step infos (the keys fixed in the project's shared interface) into DSA records.

    :param infos: one info dict per UAV frame, with ``"pose"`` (3,), ``"step"``, ``"weather"`` (dict),
        ``"locational_probabilities"`` (n_objects,) and ``"detections"`` (k, 7) rows
        ``class_id, confidence, u, v, w, h, object_id``.
    :param sigma: ambiguity threshold σ for the labels
    :param entropy_kind: ``"binary"`` or ``"paper"`` (see :mod:`sb3_erppo.ambiguity`)
    :param skip_incomplete: drop infos that lack one of the keys instead of raising
    :return: ``(features (n, 8) float32, confidences (n, n_objects + k) float32, labels (n,) int8)``. The
        confidences are the true objects' locational probabilities followed by, per detection slot, the
        confidence of a detection not counted there (a false positive, object_id −1, or a class confusion of a
        true object, whose locational probability is 0); 0 elsewhere.
    """
    keys = ("pose", "step", "weather", "locational_probabilities", "detections")
    usable = []
    for i, info in enumerate(infos):
        missing = [k for k in keys if k not in info]
        if missing:
            if skip_incomplete:
                continue
            raise ValueError(f"info {i} lacks the key(s) {missing}; DSA records need {list(keys)}")
        usable.append(info)
    if not usable:
        return np.zeros((0, len(FEATURE_NAMES)), np.float32), np.zeros((0, 0), np.float32), np.zeros(0, np.int8)
    pose = np.asarray([info["pose"] for info in usable], dtype=np.float64).reshape(len(usable), 3)
    step = np.asarray([info["step"] for info in usable], dtype=np.float64)
    try:
        weather = np.asarray([[float(info["weather"][k]) for k in WEATHER_KEYS] for info in usable], dtype=np.float64)
    except KeyError as exc:
        raise ValueError(f"info 'weather' lacks the key {exc.args[0]!r}; expected {list(WEATHER_KEYS)}") from None
    locational = np.asarray([info["locational_probabilities"] for info in usable], dtype=np.float32)
    locational = locational.reshape(len(usable), -1)
    detections = np.asarray([info["detections"] for info in usable], dtype=np.float32)
    return records_from_arrays(pose, step, weather, locational, detections, sigma, entropy_kind)


def records_from_arrays(
    poses: np.ndarray,
    steps: np.ndarray,
    weather: np.ndarray,
    locational_probabilities: np.ndarray,
    detections: np.ndarray,
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorized core of :func:`records_from_infos` for n frames: ``poses`` (n, 3), ``steps`` (n,), ``weather``
    (n, 4) in :data:`WEATHER_KEYS` order (rain, fog, wave_length, wave_amplitude), ``locational_probabilities``
    (n, n_objects), ``detections`` (n, k, 7)."""
    n = len(poses)
    locational = np.asarray(locational_probabilities, dtype=np.float32).reshape(n, -1)
    detections = np.asarray(detections, dtype=np.float32)
    if detections.ndim != 3 or detections.shape[-1] != 7:
        raise ValueError(f"detections must be (n, k, 7) arrays, got shape {detections.shape}")
    # detections not already counted as a true object's locational probability: false positives (object_id −1)
    # and class confusions (a true object's row whose locational probability is 0 because the class is wrong)
    object_id = detections[..., 6].astype(np.int64)
    n_objects = locational.shape[1]
    if n_objects:
        counted = np.take_along_axis(locational, np.clip(object_id, 0, n_objects - 1), axis=1) > 0
        extra = (object_id < 0) | ~counted
    else:
        extra = np.ones(object_id.shape, dtype=bool)
    extra_conf = np.where(extra, detections[..., 1], 0.0).astype(np.float32)
    confidences = np.clip(np.concatenate([locational, extra_conf], axis=1), 0.0, 1.0)
    features = np.empty((n, len(FEATURE_NAMES)), dtype=np.float32)
    features[:, 0:3] = np.asarray(poses).reshape(n, 3)
    features[:, 3] = np.asarray(steps).reshape(n)
    features[:, 4:] = np.asarray(weather).reshape(n, 4)
    labels = ambiguity_mask(confidences, sigma, kind=entropy_kind)  # type: ignore[arg-type]
    return features, confidences, labels


# ----------------------------------------------------------------------------------------------------------------
# dataset
# ----------------------------------------------------------------------------------------------------------------
class DetectionDataset:
    """Survey records: features, per-frame confidences and ambiguity labels, plus metadata.

    :param features: (N, 8) float32, columns :data:`FEATURE_NAMES` (``t`` = step index since reset)
    :param confidences: (N, K) float32 in [0, 1]: true objects' locational probabilities then false-positive
        confidences (0 = not seen / empty slot). K may be 0 when only labels are known.
    :param labels: (N,) in {0, 1}: the ambiguity mask M of each record
    :param metadata: JSON-serializable dict: ``sigma``, ``entropy_kind``, ``detector``, ``preset``, ``area_size``,
        ``max_altitude``, ``time_unit``, and optionally ``feature_bounds`` ``{name: [low, high]}`` which is checked.
    :raises ValueError: naming the field on a wrong shape, NaN/inf or an out-of-range value
    """

    def __init__(
        self,
        features: np.ndarray,
        confidences: np.ndarray,
        labels: np.ndarray,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        self.features = np.ascontiguousarray(features, dtype=np.float32)
        self.confidences = np.ascontiguousarray(confidences, dtype=np.float32)
        labels_arr = np.asarray(labels)
        self.metadata: dict[str, Any] = _json_safe(dict(metadata or {}))
        self.metadata.setdefault("time_unit", "step")
        self._validate(labels_arr)
        self.labels = labels_arr.astype(np.int8)

    # -- validation ------------------------------------------------------------------------------------------
    def _validate(self, labels: np.ndarray) -> None:
        f, c = self.features, self.confidences
        n_feat = len(FEATURE_NAMES)
        if f.ndim != 2 or f.shape[1] != n_feat:
            raise ValueError(f"features must have shape (N, {n_feat}) with columns {FEATURE_NAMES}, got {f.shape}")
        n = f.shape[0]
        if c.ndim != 2 or c.shape[0] != n:
            raise ValueError(f"confidences must have shape (N={n}, K), got {c.shape}")
        if labels.ndim != 1 or labels.shape[0] != n:
            raise ValueError(f"labels must have shape (N={n},), got {labels.shape}")
        bad = ~np.isfinite(f)
        if bad.any():
            col = FEATURE_NAMES[int(np.flatnonzero(bad.any(axis=0))[0])]
            raise ValueError(f"features contain NaN or inf (first in column {col!r}, {int(bad.sum())} values)")
        if c.size:
            if np.isnan(c).any():
                raise ValueError(f"confidences contain NaN ({int(np.isnan(c).sum())} values)")
            if c.min() < 0.0 or c.max() > 1.0:
                raise ValueError(f"confidences must lie in [0, 1], got values in [{c.min():.6g}, {c.max():.6g}]")
        if labels.size:
            if labels.dtype.kind == "f" and np.isnan(labels).any():
                raise ValueError("labels contain NaN; labels must be 0 or 1")
            if not np.isin(labels, (0, 1)).all():
                raise ValueError(f"labels must be 0 or 1, got values {np.unique(labels)[:10].tolist()}")
        if n:
            for name in _NON_NEGATIVE:
                col = f[:, FEATURE_NAMES.index(name)]
                if col.min() < 0:
                    raise ValueError(f"feature {name!r} must be >= 0, got minimum {col.min():.6g}")
        bounds = self.metadata.get("feature_bounds") or {}
        if not isinstance(bounds, Mapping):
            raise ValueError(f"metadata 'feature_bounds' must be a dict {{name: [low, high]}}, got {bounds!r}")
        for name, lo_hi in bounds.items():
            if name not in FEATURE_NAMES:
                raise ValueError(f"metadata 'feature_bounds' names unknown feature {name!r}; features are {FEATURE_NAMES}")
            lo, hi = float(lo_hi[0]), float(lo_hi[1])
            if n:
                col = f[:, FEATURE_NAMES.index(name)]
                # float32 storage: allow a relative slack of a few ulps
                tol = 1e-5 * max(1.0, abs(lo), abs(hi))
                if col.min() < lo - tol or col.max() > hi + tol:
                    raise ValueError(
                        f"feature {name!r} out of range: values in [{col.min():.6g}, {col.max():.6g}], "
                        f"allowed [{lo:.6g}, {hi:.6g}] (metadata 'feature_bounds')"
                    )
        sigma = self.metadata.get("sigma")
        if sigma is not None and not (isinstance(sigma, (int, float)) and 0.0 <= float(sigma) <= 1.0):
            raise ValueError(f"metadata 'sigma' must be a number in [0, 1], got {sigma!r}")
        kind = self.metadata.get("entropy_kind")
        if kind is not None and kind not in ENTROPY_KINDS:
            raise ValueError(f"metadata 'entropy_kind' must be one of {ENTROPY_KINDS}, got {kind!r}")

    # -- container protocol ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.features.shape[0])

    def __repr__(self) -> str:
        rate = float(self.labels.mean()) if len(self) else float("nan")
        return f"DetectionDataset(n={len(self)}, n_confidences={self.confidences.shape[1]}, ambiguous_fraction={rate:.3f})"

    @property
    def n_features(self) -> int:
        return int(self.features.shape[1])

    def subset(self, index: np.ndarray) -> DetectionDataset:
        """Records at ``index`` (an integer or boolean array), same metadata."""
        return DetectionDataset(self.features[index], self.confidences[index], self.labels[index], self.metadata)

    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple[DetectionDataset, DetectionDataset]:
        """Random ``(train, val)`` split; ``val_fraction`` in [0, 1), the validation part gets ``round(N·f)``
        records (at least one when f > 0 and N ≥ 2)."""
        if not (isinstance(val_fraction, (int, float)) and 0.0 <= float(val_fraction) < 1.0):
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
        n = len(self)
        n_val = round(n * float(val_fraction))
        if val_fraction > 0 and n >= 2:
            n_val = min(max(n_val, 1), n - 1)
        perm = np.random.default_rng(seed).permutation(n)
        return self.subset(np.sort(perm[n_val:])), self.subset(np.sort(perm[:n_val]))

    @classmethod
    def concatenate(cls, datasets: Iterable[DetectionDataset]) -> DetectionDataset:
        """Stack datasets (confidences are zero-padded to the widest K); metadata of the first."""
        datasets = list(datasets)
        if not datasets:
            raise ValueError("concatenate needs at least one dataset")
        k = max(d.confidences.shape[1] for d in datasets)
        conf = [np.pad(d.confidences, ((0, 0), (0, k - d.confidences.shape[1]))) for d in datasets]
        return cls(
            np.concatenate([d.features for d in datasets]),
            np.concatenate(conf),
            np.concatenate([d.labels for d in datasets]),
            datasets[0].metadata,
        )

    # -- persistence -----------------------------------------------------------------------------------------
    def _header(self) -> dict[str, Any]:
        return {
            "schema": DATASET_SCHEMA,
            "version": DATASET_SCHEMA_VERSION,
            "feature_names": list(FEATURE_NAMES),
            "n_records": len(self),
            "metadata": self.metadata,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Save as one ``.npz`` (arrays ``features``, ``confidences``, ``labels`` and ``header``, the JSON header
        as UTF-8 bytes), written atomically (a failed save leaves any previous file intact). No pickle is used."""
        header = np.frombuffer(json.dumps(self._header()).encode("utf-8"), dtype=np.uint8)

        def write(f: io.BufferedWriter) -> None:
            np.savez(f, header=header, features=self.features, confidences=self.confidences, labels=self.labels)

        atomic_write(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> DetectionDataset:
        """Load and validate a file written by :meth:`save`.

        :raises ValueError: naming the file and the field on an unreadable file, a wrong schema or version,
            missing arrays, wrong shapes, NaN or out-of-range values
        """
        path = os.fspath(path)
        try:
            # the file is opened here so that it is closed even when np.load fails on a corrupt archive
            with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise ValueError(f"{path}: not a readable DetectionDataset file ({type(exc).__name__}: {exc})") from exc
        if not isinstance(arrays, dict) or "header" not in arrays:
            raise ValueError(f"{path}: missing field 'header' (not a DetectionDataset file)")
        try:
            header = json.loads(bytes(arrays["header"].astype(np.uint8)).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: field 'header' is not valid JSON ({exc})") from exc
        if not isinstance(header, dict) or header.get("schema") != DATASET_SCHEMA:
            got = header.get("schema") if isinstance(header, dict) else header
            raise ValueError(f"{path}: field 'schema' is {got!r}, expected {DATASET_SCHEMA!r}")
        version = header.get("version")
        if not isinstance(version, int) or not 1 <= version <= DATASET_SCHEMA_VERSION:
            raise ValueError(
                f"{path}: field 'version' is {version!r}; this sb3_erppo reads versions 1..{DATASET_SCHEMA_VERSION}"
            )
        if header.get("feature_names") != list(FEATURE_NAMES):
            raise ValueError(
                f"{path}: field 'feature_names' is {header.get('feature_names')!r}, expected {list(FEATURE_NAMES)}"
            )
        for name in ("features", "confidences", "labels"):
            if name not in arrays:
                raise ValueError(f"{path}: missing field {name!r}")
        for name, kinds in (("features", "fiu"), ("confidences", "fiu"), ("labels", "fiub")):
            if arrays[name].dtype.kind not in kinds:
                raise ValueError(f"{path}: field {name!r} has dtype {arrays[name].dtype}, expected numbers")
        n_records = header.get("n_records")
        if n_records is not None and arrays["features"].shape[:1] != (n_records,):
            raise ValueError(
                f"{path}: field 'features' has {arrays['features'].shape[:1]} rows but the header says n_records={n_records}"
            )
        metadata = header.get("metadata", {})
        if not isinstance(metadata, dict):
            raise ValueError(f"{path}: field 'metadata' must be a dict, got {type(metadata).__name__}")
        try:
            return cls(arrays["features"], arrays["confidences"], arrays["labels"], metadata)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc


# ----------------------------------------------------------------------------------------------------------------
# learner
# ----------------------------------------------------------------------------------------------------------------
_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


def _forward_inplace(
    layers: Sequence[tuple[str, torch.Tensor | None, torch.Tensor | None]], x: torch.Tensor
) -> torch.Tensor:
    """Run prepared layers ``(kind, weight_t, bias)`` on ``x`` with fused bias GEMMs and in-place activations
    (``x`` is scratch: overwritten). Weights are already in the compute dtype."""
    for kind, weight_t, bias in layers:
        if kind == "linear":
            x = torch.addmm(bias, x, weight_t)  # type: ignore[arg-type]
        elif kind == "relu":
            x = torch.relu_(x)
        elif kind == "sigmoid":
            x = torch.sigmoid_(x.float())
        elif kind == "tanh":
            x = torch.tanh_(x)
        elif kind == "elu":
            x = torch.nn.functional.elu(x, inplace=True)
        else:  # silu
            x = torch.nn.functional.silu(x, inplace=True)
    return x


def _prepare_layers(
    layers: nn.Sequential, dtype: torch.dtype
) -> list[tuple[str, torch.Tensor | None, torch.Tensor | None]]:
    kinds = {nn.ReLU: "relu", nn.Sigmoid: "sigmoid", nn.Tanh: "tanh", nn.ELU: "elu", nn.SiLU: "silu"}
    prepared: list[tuple[str, torch.Tensor | None, torch.Tensor | None]] = []
    for layer in layers:
        if isinstance(layer, nn.Linear):
            prepared.append(("linear", layer.weight.detach().t().to(dtype), layer.bias.detach().to(dtype)))
        else:
            prepared.append((kinds[type(layer)], None, None))
    return prepared


class DSALearner:
    """The DSA surrogate ``q_Θ(x, t, W)`` → M̂ ∈ [0, 1] (paper Eq. for ``\\hat M``): an MLP with a sigmoid output.

    Sizes are taken from the data at the first :meth:`fit` (``DSALearner()`` works with defaults); later fits
    continue from the current weights and keep the first fit's input normalization (so a retrained learner is a
    refinement of the same function, as the :class:`~sb3_erppo.callbacks.DSACallback` needs).

    :param hidden_sizes: widths of the hidden layers; ``()`` gives logistic regression (one linear layer +
        sigmoid, the baseline used in the quality benchmark). Default (128, 128): fits the survey to AUC > 0.9 and
        the full 200³ map still predicts in a few seconds on two CPU cores.
    :param activation: hidden activation, one of ``relu``, ``tanh``, ``elu``, ``silu``
    :param device: torch device for training and prediction
    :param seed: seed of the weight initialization
    """

    def __init__(
        self,
        hidden_sizes: Sequence[int] = (128, 128),
        activation: str = "relu",
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        hidden = tuple(int(h) for h in hidden_sizes)
        if any(h < 1 for h in hidden):
            raise ValueError(f"hidden_sizes must be positive integers, got {tuple(hidden_sizes)}")
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        self.hidden_sizes = hidden
        self.activation = activation
        self.device = torch.device(device)
        self.seed = int(seed)
        self.net: nn.Sequential | None = None
        self.n_features: int | None = None
        self.input_mean: np.ndarray | None = None
        self.input_std: np.ndarray | None = None
        self.metadata: dict[str, Any] = {}
        self.n_fits = 0
        self.history: dict[str, list[float]] = {}

    # -- model -----------------------------------------------------------------------------------------------
    @property
    def is_fitted(self) -> bool:
        return self.net is not None

    def _build(self, n_features: int) -> None:
        generator_state = torch.random.get_rng_state()
        torch.manual_seed(self.seed)
        layers: list[nn.Module] = []
        width = n_features
        for h in self.hidden_sizes:
            layers += [nn.Linear(width, h), _ACTIVATIONS[self.activation]()]
            width = h
        layers += [nn.Linear(width, 1), nn.Sigmoid()]
        self.net = nn.Sequential(*layers).to(self.device)
        torch.random.set_rng_state(generator_state)
        self.n_features = n_features

    def parameters_vector(self) -> np.ndarray:
        """All weights as one flat array (for tests and change detection)."""
        if self.net is None:
            return np.zeros(0, np.float32)
        return torch.cat([p.detach().reshape(-1).cpu() for p in self.net.parameters()]).numpy()

    def _check_features(self, features: np.ndarray) -> np.ndarray:
        if self.net is None:
            raise RuntimeError("DSALearner is not fitted yet: call fit(dataset) (or DSALearner.load(path)) first")
        features = np.asarray(features, dtype=np.float32)
        if features.ndim == 1:
            features = features[None, :]
        if features.ndim != 2 or features.shape[1] != self.n_features:
            raise ValueError(
                f"features must have shape (N, {self.n_features}) with columns {FEATURE_NAMES[: self.n_features]}, "
                f"got {features.shape}"
            )
        if not np.isfinite(features).all():
            raise ValueError("features contain NaN or inf")
        return features

    def _normalize(self, features: torch.Tensor) -> torch.Tensor:
        assert self.input_mean is not None and self.input_std is not None
        mean = torch.as_tensor(self.input_mean, device=features.device)
        std = torch.as_tensor(self.input_std, device=features.device)
        return (features - mean) / std

    # -- training --------------------------------------------------------------------------------------------
    def fit(
        self,
        dataset: DetectionDataset,
        epochs: int = 20,
        batch_size: int = 1024,
        weight_decay: float = 1e-5,
        val_fraction: float = 0.1,
        lr: float = 1e-3,
        seed: int = 0,
        progress: bool = False,
    ) -> dict[str, list[float]]:
        """Minimize the paper's loss ``mean((M − q_Θ)²) + (λ/2)‖Θ‖²`` with Adam (the penalty is part of the loss,
        not Adam's ``weight_decay``, so λ means exactly the paper's λ).

        :param dataset: the records (its ``labels`` are the targets)
        :param epochs: passes over the training part
        :param batch_size: minibatch size
        :param weight_decay: λ of the paper's (λ/2)‖Θ‖², on every parameter (biases included)
        :param val_fraction: held-out fraction for ``val_loss`` / ``val_auc`` (0 disables validation: NaN)
        :param lr: Adam learning rate
        :param seed: seed of the split and the minibatch order
        :param progress: show a tqdm bar over epochs
        :return: this fit's history: ``epoch``, ``train_loss`` (full objective), ``train_mse``, ``val_loss``
            (squared error, i.e. Brier score, on the held-out part), ``val_auc``, ``epoch_time_s``
        """
        if not isinstance(dataset, DetectionDataset):
            raise ValueError(f"dataset must be a DetectionDataset, got {type(dataset).__name__}")
        if int(epochs) < 1:
            raise ValueError(f"epochs must be >= 1, got {epochs!r}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        if not (math.isfinite(weight_decay) and weight_decay >= 0):
            raise ValueError(f"weight_decay (lambda) must be a finite number >= 0, got {weight_decay!r}")
        if not (math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
        if len(dataset) < 2:
            raise ValueError(f"dataset needs at least 2 records to fit, got {len(dataset)}")
        train, val = dataset.split(val_fraction, seed) if val_fraction > 0 else (dataset, dataset.subset(np.zeros(0, int)))
        if self.net is None:
            self._build(dataset.n_features)
            self.input_mean = train.features.astype(np.float64).mean(axis=0).astype(np.float32)
            std = train.features.astype(np.float64).std(axis=0)
            self.input_std = np.where(std > 1e-6, std, 1.0).astype(np.float32)  # constant column: leave unscaled
            self.metadata = dict(dataset.metadata)
        elif dataset.n_features != self.n_features:
            raise ValueError(f"dataset has {dataset.n_features} features, the learner was fitted on {self.n_features}")
        assert self.net is not None
        x_train = self._normalize(torch.as_tensor(train.features, device=self.device))
        y_train = torch.as_tensor(train.labels, dtype=torch.float32, device=self.device)
        optimizer = torch.optim.Adam(self.net.parameters(), lr=float(lr))
        generator = torch.Generator(device="cpu").manual_seed(int(seed))
        history_keys = ("epoch", "train_loss", "train_mse", "val_loss", "val_auc", "epoch_time_s")
        history: dict[str, list[float]] = {k: [] for k in history_keys}
        n = len(train)
        bs = min(int(batch_size), n)
        epoch_iter: Iterable[int] = range(int(epochs))
        if progress:
            from tqdm.auto import tqdm

            epoch_iter = tqdm(epoch_iter, desc="DSA fit", unit="epoch")
        params = list(self.net.parameters())
        for epoch in epoch_iter:
            start = time.perf_counter()
            self.net.train()
            perm = torch.randperm(n, generator=generator).to(self.device)
            total_loss = total_mse = 0.0
            for i in range(0, n, bs):
                idx = perm[i : i + bs]
                pred = self.net(x_train[idx]).squeeze(-1)
                mse = torch.mean((pred - y_train[idx]) ** 2)
                penalty = 0.5 * float(weight_decay) * sum(torch.sum(p * p) for p in params) if weight_decay else 0.0
                loss = mse + penalty
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                total_loss += float(loss.detach()) * idx.numel()
                total_mse += float(mse.detach()) * idx.numel()
            self.net.eval()
            if len(val):
                val_pred = self.predict(val.features)
                val_loss = float(np.mean((val_pred - val.labels) ** 2))
                val_auc = roc_auc(val.labels, val_pred)
            else:
                val_loss = val_auc = float("nan")
            history["epoch"].append(float(epoch + 1))
            history["train_loss"].append(total_loss / n)
            history["train_mse"].append(total_mse / n)
            history["val_loss"].append(val_loss)
            history["val_auc"].append(val_auc)
            history["epoch_time_s"].append(time.perf_counter() - start)
            if progress and hasattr(epoch_iter, "set_postfix"):
                epoch_iter.set_postfix(loss=f"{total_loss / n:.4f}", val_auc=f"{val_auc:.3f}")
        self.n_fits += 1
        for k, v in history.items():
            self.history.setdefault(k, []).extend(v)
        return history

    # -- prediction ------------------------------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, features: np.ndarray, chunk_size: int = 262_144) -> np.ndarray:
        """M̂ = q_Θ(features) in [0, 1], float32 of shape (N,). ``features`` (N, 8) or (8,) in
        :data:`FEATURE_NAMES` order; computed in chunks of ``chunk_size`` rows.

        :raises ValueError: on a wrong width or NaN; RuntimeError if not fitted
        """
        features = self._check_features(features)
        assert self.net is not None
        out = np.empty(features.shape[0], dtype=np.float32)
        self.net.eval()
        for i in range(0, features.shape[0], chunk_size):
            x = self._normalize(torch.as_tensor(features[i : i + chunk_size], device=self.device))
            out[i : i + chunk_size] = self.net(x).squeeze(-1).cpu().numpy()
        return out

    def map_axes(
        self, resolution: float = 2.5, bounds: Mapping[str, Sequence[float]] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell-centre coordinates ``(xs, ys, zs)`` of the map grid at ``resolution`` metres.

        :param bounds: ``{"x": (lo, hi), "y": ..., "z": ...}``; default ``(0, area_size)`` for x and y and
            ``(0, max_altitude)`` for z from the training data's metadata (500 m each if absent), so the default
            map is the paper's 200³ at 2.5 m (the cells below the UAVs' altitude floor are an extrapolation)
        :raises ValueError: when ``resolution`` does not divide an extent, or is not positive
        """
        if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
        area = float(self.metadata.get("area_size", 500.0))
        alt = float(self.metadata.get("max_altitude", 500.0))
        default_bounds: dict[str, Sequence[float]] = {"x": (0.0, area), "y": (0.0, area), "z": (0.0, alt)}
        if bounds is not None:
            unknown = set(bounds) - {"x", "y", "z"}
            if unknown:
                raise ValueError(f"bounds keys must be among 'x', 'y', 'z', got {sorted(unknown)}")
            default_bounds.update(bounds)
        axes = []
        for name in ("x", "y", "z"):
            lo, hi = (float(v) for v in default_bounds[name])
            extent = hi - lo
            if extent <= 0:
                raise ValueError(f"map extent along {name} must be positive, got bounds ({lo}, {hi})")
            cells = extent / resolution
            n_cells = round(cells)
            if n_cells < 1 or abs(cells - n_cells) > 1e-6 * max(1.0, cells):
                raise ValueError(
                    f"resolution {resolution} m does not divide the {name} extent {extent} m "
                    f"({cells:.6g} cells); pick a divisor, e.g. {extent / max(1, round(cells)):.6g}"
                )
            axes.append((lo + (np.arange(n_cells) + 0.5) * resolution).astype(np.float32))
        return axes[0], axes[1], axes[2]

    @torch.no_grad()
    def predict_map(
        self,
        resolution: float = 2.5,
        t: float = 0.0,
        weather: Mapping[str, float] | None = None,
        bounds: Mapping[str, Sequence[float]] | None = None,
        chunk_points: int = 131_072,
        precision: str = "float32",
        num_threads: int | None = 1,
    ) -> np.ndarray:
        """The dense ambiguity map M̂ over the area × altitude at time ``t`` under ``weather``, float32 array
        indexed ``[ix, iy, iz]`` at the cell centres of :meth:`map_axes` (paper: 200×200×200 at 2.5 m).

        Memory stays bounded: the first layer is affine in (x, y, z), so its pre-activation is a broadcast sum of
        per-axis terms; the grid is evaluated in chunks of about ``chunk_points`` points (whole (y, z) planes or
        parts of one), so peak extra memory is ~``chunk_points × max(hidden) × 4`` bytes.

        :param t: step index (same unit as the training data)
        :param weather: ``{"fog", "rain", "wave_length", "wave_amplitude"}`` in the env's units
        :param precision: ``"float32"`` (default, matches :meth:`predict` to ~1e-6) or ``"bfloat16"``: the hidden
            layers' GEMMs in bfloat16 (the first layer's pre-activation and the sigmoid stay float32). On CPUs with
            AMX/AVX512-BF16 that is several times faster; M̂ then differs from float32 by about 1e-2 at most.
        :param num_threads: torch threads for this call only (restored afterwards); None keeps torch's setting.
            Default 1: the map is many small GEMMs, and on a CPU shared with other jobs OpenMP workers that get
            descheduled made 2 threads 4× slower than 1 in ``benchmarks/dsa_throughput.py`` (20.6 s vs 4.9 s); on a
            quiet machine 2 threads were 2× faster (3.1 s vs 6.2 s)
        :raises ValueError: on a resolution that does not divide the area, missing/invalid weather or t
        """
        if self.net is None:
            raise RuntimeError("DSALearner is not fitted yet: call fit(dataset) (or DSALearner.load(path)) first")
        if weather is None:
            raise ValueError(f"weather must be a dict with keys {list(WEATHER_KEYS)}")
        missing = [k for k in WEATHER_KEYS if k not in weather]
        if missing:
            raise ValueError(f"weather lacks the key(s) {missing}; expected {list(WEATHER_KEYS)}")
        if not math.isfinite(float(t)) or float(t) < 0:
            raise ValueError(f"t (step index) must be a finite number >= 0, got {t!r}")
        xs, ys, zs = self.map_axes(resolution, bounds)
        if self.n_features != len(FEATURE_NAMES):
            raise ValueError(f"predict_map needs a learner over {FEATURE_NAMES}, this one has {self.n_features} features")
        assert self.input_mean is not None and self.input_std is not None
        first = self.net[0]
        assert isinstance(first, nn.Linear)
        if precision not in ("float32", "bfloat16"):
            raise ValueError(f"precision must be 'float32' or 'bfloat16', got {precision!r}")
        if num_threads is not None and int(num_threads) < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {num_threads!r}")
        dtype = torch.float32 if precision == "float32" else torch.bfloat16
        rest = _prepare_layers(self.net[1:], dtype)
        # fold the normalization into the first layer: pre = W·((f − μ)/s) + b = (W/s)·f + (b − (W/s)·μ)
        w = first.weight.detach().double().cpu() / torch.as_tensor(self.input_std, dtype=torch.float64)[None, :]
        b = first.bias.detach().double().cpu() - w @ torch.as_tensor(self.input_mean, dtype=torch.float64)
        const_feat = torch.tensor([float(t)] + [float(weather[k]) for k in WEATHER_KEYS], dtype=torch.float64)
        b = b + w[:, 3:] @ const_feat
        ax = (torch.as_tensor(xs, dtype=torch.float64)[:, None] * w[:, 0][None, :]).float().to(self.device)
        ay = (torch.as_tensor(ys, dtype=torch.float64)[:, None] * w[:, 1][None, :]).float().to(self.device)
        az = (torch.as_tensor(zs, dtype=torch.float64)[:, None] * w[:, 2][None, :] + b[None, :]).float().to(self.device)
        nx, ny, nz = len(xs), len(ys), len(zs)
        out = np.empty((nx, ny, nz), dtype=np.float32)
        rows_per_chunk = max(1, int(chunk_points) // nz)  # y rows of one x plane per chunk
        self.net.eval()
        threads_before = torch.get_num_threads()
        if num_threads is not None:
            torch.set_num_threads(int(num_threads))
        try:
            for ix in range(nx):
                base = az + ax[ix][None, :]  # (nz, h)
                for iy in range(0, ny, rows_per_chunk):
                    pre = ay[iy : iy + rows_per_chunk, None, :] + base[None, :, :]  # (rows, nz, h)
                    pre = pre.reshape(-1, pre.shape[-1])
                    if dtype != torch.float32:
                        pre = pre.to(dtype)
                    val = _forward_inplace(rest, pre).reshape(-1, nz)
                    out[ix, iy : iy + rows_per_chunk] = val.cpu().numpy()
        finally:
            if num_threads is not None:
                torch.set_num_threads(threads_before)
        return out

    # -- persistence -----------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Save the learner (config, weights, normalization, metadata, history) as one file, atomically."""
        payload: dict[str, Any] = {
            "schema": LEARNER_SCHEMA,
            "version": LEARNER_SCHEMA_VERSION,
            "hidden_sizes": list(self.hidden_sizes),
            "activation": self.activation,
            "seed": self.seed,
            "n_features": self.n_features,
            "feature_names": list(FEATURE_NAMES),
            "metadata": json.dumps(self.metadata),
            "n_fits": self.n_fits,
            "history": {k: [float(x) for x in v] for k, v in self.history.items()},
            "input_mean": None if self.input_mean is None else torch.as_tensor(self.input_mean),
            "input_std": None if self.input_std is None else torch.as_tensor(self.input_std),
            "state_dict": None if self.net is None else {k: v.detach().cpu() for k, v in self.net.state_dict().items()},
        }
        atomic_write(path, lambda f: torch.save(payload, f))

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> DSALearner:
        """Load a learner written by :meth:`save` (``weights_only`` unpickling: no code runs).

        :raises ValueError: naming the file and the problem on a corrupt file, wrong schema or version
        """
        path = os.fspath(path)
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise ValueError(f"{path}: not a readable DSALearner file ({type(exc).__name__}: {exc})") from exc
        if not isinstance(payload, dict) or payload.get("schema") != LEARNER_SCHEMA:
            got = payload.get("schema") if isinstance(payload, dict) else type(payload).__name__
            raise ValueError(f"{path}: field 'schema' is {got!r}, expected {LEARNER_SCHEMA!r}")
        version = payload.get("version")
        if not isinstance(version, int) or not 1 <= version <= LEARNER_SCHEMA_VERSION:
            raise ValueError(
                f"{path}: field 'version' is {version!r}; this sb3_erppo reads versions 1..{LEARNER_SCHEMA_VERSION}"
            )
        try:
            learner = cls(payload["hidden_sizes"], payload["activation"], device=device, seed=payload.get("seed", 0))
            learner.metadata = json.loads(payload["metadata"])
            learner.n_fits = int(payload["n_fits"])
            learner.history = {k: list(v) for k, v in payload["history"].items()}
            if payload["state_dict"] is not None:
                learner._build(int(payload["n_features"]))
                assert learner.net is not None
                learner.net.load_state_dict(payload["state_dict"])
                learner.input_mean = payload["input_mean"].numpy().astype(np.float32)
                learner.input_std = payload["input_std"].numpy().astype(np.float32)
                if learner.input_mean.shape != (learner.n_features,) or learner.input_std.shape != (learner.n_features,):
                    raise ValueError("field 'input_mean'/'input_std' has the wrong shape")
                if not (np.isfinite(learner.input_mean).all() and (learner.input_std > 0).all()):
                    raise ValueError("field 'input_mean'/'input_std' holds NaN or non-positive scales")
                for name, p in learner.net.state_dict().items():
                    if not torch.isfinite(p).all():
                        raise ValueError(f"weight {name!r} holds NaN or inf")
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
        except (KeyError, TypeError, RuntimeError, AttributeError) as exc:
            raise ValueError(f"{path}: malformed DSALearner file ({type(exc).__name__}: {exc})") from exc
        return learner

    def __repr__(self) -> str:
        state = f"fitted on {self.n_features} features" if self.is_fitted else "not fitted"
        return f"DSALearner(hidden_sizes={self.hidden_sizes}, activation={self.activation!r}, {state}, n_fits={self.n_fits})"


# ----------------------------------------------------------------------------------------------------------------
# survey
# ----------------------------------------------------------------------------------------------------------------
SURVEY_MODES = ("random", "grid")
SURVEY_SCENES = ("fixed", "random")


def _survey_config(preset: Any, detector: str, config: Mapping[str, Any]) -> Any:
    """The env config of a survey: the user's, plus the two changes that make a survey possible through the
    simulator's own action path: ``max_speed`` large enough that one continuous action reaches any pose (so
    every step visits a fresh, independent pose) and ``confirm_threshold = 1`` (no early termination when all
    objects are confirmed, so every step index 0 … max_steps is covered)."""
    try:
        import maritime_env
    except ImportError as exc:  # pragma: no cover - maritime_env ships with this package
        raise RuntimeError(f"survey needs the maritime_env simulator: {exc}") from exc
    overrides = dict(config)
    for key in ("action_type", "max_speed"):
        if key in overrides:
            raise ValueError(f"survey sets {key!r} itself (it teleports the camera with continuous actions); remove it")
    # one camera per simulated env unless asked otherwise: UAVs do not interact in the physics, and each episode
    # has one weather, so one UAV per env gives n_uavs times more weathers for the same number of records
    overrides.setdefault("n_uavs", 1)
    base = maritime_env.make_config(preset, detector=detector, **overrides)
    reach = float(max(base.area_size, base.max_altitude))
    return base.replace(action_type="continuous", max_speed=reach, confirm_threshold=overrides.get("confirm_threshold", 1.0))


def _grid_poses(cfg: Any, resolution: float) -> np.ndarray:
    """Cell centres (n, 3) of the survey grid: x, y over [0, area] and z over [0, max_altitude] at
    ``resolution``, keeping the altitude cells inside the UAVs' band [min_altitude, max_altitude]."""
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    axes = []
    for name, extent in (("x", cfg.area_size), ("y", cfg.area_size), ("z", cfg.max_altitude)):
        cells = extent / resolution
        n_cells = round(cells)
        if n_cells < 1 or abs(cells - n_cells) > 1e-6 * max(1.0, cells):
            raise ValueError(f"resolution {resolution} m does not divide the {name} extent {extent} m ({cells:.6g} cells)")
        axes.append((np.arange(n_cells) + 0.5) * resolution)
    axes[2] = axes[2][(axes[2] >= cfg.min_altitude) & (axes[2] <= cfg.max_altitude)]
    if len(axes[2]) == 0:
        raise ValueError(f"no altitude cell of {resolution} m lies in the band [{cfg.min_altitude}, {cfg.max_altitude}]")
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)


def _sample_poses(
    rng: np.random.Generator, cfg: Any, object_positions: np.ndarray, n_b: int, n_u: int, near_fraction: float
) -> np.ndarray:
    """(B, U, 3) random survey poses. Altitude: half uniform over the band, half log-uniform (more low poses,
    where persons are resolvable). Horizontal: a ``near_fraction`` share put inside the camera footprint of a
    random object (so the frame sees it), the rest uniform over the area (mostly empty sea: false positives)."""
    lo, hi = cfg.min_altitude, cfg.max_altitude
    uniform_z = rng.uniform(lo, hi, (n_b, n_u))
    log_z = np.exp(rng.uniform(np.log(lo), np.log(hi), (n_b, n_u)))
    z = np.where(rng.random((n_b, n_u)) < 0.5, uniform_z, log_z)
    xy = rng.uniform(0.0, cfg.area_size, (n_b, n_u, 2))
    near = rng.random((n_b, n_u)) < near_fraction
    n_o = object_positions.shape[1]
    if n_o and near.any():
        which = rng.integers(0, n_o, (n_b, n_u))
        target = np.take_along_axis(object_positions, which[..., None], axis=1)  # (B, U, 2)
        half_w = z * math.tan(math.radians(cfg.camera_fov_deg) / 2.0)
        half = np.stack([half_w, half_w * cfg.image_size[1] / cfg.image_size[0]], axis=-1)
        offset = rng.uniform(-1.0, 1.0, (n_b, n_u, 2)) * half
        xy = np.where(near[..., None], target + offset, xy)
    xy = np.clip(xy, 0.0, cfg.area_size)
    return np.concatenate([xy, z[..., None]], axis=-1)


def _check_survey_arguments(
    detector: str, mode: str, scene: str, entropy_kind: str, sigma: float, near_fraction: float, n_envs: int
) -> None:
    if detector not in ("analytic", "image"):
        raise ValueError(f"detector must be 'analytic' or 'image', got {detector!r}")
    if mode not in SURVEY_MODES:
        raise ValueError(f"mode must be one of {SURVEY_MODES}, got {mode!r}")
    if scene not in SURVEY_SCENES:
        raise ValueError(f"scene must be one of {SURVEY_SCENES}, got {scene!r}")
    if entropy_kind not in ENTROPY_KINDS:
        raise ValueError(f"entropy_kind must be one of {ENTROPY_KINDS}, got {entropy_kind!r}")
    if not (isinstance(sigma, (int, float)) and 0.0 <= sigma <= 1.0):
        raise ValueError(f"sigma must be a number in [0, 1], got {sigma!r}")
    if not 0.0 <= near_fraction <= 1.0:
        raise ValueError(f"near_fraction must be in [0, 1], got {near_fraction!r}")
    if int(n_envs) < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")


def _survey_metadata(
    cfg: Any,
    *,
    sigma: float,
    entropy_kind: str,
    missed_in_view: bool,
    detector: str,
    preset: Any,
    config: Mapping[str, Any],
    seed: int,
    mode: str,
    resolution: float | None,
    scene: str,
    scene_positions: np.ndarray | None,
    near_fraction: float,
    weather: Mapping[str, float] | None,
) -> dict[str, Any]:
    low = {
        "fog": cfg.fog_range[0],
        "rain": cfg.rain_range[0],
        "wave_length": cfg.wave_length_range[0],
        "wave_amplitude": cfg.wave_amplitude_range[0],
    }
    high = {
        "fog": cfg.fog_range[1],
        "rain": cfg.rain_range[1],
        "wave_length": cfg.wave_length_range[1],
        "wave_amplitude": cfg.wave_amplitude_range[1],
    }
    metadata = {
        "sigma": float(sigma),
        "entropy_kind": entropy_kind,
        "missed_in_view": bool(missed_in_view),
        "detector": detector,
        "preset": preset if isinstance(preset, str) else "custom",
        "config_overrides": {k: v for k, v in config.items()},
        "seed": int(seed),
        "mode": mode,
        "resolution": resolution,
        "scene": scene,
        "object_positions": None if scene_positions is None else scene_positions.tolist(),
        "object_classes": [0] * cfg.n_persons + [1] * cfg.n_ships,
        "near_fraction": float(near_fraction),
        "weather": None if weather is None else {k: float(v) for k, v in weather.items()},
        "area_size": float(cfg.area_size),
        "min_altitude": float(cfg.min_altitude),
        "max_altitude": float(cfg.max_altitude),
        "max_steps": int(cfg.max_steps),
        "time_unit": "step",
        "confidence_columns": f"{cfg.n_objects} objects (persons then ships) + {cfg.max_detections} detection slots",
        "feature_bounds": {
            "x": [0.0, float(cfg.area_size)],
            "y": [0.0, float(cfg.area_size)],
            "z": [float(cfg.min_altitude), float(cfg.max_altitude)],
            "t": [0.0, float(cfg.max_steps)],
            **{k: [float(low[k]), float(high[k])] for k in WEATHER_KEYS},
        },
    }
    return metadata


def survey(
    n_samples: int | None = 10_000,
    preset: Any = "paper",
    detector: str = "analytic",
    seed: int = 0,
    progress: bool = False,
    mode: str = "random",
    resolution: float = 2.5,
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    missed_in_view: bool = False,
    scene: str = "fixed",
    object_positions: np.ndarray | None = None,
    near_fraction: float = 0.5,
    n_envs: int = 256,
    poses: np.ndarray | None = None,
    weather: Mapping[str, float] | None = None,
    **config: Any,
) -> DetectionDataset:
    """Survey the simulator: camera frames over poses × time × weather, labelled with the ambiguity mask
    (paper Sec. "DSA Learner": "a systematic survey of the search area … at given positions, time and weather").

    It drives :class:`maritime_env.SimulationCore` (the one physics core behind the ParallelEnv and the batched
    VecEnv) with ``n_envs`` environments at once, through its ordinary reset options and continuous actions: the
    config gets ``max_speed`` = the area size (one action reaches any pose: every step a fresh pose) and
    ``confirm_threshold`` = 1 (no early termination). Each episode draws its weather from the config's ranges
    (the env's own draw); every step 0 … ``max_steps`` of the episode is recorded, so ``t`` (the step index)
    covers the episode and the objects drift as in training. One record per (env, UAV, step); by default each
    env flies one UAV (``n_uavs=1``), so every 201 records (one episode) get a fresh weather.

    :param n_samples: number of records (default 10 000). In ``mode="grid"`` None means one record per grid cell.
    :param preset: a ``maritime_env.PRESETS`` name or a ``MaritimeSearchConfig``
    :param detector: ``"analytic"`` (vectorized) or ``"image"`` (render + OpenCV detector per frame; slow)
    :param seed: seed of everything (episodes, poses, the scene): the same seed gives the same dataset
    :param progress: tqdm progress bar over env steps
    :param mode: ``"random"``: poses sampled (see ``near_fraction``); ``"grid"``: the cell centres of a
        systematic grid at ``resolution`` metres (the paper's 2.5 m), visited in a seeded random order so time and
        weather vary across cells; the altitude cells inside the UAV band are kept
    :param resolution: grid spacing [m] for ``mode="grid"`` (must divide the area and the altitude)
    :param sigma: ambiguity threshold σ of the labels. Default 0.8 bits of binary entropy ⇔ ambiguous when some
        confidence lies in [0.24, 0.76]: with σ = 0.5 (⇔ [0.11, 0.89]) a person, whose confidence saturates at the
        simulator's ``max_confidence`` 0.92, would count as ambiguous even seen from 10 m in clear air, so no
        viewpoint could ever resolve it and the map would only say "something is in view"
    :param entropy_kind: ``"binary"`` or ``"paper"`` (see :mod:`sb3_erppo.ambiguity`)
    :param missed_in_view: the paper's mask gives a target the detector did not report p = 0, entropy 0: "certain".
        With True, a true object inside the camera footprint that was not reported with its class also makes the
        frame ambiguous (a detection failure; the survey knows the ground truth, the step infos of training do
        not, so a :class:`~sb3_erppo.callbacks.DSACallback` cannot reproduce these labels). Default False (literal)
    :param scene: ``"fixed"`` (default, the paper's survey of one scenario): every episode starts from the same
        object positions (``object_positions``, else drawn once from ``seed`` by the env's own rule), so M is a
        function of (x, t, W) that a map can hold; ``"random"``: each episode draws new objects, and M̂ can only
        learn what altitude, time and weather imply on average
    :param object_positions: (n_objects, 2) initial positions of the fixed scene (persons first, then ships)
    :param near_fraction: share of random poses placed so that a (random) object is in the camera footprint
    :param n_envs: batch size of the simulation core
    :param poses: optional explicit (n, 3) poses (overrides ``mode``); ``n_samples`` defaults to ``len(poses)``
        and the poses are visited in order (used to label the same poses with two detectors)
    :param weather: fix (some of) ``fog``, ``rain``, ``wave_length``, ``wave_amplitude`` for every episode
        (reset option ``"weather"``); the others are still drawn from the config's ranges
    :param config: ``MaritimeSearchConfig`` overrides (e.g. ``n_uavs``, ``fog_range``)
    :return: the :class:`DetectionDataset` with metadata (sigma, detector, preset, seed, mode, scene, the
        scene's object positions, area, altitude band, feature bounds)
    """
    import maritime_env

    _check_survey_arguments(detector, mode, scene, entropy_kind, sigma, near_fraction, n_envs)
    cfg = _survey_config(preset, detector, config)
    n_u = cfg.n_uavs
    visit: np.ndarray | None = None
    if poses is not None:
        visit = np.asarray(poses, dtype=np.float64)
        if visit.ndim != 2 or visit.shape[1] != 3 or not np.isfinite(visit).all():
            raise ValueError(f"poses must be a finite (n, 3) array of metres, got shape {visit.shape}")
        n_samples = len(visit) if n_samples is None else n_samples
    elif mode == "grid":
        grid = _grid_poses(cfg, resolution)
        visit = grid[np.random.default_rng([seed, 1]).permutation(len(grid))]
        n_samples = len(grid) if n_samples is None else n_samples
    if n_samples is None or int(n_samples) < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    n_samples = int(n_samples)
    if visit is not None:
        visit = np.resize(visit, (n_samples, 3))  # cycle through the poses if more samples than poses
        visit[:, :2] = np.clip(visit[:, :2], 0.0, cfg.area_size)
        visit[:, 2] = np.clip(visit[:, 2], cfg.min_altitude, cfg.max_altitude)

    rng = np.random.default_rng([seed, 0])
    scene_positions: np.ndarray | None = None
    if scene == "fixed":
        if object_positions is not None:
            scene_positions = np.asarray(object_positions, dtype=np.float64)
            maritime_env.core.validate_reset_options({"object_positions": scene_positions}, cfg)
        else:
            probe = maritime_env.SimulationCore(cfg.replace(detector="analytic"), 1)
            probe.reset([0], [int(np.random.default_rng([seed, 2]).integers(2**31))])
            scene_positions = probe.object_positions[0].copy()
    elif object_positions is not None:
        raise ValueError("object_positions is only used with scene='fixed'")
    base_options: dict[str, Any] = {}
    if scene_positions is not None:
        base_options["object_positions"] = scene_positions
    if weather is not None:
        base_options["weather"] = dict(weather)
        maritime_env.core.validate_reset_options({"weather": base_options["weather"]}, cfg)

    steps_per_episode = cfg.max_steps + 1  # the reset frame (t = 0) and steps 1 … max_steps
    per_round = n_u * steps_per_episode
    n_b = int(min(n_envs, max(1, math.ceil(n_samples / per_round))))
    core = maritime_env.SimulationCore(cfg, n_b)
    reach = cfg.max_speed
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    collected = 0
    cursor = 0  # into ``visit``
    episode_seeds = np.random.default_rng([seed, 3])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_samples, desc=f"DSA survey ({detector})", unit="rec")

    def next_poses() -> np.ndarray:
        nonlocal cursor
        if visit is None:
            return _sample_poses(rng, cfg, core.object_positions, n_b, n_u, near_fraction)
        take = np.arange(cursor, cursor + n_b * n_u) % len(visit)
        cursor += n_b * n_u
        return visit[take].reshape(n_b, n_u, 3)

    def record() -> None:
        nonlocal collected
        weather_rows = core.weather[:, [1, 0, 2, 3]]  # core order fog, rain, … → feature order rain, fog, …
        f, c, lab = records_from_arrays(
            core.uav_positions.reshape(-1, 3),
            np.repeat(core.steps, n_u),
            np.repeat(weather_rows, n_u, axis=0),
            core.locational_probabilities.reshape(n_b * n_u, -1),
            core.detections.reshape(n_b * n_u, *core.detections.shape[2:]),
            sigma,
            entropy_kind,
        )
        if missed_in_view and core.n_objects:
            width, height = cfg.image_size
            pos = core.uav_positions
            gsd = (2.0 * pos[..., 2] * math.tan(math.radians(cfg.camera_fov_deg) / 2.0) / width)[..., None]
            u_px = width / 2.0 + (core.object_positions[:, None, :, 0] - pos[..., 0:1]) / gsd
            v_px = height / 2.0 + (core.object_positions[:, None, :, 1] - pos[..., 1:2]) / gsd
            in_view = (u_px >= 0) & (u_px < width) & (v_px >= 0) & (v_px < height)  # (B, U, O)
            missed = (in_view & (core.locational_probabilities <= 0)).any(axis=-1).reshape(-1)
            lab = np.maximum(lab, missed.astype(np.int8))
        keep = min(len(f), n_samples - collected)
        chunks.append((f[:keep], c[:keep], lab[:keep]))
        collected += keep
        if bar is not None:
            bar.update(keep)

    try:
        while collected < n_samples:
            first = next_poses()
            options = [{"uav_positions": first[b], **base_options} for b in range(n_b)]
            seeds = [int(s) for s in episode_seeds.integers(0, 2**31, n_b)]
            core.reset(None, seeds, options)
            record()
            for _ in range(cfg.max_steps):
                if collected >= n_samples:
                    break
                target = next_poses()
                core.step((target - core.uav_positions) / reach)
                record()
                if np.any(core.terminated | core.truncated) and core.steps.max() < cfg.max_steps:
                    break  # an env ended early (e.g. confirm_threshold given by the user): start new episodes
    finally:
        if bar is not None:
            bar.close()

    features = np.concatenate([ch[0] for ch in chunks])
    confidences = np.concatenate([ch[1] for ch in chunks])
    labels = np.concatenate([ch[2] for ch in chunks])
    metadata = _survey_metadata(
        cfg,
        sigma=sigma,
        entropy_kind=entropy_kind,
        missed_in_view=missed_in_view,
        detector=detector,
        preset=preset,
        config=config,
        seed=seed,
        mode="poses" if poses is not None else mode,
        resolution=float(resolution) if mode == "grid" and poses is None else None,
        scene=scene,
        scene_positions=scene_positions,
        near_fraction=near_fraction,
        weather=weather,
    )
    return DetectionDataset(features, confidences, labels, metadata)
