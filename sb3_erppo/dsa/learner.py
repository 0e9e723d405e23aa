"""The DSA learner ``q_Θ(x, t, W)`` (paper Sec. "DSA Learner", the equation for ``\\hat M``).

An MLP with a sigmoid output, trained with the paper's loss: squared error + (λ/2)‖Θ‖², the penalty written
explicitly (all parameters, biases included, as ``|Θ|²`` in the paper) and the squared error averaged over the
minibatch (the paper writes the L2 norm ‖M − q‖₂; its square averaged over records is the Brier score, whose
minimizer is the calibrated probability P(M = 1 | x, t, W)).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_erppo.common.files import atomic_write
from sb3_erppo.dsa.features import compute_features, feature_names_of
from sb3_erppo.dsa.dataset import (
    LEARNER_SCHEMA,
    LEARNER_SCHEMA_VERSION,
    WEATHER_KEYS,
    DetectionDataset,
    roc_auc,
)

# ----------------------------------------------------------------------------------------------------------------
# learner
# ----------------------------------------------------------------------------------------------------------------
__all__ = [
    "DSALearner",
]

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
    refinement of the same function, as the :class:`~sb3_erppo.dsa.DSACallback` needs).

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

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The columns the learner was fitted on (:mod:`sb3_erppo.dsa.features`); every consumer computes these."""
        if self.n_features is None:
            raise RuntimeError("DSALearner is not fitted yet: its feature columns are those of its first dataset")
        return feature_names_of(self.metadata, self.n_features)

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
                f"features must have shape (N, {self.n_features}) with columns {list(self.feature_names)}, "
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
        elif dataset.feature_names != self.feature_names:
            raise ValueError(f"the dataset's feature columns {list(dataset.feature_names)} are not the learner's "
                             f"{list(self.feature_names)}")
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
        datum: Sequence[float] | None = None,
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
        :param datum: (x, y) search datum [m] of the scene the map is drawn for, for a learner that reads
            ``datum_distance``; None: :meth:`map_datum` (a fixed-scene survey's datum, else the area's centre)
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
        names = self.feature_names
        if names[:2] != ("x", "y") or any(n in ("x", "y") for n in names[2:]):
            raise ValueError(f"predict_map needs a learner whose first columns are x, y; this one has {list(names)}")
        if "sun_elevation" in names and "sun_elevation" not in weather:
            raise ValueError("this learner reads the sun: weather needs 'sun_elevation' (degrees) too")
        datum_xy = self.map_datum(datum)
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
        # every column but x, y and the datum distance depends on the altitude, the step and the weather alone: one
        # row per altitude (x = y = 0, at the datum) gives its part of the pre-activation, x and y enter as two affine
        # terms, and the datum distance (a function of x and y alone) as a third, per (x, y) cell
        n_z = len(zs)
        rows = compute_features(
            np.column_stack([np.zeros(n_z), np.zeros(n_z), zs]), np.full(n_z, float(t)),
            np.tile([float(weather[k]) for k in WEATHER_KEYS], (n_z, 1)), self.metadata.get("feature_context") or {},
            np.full(n_z, float(weather.get("sun_elevation", 0.0))), names, datum=np.zeros(2))
        ax = (torch.as_tensor(xs, dtype=torch.float64)[:, None] * w[:, 0][None, :]).float().to(self.device)
        ay = (torch.as_tensor(ys, dtype=torch.float64)[:, None] * w[:, 1][None, :]).float().to(self.device)
        az = (torch.as_tensor(rows, dtype=torch.float64) @ w.T + b[None, :]).float().to(self.device)
        w_datum = w[:, names.index("datum_distance")] if "datum_distance" in names else None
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
                ay_x = ay
                if w_datum is not None:
                    distance = torch.as_tensor(np.hypot(xs[ix] - datum_xy[0], ys - datum_xy[1]), dtype=torch.float64)
                    ay_x = ay + (distance[:, None] * w_datum[None, :]).float().to(self.device)
                for iy in range(0, ny, rows_per_chunk):
                    pre = ay_x[iy : iy + rows_per_chunk, None, :] + base[None, :, :]  # (rows, nz, h)
                    pre = pre.reshape(-1, pre.shape[-1])
                    if dtype != torch.float32:
                        pre = pre.to(dtype)
                    val = _forward_inplace(rest, pre).reshape(-1, nz)
                    out[ix, iy : iy + rows_per_chunk] = val.cpu().numpy()
        finally:
            if num_threads is not None:
                torch.set_num_threads(threads_before)
        return out

    def partial_dependence(self, features: np.ndarray, **columns: float) -> float:
        """Mean M̂ over the looks ``features`` (rows of this learner's columns, e.g. a held-out survey) with some raw
        columns set to one value for every look: ``partial_dependence(test.features, z=30.0, fog=0.2)``. The derived
        columns (``log_pixels_on_person``, ``optical_depth``) are recomputed from the set values; the others keep
        each look's own (position, time, distance to the datum, sun). This is how a factor's direction is read off a
        map whose M̂ also depends on where and when a look is made.

        :raises ValueError: on a column this learner does not read, or one that is derived (and x, y for a learner
            that reads the distance to the datum, which they would leave inconsistent)
        """
        names = self.feature_names
        derived = ("log_pixels_on_person", "optical_depth", "datum_distance")
        if "datum_distance" in names:  # x, y and the distance to the datum move together: a set x, y would not
            derived = (*derived, "x", "y")
        bad = [k for k in columns if k not in names or k in derived]
        if bad:
            raise ValueError(f"partial_dependence sets raw columns of this learner {[n for n in names if n not in derived]}, "
                             f"got {bad}")
        rows = np.array(features, dtype=np.float32, copy=True).reshape(-1, len(names))
        for key, value in columns.items():
            rows[:, names.index(key)] = float(value)
        recompute = [n for n in ("log_pixels_on_person", "optical_depth") if n in names]
        if recompute:
            col = {n: rows[:, i].astype(np.float64) for i, n in enumerate(names)}
            zeros = np.zeros(len(rows))
            poses = np.column_stack([col.get("x", zeros), col.get("y", zeros), col["z"]])
            weather = np.column_stack([col.get(k, zeros) for k in ("rain", "fog", "wave_length", "wave_amplitude")])
            values = compute_features(poses, col.get("t", zeros), weather, self.metadata.get("feature_context") or {},
                                      None, recompute)
            for j, n in enumerate(recompute):
                rows[:, names.index(n)] = values[:, j]
        return float(self.predict(rows).mean())

    def map_datum(self, datum: Sequence[float] | None = None) -> np.ndarray:
        """The (x, y) datum a map is drawn for: ``datum``, checked; else the datum of the learner's survey scene when
        it surveyed one fixed scene (its first ship's initial position), else the centre of the learner's area."""
        if datum is None:
            positions = self.metadata.get("object_positions")
            classes = self.metadata.get("object_classes")
            if self.metadata.get("scene") == "fixed" and positions is not None and classes is not None:
                ships = [i for i, c in enumerate(classes) if int(c) == 1]
                if ships:
                    return np.asarray(positions[ships[0]], dtype=np.float64).reshape(2)
            area = float(self.metadata.get("area_size", 500.0))
            return np.array([area / 2.0, area / 2.0])
        xy = np.asarray(datum, dtype=np.float64).reshape(-1)
        if xy.shape != (2,) or not np.isfinite(xy).all():
            raise ValueError(f"datum must be a finite (x, y) pair of metres, got {datum!r}")
        return xy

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
            "feature_names": list(self.feature_names) if self.is_fitted else [],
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
            if payload.get("feature_names") and "feature_names" not in learner.metadata:
                learner.metadata["feature_names"] = list(payload["feature_names"])  # a 0.1 file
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


