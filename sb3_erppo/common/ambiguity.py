"""Detection ambiguity: locational entropy and the ambiguity mask (paper Sec. "Spatiotemporal Ambiguity").

The paper defines the locational probability ``p(o, x, t)`` (the detector's confidence that a detection is target
``o``, seen from UAV pose ``x`` at time ``t``), quantifies its ambiguity with "Shannon entropy"
``H(o, x, t) = -p log p`` and says that H "converges to 0 for probabilities that can be determined with certainty,
while to 1 for probabilities that are ambiguous". The literal formula does not do that: ``-p ln p`` is 0 at p = 0 and
p = 1 but peaks at p = 1/e with value 1/e ≈ 0.368 (and 0.531 in bits). The quantity that is 0 when certain and 1 when
most ambiguous (p = 0.5) is the *binary* entropy in bits,

    H₂(p) = −p log₂ p − (1 − p) log₂(1 − p),

which is what :func:`locational_entropy` returns by default (``kind="binary"``). ``kind="paper"`` returns the literal
``-p ln p`` (natural log, max 1/e at p = 1/e), so a threshold σ chosen for one kind is not comparable with the other.

The ambiguity mask (paper Eq. (amb)) is ``M(x, t) = 1`` if ``max_o H(o, x, t) ≥ σ`` else 0.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = ["ENTROPY_KINDS", "PAPER_ENTROPY_MAX", "ambiguity_mask", "locational_entropy"]

EntropyKind = Literal["binary", "paper"]
ENTROPY_KINDS: tuple[str, ...] = ("binary", "paper")
#: maximum of the paper's literal −p ln p (reached at p = 1/e)
PAPER_ENTROPY_MAX: float = float(np.exp(-1.0))


def _validate_probabilities(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.size and np.isnan(p).any():
        raise ValueError(f"{name} contains NaN ({int(np.isnan(p).sum())} of {p.size} values); probabilities must be in [0, 1]")
    if p.size and (p.min() < 0.0 or p.max() > 1.0):
        raise ValueError(f"{name} must lie in [0, 1], got values in [{p.min():.6g}, {p.max():.6g}]")
    return p


def locational_entropy(p: np.ndarray | float, kind: EntropyKind = "binary") -> np.ndarray:
    """Entropy of a locational probability, element-wise.

    :param p: locational probabilities (any shape) in [0, 1]
    :param kind: ``"binary"`` (default): binary entropy in bits, 0 at p ∈ {0, 1}, 1 at p = 0.5 — the behaviour the
        paper describes in words; ``"paper"``: the paper's literal ``-p ln p`` (natural log), whose maximum is
        1/e ≈ 0.368 at p = 1/e (so thresholds must be chosen below 1/e).
    :return: float64 array of the same shape as ``p``
    :raises ValueError: on NaN, values outside [0, 1] or an unknown ``kind``
    """
    if kind not in ENTROPY_KINDS:
        raise ValueError(f"kind must be one of {ENTROPY_KINDS}, got {kind!r}")
    p = _validate_probabilities(p, "p")
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "binary":
            q = 1.0 - p
            h = -(
                np.where(p > 0, p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
                + np.where(q > 0, q * np.log2(np.where(q > 0, q, 1.0)), 0.0)
            )
        else:
            h = -np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    # -0.0 -> 0.0 and guard rounding just outside [0, max]
    return np.maximum(h, 0.0) + 0.0


def ambiguity_mask(probs: np.ndarray, threshold: float, kind: EntropyKind = "binary") -> np.ndarray:
    """The ambiguity mask M (paper Eq. (amb)): 1 where the maximum entropy over objects is ≥ σ, else 0.

    :param probs: locational probabilities with objects (or detections) along the **last** axis, shape (..., K).
        Empty slots should hold 0 (entropy 0, never ambiguous). K = 0 gives an all-zero mask.
    :param threshold: σ in [0, 1]. With ``kind="paper"`` a σ above 1/e makes every mask 0 (allowed, but warned
        about in the docs).
    :param kind: entropy kind, see :func:`locational_entropy`
    :return: int8 array of shape ``probs.shape[:-1]`` with values in {0, 1}
    :raises ValueError: on bad probabilities, a scalar ``probs`` or a threshold outside [0, 1] / NaN
    """
    threshold_f = float(threshold)
    if not np.isfinite(threshold_f) or not 0.0 <= threshold_f <= 1.0:
        raise ValueError(f"threshold (sigma) must be a finite number in [0, 1], got {threshold!r}")
    probs = np.asarray(probs)
    if probs.ndim == 0:
        raise ValueError("probs must have at least one axis (objects along the last axis), got a scalar")
    h = locational_entropy(probs, kind=kind)
    if h.shape[-1] == 0:
        return np.zeros(h.shape[:-1], dtype=np.int8)
    return (h.max(axis=-1) >= threshold_f).astype(np.int8)
