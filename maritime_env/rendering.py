"""OpenCV renderer for the nadir UAV camera, the mission map, and annotated frames.

This module draws what a UAV's downward-looking camera sees over the open sea: a wave field with
slope shading, sun glint, whitecaps, a ship with its wake, persons in water (orange life jackets),
then the atmosphere (fog as Koschmieder airlight along the per-pixel slant range) and rain
(streaks and a contrast loss). It imports only numpy, OpenCV and :mod:`maritime_env.camera`, so it
works without the rest of ``maritime_env`` (no simulator, no detector).

Camera model (fixed for the whole project, defined in :mod:`maritime_env.camera`): nadir camera at
``(x, y, z)`` (metres, ``z`` = altitude above sea), horizontal field of view ``fov``, image
``(w, h)`` pixels, square pixels::

    GSD [m/px] = 2 z tan(fov / 2) / w
    u = w / 2 + (X - x) / GSD        (u along world +x, column index)
    v = h / 2 + (Y - y) / GSD        (v along world +y, row index)

Pixel ``(row j, column i)`` covers ``u in [i, i + 1)``, so its centre is at ``u = i + 0.5``.

Speed: everything that depends only on ``(image_size, fov)`` (pixel offsets, slant-range factor,
view directions, noise textures) is computed once and cached. The sea (waves, glint, whitecaps,
wakes, fog) is smooth on the pixel scale and is computed on a grid of half the resolution, then
upsampled bilinearly; sensor noise, rain streaks, persons and small ships are drawn at full
resolution. The wave field is separable in the pixel coordinates (a plane wave's phase is linear
in ``u`` and ``v``), so height and both slopes of all components come out of one small matrix
product; the sea colour is a second small product of five per-cell basis planes (fog
transmittance, shading, whitecap/wake foam, glint, 1) with a colour matrix. Objects are
composited only inside their bounding boxes, with exact box-filter coverage, so a sub-pixel
person still tints its pixel by its area fraction and detectability falls smoothly with altitude.
``benchmarks/render_throughput.py`` measures the rate (results in ``benchmarks/results``).

Physical choices (documented, not measured): sea colour deep blue-teal with slope shading along a
colour direction of equal red and blue weight; glint where the resolved slope matches the slope
that mirrors the sun into the camera, with a Cox-Munk-like tolerance (calm-sea mean square slope
0.004 plus the variance of unresolved waves); whitecaps on crests with the area fraction
``whitecap_fraction``; fog ``pixel = t * scene + (1 - t) * airlight``, ``t = exp(-beta R)``;
rain streaks (faint, near the lens, not fogged) and a contrast loss of ``0.4 * rain`` towards grey;
sensor noise 2 DN per channel.

Public API
----------
- :class:`CameraScene`: everything needed to draw one frame (validated on construction).
- :func:`render_camera_frame`: the RGB uint8 camera frame.
- :func:`annotate_frame`: boxes and ``p(o)=0.80`` labels, green above a threshold, red below.
- :func:`render_mission_map`, :func:`compose_render`: the top-down map and the composite view.
- :func:`ground_sampling_distance`, :func:`project_to_pixels`: the camera model, re-exported from
  :mod:`maritime_env.camera`.
- :func:`configure_opencv_threads`: the first render or detection sets OpenCV single-threaded for
  the process (faster at these image sizes); call this first to choose otherwise.
"""

from __future__ import annotations

import functools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from maritime_env import camera
from maritime_env.camera import ground_sampling_distance, project_to_pixels

__all__ = [
    "CLASS_NAMES",
    "CameraScene",
    "annotate_frame",
    "compose_render",
    "configure_opencv_threads",
    "ground_sampling_distance",
    "project_to_pixels",
    "render_camera_frame",
    "render_mission_map",
]

#: Class names by class_id (shared interface: 0 person in water, 1 ship).
CLASS_NAMES: tuple[str, ...] = ("person", "ship")

# --- colours (RGB, 0-255) ------------------------------------------------------------------
# The sea's wave shading is deliberately along a direction with equal red and blue weights
# (SEA_SHADE): the image detector's "life-jacket" colour axis is orthogonal to it and to white,
# so wave shading, whitecaps and fog do not look orange (see image_detector.py).
SEA_BASE = np.array([16.0, 52.0, 76.0])
SEA_SHADE = np.array([14.0, 22.0, 14.0])  # colour change per unit of slope shading
WHITECAP_COLOUR = np.array([228.0, 236.0, 238.0])
GLINT_COLOUR = np.array([255.0, 250.0, 232.0])
FOG_COLOUR = np.array([196.0, 202.0, 208.0])  # airlight
_FOG_COLOUR_32 = FOG_COLOUR.astype(np.float32)
RAIN_GREY = 150.0
JACKET_COLOUR = np.array([250.0, 92.0, 18.0])  # life-jacket orange
SPLASH_COLOUR = np.array([215.0, 228.0, 232.0])
HULL_COLOUR = np.array([58.0, 60.0, 66.0])
DECK_COLOUR = np.array([168.0, 166.0, 160.0])
SUPERSTRUCTURE_COLOUR = np.array([236.0, 236.0, 230.0])
WAKE_COLOUR = np.array([222.0, 232.0, 235.0])

# colour matrix of the sea basis planes (t, t s (1-a), t a_w, t a_g, 1), see render_camera_frame
_COLOUR_MATRIX = np.stack(
    [SEA_BASE - FOG_COLOUR, SEA_SHADE, WHITECAP_COLOUR - SEA_BASE, GLINT_COLOUR - SEA_BASE, FOG_COLOUR], axis=1
).astype(np.float32)

# --- sea model -----------------------------------------------------------------------------
# A few directional components around the dominant wave: relative wavelength, direction offset
# (rad), relative amplitude and a fixed phase. Deep-water dispersion w = sqrt(g k).
_WAVE_REL_LENGTH = np.array([1.0, 0.71, 0.53, 0.37, 0.23])
_WAVE_DIR_OFFSET = np.array([0.0, 0.45, -0.6, 1.0, -1.3])
_WAVE_REL_AMPLITUDE = np.array([1.0, 0.6, 0.42, 0.26, 0.15])
_WAVE_PHASE = np.array([0.0, 1.7, 4.1, 2.6, 5.3])
_GRAVITY = 9.81
_MAX_STEEPNESS = 0.44  # k a clamp (breaking limit), as in the drift model
_SHADE_SLOPE = 0.12  # slope that gives one unit of shading
_NOISE_SIGMA = 2.0  # sensor noise, DN
_GLINT_BASE_SLOPE_VAR = 0.004  # Cox-Munk calm-sea mean square slope, unresolved capillaries
_WHITECAP_PATCH_M = 2.5  # typical whitecap patch size
_NOISE_PAD = 40  # the noise texture is this many pixels larger than the image in each direction
_RAIN_STREAK_DN = 14.0  # peak brightness of a rain streak at rain = 1
SEA_SUBSAMPLE = 2  # the sea is computed on a grid this many times coarser, then upsampled


def _check_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> float:
    value = float(value)
    bad = not math.isfinite(value) or value > high or (value <= low if low_open else value < low)
    if bad:
        bracket = "(" if low_open else "["
        raise ValueError(f"CameraScene.{name}={value!r} is outside the allowed range {bracket}{low}, {high}]")
    return value


@dataclass
class CameraScene:
    """Everything the renderer needs to draw one nadir camera frame.

    :param uav_position: ``(3,)`` UAV pose ``(x, y, z)`` in metres; ``z`` is the altitude above the sea, > 0.
    :param fov_deg: horizontal field of view in degrees, in (0, 170].
    :param image_size: ``(width, height)`` in pixels, each in [8, 4096].
    :param object_positions: ``(O, 2)`` object positions ``(X, Y)`` in metres.
    :param object_classes: ``(O,)`` class ids, 0 person in water, 1 ship.
    :param object_sizes: ``(O, 2)`` ``(length, width)`` in metres, > 0 (a person's "length" is the
        extent along its heading; a ship's length is bow to stern).
    :param object_headings: ``(O,)`` headings in radians (bow direction ``(cos, sin)`` in world x, y).
    :param object_visible_fraction: ``(O,)`` in [0, 1]: the part of a person above the water (wave
        troughs hide persons); it scales the drawn area. Ships use it as well (1 = fully visible).
    :param wave_length: dominant wave length in cm (the paper's Unreal units; the paper's range is
        521-6000), in (0, 100000].
    :param wave_amplitude: dominant wave amplitude in cm (paper: 4-80), in [0, 1000]; the wave height is
        twice the amplitude. Steepness is clamped to ``k a <= 0.44``.
    :param time_s: simulation time in seconds (sets the wave phase).
    :param extinction_per_m: total atmospheric extinction coefficient beta in 1/m (fog + rain; visibility
        ``V = 3.912 / beta``), in [0, 10]. Contrast transmittance is ``exp(-beta R)`` along the slant range R.
    :param rain: rain slider in [0, 1]: streaks and a contrast loss (the extinction of rain belongs in
        ``extinction_per_m``).
    :param whitecap_fraction: fraction of the sea surface covered by whitecaps, in [0, 1].
    :param glint_strength: strength of the sun glint in [0, 1] (0 = overcast).
    :param sun_azimuth: sun azimuth in radians, measured in the world x-y plane from +x towards +y.
    :param sun_elevation: sun elevation above the horizon in radians, in (0, pi/2]. Glint appears where the
        wave slope turns the camera's view ray towards the sun (about ``z / tan(elevation)`` from nadir).
    :param wave_direction: direction the dominant waves travel, radians in the world x-y plane.
    """

    uav_position: np.ndarray
    fov_deg: float = 90.0
    image_size: tuple[int, int] = (256, 144)
    object_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    object_classes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    object_sizes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    object_headings: np.ndarray = field(default_factory=lambda: np.zeros(0))
    object_visible_fraction: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wave_length: float = 2000.0
    wave_amplitude: float = 20.0
    time_s: float = 0.0
    extinction_per_m: float = 0.0
    rain: float = 0.0
    whitecap_fraction: float = 0.0
    glint_strength: float = 0.5
    sun_azimuth: float = 0.8
    sun_elevation: float = 1.1
    wave_direction: float = 0.3

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check and normalise every field; raise ``ValueError`` naming the field, value and allowed range."""
        pos = np.asarray(self.uav_position, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"CameraScene.uav_position={self.uav_position!r} must be a finite (3,) array (x, y, z) in metres")
        if pos[2] <= 0.0:
            raise ValueError(f"CameraScene.uav_position altitude z={pos[2]!r} must be > 0 m")
        self.uav_position = pos
        self.fov_deg = _check_range("fov_deg", self.fov_deg, 0.0, 170.0, low_open=True)
        try:
            w, h = (int(s) for s in self.image_size)
        except (TypeError, ValueError):
            raise ValueError(f"CameraScene.image_size={self.image_size!r} must be (width, height) integers") from None
        if not (8 <= w <= 4096 and 8 <= h <= 4096):
            raise ValueError(f"CameraScene.image_size={self.image_size!r}: width and height must be in [8, 4096]")
        self.image_size = (w, h)

        positions = np.asarray(self.object_positions, dtype=np.float64)
        if positions.size == 0:
            positions = np.zeros((0, 2))
        elif positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"CameraScene.object_positions has shape {positions.shape}, expected (O, 2)")
        n_obj = len(positions)
        if not np.all(np.isfinite(positions)):
            raise ValueError("CameraScene.object_positions must be finite")
        self.object_positions = positions

        def per_object(name: str, value: object, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
            arr: np.ndarray = np.asarray(value, dtype=dtype)
            if arr.size == 0 and n_obj == 0:
                return arr.reshape(shape)
            if arr.shape != shape:
                raise ValueError(f"CameraScene.{name} has shape {arr.shape}, expected {shape} (one entry per object)")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"CameraScene.{name}={arr!r} must be finite")
            return arr

        classes = per_object("object_classes", self.object_classes, np.float64, (n_obj,))
        if np.any((classes != 0) & (classes != 1)):
            raise ValueError(f"CameraScene.object_classes={classes!r}: allowed values are 0 (person in water) and 1 (ship)")
        self.object_classes = classes.astype(np.int64)
        sizes = per_object("object_sizes", self.object_sizes, np.float64, (n_obj, 2))
        if np.any(sizes <= 0.0):
            raise ValueError(f"CameraScene.object_sizes={sizes!r}: lengths and widths must be > 0 m")
        self.object_sizes = sizes
        self.object_headings = per_object("object_headings", self.object_headings, np.float64, (n_obj,))
        visible = per_object("object_visible_fraction", self.object_visible_fraction, np.float64, (n_obj,))
        if np.any((visible < 0.0) | (visible > 1.0)):
            raise ValueError(f"CameraScene.object_visible_fraction={visible!r} must be in [0, 1]")
        self.object_visible_fraction = visible

        self.wave_length = _check_range("wave_length", self.wave_length, 0.0, 1e5, low_open=True)
        self.wave_amplitude = _check_range("wave_amplitude", self.wave_amplitude, 0.0, 1000.0)
        self.time_s = _check_range("time_s", self.time_s, -1e12, 1e12)
        self.extinction_per_m = _check_range("extinction_per_m", self.extinction_per_m, 0.0, 10.0)
        self.rain = _check_range("rain", self.rain, 0.0, 1.0)
        self.whitecap_fraction = _check_range("whitecap_fraction", self.whitecap_fraction, 0.0, 1.0)
        self.glint_strength = _check_range("glint_strength", self.glint_strength, 0.0, 1.0)
        self.sun_azimuth = _check_range("sun_azimuth", self.sun_azimuth, -1e6, 1e6)
        self.sun_elevation = _check_range("sun_elevation", self.sun_elevation, 0.0, math.pi / 2, low_open=True)
        self.wave_direction = _check_range("wave_direction", self.wave_direction, -1e6, 1e6)

    @property
    def gsd(self) -> float:
        """Ground sampling distance in metres per pixel."""
        return float(ground_sampling_distance(self.uav_position[2], self.fov_deg, self.image_size[0]))


class _Geometry:
    """Per-(image_size, fov) grids and textures, computed once (see :func:`_geometry`).

    The sea (waves, glint, whitecaps, fog) is smooth on the pixel scale, so it is computed on a grid
    of half the resolution (``SEA_SUBSAMPLE``) and upsampled bilinearly; sensor noise, rain streaks
    and the objects are drawn at full resolution.
    """

    def __init__(self, width: int, height: int, fov_deg: float) -> None:
        self.width, self.height = width, height
        self.tan_half = camera.tan_half_fov(fov_deg)
        self.tau = camera.gsd_per_altitude(fov_deg, width)  # GSD / z
        # full-resolution slant-range factor (for objects): R = z * slant_factor
        du = np.arange(width) + 0.5 - width / 2.0
        dv = np.arange(height) + 0.5 - height / 2.0
        self.slant_factor = np.sqrt(1.0 + (du[None, :] ** 2 + dv[:, None] ** 2) * self.tau**2).astype(np.float32)
        # low-resolution sea grid: cell i covers full-res pixels s*i .. s*i+s-1, centre at u = s*i + s/2
        sub = SEA_SUBSAMPLE if min(width, height) >= 32 else 1
        self.sub = sub
        self.lo_width, self.lo_height = -(-width // sub), -(-height // sub)
        self.du = (sub * (np.arange(self.lo_width) + 0.5) - width / 2.0).astype(np.float32)
        self.dv = (sub * (np.arange(self.lo_height) + 0.5) - height / 2.0).astype(np.float32)
        rho2 = (self.du[None, :] ** 2 + self.dv[:, None] ** 2) * self.tau**2
        lo_slant = np.sqrt(1.0 + rho2)
        self.lo_slant = lo_slant.astype(np.float32)
        self.neg_slant_factor = -self.lo_slant
        # view direction (sea point -> camera) is (-du tau, -dv tau, 1) / norm
        self.view_x = (-self.du[None, :] * self.tau / lo_slant).astype(np.float32)
        self.view_y = (-self.dv[:, None] * self.tau / lo_slant).astype(np.float32)
        self.view_z = (1.0 / lo_slant).astype(np.float32)
        n_lo = self.lo_width * self.lo_height
        self.basis = np.empty((5, n_lo), dtype=np.float32)  # scratch: per-cell colour basis planes (last = 1)
        self.basis[4] = 1.0

        tex_rng = np.random.default_rng(12345)  # fixed: textures are part of the model, offsets come from the caller's rng
        th, tw = 2 * height + 8, 2 * width + 8
        # independent per channel; kept small (offsets < _NOISE_PAD) so the per-frame window stays in cache
        self.noise_tex = (
            tex_rng.standard_normal((height + _NOISE_PAD, width + _NOISE_PAD, 3)).astype(np.float32) * _NOISE_SIGMA
        )
        lh, lw = 2 * self.lo_height + 8, 2 * self.lo_width + 8
        blobs = cv2.GaussianBlur(tex_rng.standard_normal((lh, lw)).astype(np.float32), (0, 0), 0.9)
        self.blob_tex = ((blobs - blobs.mean()) / blobs.std()).astype(np.float32)  # ~N(0, 1) whitecap and wake foam
        sparkle = tex_rng.standard_normal((lh, lw)).astype(np.float32) ** 2
        self.sparkle_tex = (sparkle / sparkle.mean()).astype(np.float32)  # mean 1, heavy-tailed speckle
        streaks = np.zeros((th, tw), dtype=np.float32)
        n_streaks = max(8, (th * tw) // 900)
        x0 = tex_rng.uniform(0, tw, n_streaks)
        y0 = tex_rng.uniform(0, th, n_streaks)
        lengths = tex_rng.uniform(0.03, 0.07, n_streaks) * max(th, tw)
        for xs, ys, ln in zip(x0, y0, lengths, strict=False):
            cv2.line(streaks, (int(xs), int(ys)), (int(xs + 0.25 * ln), int(ys + ln)), 1.0, 1, cv2.LINE_AA)
        # faint motion-blurred drops near the lens (not fogged); their main effect is the contrast loss
        self.streak_tex = np.repeat((cv2.GaussianBlur(streaks, (0, 0), 0.7) * _RAIN_STREAK_DN)[:, :, None], 3, axis=2)
        self._sun_cache: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}

    def glint_slopes(self, azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel surface slope (d eta/dx, d eta/dy) that reflects the sun into the camera."""
        key = (round(azimuth, 4), round(elevation, 4))
        cached = self._sun_cache.get(key)
        if cached is None:
            ce = math.cos(elevation)
            sx, sy, sz = ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation)
            nz = self.view_z + sz
            cached = ((-(self.view_x + sx) / nz).astype(np.float32), (-(self.view_y + sy) / nz).astype(np.float32))
            if len(self._sun_cache) > 64:
                self._sun_cache.clear()
            self._sun_cache[key] = cached
        return cached


_OPENCV_THREADS_CONFIGURED = False


def configure_opencv_threads(n_threads: int | None = 1) -> None:
    """Set OpenCV's thread count for this process (``None``: leave it alone), once and for all.

    The renderer and the image detector work on images of ~36k pixels, where OpenCV's thread pool
    costs more than it saves: on the loaded 2-core development machine its parallel
    connected-components labelling ran ~4x slower than the sequential one, and switching the pool
    off and on around each call cost 0.2-0.4 ms. So on their first call, unless this function was
    called before, they set OpenCV single-threaded for the process (RL environments usually run one
    per core anyway; SB3's Atari wrappers likewise switch OpenCL off globally). Call
    ``configure_opencv_threads(None)`` first to keep your own setting.
    """
    global _OPENCV_THREADS_CONFIGURED
    _OPENCV_THREADS_CONFIGURED = True
    if n_threads is not None:
        cv2.setNumThreads(int(n_threads))


def _ensure_opencv_threads() -> None:
    if not _OPENCV_THREADS_CONFIGURED:
        configure_opencv_threads(1)


@functools.lru_cache(maxsize=16)
def _geometry(width: int, height: int, fov_deg: float) -> _Geometry:
    return _Geometry(width, height, fov_deg)


@functools.lru_cache(maxsize=256)
def _normal_quantile(p: float) -> float:
    return statistics.NormalDist().inv_cdf(min(max(p, 1e-9), 1.0 - 1e-9))


# --- sea -----------------------------------------------------------------------------------


def _wave_fields(scene: CameraScene, geo: _Geometry, gsd: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Height (m) and both slopes of the resolved wave field at the pixel centres, shape (h, w) each.

    Each component's phase k d.(X, Y) - w t + phi is linear in the pixel offsets, so
    cos/sin(A(u) + B(v)) splits into outer products and all components of all three fields are one
    (3h, 2N) @ (2N, w) product. Components shorter than a few pixels are attenuated by the pixel's
    box filter (characteristic function ~ exp(-(k GSD)^2 / 24)); their slope variance is returned as
    unresolved roughness (it widens the glint).
    """
    x, y, _ = scene.uav_position
    lam = scene.wave_length / 100.0 * _WAVE_REL_LENGTH
    k = 2.0 * np.pi / lam
    amp = scene.wave_amplitude / 100.0 * _WAVE_REL_AMPLITUDE
    amp = np.minimum(amp, _MAX_STEEPNESS / k)
    theta = scene.wave_direction + _WAVE_DIR_OFFSET
    dx, dy = np.cos(theta), np.sin(theta)
    omega = np.sqrt(_GRAVITY * k)
    resolved = np.exp(-((k * gsd * geo.sub) ** 2) / 24.0)  # box filter of one sea cell
    a_res = amp * resolved
    unresolved_slope_var = float(np.sum((amp * k) ** 2 * (1.0 - resolved**2)) / 2.0)
    height_sigma = float(np.sqrt(np.sum(a_res**2) / 2.0))

    phase0 = k * (dx * x + dy * y) - omega * scene.time_s + _WAVE_PHASE
    col_phase = (k * dx * gsd)[:, None] * geo.du[None, :] + phase0[:, None]  # (N, w)
    row_phase = (k * dy * gsd)[:, None] * geo.dv[None, :]  # (N, h)
    cos_a, sin_a = np.cos(col_phase), np.sin(col_phase)
    cos_b, sin_b = np.cos(row_phase), np.sin(row_phase)
    n_comp = len(k)
    h = geo.lo_height
    left = np.empty((3 * h, 2 * n_comp))
    # eta = sum a sin(A + B) = sum a (sinA cosB + cosA sinB)
    left[:h, :n_comp] = (a_res[:, None] * sin_b).T  # multiplies cosA
    left[:h, n_comp:] = (a_res[:, None] * cos_b).T  # multiplies sinA
    # d eta / dX_j = sum a k d_j cos(A + B) = sum a k d_j (cosA cosB - sinA sinB)
    for j, d in enumerate((dx, dy)):
        g = a_res * k * d
        left[(j + 1) * h : (j + 2) * h, :n_comp] = (g[:, None] * cos_b).T
        left[(j + 1) * h : (j + 2) * h, n_comp:] = -(g[:, None] * sin_b).T
    right = np.concatenate([cos_a, sin_a], axis=0)  # (2N, w)
    fields = _matmul(left.astype(np.float32), right.astype(np.float32)).reshape(3, h, geo.lo_width)
    return fields[0], fields[1], fields[2], height_sigma, unresolved_slope_var


_MAX_GEMM_MACS = 1 << 18  # below OpenBLAS's multithreading threshold


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b in chunks small enough that BLAS stays single-threaded.

    Multithreaded BLAS on these small products costs more than it saves, and on a loaded machine a
    descheduled BLAS thread stalls the whole product for milliseconds.
    """
    m, k = a.shape
    n = b.shape[1]
    if m * k * n <= _MAX_GEMM_MACS:
        return a @ b
    out = np.empty((m, n), dtype=np.result_type(a, b))
    if m >= n:
        step = max(1, _MAX_GEMM_MACS // (k * n))
        for i in range(0, m, step):
            np.matmul(a[i : i + step], b, out=out[i : i + step])
    else:
        step = max(1, _MAX_GEMM_MACS // (k * m))
        for j in range(0, n, step):
            np.matmul(a, b[:, j : j + step], out=out[:, j : j + step])
    return out


def _texture_window(tex: np.ndarray, offset: tuple[int, int], h: int, w: int) -> np.ndarray:
    return tex[offset[0] : offset[0] + h, offset[1] : offset[1] + w]


# --- objects -------------------------------------------------------------------------------


def _clip01(x: np.ndarray) -> np.ndarray:
    """In-place clip to [0, 1] with two ufunc calls (np.clip's Python wrapper costs more at these sizes)."""
    np.maximum(x, 0.0, out=x)
    return np.minimum(x, 1.0, out=x)


def _box_overlap(a: np.ndarray, half_len: np.ndarray | float, gsd: float) -> np.ndarray:
    """Fraction of a pixel (side gsd, centred at a) that lies inside [-half_len, half_len] (1-D box filter).

    The product of two such overlaps in the object's frame is the pixel's area coverage by a
    rectangle (exact when the rectangle is aligned with the pixel grid, close otherwise): its sum
    over pixels is the object's area in pixels, so a sub-pixel object tints its pixel by its area.
    """
    half_px = 0.5 * gsd
    out = np.minimum(a + half_px, half_len)
    out -= np.maximum(a - half_px, -half_len)
    np.maximum(out, 0.0, out=out)  # never above gsd: (a + g/2) - (a - g/2) = g
    out *= 1.0 / gsd
    return out


def _window(
    u_lo: float, u_hi: float, v_lo: float, v_hi: float, size: tuple[int, int], sub: int = 1
) -> tuple[slice, slice] | None:
    """Grid cells (rows, cols) covering full-resolution pixel coordinates [u_lo, u_hi] x [v_lo, v_hi] plus a margin,
    on a grid ``sub`` times coarser than the image (``size`` = that grid's (width, height))."""
    w, h = size
    i0, i1 = max(math.floor((u_lo - 1.5) / sub), 0), min(math.ceil((u_hi + 1.5) / sub), w)
    j0, j1 = max(math.floor((v_lo - 1.5) / sub), 0), min(math.ceil((v_hi + 1.5) / sub), h)
    if i0 >= i1 or j0 >= j1:
        return None
    return slice(j0, j1), slice(i0, i1)


def _patch_transmittance(geo: _Geometry, rows: slice, cols: slice, beta_z: float) -> np.ndarray | None:
    if beta_z <= 0.0:
        return None
    return np.exp(geo.slant_factor[rows, cols] * np.float32(-beta_z))


def _composite(region: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], transmittance: np.ndarray | None) -> None:
    """Paint ``layers`` (coverage, colour), bottom first, over an RGB (ph, pw, 3) region, seen through the fog.

    Equivalent to blending them one after the other ("over"), folded into one pass per channel:
    region <- region * prod(1 - a_l) + sum_l w_l seen_l, with w_l = a_l prod_{m > l}(1 - a_m) and
    seen_l = air + t (colour_l - air).
    """
    top = layers[-1][0]
    remaining = 1.0 - top
    weights = [top]
    for coverage, _ in reversed(layers[:-1]):
        weights.append(coverage * remaining)
        remaining *= 1.0 - coverage
    weights.reverse()
    weighted = [(wt, colour) for wt, (_, colour) in zip(weights, layers, strict=True)]
    _composite_weights(region, remaining, weighted, transmittance)


def _grid_frame(
    rows: slice, cols: slice, uc: float, vc: float, ch: float, sh: float, gsd: float, sub: int
) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of a grid window (``sub`` pixels per cell) in an object's frame: a along the heading, c across (m)."""
    scale = np.float32(gsd * sub)
    ox = ((np.arange(cols.start, cols.stop, dtype=np.float32) + np.float32(0.5 - uc / sub)) * scale)[None, :]
    oy = ((np.arange(rows.start, rows.stop, dtype=np.float32) + np.float32(0.5 - vc / sub)) * scale)[:, None]
    return ox * np.float32(ch) + oy * np.float32(sh), oy * np.float32(ch) - ox * np.float32(sh)


def _ship_window(
    a_lo: float,
    a_hi: float,
    c_half_lo: float,
    c_half_hi: float,
    uc: float,
    vc: float,
    ch: float,
    sh: float,
    inv_gsd: float,
    size: tuple[int, int],
    sub: int,
) -> tuple[slice, slice] | None:
    # corners (a, c) of the trapezoid a in [a_lo, a_hi], |c| <= c_half at each end; u = a ch - c sh, v = a sh + c ch
    us, vs = [], []
    for a, c in ((a_lo, c_half_lo), (a_lo, -c_half_lo), (a_hi, c_half_hi), (a_hi, -c_half_hi)):
        us.append((a * ch - c * sh) * inv_gsd)
        vs.append((a * sh + c * ch) * inv_gsd)
    return _window(uc + min(us), uc + max(us), vc + min(vs), vc + max(vs), size, sub)


_WAKE_LENGTH = 2.0  # wake length in ship lengths
_WAKE_SPREAD = 0.14  # tan of the wake's half-angle (~8 degrees)
_SHIP_LOW_RES_PX = 40.0  # ships longer than this (pixels) are drawn on the half-resolution sea grid


def _object_centres(scene: CameraScene, gsd: float) -> np.ndarray:
    w, h = scene.image_size
    x, y, _ = scene.uav_position
    return np.stack(
        [w / 2.0 + (scene.object_positions[:, 0] - x) / gsd, h / 2.0 + (scene.object_positions[:, 1] - y) / gsd], axis=1
    )


def _add_wakes(foam: np.ndarray, scene: CameraScene, gsd: float, geo: _Geometry, offsets: np.ndarray) -> None:
    """Add ship wakes (turbulent foam behind the stern, widening and fading downstream) to the sea's
    whitecap plane on the coarse grid; the foam is then shaded, fogged and glint-masked like whitecaps."""
    centres = _object_centres(scene, gsd)
    inv_gsd = 1.0 / gsd
    sub = geo.sub
    size_lo = (geo.lo_width, geo.lo_height)
    cell = gsd * sub
    for (uc, vc), cls, size, heading, visible in zip(
        centres, scene.object_classes, scene.object_sizes, scene.object_headings, scene.object_visible_fraction, strict=False
    ):
        if cls != 1 or visible <= 0.0:
            continue
        length, width = float(size[0]), float(size[1])
        half_l, w0 = 0.5 * length, 0.4 * width
        wake_len = _WAKE_LENGTH * length
        ch, sh = math.cos(heading), math.sin(heading)
        win = _ship_window(
            -half_l - wake_len, -half_l, w0 + _WAKE_SPREAD * wake_len, w0, uc, vc, ch, sh, inv_gsd, size_lo, sub
        )
        if win is None:
            continue
        rows, cols = win
        a, c = _grid_frame(rows, cols, uc, vc, ch, sh, gsd, sub)
        behind = np.maximum(-a - np.float32(half_l), 0.0)
        wake = _box_overlap(c, behind * np.float32(_WAKE_SPREAD) + np.float32(w0), cell)
        wake *= _box_overlap(a + np.float32(half_l + 0.5 * wake_len), 0.5 * wake_len, cell)
        behind *= np.float32(-1.0 / (0.45 * wake_len))
        wake *= np.exp(behind, out=behind)
        texture = _texture_window(
            geo.blob_tex,
            (int(offsets[4]) % (geo.lo_height + 8), int(offsets[5]) % (geo.lo_width + 8)),
            geo.lo_height,
            geo.lo_width,
        )
        wake *= _clip01(texture[rows, cols] * np.float32(0.25) + np.float32(0.75))
        wake *= np.float32(0.75 * visible)
        region = foam[rows, cols]
        region += wake * (1.0 - region)


def _draw_ship_hull(
    planes: np.ndarray,
    uc: float,
    vc: float,
    heading: float,
    length: float,
    width: float,
    gsd: float,
    sub: int,
    slant: np.ndarray,
    beta_z: float,
    visible: float,
) -> None:
    """Hull with a pointed bow (half-width tapers over the forward 30 %), deck, and a white bridge aft, on a grid
    of ``sub`` pixels per cell (``planes`` and the slant-range factor ``slant`` of that grid)."""
    half_l, half_w = 0.5 * length, 0.5 * width
    ch, sh = math.cos(heading), math.sin(heading)
    size = (planes.shape[1], planes.shape[0])
    win = _ship_window(-half_l, half_l, half_w, half_w, uc, vc, ch, sh, 1.0 / gsd, size, sub)
    if win is None:
        return
    rows, cols = win
    a, c = _grid_frame(rows, cols, uc, vc, ch, sh, gsd, sub)
    cell = gsd * sub
    taper = np.sqrt(_clip01((np.float32(half_l) - a) * np.float32(1.0 / (0.3 * length))))
    vis = np.float32(visible)
    hull = _box_overlap(a, half_l, cell) * _box_overlap(c, taper * np.float32(half_w), cell)
    hull *= vis
    deck = _box_overlap(a + np.float32(0.02 * length), 0.44 * length, cell) * _box_overlap(
        c, taper * np.float32(0.78 * half_w), cell
    )
    deck *= vis
    bridge = _box_overlap(a + np.float32(0.27 * length), 0.12 * length, cell) * _box_overlap(c, 0.6 * half_w, cell)
    bridge *= vis
    t_patch = np.exp(slant[rows, cols] * np.float32(-beta_z)) if beta_z > 0.0 else None
    _composite(planes[rows, cols], [(hull, HULL_COLOUR), (deck, DECK_COLOUR), (bridge, SUPERSTRUCTURE_COLOUR)], t_patch)


def _large_ships(scene: CameraScene, gsd: float) -> np.ndarray:
    return (scene.object_classes == 1) & (scene.object_sizes[:, 0] / gsd > _SHIP_LOW_RES_PX)


def _draw_objects(planes: np.ndarray, scene: CameraScene, gsd: float, geo: _Geometry, skip: np.ndarray) -> None:
    """Full-resolution objects: persons (all at once), and ships not already drawn on the coarse grid (``skip``)."""
    beta_z = scene.extinction_per_m * scene.uav_position[2]
    centres = _object_centres(scene, gsd)
    visible = scene.object_visible_fraction
    ships = np.flatnonzero((scene.object_classes == 1) & (visible > 0.0) & ~skip)
    for i in ships:
        size = scene.object_sizes[i]
        _draw_ship_hull(
            planes,
            centres[i, 0],
            centres[i, 1],
            float(scene.object_headings[i]),
            float(size[0]),
            float(size[1]),
            gsd,
            1,
            geo.slant_factor,
            beta_z,
            float(visible[i]),
        )
    persons = np.flatnonzero((scene.object_classes == 0) & (visible > 0.0))
    if len(persons):
        _draw_persons(planes, centres[persons], scene.object_sizes[persons], visible[persons], gsd, geo, beta_z)


def _draw_persons(
    planes: np.ndarray, centres: np.ndarray, sizes: np.ndarray, visible: np.ndarray, gsd: float, geo: _Geometry, beta_z: float
) -> None:
    """Persons in water, vectorised over persons: roughly round from above, drawn axis-aligned as the
    area-equivalent box of the visible ellipse (head and life jacket) over a faint splash ring, with
    separable box-filter coverage in a K x K window around each."""
    h, w = planes.shape[:2]
    n = len(centres)
    reach = 1.1 * float(sizes.max()) / gsd
    k = math.ceil(2.0 * reach) + 4
    start = np.floor(centres - k / 2.0).astype(np.int64)  # (n, 2) window origin (u, v)
    offs = np.arange(k, dtype=np.float32)
    # pixel-centre offsets from each person, metres: (n, k) along u and along v
    ox = (start[:, 0:1] + offs[None, :] + np.float32(0.5) - centres[:, 0:1].astype(np.float32)) * np.float32(gsd)
    oy = (start[:, 1:2] + offs[None, :] + np.float32(0.5) - centres[:, 1:2].astype(np.float32)) * np.float32(gsd)
    length = sizes[:, 0:1].astype(np.float32)
    width = sizes[:, 1:2].astype(np.float32)
    scale = np.sqrt(visible * (math.pi / 4.0)).astype(np.float32)[:, None]
    splash = _box_overlap(oy, 1.1 * width, gsd)[:, :, None] * _box_overlap(ox, 1.1 * length, gsd)[:, None, :]
    splash *= np.float32(0.22)
    body = _box_overlap(oy, 0.5 * width * scale, gsd)[:, :, None] * _box_overlap(ox, 0.5 * length * scale, gsd)[:, None, :]
    # "over" compositing of splash then body: weights and what remains of the sea
    w_splash = splash * (1.0 - body)
    remaining = (1.0 - splash) * (1.0 - body)
    for p in range(n):
        u0, v0 = int(start[p, 0]), int(start[p, 1])
        i0, i1, j0, j1 = max(u0, 0), min(u0 + k, w), max(v0, 0), min(v0 + k, h)
        if i0 >= i1 or j0 >= j1:
            continue
        win = (slice(j0 - v0, j1 - v0), slice(i0 - u0, i1 - u0))
        rows, cols = slice(j0, j1), slice(i0, i1)
        t_patch = _patch_transmittance(geo, rows, cols, beta_z)
        _composite_weights(
            planes[rows, cols], remaining[p][win], [(w_splash[p][win], SPLASH_COLOUR), (body[p][win], JACKET_COLOUR)], t_patch
        )


def _composite_weights(
    region: np.ndarray, remaining: np.ndarray, weighted: list[tuple[np.ndarray, np.ndarray]], transmittance: np.ndarray | None
) -> None:
    """region <- region * remaining + sum_l w_l (air + t (colour_l - air)), per channel of an RGB region."""
    total = 1.0 - remaining
    # all three channels at once (the same float32 operations, in the same order, as channel by channel)
    weight, colour = weighted[0]
    paint = weight[..., None] * (colour - FOG_COLOUR).astype(np.float32)
    for weight, colour in weighted[1:]:
        paint += weight[..., None] * (colour - FOG_COLOUR).astype(np.float32)
    if transmittance is not None:
        paint *= transmittance[..., None]
    paint += total[..., None] * _FOG_COLOUR_32
    region *= remaining[..., None]
    region += paint


# --- the frame -----------------------------------------------------------------------------


def render_camera_frame(scene: CameraScene, rng: np.random.Generator) -> np.ndarray:
    """Render the nadir camera frame of ``scene``; returns RGB uint8 of shape (h, w, 3).

    Deterministic for a given scene and generator state: the only randomness is where the cached
    noise, speckle, whitecap, foam and rain textures are sampled (eight integers drawn from ``rng``).

    Layers, in physical order: sea (wave slope shading), whitecaps on crests, sun glint where the
    resolved slope reflects the sun into the camera (Cox-Munk-like slope tolerance widened by the
    unresolved waves), ship (wake, hull, deck, bridge) and persons with box-filter coverage,
    fog (pixel = t * scene + (1 - t) * airlight, t = exp(-beta R), R the per-pixel slant range),
    rain (streaks, then a contrast loss towards grey), sensor noise, 8-bit quantisation.
    Not thread-safe (it reuses per-geometry scratch buffers). On first use it sets OpenCV
    single-threaded for the process, see :func:`configure_opencv_threads`.
    """
    if not isinstance(scene, CameraScene):
        raise ValueError(f"scene must be a CameraScene, got {type(scene).__name__}")
    _ensure_opencv_threads()
    return _render(scene, rng)


def _render(scene: CameraScene, rng: np.random.Generator) -> np.ndarray:
    w, h = scene.image_size
    geo = _geometry(w, h, scene.fov_deg)
    lw, lh = geo.lo_width, geo.lo_height
    z = float(scene.uav_position[2])
    gsd = z * geo.tau
    offsets = rng.integers(0, [h + 8, w + 8, lh + 8, lw + 8, h + 8, w + 8, lh + 8, lw + 8])

    eta, slope_x, slope_y, eta_sigma, unresolved_var = _wave_fields(scene, geo, gsd)
    ca, sa = math.cos(scene.sun_azimuth), math.sin(scene.sun_azimuth)
    shade = slope_x * np.float32(ca / _SHADE_SLOPE)
    shade += slope_y * np.float32(sa / _SHADE_SLOPE)
    np.maximum(shade, -1.6, out=shade)
    np.minimum(shade, 1.6, out=shade)

    # whitecaps: on crests (height) and in blobs (texture); threshold from the N(0,1) quantile so the
    # covered fraction ~ whitecap_fraction. Patches smaller than a cell become a uniform whitening.
    whitecap = None
    wc_frac = scene.whitecap_fraction
    if wc_frac > 0.0:
        cell = gsd * geo.sub
        peak = min(1.0, _WHITECAP_PATCH_M / (1.5 * cell))
        score = _texture_window(geo.blob_tex, (int(offsets[2]), int(offsets[3])), lh, lw).copy()
        if eta_sigma > 1e-6:
            score += eta * np.float32(1.0 / eta_sigma)
            score *= np.float32(1.0 / math.sqrt(2.0))
        thresh = _normal_quantile(1.0 - wc_frac)
        score -= np.float32(thresh)
        score *= np.float32(peak / 0.35)
        np.maximum(score, 0.0, out=score)
        np.minimum(score, peak, out=score)
        if peak < 1.0:
            score += np.float32(wc_frac * (1.0 - peak))
        whitecap = score

    has_objects = len(scene.object_positions) > 0
    if has_objects and np.any(scene.object_classes == 1):
        if whitecap is None:
            whitecap = np.zeros((lh, lw), dtype=np.float32)
        _add_wakes(whitecap, scene, gsd, geo, offsets)

    # glint: Gaussian in the slope mismatch, speckled; dimmer when spread over a wide slope distribution
    glint = None
    if scene.glint_strength > 0.0:
        req_x, req_y = geo.glint_slopes(scene.sun_azimuth, scene.sun_elevation)
        var = _GLINT_BASE_SLOPE_VAR + unresolved_var
        mx = slope_x - req_x
        my = slope_y - req_y
        mx *= mx
        my *= my
        mx += my
        mx *= np.float32(-0.5 / var)
        glint = np.exp(mx, out=mx)
        glint *= _texture_window(geo.sparkle_tex, (int(offsets[6]), int(offsets[7])), lh, lw)
        glint *= np.float32(scene.glint_strength * min(1.0, 0.02 / var))
        np.minimum(glint, 1.0, out=glint)
        if whitecap is not None:
            glint *= 1.0 - whitecap

    # per-cell colour basis (module doc): pixel = air + (c0-air) t + c1 t s (1-a) + (cw-c0) t aw + (cg-c0) t ag
    basis = geo.basis
    t_lo = basis[0].reshape(lh, lw)
    if scene.extinction_per_m > 0.0:
        np.multiply(geo.neg_slant_factor, np.float32(scene.extinction_per_m * z), out=t_lo)
        np.exp(t_lo, out=t_lo)
    else:
        t_lo[:] = 1.0
    b1 = basis[1].reshape(lh, lw)
    np.multiply(shade, t_lo, out=b1)
    if whitecap is not None or glint is not None:
        whiten = whitecap + glint if whitecap is not None and glint is not None else (whitecap if glint is None else glint)
        b1 *= 1.0 - whiten  # type: ignore[operator]
    if whitecap is not None:
        np.multiply(whitecap, t_lo, out=basis[2].reshape(lh, lw))
    else:
        basis[2] = 0.0
    if glint is not None:
        np.multiply(glint, t_lo, out=basis[3].reshape(lh, lw))
    else:
        basis[3] = 0.0
    # interleaved RGB directly: (n, 5) @ (5, 3)
    planes_lo = _matmul(basis.T, _COLOUR_MATRIX.T).reshape(lh, lw, 3)

    # large ships are smooth on the pixel scale: draw them on the coarse grid (4x fewer cells)
    large = _large_ships(scene, gsd) if has_objects else None
    if large is not None and large.any():
        beta_z = scene.extinction_per_m * z
        for (uc, vc), size, heading, visible in zip(
            _object_centres(scene, gsd)[large],
            scene.object_sizes[large],
            scene.object_headings[large],
            scene.object_visible_fraction[large],
            strict=False,
        ):
            if visible > 0.0:
                _draw_ship_hull(
                    planes_lo,
                    uc,
                    vc,
                    float(heading),
                    float(size[0]),
                    float(size[1]),
                    gsd,
                    geo.sub,
                    geo.lo_slant,
                    beta_z,
                    float(visible),
                )

    planes = cv2.resize(planes_lo, (w, h), interpolation=cv2.INTER_LINEAR)

    if large is not None:
        _draw_objects(planes, scene, gsd, geo, large)

    # full resolution: sensor noise and rain streaks (equal in all channels), then contrast loss and 8 bits
    o_b = int(offsets[1])
    cv2.add(planes, _texture_window(geo.noise_tex, (int(offsets[0]) % _NOISE_PAD, o_b % _NOISE_PAD), h, w), dst=planes)
    if scene.rain > 0.0:
        cv2.scaleAdd(_texture_window(geo.streak_tex, (int(offsets[4]), o_b), h, w), float(scene.rain), planes, dst=planes)
    contrast = 1.0 - 0.4 * scene.rain
    return cv2.convertScaleAbs(planes, alpha=contrast, beta=RAIN_GREY * (1.0 - contrast))


# --- annotation, map, composite ------------------------------------------------------------

_GREEN = (40, 220, 60)
_RED = (235, 40, 40)


def annotate_frame(
    frame: np.ndarray, detections: np.ndarray | None, threshold: float = 0.5, min_confidence: float = 0.0
) -> np.ndarray:
    """Draw detection boxes with ``ship p(o)=0.80`` labels: green if confidence >= threshold, else red.

    Green marks "high object locational probability", red "low" (the paper's qualitative figure).
    Rows with confidence 0 are empty slots and are skipped. Returns a new RGB uint8 image.

    :param frame: RGB uint8 (h, w, 3).
    :param detections: (k, 7) rows ``class_id, confidence, u, v, w, h, object_id`` or None.
    :param threshold: the confidence that separates high from low locational probability.
    :param min_confidence: detections below this are not drawn (to declutter a frame full of sea clutter).
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be an RGB uint8 (h, w, 3) array, got {frame.dtype} {frame.shape}")
    out = np.ascontiguousarray(frame.copy())
    if detections is None or len(detections) == 0:
        return out
    dets = np.asarray(detections, dtype=np.float64)
    if dets.ndim != 2 or dets.shape[1] != 7:
        raise ValueError(f"detections must have shape (k, 7), got {dets.shape}")
    h, w = out.shape[:2]
    font_scale = max(0.28, min(0.6, h / 400.0))
    for cls, conf, u, v, bw, bh, _ in dets[np.argsort(dets[:, 1], kind="stable")]:  # most confident drawn last, on top
        if conf <= 0.0 or conf < min_confidence:
            continue
        colour = _GREEN if conf >= threshold else _RED
        x0, y0 = round(u - bw / 2.0) - 1, round(v - bh / 2.0) - 1
        x1, y1 = round(u + bw / 2.0), round(v + bh / 2.0)
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, 1)
        name = CLASS_NAMES[int(cls)] if 0 <= int(cls) < len(CLASS_NAMES) else str(int(cls))
        label = f"{name} p(o)={conf:.2f}"
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)
        ty = y0 - 3 if y0 - th - 4 >= 0 else min(y1 + th + 3, h - 2)
        tx = min(max(x0, 0), max(w - tw - 1, 0))
        cv2.rectangle(out, (tx - 1, ty - th - 2), (tx + tw + 1, ty + base - 1), (0, 0, 0), -1)
        cv2.putText(out, label, (tx, ty), cv2.FONT_HERSHEY_SIMPLEX, font_scale, colour, 1, cv2.LINE_AA)
    return out


def _draw_poc(img: np.ndarray, poc: np.ndarray, area_size: float, margin: int, scale: float,
              offset: np.ndarray) -> None:
    """Blend a heat map of the belief map (cells × cells, x first, cell ``area_size / cells`` wide, its frame at
    ``offset`` metres) into the area's pixels of ``img``."""
    cells = poc.shape[0]
    if poc.ndim != 2 or poc.shape[1] != cells:
        raise ValueError(f"poc has shape {poc.shape}: allowed a square (cells, cells) map")
    peak = float(poc.max())
    if not peak > 0:
        return
    size = img.shape[0]
    ground = (np.arange(size) + 0.5 - margin) / scale  # pixel centres in metres (same along x and y)
    index = np.floor((ground[None, :] - offset[:, None]) / (area_size / cells)).astype(np.int64)  # (2, size)
    inside_area = (ground >= 0) & (ground <= area_size)
    ok_x = (index[0] >= 0) & (index[0] < cells) & inside_area
    ok_y = (index[1] >= 0) & (index[1] < cells) & inside_area
    value = poc[np.clip(index[0], 0, cells - 1)[None, :], np.clip(index[1], 0, cells - 1)[:, None]] / peak
    heat = cv2.applyColorMap(np.round(255 * np.sqrt(value)).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
    mask = ok_y[:, None] & ok_x[None, :]
    img[mask] = (0.55 * heat[mask] + 0.45 * img[mask]).astype(np.uint8)


def render_mission_map(
    area_size: float,
    uav_positions: np.ndarray,
    footprints: np.ndarray,
    object_positions: np.ndarray,
    object_classes: np.ndarray,
    confirmed: np.ndarray,
    detections_per_uav: Sequence[np.ndarray | None] | None = None,
    size_px: int = 400,
    fov_deg: float | None = None,
    image_size: tuple[int, int] | None = None,
    threshold: float = 0.5,
    min_confidence: float = 0.0,
    poc: np.ndarray | None = None,
    poc_offset: np.ndarray | None = None,
    tracks: np.ndarray | None = None,
) -> np.ndarray:
    """Top-down map of the square search area ``[0, area_size]^2``; returns RGB uint8 (size_px, size_px, 3).

    UAVs are numbered markers with their camera footprint rectangles; persons are circles and the
    ship a diamond, filled once confirmed; detections are crosses at their ground positions (green
    above ``threshold``, red below). A detection's ground position needs the camera model: it is
    back-projected with ``fov_deg`` and ``image_size`` when given, else from the footprint (the box
    centre's offset from the image centre scaled by footprint / image size, assuming the default 256x144).

    :param area_size: side of the square search area in metres, > 0.
    :param uav_positions: (U, 3) UAV poses (x, y, z) in metres.
    :param footprints: (U, 2) footprint (width, height) of each UAV's camera on the sea, metres.
    :param object_positions: (O, 2) true object positions in metres.
    :param object_classes: (O,) class ids (0 person, 1 ship).
    :param confirmed: (O,) bool, whether the team has confirmed each object.
    :param detections_per_uav: per UAV a (k, 7) detections array, or None.
    :param size_px: side of the output image in pixels (>= 64).
    :param fov_deg: camera field of view, to place detections on the map (optional, see above).
    :param image_size: camera image (width, height), to place detections on the map (optional).
    :param threshold: detections at or above are drawn green, below red.
    :param min_confidence: detections below this are not drawn.
    :param poc: the team belief map (cells, cells), x first, drawn as a heat map under everything else (scaled to its
        largest cell; dark where the team has looked and ruled the water out)
    :param poc_offset: (2,) metres: where the map's frame is (it drifts with the water); None: (0, 0)
    :param tracks: (T, U, 2) the UAVs' ground positions so far, drawn as lines in each UAV's colour
    """
    if not (area_size > 0 and math.isfinite(area_size)):
        raise ValueError(f"area_size={area_size!r} must be a positive finite number of metres")
    if int(size_px) < 64:
        raise ValueError(f"size_px={size_px!r} must be >= 64")
    size_px = int(size_px)
    uavs = np.asarray(uav_positions, dtype=np.float64).reshape(-1, 3)
    feet = np.asarray(footprints, dtype=np.float64).reshape(-1, 2)
    if len(feet) != len(uavs):
        raise ValueError(f"footprints has {len(feet)} rows but uav_positions has {len(uavs)}")
    objs = np.asarray(object_positions, dtype=np.float64).reshape(-1, 2)
    classes = np.asarray(object_classes).reshape(-1)
    conf_mask = np.asarray(confirmed, dtype=bool).reshape(-1)
    if len(classes) != len(objs) or len(conf_mask) != len(objs):
        raise ValueError(
            f"object_classes ({len(classes)}) and confirmed ({len(conf_mask)}) need one entry per object ({len(objs)})"
        )

    margin = 14
    scale = (size_px - 2 * margin) / area_size

    def to_px(xy: np.ndarray) -> tuple[int, int]:
        return round(margin + xy[0] * scale), round(margin + xy[1] * scale)

    img = np.empty((size_px, size_px, 3), dtype=np.uint8)
    img[:] = (12, 30, 52)
    cv2.rectangle(img, to_px(np.zeros(2)), to_px(np.full(2, area_size)), (28, 70, 104), -1)
    if poc is not None:
        _draw_poc(img, np.asarray(poc, dtype=np.float64), area_size, margin, scale,
                  np.zeros(2) if poc_offset is None else np.asarray(poc_offset, dtype=np.float64).reshape(2))
    n_grid = 5
    for g in range(1, n_grid):
        p = round(margin + g * area_size / n_grid * scale)
        cv2.line(img, (p, margin), (p, size_px - margin), (40, 86, 120), 1)
        cv2.line(img, (margin, p), (size_px - margin, p), (40, 86, 120), 1)
    cv2.rectangle(img, to_px(np.zeros(2)), to_px(np.full(2, area_size)), (120, 170, 200), 1)

    uav_colours = [(255, 220, 60), (120, 255, 255), (255, 140, 255), (160, 255, 120), (255, 180, 120), (200, 200, 255)]
    footprint_layer = img.copy()
    for i, (pose, fp) in enumerate(zip(uavs, feet, strict=False)):
        colour = uav_colours[i % len(uav_colours)]
        p0 = to_px(pose[:2] - fp / 2.0)
        p1 = to_px(pose[:2] + fp / 2.0)
        cv2.rectangle(footprint_layer, p0, p1, colour, -1)
    cv2.addWeighted(footprint_layer, 0.18, img, 0.82, 0.0, dst=img)
    for i, (pose, fp) in enumerate(zip(uavs, feet, strict=False)):
        colour = uav_colours[i % len(uav_colours)]
        cv2.rectangle(img, to_px(pose[:2] - fp / 2.0), to_px(pose[:2] + fp / 2.0), colour, 1)

    if tracks is not None:
        path = np.asarray(tracks, dtype=np.float64).reshape(-1, len(uavs), 2)
        for i in range(len(uavs)):
            points = np.array([to_px(xy) for xy in path[:, i]], np.int32)
            if len(points) > 1:
                cv2.polylines(img, [points], False, uav_colours[i % len(uav_colours)], 1, cv2.LINE_AA)

    for pos, cls, done in zip(objs, classes, conf_mask, strict=False):
        centre = to_px(pos)
        thickness = -1 if done else 2
        if int(cls) == 1:
            r = 7
            pts = np.array(
                [
                    [centre[0], centre[1] - r],
                    [centre[0] + r, centre[1]],
                    [centre[0], centre[1] + r],
                    [centre[0] - r, centre[1]],
                ],
                np.int32,
            )
            if done:
                cv2.fillPoly(img, [pts], (245, 245, 245))
            cv2.polylines(img, [pts], True, (245, 245, 245), 2)
        else:
            cv2.circle(img, centre, 5, (255, 120, 20), thickness, cv2.LINE_AA)

    if detections_per_uav is not None:
        for i, dets in enumerate(detections_per_uav):
            if dets is None or i >= len(uavs):
                continue
            dets = np.asarray(dets, dtype=np.float64).reshape(-1, 7)
            pose = uavs[i]
            if fov_deg is not None and image_size is not None:
                iw, ih = image_size
                gsd = float(ground_sampling_distance(pose[2], fov_deg, iw))
                gx, gy = gsd, gsd
            else:
                iw, ih = (256, 144)
                gx, gy = feet[i, 0] / iw, feet[i, 1] / ih
            for _cls, conf, u, v, *_ in dets:
                if conf <= 0.0 or conf < min_confidence:
                    continue
                ground = np.array([pose[0] + (u - iw / 2.0) * gx, pose[1] + (v - ih / 2.0) * gy])
                colour = _GREEN if conf >= threshold else _RED
                cv2.drawMarker(img, to_px(ground), colour, cv2.MARKER_TILTED_CROSS, 9, 2)

    for i, pose in enumerate(uavs):
        colour = uav_colours[i % len(uav_colours)]
        centre = to_px(pose[:2])
        cv2.circle(img, centre, 4, colour, -1, cv2.LINE_AA)
        cv2.putText(
            img, f"{i} {pose[2]:.0f}m", (centre[0] + 6, centre[1] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.36, colour, 1, cv2.LINE_AA
        )
    return img


def compose_render(mission_map: np.ndarray, camera_frames: Sequence[np.ndarray]) -> np.ndarray:
    """Mission map on the left, a grid of (already annotated) camera frames on the right, one RGB image.

    The grid has ceil(sqrt(n)) columns; every frame is scaled to a common cell size so that the grid's
    height equals the map's height. Each cell is labelled with the UAV index.
    """
    mission_map = np.asarray(mission_map)
    if mission_map.ndim != 3 or mission_map.shape[2] != 3:
        raise ValueError(f"mission_map must be an RGB (H, W, 3) image, got shape {mission_map.shape}")
    map_h = mission_map.shape[0]
    frames = [np.asarray(f) for f in camera_frames]
    if not frames:
        return mission_map.astype(np.uint8, copy=True)
    for f in frames:
        if f.ndim != 3 or f.shape[2] != 3:
            raise ValueError(f"camera frames must be RGB (h, w, 3) images, got shape {f.shape}")
    n = len(frames)
    n_cols = math.ceil(math.sqrt(n))
    n_rows = math.ceil(n / n_cols)
    fh, fw = frames[0].shape[:2]
    cell_h = max(8, (map_h - (n_rows + 1) * 4) // n_rows)
    cell_w = max(8, round(cell_h * fw / fh))
    grid_w = n_cols * cell_w + (n_cols + 1) * 4
    grid = np.full((map_h, grid_w, 3), 18, dtype=np.uint8)
    for idx, f in enumerate(frames):
        r, c = divmod(idx, n_cols)
        y0 = 4 + r * (cell_h + 4)
        x0 = 4 + c * (cell_w + 4)
        cell = cv2.resize(
            f.astype(np.uint8), (cell_w, cell_h), interpolation=cv2.INTER_NEAREST if cell_h >= fh else cv2.INTER_AREA
        )
        grid[y0 : y0 + cell_h, x0 : x0 + cell_w] = cell
        cv2.putText(
            grid, f"uav_{idx}", (x0 + 3, y0 + cell_h - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
        )
    return np.concatenate([mission_map.astype(np.uint8), grid], axis=1)
