"""Sea state, drift and wave hiding, vectorized over any leading batch shape.

Inputs are in the simulator's units: wave length and amplitude in cm (the Unreal ocean's units the paper uses),
everything else SI. Nothing here draws random numbers: the caller passes the noise, so the simulation core keeps
one reproducible stream per environment.

Models and sources
------------------
- Deep-water linear waves: k = 2π/λ, ω = √(g k).
- Stokes drift at the surface (Stokes 1847): u_s = ω k a², with the steepness k·a clamped at 0.44 (breaking
  limit), so very short, high waves do not produce absurd drift.
- Wind from the sea state (Pierson & Moskowitz 1964, fully developed sea): H_s = 0.21 U²/g with H_s = 2·amplitude,
  so U = √(g H_s / 0.21). The wind direction is the wave direction.
- Leeway (OpenDrift leeway model, Allen & Plourde 1999 coefficients): a person in water drifts downwind at 0.96 %
  of the wind speed (σ 12 cm/s) and crosswind at ±0.54 % (σ 9.4 cm/s, sign drawn per object); a drifting small
  vessel at 3 % downwind (σ 5 cm/s) and ±1 % crosswind (σ 3 cm/s).
- Stokes drift acts fully on a person at the surface; a ship's hull (draft 2 m) feels it reduced by exp(-2 k d).
- Random walk: horizontal eddy diffusivity K, step std √(2 K Δt) per axis.
- Whitecap cover (Monahan & O'Muircheartaigh 1980): W = 3.84e-6 · U^3.41.
- Sun glint in a nadir camera (Cox & Munk 1954): the specular facet must tilt by (90° - sun elevation)/2; its
  relative brightness is exp(-tan²θ / σ²) with the mean-square slope σ² = 0.003 + 5.12e-3 U.
- Sea-state corrections to detectability (US National SAR Supplement, weather correction table): person in water
  ×1 below 0.3 m waves, ×0.5 at 0.6-0.9 m, ×0.25 above 1.2 m; large targets ×0.9 above 1.2 m (linear in between).
- Trough hiding: a person whose head is ≈ 0.3 m above the mean surface disappears behind crests when the wave
  height exceeds that; the visible fraction is 1 - s·max(0, -sin φ) with φ the local wave phase and
  s = clip((H - 0.3 m)/1 m, 0, 0.9). Ships are never hidden.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "GRAVITY",
    "glint_strength",
    "leeway_velocity",
    "person_sea_factor",
    "ship_sea_factor",
    "stokes_drift_speed",
    "trough_visible_fraction",
    "wave_angular_frequency",
    "wave_height_m",
    "wave_number",
    "wave_phase",
    "whitecap_fraction",
    "wind_speed_from_waves",
]

GRAVITY = 9.81
MAX_STEEPNESS = 0.44
SHIP_DRAFT_M = 2.0
PERSON_HEAD_HEIGHT_M = 0.3
# (downwind coefficient, downwind σ [m/s], crosswind coefficient, crosswind σ [m/s]) per class (0 person, 1 ship)
LEEWAY = np.array([[0.0096, 0.12, 0.0054, 0.094], [0.03, 0.05, 0.01, 0.03]])


def wave_height_m(wave_amplitude_cm: np.ndarray | float) -> np.ndarray:
    """Wave height H = 2·amplitude, in metres."""
    return 2.0 * np.asarray(wave_amplitude_cm) / 100.0


def wave_number(wave_length_cm: np.ndarray | float) -> np.ndarray:
    """k = 2π/λ [1/m]."""
    return 2.0 * np.pi / (np.asarray(wave_length_cm) / 100.0)


def wave_angular_frequency(wave_length_cm: np.ndarray | float) -> np.ndarray:
    """ω = √(g k) [rad/s] (deep water)."""
    return np.sqrt(GRAVITY * wave_number(wave_length_cm))


def stokes_drift_speed(wave_length_cm: np.ndarray | float, wave_amplitude_cm: np.ndarray | float) -> np.ndarray:
    """Surface Stokes drift u_s = ω k a² [m/s], steepness clamped at k·a ≤ 0.44."""
    k = wave_number(wave_length_cm)
    a = np.minimum(np.asarray(wave_amplitude_cm) / 100.0, MAX_STEEPNESS / k)
    return np.sqrt(GRAVITY * k) * k * a * a


def wind_speed_from_waves(wave_amplitude_cm: np.ndarray | float) -> np.ndarray:
    """10 m wind speed [m/s] of a fully developed sea with H_s = 2·amplitude (Pierson-Moskowitz)."""
    return np.sqrt(GRAVITY * wave_height_m(wave_amplitude_cm) / 0.21)


def whitecap_fraction(wind_speed: np.ndarray | float) -> np.ndarray:
    """Fraction of the sea surface covered by whitecaps (Monahan & O'Muircheartaigh 1980)."""
    return np.minimum(3.84e-6 * np.power(np.asarray(wind_speed), 3.41), 1.0)


def glint_strength(sun_elevation_rad: np.ndarray | float, wind_speed: np.ndarray | float) -> np.ndarray:
    """Relative sun-glint brightness in a nadir view, in [0, 1] (Cox-Munk slope statistics)."""
    tilt = 0.5 * (0.5 * np.pi - np.asarray(sun_elevation_rad))
    mean_square_slope = 0.003 + 5.12e-3 * np.asarray(wind_speed)
    return np.exp(-np.tan(tilt) ** 2 / mean_square_slope)


def person_sea_factor(wave_height: np.ndarray | float) -> np.ndarray:
    """Sea-state multiplier on a person's detectability (National SAR Supplement)."""
    return np.interp(wave_height, [0.3, 0.6, 0.9, 1.2], [1.0, 0.5, 0.5, 0.25])


def ship_sea_factor(wave_height: np.ndarray | float) -> np.ndarray:
    """Sea-state multiplier on a ship's detectability (National SAR Supplement, large targets)."""
    return np.interp(wave_height, [0.3, 1.2], [1.0, 0.9])


def wave_phase(
    positions: np.ndarray, wave_direction: np.ndarray, wave_length_cm: np.ndarray, time_s: np.ndarray,
    phase_offset: np.ndarray,
) -> np.ndarray:
    """Local phase φ = k (x·d) - ω t + φ0 of the dominant wave at ``positions`` (..., O, 2).

    ``wave_direction`` (..., 2) unit vectors, ``wave_length_cm`` and ``time_s`` shape (...), ``phase_offset`` (..., O).
    """
    k = wave_number(wave_length_cm)[..., None]
    omega = np.sqrt(GRAVITY * k)
    along = np.einsum("...oi,...i->...o", positions, wave_direction)
    return k * along - omega * np.asarray(time_s)[..., None] + phase_offset


def trough_visible_fraction(phase: np.ndarray, wave_height: np.ndarray, is_person: np.ndarray) -> np.ndarray:
    """Visible fraction in [0.1, 1] of each object; persons hide in troughs, ships never.

    ``phase`` (..., O), ``wave_height`` (...) metres, ``is_person`` (O,) bool.
    """
    strength = np.clip((np.asarray(wave_height) - PERSON_HEAD_HEIGHT_M) / 1.0, 0.0, 0.9)[..., None]
    hidden = strength * np.maximum(0.0, -np.sin(phase))
    return np.where(is_person, 1.0 - hidden, 1.0)


def leeway_velocity(
    wind_speed: np.ndarray, wind_direction: np.ndarray, leeway_offsets: np.ndarray, crosswind_sign: np.ndarray,
    object_classes: np.ndarray,
) -> np.ndarray:
    """Leeway drift velocity (..., O, 2) [m/s] in world axes.

    ``wind_speed`` (...), ``wind_direction`` (..., 2) unit vector (towards which the wind blows),
    ``leeway_offsets`` (..., O, 2) standard normals (downwind, crosswind) drawn per object per episode,
    ``crosswind_sign`` (..., O) ±1, ``object_classes`` (O,) ints.
    """
    coef = LEEWAY[object_classes]  # (O, 4)
    u = np.asarray(wind_speed)[..., None]
    downwind = coef[:, 0] * u + coef[:, 1] * leeway_offsets[..., 0]
    crosswind = crosswind_sign * (coef[:, 2] * u + coef[:, 3] * leeway_offsets[..., 1])
    d = np.asarray(wind_direction)[..., None, :]
    perpendicular = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    return downwind[..., None] * d + crosswind[..., None] * perpendicular


def stokes_depth_factor(wave_length_cm: np.ndarray, object_classes: np.ndarray) -> np.ndarray:
    """Share (..., O) of the surface Stokes drift felt by each object: 1 for persons, exp(-2kd) for a ship's hull."""
    k = wave_number(wave_length_cm)[..., None]
    return np.where(object_classes == 0, 1.0, np.exp(-2.0 * k * SHIP_DRAFT_M))
