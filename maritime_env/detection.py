"""The analytic detector: pixels on target, contrast transmittance and sea state → detections with confidences.

Vectorized over envs × UAVs × objects (B, U, O); it draws no random numbers itself (the core passes per-env
uniform/normal noise), so one call serves a batch of 1 (the ParallelEnv) and of 1024 (the batched VecEnv).

The chain, per (env, UAV, object)
---------------------------------
1. Camera geometry (:mod:`maritime_env.camera`, shared with the renderer): GSD = 2 z tan(fov/2) / width [m/px];
   the object is in view when its pixel (u, v) = (W/2 + ΔX/GSD, H/2 + ΔY/GSD) lies inside the image.
2. Pixels on target (Johnson 1958): N = d_c · f_vis / GSD with the critical dimension d_c = √(length·width) and
   f_vis the fraction not hidden in a wave trough (:func:`maritime_env.ocean.trough_visible_fraction`).
3. Contrast through the atmosphere (Koschmieder): apparent contrast C = C₀ · exp(-β R) along the slant range R;
   effective pixels shrink as the contrast approaches the threshold c_t:
   g = [C/(C + c_t)] / [C₀/(C₀ + c_t)] (1 in clear air, → 0 when the target fades into the haze).
4. Sea state (National SAR Supplement) and rain's image degradation multiply the effective pixels:
   N_eff = N · g · f_sea · f_rain.
5. Detection probability (NVESD TTP form of the Johnson criteria): r = N_eff/N₅₀,
   P_d = r^E / (1 + r^E), E = 2.7 + 0.7 r. A detection happens when a uniform u < P_d.
6. Confidence (the paper's locational probability p(o, x, t)): a deterministic function of the physics plus modest
   noise, c = c_max · σ(s · ln(N_eff/N_c) + ε), ε ~ N(0, σ_c²). Close and clear → ≈ 0.9; a person near the
   resolution limit, in fog or behind a crest → 0.2-0.7 (high binary entropy): ambiguity comes from physics.
7. Ship/person confusion at low pixel counts: with probability κ·(1 - P_rec), P_rec the same TTP curve at the
   recognition criterion N₅₀,rec (≈ 8 px), the class flips and the confidence drops by 40 %. The uniform for this is
   u/P_d (uniform again given a detection), so no extra random stream is needed.

False positives (clutter), per (env, UAV)
-----------------------------------------
A Poisson count (truncated at ``max_false_positives``) with mean
λ = rate · (W/1 % + 2·glint) · (1 + rain/2) · exp(-β z) · P_resolved · (1 - P_recognized) · m(x, y),
where W is the whitecap cover, glint the Cox-Munk glint strength, and the last two factors are the TTP curves of
a 2 m clutter patch at the detection and recognition criteria: clutter fools the detector when it is resolved but
not recognizable (at intermediate altitudes); m(x, y) is the episode's spatial clutter field (patchy whitecaps,
:meth:`maritime_env.core.SimulationCore.clutter_field`), mean 1. Confidences follow a Beta(a, b) law (inverse-CDF table), class
person with probability 0.75 (whitecaps look like a head), uniform position in the image, box 1-3 × the 2 m
patch (brighter = bigger), object_id = -1. Only the active candidates are computed.

Output rows follow the shared interface: ``class_id, confidence, u, v, w, h, object_id`` sorted by descending
confidence into ``max_detections`` slots; confidence 0 marks an empty slot (object_id -1).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from maritime_env import ocean, weather
from maritime_env.camera import ground_sampling_distance

__all__ = [
    "INHERENT_CONTRAST",
    "DetectionResult",
    "analytic_detect",
    "beta_inverse_cdf",
    "expected_confidence",
    "ground_sampling_distance",
    "ttp_probability",
]

#: Inherent contrast C₀ of each class against the sea: an orange life jacket (0.6), a white hull (0.8).
INHERENT_CONTRAST = np.array([0.6, 0.8])
CONFUSED_CONFIDENCE_FACTOR = 0.6
CLUTTER_PATCH_M = 2.0
GLINT_WEIGHT = 2.0
FP_SHIP_PROBABILITY = 0.25
N_FP_UNIFORMS = 3  # per clutter candidate: class (then confidence and size), u, v


class DetectionResult(NamedTuple):
    """Output of :func:`analytic_detect` (all leading dims (B, U))."""

    detections: np.ndarray  # (B, U, k, 7) float32
    locational_probabilities: np.ndarray  # (B, U, O) float32, confidence of a correct-class detection, else 0
    correct: np.ndarray  # (B, U, O) bool, detected with the right class
    n_false_positives: np.ndarray  # (B, U) int64


@lru_cache(maxsize=8)
def _empty_detections(n_frames: int, n_slots: int) -> np.ndarray:
    """Read-only (n_frames, n_slots, 7) float32 of empty slots (confidence 0, object_id -1): a copy is one memcpy."""
    empty = np.zeros((n_frames, n_slots, 7), dtype=np.float32)
    empty[..., 6] = -1.0
    empty.flags.writeable = False
    return empty


def ttp_probability(ratio: np.ndarray) -> np.ndarray:
    """P = r^E/(1+r^E), E = 2.7 + 0.7 r (NVESD TTP), computed as a logistic of E ln r (no overflow)."""
    r = np.maximum(ratio, 1e-9)
    exponent = (2.7 + 0.7 * np.minimum(r, 50.0)) * np.log(r)
    return 1.0 / (1.0 + np.exp(-np.clip(exponent, -60.0, 60.0)))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0)))


@lru_cache(maxsize=16)
def _beta_table(a: float, b: float, n: int = 2049) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(0.0, 1.0, n)
    mid = 0.5 * (x[1:] + x[:-1])
    pdf = mid ** (a - 1.0) * (1.0 - mid) ** (b - 1.0)
    cdf = np.concatenate([[0.0], np.cumsum(pdf)])
    cdf /= cdf[-1]
    return cdf, x


def beta_inverse_cdf(u: np.ndarray, a: float, b: float) -> np.ndarray:
    """Beta(a, b) quantiles of uniforms ``u`` by a tabulated inverse CDF (vectorized, exact to ~1e-3)."""
    cdf, x = _beta_table(float(a), float(b))
    return np.interp(u, cdf, x)


def effective_pixels(
    critical_size: np.ndarray, visible_fraction: np.ndarray, gsd: np.ndarray, slant_range: np.ndarray,
    extinction: np.ndarray, inherent_contrast: np.ndarray, sea_factor: np.ndarray, rain_factor: np.ndarray,
    contrast_threshold: float,
) -> np.ndarray:
    """N_eff (steps 2-4 of the module docstring); all arguments broadcast together."""
    transmitted = inherent_contrast * np.exp(-extinction * slant_range)
    contrast_factor = (transmitted / (transmitted + contrast_threshold)) * (
        (inherent_contrast + contrast_threshold) / inherent_contrast
    )
    return critical_size * visible_fraction / gsd * contrast_factor * sea_factor * rain_factor


def expected_confidence(n_eff: np.ndarray, object_class: np.ndarray, cfg) -> np.ndarray:
    """Noise-free confidence c_max · σ(s ln(N_eff/N_c)) (step 6), for surveys, tests and docs."""
    c_max = np.asarray(cfg.max_confidence)[object_class]
    return c_max * _sigmoid(cfg.confidence_slope * np.log(np.maximum(n_eff, 1e-9) / cfg.confidence_n50))


def analytic_detect(
    cfg,
    uav_positions: np.ndarray,
    object_positions: np.ndarray,
    object_classes: np.ndarray,
    object_headings: np.ndarray,
    visible_fraction: np.ndarray,
    extinction: np.ndarray,
    rain: np.ndarray,
    wave_height: np.ndarray,
    whitecap: np.ndarray,
    glint: np.ndarray,
    clutter_field: np.ndarray,
    uniforms_objects: np.ndarray,
    normals_objects: np.ndarray,
    uniforms_clutter: np.ndarray,
    out: np.ndarray | None = None,
) -> DetectionResult:
    """Run the analytic detector for every (env, UAV).

    :param cfg: the :class:`~maritime_env.config.MaritimeSearchConfig`.
    :param uav_positions: (B, U, 3) metres.
    :param object_positions: (B, O, 2) metres.
    :param object_classes: (O,) int, 0 person, 1 ship.
    :param object_headings: (B, O) radians.
    :param visible_fraction: (B, O) in [0, 1] (trough hiding).
    :param extinction: (B,) total β [1/m]; ``rain`` (B,) slider; ``wave_height`` (B,) metres;
        ``whitecap`` (B,) fraction; ``glint`` (B,) in [0, 1]; ``clutter_field`` (B, U) spatial multiplier of the
        clutter rate at each UAV's ground position (1 on average).
    :param uniforms_objects: (B, U, O) uniforms (detection draw; reused for the confusion draw).
    :param normals_objects: (B, U, O, 3) standard normals (confidence noise, box-centre noise u, v).
    :param uniforms_clutter: (B, U, 1 + 3F) uniforms (count, then class/u/v per candidate).
    :param out: optional (B·U, k, 7) float32 array the detections are written into (no one else may hold it).
    """
    width, height = cfg.image_size
    n_slots = cfg.max_detections
    n_fp_max = cfg.max_false_positives
    n_b, n_u = uav_positions.shape[:2]
    n_o = object_positions.shape[1]
    n_cand = n_o + n_fp_max

    z = uav_positions[..., 2]  # (B, U)
    gsd = ground_sampling_distance(z, cfg.camera_fov_deg, width, tangent="numpy")  # (B, U); numpy: bit-identical physics
    dx = object_positions[:, None, :, 0] - uav_positions[..., 0:1]  # (B, U, O)
    dy = object_positions[:, None, :, 1] - uav_positions[..., 1:2]
    half_w = (0.5 * width) * gsd[..., None]
    half_h = (0.5 * height) * gsd[..., None]
    in_view = (dx >= -half_w) & (dx < half_w) & (dy >= -half_h) & (dy < half_h)

    # Everything below runs on the (few) (env, UAV, object) triples in view: elementwise, so the result of a
    # triple never depends on which other triples are in the batch.
    bi, ui, oi = np.nonzero(in_view)
    cls = object_classes[oi]
    g = gsd[bi, ui]
    ddx, ddy, zz = dx[bi, ui, oi], dy[bi, ui, oi], z[bi, ui]
    u_px = width / 2.0 + ddx / g
    v_px = height / 2.0 + ddy / g
    slant_range = np.sqrt(ddx * ddx + ddy * ddy + zz * zz)
    sizes = np.array([cfg.person_size, cfg.ship_size])  # (2, 2) by class
    critical = np.sqrt(sizes[:, 0] * sizes[:, 1])[cls]
    vis = visible_fraction[bi, oi]
    height_b = wave_height[bi]
    sea = np.where(cls == 0, ocean.person_sea_factor(height_b), ocean.ship_sea_factor(height_b))
    n_eff = effective_pixels(critical, vis, g, slant_range, extinction[bi], INHERENT_CONTRAST[cls], sea,
                             weather.rain_image_factor(rain[bi]), cfg.contrast_threshold)
    p_detect = ttp_probability(n_eff / cfg.detection_n50)
    u_detect = uniforms_objects[bi, ui, oi]
    hit = u_detect < p_detect

    # detected triples only
    bi, ui, oi, cls = bi[hit], ui[hit], oi[hit], cls[hit]
    n_eff, g, vis = n_eff[hit], g[hit], vis[hit]
    u_px, v_px = u_px[hit], v_px[hit]
    u_conditional = u_detect[hit] / p_detect[hit]  # uniform again given the detection: reused for the confusion
    p_confuse = cfg.confusion_scale * (1.0 - ttp_probability(n_eff / cfg.recognition_n50))
    confused = u_conditional < p_confuse
    noise = normals_objects[bi, ui, oi]  # (n, 3)
    logit = cfg.confidence_slope * np.log(np.maximum(n_eff, 1e-9) / cfg.confidence_n50) + cfg.confidence_noise * noise[:, 0]
    confidence = np.asarray(cfg.max_confidence)[cls] * _sigmoid(logit)
    confidence = np.where(confused, CONFUSED_CONFIDENCE_FACTOR * confidence, confidence)
    reported_class = np.where(confused, 1 - cls, cls)
    # axis-aligned box of the rotated footprint, shrunk by trough hiding
    heading = object_headings[bi, oi]
    cos_h, sin_h = np.abs(np.cos(heading)), np.abs(np.sin(heading))
    length, breadth = sizes[cls, 0], sizes[cls, 1]
    box_w = np.maximum((length * cos_h + breadth * sin_h) * vis / g, 1.0)
    box_h = np.maximum((length * sin_h + breadth * cos_h) * vis / g, 1.0)
    centre_sigma = 0.25 + 0.05 * np.maximum(box_w, box_h)
    box_u = np.clip(u_px + centre_sigma * noise[:, 1], 0.0, width)
    box_v = np.clip(v_px + centre_sigma * noise[:, 2], 0.0, height)

    object_rows = np.stack([reported_class, confidence, box_u, box_v, box_w, box_h, oi], axis=-1)
    object_row_id = bi * n_u + ui
    locational = np.zeros((n_b, n_u, n_o), dtype=np.float32)
    correct = np.zeros((n_b, n_u, n_o), dtype=bool)
    right = ~confused
    locational[bi[right], ui[right], oi[right]] = confidence[right]
    correct[bi[right], ui[right], oi[right]] = True

    # --- clutter false positives (B, U, F)
    fp_rows = np.zeros((0, 7))
    fp_row_id = np.zeros(0, dtype=np.int64)
    fp_slot = np.zeros(0, dtype=np.int64)
    if n_fp_max > 0:
        patch_px = CLUTTER_PATCH_M / gsd
        resolvable = ttp_probability(patch_px / cfg.detection_n50) * (
            1.0 - ttp_probability(patch_px / cfg.recognition_n50))
        rate = (
            cfg.false_positive_rate
            * ((whitecap / 0.01 + GLINT_WEIGHT * glint) * (1.0 + 0.5 * rain))[:, None]
            * np.exp(-extinction[:, None] * z)
            * resolvable
            * clutter_field
        )  # (B, U)
        # truncated Poisson count by inversion: count = #{k < F : u > P(count <= k)}
        u_count = uniforms_clutter[..., 0]
        term = np.exp(-rate)
        cdf = term.copy()
        n_fp = (u_count > cdf).astype(np.int64)
        for k in range(1, n_fp_max):
            term = term * rate / k
            cdf = cdf + term
            n_fp += u_count > cdf
        # the active candidates (frame, f < n_fp[frame]) in row-major order, as np.nonzero(f < n_fp[..., None])
        # gives them, by a repeat (4x faster: most frames have none)
        counts = n_fp.reshape(-1)
        active_row = np.repeat(np.arange(n_b * n_u), counts)
        active_f = np.arange(active_row.size) - np.repeat(np.cumsum(counts) - counts, counts)
        if active_row.size:  # only the active clutter candidates are computed
            cand = uniforms_clutter[..., 1:].reshape(n_b * n_u, n_fp_max, N_FP_UNIFORMS)[active_row, active_f]
            u_class = cand[:, 0].astype(np.float64)
            is_ship = u_class < FP_SHIP_PROBABILITY
            # the class draw's uniform, rescaled, is again uniform: it drives the confidence (Beta quantile)
            u_conf = np.where(is_ship, u_class / FP_SHIP_PROBABILITY,
                              (u_class - FP_SHIP_PROBABILITY) / (1.0 - FP_SHIP_PROBABILITY))
            fp_conf = np.maximum(beta_inverse_cdf(u_conf, *cfg.false_positive_beta), 1e-3)  # never reads as empty
            # a brighter clutter patch is a bigger one: 1-3 × the 2 m patch
            fp_size = np.clip((1.0 + 2.0 * u_conf) * CLUTTER_PATCH_M / gsd.reshape(-1)[active_row], 1.0, 0.25 * width)
            fp_rows = np.stack([is_ship.astype(np.float64), fp_conf, cand[:, 1] * width, cand[:, 2] * height,
                                fp_size, fp_size, np.full(fp_size.shape, -1.0)], axis=-1)
            fp_row_id = active_row
            fp_slot = n_o + active_f

    # --- keep the top-k candidates by confidence (stable: ties keep object order), only for frames with any
    n_keep = min(n_slots, n_cand)
    if out is None:
        detections = _empty_detections(n_b * n_u, n_slots).copy()
    else:
        if out.shape != (n_b * n_u, n_slots, 7) or out.dtype != np.float32:
            raise ValueError(f"out: shape {out.shape} dtype {out.dtype}; allowed ({n_b * n_u}, {n_slots}, 7) float32")
        np.copyto(out, _empty_detections(n_b * n_u, n_slots))
        detections = out
    n_reported_fp = np.zeros(n_b * n_u, dtype=np.int64)
    row_id = np.concatenate([object_row_id, fp_row_id])
    if row_id.size:
        all_rows = np.concatenate([object_rows, fp_rows]).astype(np.float32)
        slot = np.concatenate([oi, fp_slot])
        per_frame = np.bincount(row_id, minlength=n_b * n_u)
        single = per_frame[row_id] == 1  # frames with one candidate need no sorting
        detections[row_id[single], 0] = all_rows[single]
        n_reported_fp[row_id[single]] = all_rows[single, 6] == -1.0
        multi = ~single
        if multi.any():
            busy = np.flatnonzero(per_frame > 1)
            sub = np.zeros((busy.size, n_cand, 7), dtype=np.float32)
            sub[..., 6] = -1.0
            sub[np.searchsorted(busy, row_id[multi]), slot[multi]] = all_rows[multi]
            order = np.argsort(-sub[..., 1], axis=-1, kind="stable")[:, :n_keep]
            top = np.take_along_axis(sub, order[..., None], axis=1)
            detections[busy, :n_keep] = top
            # count the clutter rows actually reported (one cut from the top-k slots is not a false positive)
            n_reported_fp[busy] = np.sum((top[..., 6] == -1.0) & (top[..., 1] > 0.0), axis=-1)
    return DetectionResult(detections.reshape(n_b, n_u, n_slots, 7), locational, correct,
                           n_reported_fp.reshape(n_b, n_u))


_EMPTY_ROW = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)

