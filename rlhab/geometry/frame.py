"""The flat local frame: km east/north of the region centre <-> latitude/longitude.

Positions live in an equirectangular frame centred on the region: x_km = (lon - lon0) * K *
cos(lat0), y_km = (lat - lat0) * K with K km per degree of a great circle. Inside the 150 km
circle distances are exact to < 0.1 %; far outside they are only used to look winds up, and the
motion equations carry the frame's scale factor so a wind of u m/s east always moves a balloon
u m/s east over the ground (see `ground_velocity_kmps`).
"""

from __future__ import annotations

import numpy as np

EARTH_RADIUS_KM = 6371.0088  # mean Earth radius (IUGG)
KM_PER_DEG = EARTH_RADIUS_KM * np.pi / 180.0  # ~111.195 km per degree of latitude


def xy_to_latlon(x_km: np.ndarray, y_km: np.ndarray, lat0: float, lon0: float) -> tuple[np.ndarray, np.ndarray]:
    lat = lat0 + y_km / KM_PER_DEG
    lon = lon0 + x_km / (KM_PER_DEG * np.cos(np.deg2rad(lat0)))
    return lat, lon


def latlon_to_xy(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of `xy_to_latlon`: (latitude, longitude) -> frame km (longitudes taken within 180 deg of lon0)."""
    dlon = (np.asarray(lon, dtype=np.float64) - lon0 + 180.0) % 360.0 - 180.0
    x = dlon * (KM_PER_DEG * np.cos(np.deg2rad(lat0)))
    y = (np.asarray(lat, dtype=np.float64) - lat0) * KM_PER_DEG
    return x, y


def ground_velocity_kmps(u_mps: np.ndarray, v_mps: np.ndarray, lat: np.ndarray, lat0: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame velocity (dx/dt, dy/dt) in km/s of a balloon carried by wind (u, v) at latitude `lat`.

    dy/dt = v                         (a degree of latitude is K km everywhere)
    dx/dt = u * cos(lat0) / cos(lat)  (a degree of longitude is K cos(lat) km on the ground
                                       but K cos(lat0) km in the frame)
    """
    scale = np.cos(np.deg2rad(lat0)) / np.cos(np.deg2rad(lat))
    return u_mps * 1e-3 * scale, v_mps * 1e-3
