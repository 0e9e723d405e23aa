"""The camera model of the whole project: a nadir (straight-down) pinhole camera with square pixels.

Physics (:mod:`maritime_env.detection`, :mod:`maritime_env.core`), the renderer (:mod:`maritime_env.rendering`),
the image detector and the env's mission map all take their geometry from here. A camera at ``(x, y, z)``
(metres, ``z`` = altitude above the sea) with horizontal field of view ``fov`` and an image of ``(w, h)``
pixels sees::

    GSD [m/px] = 2 z tan(fov / 2) / w         (ground sampling distance)
    footprint  = (w GSD, h GSD) metres        (half-width z tan(fov / 2))
    u = w / 2 + (X - x) / GSD                 (u along world +x, column index)
    v = h / 2 + (Y - y) / GSD                 (v along world +y, row index)

Pixel ``(row j, column i)`` covers ``u in [i, i + 1)``, so its centre is at ``u = i + 0.5``.

Every function takes an altitude as a scalar or an array (any shape, the result has its shape) and a scalar
field of view (arrays are accepted too, elementwise); ``fov_deg`` must lie in (0, 180) degrees, widths in
pixels must be > 0, else ``ValueError`` names the value.

How ``tan(fov / 2)`` is evaluated
---------------------------------
``tangent="libm"`` (the default) uses Python's ``math.tan`` (the C library's scalar tan, no SIMD variant); this is
what the renderer, the image detector and the mission map have always used. ``tangent="numpy"`` uses NumPy's
``np.tan`` ufunc, which the physics (the analytic detector and the observation's detection offsets) has always
used. Both compute ``tan(radians(fov) / 2)``, but NumPy's SIMD ``tan`` can differ from libm's in the last bit
for some angles (under 1 % of them on an AVX-512 machine; not 80° or 90°, so no preset is affected). The
physics call sites pass ``tangent="numpy"`` so that trajectories stay bit-identical (``scripts/trajectory_hash.py``);
moving them to libm would be a simulator change for the env card's version history.

Each helper keeps the order of operations its callers had (e.g. GSD is ``2 z t / w``, not ``z (2 t / w)``), so
moving a call site here changes no number.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "TANGENTS",
    "footprint_half_width",
    "footprint_size",
    "footprint_width",
    "ground_sampling_distance",
    "gsd_per_altitude",
    "project_to_pixels",
    "tan_half_fov",
]

#: Allowed values of the ``tangent`` argument (see the module docstring).
TANGENTS = ("libm", "numpy")


def _libm_tan_half(fov_deg: float) -> float:
    return math.tan(math.radians(fov_deg) / 2.0)


_libm_tan_half_array = np.vectorize(_libm_tan_half, otypes=[np.float64])


def tan_half_fov(fov_deg: float | np.ndarray, tangent: str = "libm") -> float | np.ndarray:
    """``tan(fov / 2)`` of a field of view in degrees, in (0, 180).

    :param fov_deg: horizontal field of view in degrees (a scalar, or an array evaluated elementwise).
    :param tangent: ``"libm"`` (``math.tan``) or ``"numpy"`` (``np.tan``), see the module docstring.
    :return: a Python float for a scalar ``fov_deg`` with ``"libm"``, an ``np.float64`` with ``"numpy"``, an array
        for an array ``fov_deg``.
    """
    scalar = np.ndim(fov_deg) == 0
    try:
        fov = fov_deg if scalar else np.asarray(fov_deg)
        valid = bool(0.0 < fov < 180.0) if scalar else bool(np.all((fov > 0.0) & (fov < 180.0)))
    except TypeError:
        valid = False
    if not valid:  # NaN fails the comparisons too
        raise ValueError(f"fov_deg={fov_deg!r}: allowed a field of view (or an array of them) in (0, 180) degrees")
    if tangent == "libm":
        return _libm_tan_half(fov_deg) if scalar else _libm_tan_half_array(fov_deg)
    if tangent == "numpy":
        return np.tan(np.deg2rad(fov_deg) / 2.0)
    raise ValueError(f"tangent={tangent!r} is unknown: allowed {', '.join(map(repr, TANGENTS))}")


def _check_pixels(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not value > 0:
        raise ValueError(f"{name}={value!r}: allowed a number of pixels > 0")


def ground_sampling_distance(altitude: float | np.ndarray, fov_deg: float, width_px: int,
                             tangent: str = "libm") -> float | np.ndarray:
    """GSD [m/px] = 2 z tan(fov/2) / width: the ground size of one pixel at altitude ``z``.

    :param altitude: altitude(s) above the sea in metres, a scalar or an array (the result has its shape; dtypes
        promote as in ``2.0 * np.asarray(altitude) * t / width_px``).
    :param fov_deg: horizontal field of view in degrees, in (0, 180).
    :param width_px: image width in pixels, > 0.
    :param tangent: how ``tan(fov/2)`` is evaluated, ``"libm"`` or ``"numpy"`` (module docstring).
    """
    _check_pixels("width_px", width_px)
    return 2.0 * np.asarray(altitude) * tan_half_fov(fov_deg, tangent) / width_px


def gsd_per_altitude(fov_deg: float, width_px: int, tangent: str = "libm") -> float | np.ndarray:
    """GSD / z = 2 tan(fov/2) / width [px⁻¹]: multiply by an altitude to get the ground sampling distance.

    The renderer caches it per (image size, fov) and computes ``gsd = z * gsd_per_altitude(...)``, which can differ
    from :func:`ground_sampling_distance` in the last bit.
    """
    _check_pixels("width_px", width_px)
    return 2.0 * tan_half_fov(fov_deg, tangent) / width_px


def footprint_half_width(altitude: float | np.ndarray, fov_deg: float, tangent: str = "libm") -> float | np.ndarray:
    """Half the width of the camera's footprint on the sea, ``z tan(fov/2)`` metres (along the image's u axis)."""
    return np.asarray(altitude) * tan_half_fov(fov_deg, tangent)


def footprint_width(altitude: float | np.ndarray, fov_deg: float, tangent: str = "libm") -> float | np.ndarray:
    """The width of the camera's footprint on the sea, ``2 z tan(fov/2)`` metres (along the image's u axis)."""
    return 2.0 * np.asarray(altitude) * tan_half_fov(fov_deg, tangent)


def footprint_size(altitude: float | np.ndarray, fov_deg: float, image_size: tuple[int, int],
                   tangent: str = "libm") -> np.ndarray:
    """Footprint ``(width, height)`` on the sea in metres, ``(w GSD, h GSD)``: shape ``(*altitude.shape, 2)``.

    :param image_size: the image ``(width, height)`` in pixels.
    """
    width, height = _image_size(image_size)
    gsd = ground_sampling_distance(altitude, fov_deg, width, tangent)
    return np.stack([gsd * width, gsd * height], axis=-1)


def project_to_pixels(points_xy: np.ndarray, uav_position: np.ndarray, fov_deg: float, image_size: tuple[int, int],
                      tangent: str = "libm") -> np.ndarray:
    """World ``(X, Y)`` points (N, 2) to pixel ``(u, v)`` (N, 2): u = w/2 + (X-x)/GSD, v = h/2 + (Y-y)/GSD.

    :param points_xy: ``(N, 2)`` (or anything that reshapes to it) world positions in metres.
    :param uav_position: the camera's ``(x, y, z)`` in metres.
    :param fov_deg: horizontal field of view in degrees, in (0, 180).
    :param image_size: the image ``(width, height)`` in pixels.
    """
    w, h = _image_size(image_size)
    gsd = ground_sampling_distance(uav_position[2], fov_deg, w, tangent)
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    return np.stack([w / 2.0 + (pts[:, 0] - uav_position[0]) / gsd, h / 2.0 + (pts[:, 1] - uav_position[1]) / gsd], axis=1)


def _image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    try:
        width, height = image_size
    except (TypeError, ValueError):
        raise ValueError(f"image_size={image_size!r}: allowed (width, height) in pixels") from None
    _check_pixels("image_size width", width)
    _check_pixels("image_size height", height)
    return width, height
