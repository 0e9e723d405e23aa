"""Survey records of the DSA learner: :class:`DetectionDataset` and the conversion of env infos into records.

Each record is one camera frame seen from one UAV pose: its features ``(x, y, z, t, rain, fog, wave_length,
wave_amplitude)`` (:data:`FEATURE_NAMES`), the frame's confidences (the locational probability of every true object
followed by the confidences of the frame's false positive detections; 0 = not seen / empty slot) and the ambiguity
label ``M`` (paper Eq. (amb), computed with :func:`sb3_erppo.common.ambiguity.ambiguity_mask`). ``t`` is the **step
index** (steps since the episode's reset, the ``"step"`` key of the env infos), *not* seconds and not normalized:
the learner normalizes its inputs anyway, and the step is what the env reports at training time. Weather is in the
env config's units (fog 0–0.3 slider, rain 0–1 slider, wave length / amplitude in cm).

Also :func:`roc_auc` (rank-based, ties get the average rank), used for validation without scikit-learn.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from sb3_erppo.common.ambiguity import ENTROPY_KINDS, ambiguity_mask

from sb3_erppo.common.files import atomic_write, json_safe
from sb3_erppo.dsa.features import (
    CORE_TO_FEATURE_WEATHER,
    FEATURE_NAMES,
    LEGACY_FEATURE_NAMES,
    NON_NEGATIVE,
    WEATHER_KEYS,
    check_feature_names,
    compute_features,
    feature_names_of,
)

__all__ = [
    "DATASET_SCHEMA",
    "DATASET_SCHEMA_VERSION",
    "DEFAULT_SIGMA",
    "FEATURE_NAMES",
    "LABELS",
    "LEARNER_SCHEMA",
    "LEARNER_SCHEMA_VERSION",
    "LEGACY_FEATURE_NAMES",
    "WEATHER_KEYS",
    "DetectionDataset",
    "records_from_arrays",
    "records_from_frames",
    "records_from_infos",
    "roc_auc",
]

#: how a record is labelled (see :func:`records_from_arrays`)
LABELS: tuple[str, ...] = ("unconfirmed", "entropy", "detections")

DATASET_SCHEMA = "sb3_erppo.DetectionDataset"
DATASET_SCHEMA_VERSION = 1
LEARNER_SCHEMA = "sb3_erppo.DSALearner"
LEARNER_SCHEMA_VERSION = 1
#: default ambiguity threshold σ (binary entropy in bits): ambiguous ⇔ some confidence in [0.24, 0.76]; see survey
DEFAULT_SIGMA = 0.8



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



# ----------------------------------------------------------------------------------------------------------------
# records from env infos
# ----------------------------------------------------------------------------------------------------------------
def records_from_infos(
    infos: Sequence[Mapping[str, Any]],
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    skip_incomplete: bool = False,
    *,
    label: str = "entropy",
    confirm_threshold: float = 0.7,
    context: Mapping[str, float] | None = None,
    names: Sequence[str] = LEGACY_FEATURE_NAMES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn per-UAV step infos (the keys fixed in the project's shared interface) into DSA records.

    :param infos: one info dict per UAV frame, with ``"pose"`` (3,), ``"step"``, ``"weather"`` (dict),
        ``"detections"`` (k, 7) rows ``class_id, confidence, u, v, w, h, object_id``, ``"sun_elevation"`` (degrees,
        when ``names`` holds it), ``"datum"`` (2,) metres (when ``names`` holds ``"datum_distance"``) and, for
        ``label="entropy"`` only, the ground truth ``"locational_probabilities"``.
    :param sigma: ambiguity threshold σ for ``label="entropy"``
    :param entropy_kind: ``"binary"`` or ``"paper"`` (see :mod:`sb3_erppo.common.ambiguity`)
    :param skip_incomplete: drop infos that lack one of the keys instead of raising
    :param label: ``"detections"``: what a UAV knows in flight (its own detections), the label of online
        retraining; ``"entropy"``: the paper's literal mask over the true objects' locational probabilities (ground
        truth). ``"unconfirmed"`` needs to know which objects are in view and is the survey's (:func:`survey`).
    :param confirm_threshold: the confidence that confirms a detection (the env config's ``confirm_threshold``)
    :param context: :func:`~sb3_erppo.dsa.features.camera_context` of the env, for the derived feature columns
    :param names: the feature columns
    :return: ``(features, confidences, labels)`` of the frames the label is defined on (see
        :func:`records_from_arrays`)
    """
    if label not in ("entropy", "detections"):
        raise ValueError(f"label={label!r}: records from step infos are labelled 'detections' (in flight) or 'entropy' "
                         "(the paper's, from ground truth); 'unconfirmed' needs the survey's view of the true objects")
    names = check_feature_names(names)
    keys = ["pose", "step", "weather", "detections"]
    if label == "entropy":
        keys.append("locational_probabilities")
    if "sun_elevation" in names:
        keys.append("sun_elevation")
    if "datum_distance" in names:
        keys.append("datum")
    usable = []
    for i, info in enumerate(infos):
        missing = [k for k in keys if k not in info]
        if missing:
            if skip_incomplete:
                continue
            raise ValueError(f"info {i} lacks the key(s) {missing}; DSA records need {keys}")
        usable.append(info)
    if not usable:
        return np.zeros((0, len(names)), np.float32), np.zeros((0, 0), np.float32), np.zeros(0, np.int8)
    pose = np.asarray([info["pose"] for info in usable], dtype=np.float64).reshape(len(usable), 3)
    step = np.asarray([info["step"] for info in usable], dtype=np.float64)
    try:
        weather = np.asarray([[float(info["weather"][k]) for k in WEATHER_KEYS] for info in usable], dtype=np.float64)
    except KeyError as exc:
        raise ValueError(f"info 'weather' lacks the key {exc.args[0]!r}; expected {list(WEATHER_KEYS)}") from None
    detections = np.asarray([info["detections"] for info in usable], dtype=np.float32)
    locational = None
    if label == "entropy":
        locational = np.asarray([info["locational_probabilities"] for info in usable], dtype=np.float32)
        locational = locational.reshape(len(usable), -1)
    sun = np.asarray([info["sun_elevation"] for info in usable], dtype=np.float64) if "sun_elevation" in names else None
    datum = (np.asarray([info["datum"] for info in usable], dtype=np.float64).reshape(len(usable), 2)
             if "datum_distance" in names else None)
    return records_from_arrays(pose, step, weather, locational, detections, sigma, entropy_kind, label=label,
                               confirm_threshold=confirm_threshold, sun_elevation=sun, context=context, names=names,
                               datum=datum)


def records_from_frames(
    frames: Any,
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    *,
    label: str = "detections",
    confirm_threshold: float = 0.7,
    context: Mapping[str, float] | None = None,
    names: Sequence[str] = LEGACY_FEATURE_NAMES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`records_from_infos` for the batched VecEnv's :class:`~maritime_env.core.FrameArrays` (its
    ``step_frames``): the same records, without a dict per frame. ``label="entropy"`` reads the frames' ground
    truth ``locational_probabilities``; the in-flight ``"detections"`` label reads only the detections."""
    if label not in ("entropy", "detections"):
        raise ValueError(f"label={label!r}: records from step frames are labelled 'detections' (in flight) or 'entropy' "
                         "(the paper's, from ground truth); 'unconfirmed' needs the survey's view of the true objects")
    weather = np.asarray(frames.weather, dtype=np.float64)[:, CORE_TO_FEATURE_WEATHER]
    return records_from_arrays(
        frames.pose, frames.step, weather, frames.locational_probabilities if label == "entropy" else None,
        frames.detections, sigma, entropy_kind, label=label, confirm_threshold=confirm_threshold,
        sun_elevation=frames.sun_elevation, context=context, names=names, datum=frames.datum)


def records_from_arrays(
    poses: np.ndarray,
    steps: np.ndarray,
    weather: np.ndarray,
    locational_probabilities: np.ndarray | None,
    detections: np.ndarray,
    sigma: float = DEFAULT_SIGMA,
    entropy_kind: str = "binary",
    *,
    label: str = "entropy",
    in_view: np.ndarray | None = None,
    confirm_threshold: float = 0.7,
    sun_elevation: np.ndarray | None = None,
    context: Mapping[str, float] | None = None,
    names: Sequence[str] = LEGACY_FEATURE_NAMES,
    datum: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorized core of :func:`records_from_infos` for n frames: ``poses`` (n, 3), ``steps`` (n,), ``weather``
    (n, 4) in :data:`WEATHER_KEYS` order (rain, fog, wave_length, wave_amplitude), ``locational_probabilities``
    (n, n_objects; the ground truth, None for ``label="detections"``), ``detections`` (n, k, 7), ``datum`` (n, 2)
    the search datum (for the ``datum_distance`` column).

    The labels (paper Eq. (amb) and the choices it leaves):

    - ``"unconfirmed"`` (the survey's default): a frame with at least one true object in view (``in_view``, (n,
      n_objects), from the ground truth) is ambiguous when one of them went *unconfirmed*: no detection of it with
      its class and a confidence ≥ ``confirm_threshold`` (its locational probability is below the threshold: missed,
      confused, or seen at low confidence). Frames with no object in view are dropped: M̂ is then the probability
      that a look from this pose, now, in this weather fails to confirm what is there.
    - ``"entropy"`` (the paper's literal mask): max binary entropy over the true objects' locational probabilities
      and the unexplained detections ≥ σ. Not the default: a missed object has p = 0 and entropy 0, so in a storm,
      where everything is missed, the map reads "clear".
    - ``"detections"`` (online, what a UAV knows in flight): a frame with at least one detection is ambiguous when
      one of its detections has a confidence below ``confirm_threshold`` (seen, not confirmed); frames without a
      detection (nothing there, or missed) are dropped. It agrees with ``"unconfirmed"`` where the target was seen at
      all, and cannot see misses (``benchmarks/dsa_quality.py`` measures how often the two agree).

    :return: ``(features (m, len(names)) float32, confidences (m, K) float32, labels (m,) int8)`` for the m frames
        the label is defined on. The confidences are, for the ground-truth labels, the true objects' locational
        probabilities followed by, per detection slot, the confidence of a detection not counted there (a false
        positive or a class confusion); for ``"detections"``, the detection slots' confidences.
    """
    if label not in LABELS:
        raise ValueError(f"label={label!r}: allowed {list(LABELS)}")
    if not (np.isfinite(confirm_threshold) and 0.0 < confirm_threshold <= 1.0):
        raise ValueError(f"confirm_threshold={confirm_threshold!r}: allowed (0, 1]")
    names = check_feature_names(names)
    n = len(poses)
    detections = np.asarray(detections, dtype=np.float32)
    if detections.ndim != 3 or detections.shape[-1] != 7:
        raise ValueError(f"detections must be (n, k, 7) arrays, got shape {detections.shape}")
    derived = [name for name in names if name in ("log_pixels_on_person", "optical_depth")]
    if derived and context is None:
        raise ValueError(f"the feature(s) {derived} need the camera context (sb3_erppo.dsa.features.camera_context)")
    features = compute_features(poses, steps, weather, context or {}, sun_elevation, names, datum=datum)
    if label == "detections":
        confidences = np.clip(detections[..., 1], 0.0, 1.0)
        seen = confidences > 0
        keep = seen.any(axis=1)
        labels = (seen & (confidences < confirm_threshold)).any(axis=1).astype(np.int8)
        return features[keep], confidences[keep], labels[keep]
    if locational_probabilities is None:
        raise ValueError(f"label={label!r} needs the true objects' locational probabilities")
    locational = np.asarray(locational_probabilities, dtype=np.float32).reshape(n, -1)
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
    if label == "entropy":
        labels = ambiguity_mask(confidences, sigma, kind=entropy_kind)  # type: ignore[arg-type]
        return features, confidences, labels
    if in_view is None:
        raise ValueError("label='unconfirmed' needs in_view (n, n_objects): which true objects each frame saw")
    in_view = np.asarray(in_view, dtype=bool).reshape(n, n_objects)
    keep = in_view.any(axis=1)
    labels = (in_view & (locational < confirm_threshold)).any(axis=1).astype(np.int8)
    return features[keep], confidences[keep], labels[keep]


# ----------------------------------------------------------------------------------------------------------------
# dataset
# ----------------------------------------------------------------------------------------------------------------
class DetectionDataset:
    """Survey records: features, per-frame confidences and ambiguity labels, plus metadata.

    :param features: (N, F) float32, the columns ``metadata["feature_names"]`` (default :data:`FEATURE_NAMES` when F
        matches it; a file of sb3-erppo 0.1 has the 8 columns of :data:`LEGACY_FEATURE_NAMES`)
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
        self.metadata: dict[str, Any] = json_safe(dict(metadata or {}))
        self.metadata.setdefault("time_unit", "step")
        self._validate(labels_arr)
        self.labels = labels_arr.astype(np.int8)

    # -- validation ------------------------------------------------------------------------------------------
    def _validate(self, labels: np.ndarray) -> None:
        f, c = self.features, self.confidences
        if f.ndim != 2:
            raise ValueError(f"features must have shape (N, F), got {f.shape}")
        if "feature_names" not in self.metadata and f.shape[1] == len(FEATURE_NAMES):
            self.metadata["feature_names"] = list(FEATURE_NAMES)
        names = feature_names_of(self.metadata, f.shape[1])
        self.metadata["feature_names"] = list(names)
        self.feature_names: tuple[str, ...] = names
        n = f.shape[0]
        if c.ndim != 2 or c.shape[0] != n:
            raise ValueError(f"confidences must have shape (N={n}, K), got {c.shape}")
        if labels.ndim != 1 or labels.shape[0] != n:
            raise ValueError(f"labels must have shape (N={n},), got {labels.shape}")
        bad = ~np.isfinite(f)
        if bad.any():
            col = names[int(np.flatnonzero(bad.any(axis=0))[0])]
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
            for name in (n for n in NON_NEGATIVE if n in names):
                col = f[:, names.index(name)]
                if col.min() < 0:
                    raise ValueError(f"feature {name!r} must be >= 0, got minimum {col.min():.6g}")
        bounds = self.metadata.get("feature_bounds") or {}
        if not isinstance(bounds, Mapping):
            raise ValueError(f"metadata 'feature_bounds' must be a dict {{name: [low, high]}}, got {bounds!r}")
        for name, lo_hi in bounds.items():
            if name not in names:
                raise ValueError(f"metadata 'feature_bounds' names unknown feature {name!r}; features are {list(names)}")
            lo, hi = float(lo_hi[0]), float(lo_hi[1])
            if n:
                col = f[:, names.index(name)]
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
            "feature_names": list(self.feature_names),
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
        try:
            names = check_feature_names(header.get("feature_names") or ())
        except ValueError as exc:
            raise ValueError(f"{path}: field 'feature_names': {exc}") from exc
        if not names:
            raise ValueError(f"{path}: field 'feature_names' is missing or empty")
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
        metadata = {**metadata, "feature_names": list(names)}
        try:
            return cls(arrays["features"], arrays["confidences"], arrays["labels"], metadata)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc


