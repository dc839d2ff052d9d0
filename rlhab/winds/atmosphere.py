"""US Standard Atmosphere 1976, geopotential altitude 0-71 km: pressure <-> altitude.

Used to place pressure levels in height where a dataset has no geopotential (radiosonde-built
truth fields are written with pressure from here) and to build the embedded default.
"""

from __future__ import annotations

import numpy as np

G0_MPS2 = 9.80665  # standard gravity, m/s^2 (also ERA5's geopotential -> height divisor)
R_AIR = 287.0528  # J/(kg K), 1976 value R*/M0
# layer bases: geopotential altitude (km), temperature (K), lapse rate (K/km), pressure (Pa)
_H_KM = np.array([0.0, 11.0, 20.0, 32.0, 47.0, 51.0, 71.0])
_T_K = np.array([288.15, 216.65, 216.65, 228.65, 270.65, 270.65, 214.65])
_L_KPKM = np.array([-6.5, 0.0, 1.0, 2.8, 0.0, -2.8, -2.0])
_P_PA = np.array([101325.0, 22632.06, 5474.889, 868.0187, 110.9063, 66.93887, 3.956420])


def pressure_pa(alt_km: np.ndarray | float) -> np.ndarray:
    """Pressure at geopotential altitude (km)."""
    h = np.asarray(alt_km, dtype=np.float64)
    i = np.clip(np.searchsorted(_H_KM, h, side="right") - 1, 0, len(_H_KM) - 1)
    dh = h - _H_KM[i]
    T0, L, P0 = _T_K[i], _L_KPKM[i], _P_PA[i]
    g_over_r = G0_MPS2 / R_AIR * 1000.0  # K/km
    with np.errstate(divide="ignore", invalid="ignore"):
        grad = P0 * (T0 / (T0 + L * dh)) ** (g_over_r / np.where(L == 0, 1.0, L))
    iso = P0 * np.exp(-g_over_r * dh / T0)
    return np.where(L == 0, iso, grad)


def temperature_k(alt_km: np.ndarray | float) -> np.ndarray:
    h = np.asarray(alt_km, dtype=np.float64)
    i = np.clip(np.searchsorted(_H_KM, h, side="right") - 1, 0, len(_H_KM) - 1)
    return _T_K[i] + _L_KPKM[i] * (h - _H_KM[i])


def altitude_km(p_pa: np.ndarray | float) -> np.ndarray:
    """Geopotential altitude (km) of a pressure (Pa); the inverse of `pressure_pa`."""
    p = np.asarray(p_pa, dtype=np.float64)
    i = np.clip(np.searchsorted(-_P_PA, -p, side="right") - 1, 0, len(_P_PA) - 1)
    T0, L, P0 = _T_K[i], _L_KPKM[i], _P_PA[i]
    g_over_r = G0_MPS2 / R_AIR * 1000.0
    with np.errstate(divide="ignore", invalid="ignore"):
        grad = T0 / np.where(L == 0, 1.0, L) * ((p / P0) ** (-np.where(L == 0, 1.0, L) / g_over_r) - 1.0)
    iso = -T0 / g_over_r * np.log(p / P0)
    return _H_KM[i] + np.where(L == 0, iso, grad)
