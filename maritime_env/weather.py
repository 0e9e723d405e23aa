"""Atmospheric visibility: AirSim-style weather sliders → physical extinction coefficients.

All functions are vectorized (numpy arrays in, arrays out) and never return NaN for inputs on their scales.

Models and sources
------------------
- Koschmieder (1924): meteorological visibility V = 3.912 / β (2 % contrast threshold); the contrast of a target
  seen through a slant range R is attenuated by the transmittance exp(-β R).
- Fog, Kunkel (1984): β [km⁻¹] = 144.7 · LWC^0.88, LWC = liquid water content [g/m³].
- Rain, Gultepe & Milbrandt (2010), median fit: Vis [km] = -2.65 · PR^0.256 + 7.65, PR = rain rate [mm/h].
- Clear air: a 20 km background visibility (marine haze).
- Extinctions add (independent scatterers).

Slider → physical mapping (AirSim's own is not public, so this is our documented choice)
-----------------------------------------------------------------------------------------
- fog slider f ∈ [0, 1] → LWC = 0.5 · f g/m³. The paper caps fog at 0.3 because "higher values significantly
  cause a malfunction of object detection"; with this mapping fog 0.3 gives LWC 0.15 g/m³ and a visibility of
  ≈ 145 m, so at the cap a ship fades out beyond ≈ 150 m slant range and a person's contrast halves within 60 m:
  detection is badly degraded but not impossible, the regime the paper describes. fog 0.1 → ≈ 380 m,
  fog 1.0 → ≈ 50 m (dense fog, the value DESIGN.md suggests for the cap, which would leave nothing to detect).
- rain slider r ∈ [0, 1] → PR = 50 · r mm/h (1.0 = violent rain). Gultepe's fit gives 7.65 km at PR → 0; we subtract
  that baseline extinction so that rain 0 adds nothing (the clear-air term already covers haze). rain 1.0 → ≈ 470 m.
- Rain also degrades the image itself (drops on the lens, streaks): :func:`rain_image_factor`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CLEAR_AIR_EXTINCTION",
    "KOSCHMIEDER_CONSTANT",
    "fog_extinction",
    "fog_liquid_water_content",
    "rain_extinction",
    "rain_image_factor",
    "rain_rate",
    "sensed_visibility",
    "total_extinction",
    "visibility",
]

KOSCHMIEDER_CONSTANT = 3.912  # -ln(0.02)
CLEAR_AIR_EXTINCTION = KOSCHMIEDER_CONSTANT / 20000.0  # [1/m], 20 km marine background visibility
FOG_LWC_PER_SLIDER = 0.5  # [g/m³] at fog slider 1.0
RAIN_RATE_PER_SLIDER = 50.0  # [mm/h] at rain slider 1.0
_GULTEPE_VIS_AT_ZERO_KM = 7.65
_MIN_RAIN_VISIBILITY_KM = 0.05


def fog_liquid_water_content(fog: np.ndarray | float) -> np.ndarray:
    """Liquid water content [g/m³] for the fog slider (linear mapping, see module docstring)."""
    return FOG_LWC_PER_SLIDER * np.clip(fog, 0.0, None)


def fog_extinction(fog: np.ndarray | float) -> np.ndarray:
    """Fog extinction coefficient β_fog [1/m] (Kunkel 1984)."""
    lwc = fog_liquid_water_content(fog)
    return 144.7 * np.power(lwc, 0.88) / 1000.0


def rain_rate(rain: np.ndarray | float) -> np.ndarray:
    """Rain rate [mm/h] for the rain slider."""
    return RAIN_RATE_PER_SLIDER * np.clip(rain, 0.0, None)


def rain_extinction(rain: np.ndarray | float) -> np.ndarray:
    """Rain extinction coefficient β_rain [1/m] (Gultepe & Milbrandt 2010, zero-rain baseline removed)."""
    pr = rain_rate(rain)
    vis_km = np.maximum(-2.65 * np.power(pr, 0.256) + _GULTEPE_VIS_AT_ZERO_KM, _MIN_RAIN_VISIBILITY_KM)
    return KOSCHMIEDER_CONSTANT / (vis_km * 1000.0) - KOSCHMIEDER_CONSTANT / (_GULTEPE_VIS_AT_ZERO_KM * 1000.0)


def total_extinction(fog: np.ndarray | float, rain: np.ndarray | float) -> np.ndarray:
    """β = β_clear + β_fog + β_rain [1/m]."""
    return CLEAR_AIR_EXTINCTION + fog_extinction(fog) + rain_extinction(rain)


def visibility(extinction: np.ndarray | float) -> np.ndarray:
    """Meteorological visibility V = 3.912/β [m] (Koschmieder)."""
    return KOSCHMIEDER_CONSTANT / np.asarray(extinction)


def sensed_visibility(extinction: np.ndarray | float) -> np.ndarray:
    """The visibility a UAV's sensor reports, normalized to [0, 1] on a log scale: 0 ↔ 50 m, 1 ↔ 20 km."""
    v = visibility(extinction)
    return np.clip(np.log(v / 50.0) / np.log(20000.0 / 50.0), 0.0, 1.0)


def rain_image_factor(rain: np.ndarray | float) -> np.ndarray:
    """Fraction of effective pixels left by rain's image degradation (drops, streaks): 1 dry, 0.5 at rain 1.0."""
    return 1.0 / (1.0 + np.clip(rain, 0.0, None))
