"""Builders of small wind files in the layout the Climate Data Store delivers ERA5 pressure levels.

`write_era5_like` writes a netCDF file with float32 u, v, z, t on (valid_time, pressure_level,
latitude descending, longitude) -- or the older (time, level) names -- whose winds are given as
constants, arrays or functions of (t_h, alt_km, lat, lon). Heights come from the US Standard
Atmosphere 1976 unless `height_km` says otherwise, so geopotential z = h * 1000 * g0.

Defaults: 35.0 N, 106.6 W (the bundled profiles' centre) +- 2 deg at 0.5 deg, 7 hourly times from
2023-07-01 00Z (6 h), 6 levels 150 ... 20 hPa (13.6 ... 26.5 km, bracketing the 15-25 km band).
Big enough for a 150 km circle and a short episode (`TINY` overrides); nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from rlhab.winds.atmosphere import G0_MPS2, altitude_km

CENTER_LAT, CENTER_LON = 35.0, -106.6
LEVELS_HPA = (150.0, 100.0, 70.0, 50.0, 30.0, 20.0)
START = "2023-07-01T00:00"

# profile overrides for a quick episode on a default test file (30 minutes, 3 balloons)
TINY = {"episode.steps": 30, "agents": 3, "observation.levels": 6}

Spec = float | np.ndarray | Callable[..., np.ndarray]


def axis(center: float, half_width: float, step: float) -> np.ndarray:
    """An evenly spaced axis center +- half_width (ends included), rounded like ERA5's."""
    n = int(round(2 * half_width / step))
    return np.round(center - half_width + step * np.arange(n + 1), 6)


def hourly(n: int, start: str = START, step_h: float = 1.0) -> np.ndarray:
    """n times from `start`, `step_h` hours apart, as datetime64[ns]."""
    t0 = np.datetime64(start, "ns")
    return t0 + (np.arange(n) * step_h * 3600e9).astype("timedelta64[ns]")


def _values(spec: Spec, t_h, h_km, lat, lon) -> np.ndarray:
    """A [T, L, Y, X] array from a constant, an array or a function of broadcast coordinates."""
    shape = h_km.shape
    if callable(spec):
        return np.broadcast_to(np.asarray(spec(t_h, h_km, lat, lon), dtype=np.float64), shape).copy()
    return np.broadcast_to(np.asarray(spec, dtype=np.float64), shape).copy()


def write_era5_like(
    path: Path | str,
    *,
    u_mps: Spec = 0.0,
    v_mps: Spec = 0.0,
    lat: Sequence[float] | None = None,
    lon: Sequence[float] | None = None,
    times: Sequence | None = None,
    levels_hpa: Sequence[float] = LEVELS_HPA,
    height_km: Spec | None = None,
    layout: str = "cds",
    shuffle: bool = False,
    lon360: bool = False,
    nan_at: tuple[str, int, int, int, int] | None = None,
    drop: Sequence[str] = (),
    attrs: dict | None = None,
) -> Path:
    """Write an ERA5-layout netCDF file and return its path.

    Arrays and functions see canonical axes: time ascending, levels in the order given,
    latitude and longitude ascending; functions get broadcast [T, L, Y, X] arrays of
    (hours since the first time, the level's altitude in km, latitude, longitude).
    `height_km` (same kinds) replaces the standard-atmosphere level heights.
    `layout`: "cds" (valid_time, pressure_level, number, expver) or "old" (time, level).
    `shuffle` permutes every axis (seeded), `lon360` writes longitudes in [0, 360),
    `nan_at` = (variable, t, l, y, x) puts one NaN there, `drop` leaves variables out.
    """
    import xarray as xr

    lat = axis(CENTER_LAT, 2.0, 0.5) if lat is None else np.asarray(lat, dtype=np.float64)
    lon = axis(CENTER_LON, 2.0, 0.5) if lon is None else np.asarray(lon, dtype=np.float64)
    times = hourly(7) if times is None else np.asarray(times, dtype="datetime64[ns]")
    p_hpa = np.asarray(levels_hpa, dtype=np.float64)

    t_h = ((times - times[0]) / np.timedelta64(1, "h"))[:, None, None, None]
    la = lat[None, None, :, None]
    lo = lon[None, None, None, :]
    shape = (len(times), len(p_hpa), len(lat), len(lon))
    h_std = np.broadcast_to(altitude_km(p_hpa * 100.0)[None, :, None, None], shape)
    h = h_std.copy() if height_km is None else _values(height_km, t_h, h_std, la, lo)
    data = {
        "u": _values(u_mps, t_h, h, la, lo),
        "v": _values(v_mps, t_h, h, la, lo),
        "z": h * 1000.0 * G0_MPS2,
        "t": np.full(shape, 216.65),
    }
    if nan_at is not None:
        var, *idx = nan_at
        data[var][tuple(idx)] = np.nan

    if layout == "cds":
        dims = ("valid_time", "pressure_level", "latitude", "longitude")
    elif layout == "old":
        dims = ("time", "level", "latitude", "longitude")
    else:
        raise ValueError(f"layout must be 'cds' or 'old', not {layout!r}")
    lon_out = np.mod(lon, 360.0) if lon360 else lon
    # the CDS delivers latitude descending
    order = [np.arange(len(times)), np.arange(len(p_hpa)), np.arange(len(lat))[::-1], np.arange(len(lon))]
    if shuffle:
        rng = np.random.default_rng(12345)
        order = [rng.permutation(len(o)) for o in order]
    ix = np.ix_(*order)
    coords = {
        dims[0]: times[order[0]],
        dims[1]: (dims[1], p_hpa[order[1]], {"units": "hPa"}),
        "latitude": ("latitude", lat[order[2]], {"units": "degrees_north"}),
        "longitude": ("longitude", lon_out[order[3]], {"units": "degrees_east"}),
    }
    if layout == "cds":
        coords.update(number=0, expver="0001")
    units = {"u": "m s**-1", "v": "m s**-1", "z": "m**2 s**-2", "t": "K"}
    ds = xr.Dataset(
        {k: (dims, a[ix].astype(np.float32), {"units": units[k]}) for k, a in data.items() if k not in drop},
        coords=coords,
        attrs=dict(attrs or {}),
    )
    path = Path(path)
    ds.to_netcdf(path, engine="netcdf4")
    return path


def tiny_overrides(forecast: Path | str, truth: Path | str | None = None, **extra) -> dict:
    """Profile overrides for a quick episode flown on test files (truth defaults to the forecast)."""
    return {**TINY, "winds.forecast": str(forecast), "winds.truth": str(truth or forecast), **extra}
