"""A classical OpenCV detector for persons in water and ships in nadir sea images.

It works only from the pixels of a frame; the :class:`~maritime_env.rendering.CameraScene` is used
for two things a real UAV knows anyway, the camera geometry (altitude and field of view, hence the
ground sampling distance, to judge object sizes in metres), and, for bookkeeping only, the true
object positions, to label which true object a box belongs to (``object_id``).

Pipeline (a few dozen OpenCV/numpy calls on 256x144 planes; ``benchmarks/render_throughput.py`` times it):

1. Two feature planes from the RGB frame:

   - ``orange``: the projection on the colour axis orthogonal to both the sea's wave-shading
     direction and to white; life jackets are strongly positive, while wave shading, whitecaps,
     glint and fog (which mixes towards grey) barely move it;
   - ``luminance``: the mean of R, G, B (ships, wakes, whitecaps, glint).

2. Local sea background of each plane: an 8x area downsample, a median over the coarse grid wide
   enough to span 1.5 ship lengths (a ~30 m ship at the current GSD), bilinear upsample;
   residual = plane - background (the luminance residual after a 3x3 box filter, a matched filter
   that keeps faint hulls in fog in one piece).
3. Robust noise scale of each residual (1.4826 x median of its absolute value on a strided
   subsample; it includes the wave shading, so rough seas raise the threshold); threshold at
   ``k`` sigma (orange pixels must also be "pure": orange > 0.6 |luminance|), 3x3 dilation,
   connected components (labels only; per-component statistics with numpy over the foreground).
4. Per component: box, summed orange and luminance evidence, pixels above threshold ``n``, second
   moments. The matched-filter signal-to-noise ratio ``SNR = sum(residual) / (sigma sqrt(area))``
   goes into a detection term ``(SNR/10)^2 / (1 + (SNR/10)^2)``, the pixels on target
   ``N = sqrt(n)`` into a Johnson-criteria recognition term ``R = (N/N50)^E / (1 + (N/N50)^E)``,
   ``E = 2.7 + 0.7 N/N50`` (NVESD TTP; DESIGN.md section 4), N50 = 1.6 px for persons, 3 px for ships.
5. Class from the size in metres: blobs at least 8 m long are ship candidates, the rest persons.
   A person's confidence needs pure orange evidence; white blobs (whitecaps, glint) are reported as
   "person" with a confidence capped at 0.35, the low-confidence false positives a real detector
   makes on sea clutter. A ship's confidence also needs contrast per pixel (CNR), solidity (a hull
   is solid, glint speckle is not), elongation, and few comparable blobs around it (glint and
   whitecap fields come in crowds).

Confidence therefore falls smoothly with altitude (fewer pixels on target, lower contrast per
pixel), with fog (contrast transmittance ``exp(-beta R)`` cuts the residual, not the noise), with
rain (contrast loss) and with sea state (a larger noise scale).

Output rows ``class_id, confidence, u, v, w, h, object_id`` (box centre and size in pixels), sorted
by confidence, padded to ``max_detections`` rows of zeros with ``object_id = -1``:
confidence 0 marks an empty slot.
"""

from __future__ import annotations

import cv2
import numpy as np

from maritime_env.camera import project_to_pixels
from maritime_env.rendering import SEA_BASE, SEA_SHADE, WHITECAP_COLOUR, CameraScene, _ensure_opencv_threads

__all__ = ["DETECTION_COLUMNS", "assign_object_ids", "detect_objects", "empty_detections"]

#: Column names of a detections array.
DETECTION_COLUMNS: tuple[str, ...] = ("class_id", "confidence", "u", "v", "w", "h", "object_id")


def _orange_axis() -> np.ndarray:
    # orthogonal to the sea-shading colour direction and to (white - sea): wave shading, whitecaps and
    # glint project to ~0, life-jacket orange strongly positive
    axis = np.cross(SEA_SHADE, WHITECAP_COLOUR - SEA_BASE)
    axis /= np.linalg.norm(axis)
    if axis @ (np.array([250.0, 92.0, 18.0]) - SEA_BASE) < 0:
        axis = -axis
    return axis


_ORANGE_AXIS = _orange_axis()
_LUMA_AXIS = np.full(3, 1.0 / 3.0)

# thresholds and logistic parameters (in units of the residual's noise scale)
_K_ORANGE = 5.0  # orange residual threshold, sigmas
_K_LUMA = 4.0  # luminance residual threshold, sigmas
_MIN_SIGMA_ORANGE = 0.8  # DN: floor (8-bit quantisation and sensor noise)
_MIN_SIGMA_LUMA = 1.5
_SNR50 = 10.0  # matched-filter SNR at 50 % detection
_SNR_POWER = 2.0  # slope of the logistic in log SNR
_N50_PERSON = 1.6  # pixels across at 50 % recognition (Johnson: ~2 px for detection)
_N50_SHIP = 3.0
_CNR50_SHIP = 1.5  # mean contrast / noise per pixel at which a ship blob is half credible
_SHIP_MIN_SIZE_M = 8.0  # blobs longer than this (metres) are ship candidates
_PERSON_MAX_SIZE_M = 4.0
_CLUTTER_CAP = 0.35
_PURITY = 0.6  # orange / luminance evidence ratio below which a blob is not orange
_CROWD_RADIUS_PX = 24.0
_SHIP_SCALE_M = 30.0  # largest object the background estimate must not swallow
_KERNEL_3X3 = np.ones((3, 3), np.uint8)  # white blobs without orange are at most this confident of being a person


def empty_detections(max_detections: int = 8) -> np.ndarray:
    """A (k, 7) float32 detections array of empty slots (zeros, object_id -1)."""
    out = np.zeros((max_detections, 7), dtype=np.float32)
    out[:, 6] = -1.0
    return out


def _johnson(n_px: np.ndarray, n50: float) -> np.ndarray:
    ratio = np.maximum(n_px, 1e-6) / n50
    e = 2.7 + 0.7 * ratio
    p = ratio**e
    return p / (1.0 + p)


def _detection(snr: np.ndarray) -> np.ndarray:
    """Detection term: a logistic in log SNR, (SNR/SNR50)^2 / (1 + (SNR/SNR50)^2)."""
    r2 = (np.maximum(snr, 0.0) / _SNR50) ** _SNR_POWER
    return r2 / (1.0 + r2)


def _logistic(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _background(plane: np.ndarray, ksize: int, offset: float) -> np.ndarray:
    """Local sea background: 8x area downsample, ``ksize`` median on the coarse grid, bilinear upsample."""
    h, w = plane.shape
    small = cv2.resize(plane, (max(w // 8, 3), max(h // 8, 3)), interpolation=cv2.INTER_AREA)
    if ksize <= 5:
        small = cv2.medianBlur(small, ksize)
    else:  # large kernels need 8-bit input: offset, median, back (the background is smooth, 1 DN steps are fine)
        small_u8 = np.clip(small + offset, 0.0, 255.0).astype(np.uint8)
        small = cv2.medianBlur(small_u8, ksize).astype(np.float32) - np.float32(offset)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _median_kernel(gsd: float, w: int, h: int) -> int:
    # the median must span well over the largest object (a ~30 m ship): 1.5 x its length in coarse cells
    cells = round(1.5 * _SHIP_SCALE_M / max(gsd, 1e-6) / 8.0)
    limit = min(max(w // 8, 3), max(h // 8, 3))
    limit -= 1 - limit % 2  # largest odd kernel that fits
    return max(5, min(cells | 1, limit)) if limit >= 5 else 3


def _noise_scale(residual: np.ndarray, floor: float) -> float:
    """Robust noise scale of a residual from a strided subsample: 1.4826 x median |x| (a large ship or a
    glint field do not inflate it the way a mean or standard deviation would)."""
    a = np.abs(residual[1::4, 1::4]).ravel()
    n = a.size
    if n == 0:
        return floor
    # np.median's value (the mean of the two middle values for even n, in float32) by one partition around the
    # upper middle: the lower middle is then the largest value before it. np.median, a two-index partition and
    # ndarray.mean each cost more than the selection itself on these ~2k values.
    mid = n // 2
    part = np.partition(a, mid)
    if n % 2:
        median = float(part[mid])
    else:
        median = float((part[:mid].max() + part[mid]) / np.float32(2.0))
    return max(1.4826 * median, floor)


def detect_objects(frame: np.ndarray, scene: CameraScene, max_detections: int = 8, min_confidence: float = 0.1) -> np.ndarray:
    """Detect persons in water and ships in an RGB frame; returns float32 (max_detections, 7).

    :param frame: RGB uint8 image (h, w, 3) of the size ``scene.image_size`` (e.g. from
        :func:`~maritime_env.rendering.render_camera_frame`).
    :param scene: the camera geometry (altitude, field of view) and, for labelling only, the true
        object positions: a box's ``object_id`` is the true object whose projected position lies in
        the box (1 px margin) nearest to the box centre, else -1 (false positive).
    :param max_detections: number of rows k (>= 1); the most confident detections are kept.
    :param min_confidence: detections below this confidence are dropped, like a YOLO confidence
        threshold (0.1 keeps the low-confidence ones the paper's figure shows, e.g. p(o) <= 0.26).
    :return: rows ``class_id, confidence, u, v, w, h, object_id``, sorted by confidence; confidence 0
        marks an empty slot (object_id -1).
    """
    if not 0.0 <= min_confidence <= 1.0:
        raise ValueError(f"min_confidence={min_confidence!r} must be in [0, 1]")
    if int(max_detections) < 1:
        raise ValueError(f"max_detections={max_detections!r} must be >= 1")
    max_detections = int(max_detections)
    frame = np.asarray(frame)
    w, h = scene.image_size
    if frame.shape != (h, w, 3) or frame.dtype != np.uint8:
        raise ValueError(
            f"frame must be uint8 of shape {(h, w, 3)} (scene.image_size={scene.image_size}), got {frame.dtype} {frame.shape}"
        )
    _ensure_opencv_threads()  # OpenCV single-threaded for the process on first use (rendering.configure_opencv_threads)
    return _detect(frame, scene, max_detections, min_confidence)


def _detect(frame: np.ndarray, scene: CameraScene, max_detections: int, min_confidence: float) -> np.ndarray:
    w, h = scene.image_size
    out = empty_detections(max_detections)
    r, g, b = cv2.split(frame)
    ax = _ORANGE_AXIS
    b32 = b.astype(np.float32)
    orange = cv2.scaleAdd(b32, float(ax[2]), cv2.addWeighted(r, float(ax[0]), g, float(ax[1]), 0.0, dtype=cv2.CV_32F))
    luma = cv2.scaleAdd(b32, 1.0 / 3.0, cv2.addWeighted(r, 1.0 / 3.0, g, 1.0 / 3.0, 0.0, dtype=cv2.CV_32F))
    ksize = _median_kernel(float(scene.gsd), w, h)
    orange = cv2.subtract(orange, _background(orange, ksize, 128.0))  # orange of the sea is ~ -45 DN
    # a 3x3 box filter on the luminance residual: a matched filter for extended objects (hulls, wakes), so a
    # faint ship in fog stays one solid blob instead of fragmenting at the threshold
    luma_abs = cv2.absdiff(cv2.blur(luma, (3, 3)), _background(luma, ksize, 0.0))
    sigma_o = _noise_scale(orange, _MIN_SIGMA_ORANGE)
    sigma_l = _noise_scale(luma_abs, _MIN_SIGMA_LUMA)

    # orange pixels: above the noise and pure (warm glint and grey decks move orange by a small
    # fraction of their luminance change, a life jacket by ~2x)
    # (OpenCV takes a scalar as the second operand; its type stubs only list arrays)
    above_o = cv2.compare(orange, _K_ORANGE * sigma_o, cv2.CMP_GT)  # type: ignore[call-overload]
    pure = cv2.compare(cv2.scaleAdd(luma_abs, -_PURITY, orange), 0.0, cv2.CMP_GT)  # type: ignore[call-overload]
    cv2.bitwise_and(above_o, pure, dst=above_o)
    above_l = cv2.compare(luma_abs, _K_LUMA * sigma_l, cv2.CMP_GT)  # type: ignore[call-overload]
    above = cv2.bitwise_or(above_o, above_l)
    if cv2.countNonZero(above) == 0:
        return out
    mask = cv2.dilate(above, _KERNEL_3X3)
    # labels only (OpenCV's stats pass costs ~5x the labelling here); stats from the foreground pixels
    n_lab, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    if n_lab <= 1:
        return out
    fg = np.flatnonzero(mask.ravel() != 0)  # nonzero of a bool array: ~5x faster than of the 0/255 uint8 mask
    lab = labels.ravel()[fg]
    order = np.argsort(lab, kind="stable")
    lab_sorted = lab[order]
    starts = np.flatnonzero(np.concatenate(([True], lab_sorted[1:] != lab_sorted[:-1])))
    fg_sorted = fg[order]
    rows, cols = np.divmod(fg_sorted, w)
    x0 = np.minimum.reduceat(cols, starts).astype(np.float64)
    y0 = np.minimum.reduceat(rows, starts).astype(np.float64)
    bw = np.maximum.reduceat(cols, starts) - x0 + 1.0
    bh = np.maximum.reduceat(rows, starts) - y0 + 1.0
    area = np.diff(np.append(starts, len(fg_sorted))).astype(np.float64)

    on = above.ravel()[fg_sorted] > 0
    on_o = above_o.ravel()[fg_sorted] > 0
    orange_fg = orange.ravel()[fg_sorted].astype(np.float64)
    luma_fg = luma_abs.ravel()[fg_sorted].astype(np.float64)
    sum_o = np.add.reduceat(np.maximum(orange_fg, 0.0), starts)
    sum_l = np.add.reduceat(luma_fg, starts)
    n_on = np.add.reduceat(on.astype(np.float64), starts)
    n_on_o = np.add.reduceat(on_o.astype(np.float64), starts)
    sum_l_on_o = np.add.reduceat(luma_fg * on_o, starts)
    sum_o_on_o = np.add.reduceat(orange_fg * on_o, starts)
    # elongation of the on-pixels (second moments): hulls and wakes are long, glint and whitecap clusters round
    weight = on.astype(np.float64)
    n_w = np.maximum(n_on, 1.0)
    cx = np.add.reduceat(cols * weight, starts) / n_w
    cy = np.add.reduceat(rows * weight, starts) / n_w
    sxx = np.add.reduceat(cols * cols * weight, starts) / n_w - cx**2 + 1.0 / 12.0
    syy = np.add.reduceat(rows * rows * weight, starts) / n_w - cy**2 + 1.0 / 12.0
    sxy = np.add.reduceat(cols * rows * weight, starts) / n_w - cx * cy
    spread = np.sqrt(np.maximum((sxx - syy) ** 2 / 4.0 + sxy**2, 0.0))
    elongation = np.sqrt((0.5 * (sxx + syy) + spread) / np.maximum(0.5 * (sxx + syy) - spread, 1.0 / 12.0))

    gsd = float(scene.gsd)
    # the dilation adds a 1-px rim: sizes in metres from the box without it
    size_m = np.maximum(np.maximum(bw, bh) - 2.0, 1.0) * gsd
    sqrt_area = np.sqrt(area)
    snr_o = sum_o / (sigma_o * sqrt_area)
    snr_l = sum_l / (sigma_l * sqrt_area)
    detect_o = _detection(snr_o)
    detect_l = _detection(snr_l)
    # colour purity over the orange pixels: a life jacket moves the orange axis by ~2x its luminance
    # change, warm glint and grey decks by a small fraction of theirs
    purity = np.clip((sum_o_on_o / np.maximum(sum_l_on_o, 1e-6) - _PURITY) / 0.5, 0.0, 1.0)
    # solidity: a solid blob of n pixels dilates to ~(sqrt(n) + 2)^2 pixels; scattered glint or whitecap
    # speckles each grow their own rim, so their dilated area is much larger
    solidity = (np.sqrt(n_on) + 2.0) ** 2 / area

    # class by size in metres: ship candidates are long, persons small
    is_ship = size_m >= _SHIP_MIN_SIZE_M
    # persons: pure-orange evidence resolved by pixels above the orange threshold; white blobs without
    # orange (whitecaps, glint) are capped low; blobs much larger than a person are penalised
    size_ok = _logistic((_PERSON_MAX_SIZE_M - size_m) / 0.8)
    conf_person = detect_o * _johnson(np.sqrt(n_on_o), _N50_PERSON) * purity
    conf_clutter = _CLUTTER_CAP * detect_l * _johnson(np.sqrt(n_on), _N50_PERSON)
    conf_person = np.maximum(conf_person, conf_clutter) * size_ok
    # ships: bright/dark extended structure, more confident the longer it is in metres
    ship_size = _logistic((size_m - 1.5 * _SHIP_MIN_SIZE_M) / 3.0)
    # contrast-to-noise per pixel: falls with fog as exp(-beta R) and with sea state (noisier background)
    cnr = sum_l / np.maximum(area, 1.0) / sigma_l
    cnr2 = (cnr / _CNR50_SHIP) ** 2
    conf_ship = np.maximum(detect_l, detect_o) * _johnson(np.sqrt(n_on), _N50_SHIP) * ship_size * cnr2 / (1.0 + cnr2)
    conf_ship *= np.clip((solidity - 0.45) / 0.3, 0.0, 1.0) * np.clip((elongation - 1.4) / 1.0, 0.0, 1.0)
    # clutter crowding: glint and whitecaps come in fields of bright blobs, a ship mostly alone; count the
    # other multi-pixel blobs within _CROWD_RADIUS_PX of each blob's centre
    # other blobs of comparable size (>= 1/4 of its pixels: a ship's own wake fragments are much smaller)
    big = np.flatnonzero(n_on >= 2.0)
    cand = np.flatnonzero(is_ship & (conf_ship >= min_confidence))
    if len(big) > 1 and len(cand):
        d2 = (cx[cand, None] - cx[None, big]) ** 2 + (cy[cand, None] - cy[None, big]) ** 2
        comparable = n_on[None, big] >= 0.25 * n_on[cand, None]
        neighbours = np.count_nonzero((d2 < _CROWD_RADIUS_PX**2) & comparable, axis=1) - 1  # minus itself
        conf_ship[cand] /= 1.0 + np.maximum(neighbours, 0) / 3.0
    conf = np.where(is_ship, conf_ship, conf_person)

    keep = conf >= max(min_confidence, 1e-6)
    if not keep.any():
        return out
    order = np.flatnonzero(keep)[np.argsort(-conf[keep], kind="stable")][:max_detections]
    k = len(order)
    # box without the dilation rim (at least 1 px)
    bwk = np.maximum(bw[order] - 2.0, 1.0)
    bhk = np.maximum(bh[order] - 2.0, 1.0)
    uc = x0[order] + bw[order] / 2.0
    vc = y0[order] + bh[order] / 2.0
    out[:k, 0] = is_ship[order]
    out[:k, 1] = conf[order]
    out[:k, 2] = uc
    out[:k, 3] = vc
    out[:k, 4] = bwk
    out[:k, 5] = bhk
    out[:k, 6] = assign_object_ids(uc, vc, bw[order], bh[order], scene, margin=0.0, class_ids=is_ship[order].astype(np.int64))
    return out


def assign_object_ids(
    u: np.ndarray,
    v: np.ndarray,
    box_w: np.ndarray,
    box_h: np.ndarray,
    scene: CameraScene,
    margin: float = 1.0,
    class_ids: np.ndarray | None = None,
) -> np.ndarray:
    """Label boxes with the true object they contain: the object whose projected position lies inside the
    box (plus ``margin`` pixels) nearest to the box centre, else -1 (a false positive). With ``class_ids``
    (the boxes' classes), objects of the box's class come first (a ship box that also holds a swimmer in
    its wake is the ship's).

    Bookkeeping only (the detector itself never looks at the truth). Returns float (k,) object ids.
    """
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    k = len(u)
    if k == 0 or len(scene.object_positions) == 0:
        return np.full(k, -1.0)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    true_uv = project_to_pixels(scene.object_positions, scene.uav_position, scene.fov_deg, scene.image_size)
    du = true_uv[None, :, 0] - u[:, None]
    dv = true_uv[None, :, 1] - v[:, None]
    half_w = np.asarray(box_w, dtype=np.float64).reshape(-1, 1) / 2.0 + margin
    half_h = np.asarray(box_h, dtype=np.float64).reshape(-1, 1) / 2.0 + margin
    dist = du**2 + dv**2
    if class_ids is not None:
        mismatch = np.asarray(class_ids).reshape(-1, 1) != scene.object_classes[None, :]
        dist = dist + np.where(mismatch, 1e12, 0.0)
    dist = np.where((np.abs(du) <= half_w) & (np.abs(dv) <= half_h), dist, np.inf)
    nearest = np.argmin(dist, axis=1)
    return np.where(np.isfinite(dist[np.arange(k), nearest]), nearest, -1).astype(np.float64)
