"""Pictures of the learned ambiguity map M̂: heat-map slices by altitude (columns) and weather (rows), PNG.

Uses matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sb3_erppo.dsa.features import WEATHER_KEYS, compute_features
from sb3_erppo.dsa.learner import DSALearner

__all__ = ["DEFAULT_WEATHERS", "ambiguity_slices", "plot_ambiguity_map", "plot_training_history"]

#: rows of the default figure: calm and clear, the paper's range midpoints, and the worst of the paper's ranges (the
#: sun at 50°, the middle of the default range, in all three, so that the rows differ by the weather alone)
DEFAULT_WEATHERS: dict[str, dict[str, float]] = {
    "clear, calm": {"fog": 0.0, "rain": 0.0, "wave_length": 3000.0, "wave_amplitude": 4.0, "sun_elevation": 50.0},
    "moderate": {"fog": 0.15, "rain": 0.5, "wave_length": 3000.0, "wave_amplitude": 40.0, "sun_elevation": 50.0},
    "fog 0.3, rain 1, rough": {"fog": 0.3, "rain": 1.0, "wave_length": 3000.0, "wave_amplitude": 80.0,
                               "sun_elevation": 50.0},
}


def ambiguity_slices(
    learner: DSALearner,
    altitudes: Sequence[float],
    weather: Mapping[str, float],
    t: float = 0.0,
    resolution: float = 5.0,
    datum: Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M̂ on horizontal slices: returns ``(values (n_alt, nx, ny), xs, ys)`` at the cell centres of
    :meth:`DSALearner.map_axes` (only the requested altitudes are evaluated, not the whole 3-D map). ``datum``: the
    (x, y) search datum of the scene, for a learner that reads ``datum_distance`` (None: ``learner.map_datum()``, a
    fixed-scene survey's datum, else the area's centre)."""
    missing = [k for k in WEATHER_KEYS if k not in weather]
    if missing:
        raise ValueError(f"weather lacks the key(s) {missing}; expected {list(WEATHER_KEYS)}")
    names = learner.feature_names
    if "sun_elevation" in names and "sun_elevation" not in weather:
        raise ValueError("this learner reads the sun: weather needs 'sun_elevation' (degrees) too")
    xs, ys, _ = learner.map_axes(resolution)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    n = gx.size
    context = learner.metadata.get("feature_context") or {}
    out = np.empty((len(altitudes), len(xs), len(ys)), dtype=np.float32)
    for i, z in enumerate(altitudes):
        poses = np.column_stack([gx.ravel(), gy.ravel(), np.full(n, float(z))])
        features = compute_features(poses, np.full(n, float(t)), np.tile([float(weather[k]) for k in WEATHER_KEYS], (n, 1)),
                                    context, np.full(n, float(weather.get("sun_elevation", 0.0))), names,
                                    datum=learner.map_datum(datum))
        out[i] = learner.predict(features).reshape(gx.shape)
    return out, xs, ys


def plot_ambiguity_map(
    learner: DSALearner,
    path: str | os.PathLike,
    altitudes: Sequence[float] = (20.0, 50.0, 100.0, 200.0, 400.0),
    weathers: Mapping[str, Mapping[str, float]] | None = None,
    t: float = 0.0,
    resolution: float = 5.0,
    object_positions: np.ndarray | None = None,
    title: str | None = None,
    dpi: int = 110,
    datum: Sequence[float] | None = None,
) -> str:
    """Save a grid of M̂ heat maps (rows: weathers, columns: altitudes) as a PNG; returns the path.

    :param object_positions: optional (n, 2) positions to mark (e.g. the surveyed scene's objects)
    :param datum: the (x, y) search datum of the scene drawn, for a learner that reads ``datum_distance`` (None:
        ``learner.map_datum()``, a fixed-scene survey's datum, else the area's centre); it is marked with a cross
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    weathers = dict(weathers or DEFAULT_WEATHERS)
    n_rows, n_cols = len(weathers), len(altitudes)
    fig, axes = plt.subplots(
        n_rows, n_cols, figsize=(2.6 * n_cols + 1.0, 2.5 * n_rows + 0.6), squeeze=False, constrained_layout=True
    )
    image: Any = None
    for r, (name, weather) in enumerate(weathers.items()):
        values, xs, ys = ambiguity_slices(learner, altitudes, weather, t=t, resolution=resolution, datum=datum)
        extent = (xs[0] - resolution / 2, xs[-1] + resolution / 2, ys[0] - resolution / 2, ys[-1] + resolution / 2)
        for c, z in enumerate(altitudes):
            ax = axes[r, c]
            image = ax.imshow(values[c].T, origin="lower", extent=extent, vmin=0.0, vmax=1.0, cmap="magma")
            if object_positions is not None:
                pos = np.asarray(object_positions)
                ax.scatter(pos[:, 0], pos[:, 1], s=14, facecolors="none", edgecolors="cyan", linewidths=0.8)
            if "datum_distance" in learner.feature_names:
                xy = learner.map_datum(datum)
                ax.plot([xy[0]], [xy[1]], marker="+", color="cyan", markersize=7, linewidth=0)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"z = {z:g} m", fontsize=9)
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.colorbar(image, ax=axes, shrink=0.8, label="M̂ (predicted ambiguity)")
    fig.suptitle(title or f"DSA ambiguity map M̂(x, y | z, t={t:g}, W)", fontsize=10)
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_training_history(history: Mapping[str, Sequence[float]], path: str | os.PathLike, dpi: int = 110) -> str:
    """Loss and validation AUC per epoch (a :meth:`DSALearner.fit` history) as a PNG; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = np.arange(1, len(history["train_loss"]) + 1)
    fig, (ax_loss, ax_auc) = plt.subplots(1, 2, figsize=(8, 3), constrained_layout=True)
    ax_loss.plot(epochs, history["train_loss"], label="train objective")
    ax_loss.plot(epochs, history["val_loss"], label="val squared error")
    ax_loss.set_xlabel("epoch")
    ax_loss.legend()
    ax_auc.plot(epochs, history["val_auc"], color="C2")
    ax_auc.set_xlabel("epoch")
    ax_auc.set_ylabel("val ROC AUC")
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
