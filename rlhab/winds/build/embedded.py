"""The embedded default: a synthetic July Southwestern-US forecast/truth pair in the ERA5 layout.

SYNTHETIC DATA. It is generated (deterministically, in a few seconds) on first use into the
store as ``embedded-sw-us-july`` and ``embedded-sw-us-july-truth`` and marked ``synthetic = 1``
in its attributes. It lets rlhab run with no account and no download; for the paper's setting
fetch ERA5 and build truth winds from radiosondes (docs/winds.md, 'Fetching ERA5').

What it is built from (all numbers are the recipe below; the climatology: docs/winds.md, 'July winds over the
Southwestern US'):

- grid: 25-45 N, 118.6-94.6 W at 0.5 deg (centre 35.0 N, 106.6 W +- 10 deg lat, +- 12 deg lon),
  3-hourly 2023-07-01 00Z .. 2023-07-15 00Z (113 times), pressure levels
  175 150 125 100 70 50 30 20 10 hPa; float32 u, v (m/s), z (m^2/s^2), t (K).
- heights: US Standard Atmosphere 1976 + 250 m (a warm July column) + a 40 m rms random field.
- zonal wind: u = 9 tanh((h_rev - h) / 1.6 km) - 0.6 max(h - 21 km, 0): west-north-westerlies
  ~9 m/s at 15-16 km, a weak reversal layer at h_rev ~ 18.6 km, easterlies 8-11 m/s at 20-25 km.
  h_rev rises 0.6 km per 10 deg north, swings +-0.35 km with a 5-day period and carries a
  0.3 km rms random field (600 km, 36 h).
- meridional wind: the monsoon anticyclone (centre 108 W) gives v = -3 m/s per 10 deg east at
  15 km, decaying upward with a 4 km scale; plus a 2 m/s wave in height (5 km wavelength,
  phase drifting in space and time) so some layers blow north and some south.
- variability: a 2 m/s rms random field per component (L = 600 km, Lz = 3 km, tau = 48 h) and a
  1 m/s diurnal tide turning with local solar time.
- truth = forecast + `PerturbationSpec()` (2.5 m/s rms per component, L = 300 km, Lz = 1.5 km,
  tau = 12 h): right in its large-scale structure, wrong in its detail.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rlhab.errors import StoreError
from rlhab.geometry.frame import KM_PER_DEG
from rlhab.store import Store
from rlhab.winds.atmosphere import G0_MPS2, altitude_km, temperature_k
from rlhab.winds.build.perturb import PerturbationSpec, perturb_dataset, random_field
from rlhab.winds.layout import CDS_DIMS, cds_dataset, default_band_km, write_dataset

RECIPE_VERSION = 1
CENTER_LAT, CENTER_LON = 35.0, -106.6
LEVELS_HPA = (175, 150, 125, 100, 70, 50, 30, 20, 10)
EMBEDDED = ("sw-us-july", "sw-us-july-truth")
_SOURCE = "rlhab.data.embedded (not ERA5; generated)"  # written since 0.1.0; kept so the files stay byte-identical


def _recipe() -> dict:
    return {
        "recipe_version": RECIPE_VERSION,
        "center": [CENTER_LAT, CENTER_LON],
        "lat": [CENTER_LAT - 10.0, CENTER_LAT + 10.0, 0.5],
        "lon": [CENTER_LON - 12.0, CENTER_LON + 12.0, 0.5],
        "time": ["2023-07-01T00:00", "2023-07-15T00:00", "3h"],
        "levels_hpa": list(LEVELS_HPA),
        "forecast_seed": 20230700,
        "truth_perturbation": PerturbationSpec().as_dict(),
    }


def build_forecast():
    """The synthetic July forecast as an xarray Dataset in the CDS netCDF layout."""
    rec = _recipe()
    rng = np.random.default_rng(rec["forecast_seed"])
    lat = np.round(np.arange(rec["lat"][0], rec["lat"][1] + 1e-9, rec["lat"][2]), 4)
    lon = np.round(np.arange(rec["lon"][0], rec["lon"][1] + 1e-9, rec["lon"][2]), 4)
    times = np.arange(np.datetime64(rec["time"][0]), np.datetime64(rec["time"][1]) + np.timedelta64(1, "h"), np.timedelta64(3, "h"))
    p_hpa = np.array(LEVELS_HPA, dtype=np.float64)

    t_h = (times - times[0]) / np.timedelta64(1, "h")  # [T]
    y_km = (lat - CENTER_LAT) * KM_PER_DEG  # [Y]
    x_km = (lon - CENTER_LON) * KM_PER_DEG * np.cos(np.deg2rad(CENTER_LAT))  # [X]
    h_std = altitude_km(p_hpa * 100.0)  # [Z]

    T, Z, Y, X = len(t_h), len(p_hpa), len(lat), len(lon)
    tt = t_h[:, None, None, None]
    yy = y_km[None, None, :, None]
    xx = x_km[None, None, None, :]

    # (1) heights of the pressure levels: warm July column + small random variation
    dh = random_field(rng, t_h, h_std, y_km, x_km, 0.04, 800.0, 5.0, 48.0, 32)
    h = h_std[None, :, None, None] + 0.25 + dh  # km, [T, Z, Y, X]

    # (2) reversal altitude of the zonal wind
    lat_grid = lat[None, None, :, None]
    rev_noise = random_field(rng, t_h, np.zeros(1), y_km, x_km, 0.3, 600.0, 1.0, 36.0, 48)
    h_rev = 18.6 + 0.6 * (lat_grid - CENTER_LAT) / 10.0 + 0.35 * np.sin(2 * np.pi * tt / 120.0 + xx / 800.0) + rev_noise

    # (3) zonal climatology: westerlies below the reversal, easterlies above
    u = 9.0 * np.tanh((h_rev - h) / 1.6) - 0.6 * np.maximum(h - 21.0, 0.0)

    # (4) meridional: anticyclone flank at 15 km + a wave in height for north/south control
    lon_grid = lon[None, None, None, :]
    phase = 2 * np.pi * tt / 96.0 + yy / 500.0 - xx / 700.0
    v = -3.0 * (lon_grid - (-108.0)) / 10.0 * np.exp(-(h - 15.0) / 4.0) + 2.0 * np.sin(2 * np.pi * (h - 15.0) / 5.0 + phase)

    # (5) large-scale variability and the diurnal tide (local solar time from longitude)
    u = u + random_field(rng, t_h, h_std, y_km, x_km, 2.0, 600.0, 3.0, 48.0, 64)
    v = v + random_field(rng, t_h, h_std, y_km, x_km, 2.0, 600.0, 3.0, 48.0, 64)
    solar = 2 * np.pi * (tt + lon_grid / 15.0) / 24.0 - 2 * np.pi * h / 12.0
    u = u + 1.0 * np.cos(solar)
    v = v + 1.0 * np.sin(solar)

    temp = temperature_k(h) + 2.0
    z = h * 1000.0 * G0_MPS2  # geopotential m^2/s^2

    ds = cds_dataset(
        times, p_hpa, lat, lon, {"u": u, "v": v, "z": z, "t": temp},
        level_attrs={"units": "hPa"},
        coords={"number": 0, "expver": "0001"},
        attrs={
            "title": "rlhab embedded default: SYNTHETIC July Southwestern-US stratospheric winds (forecast)",
            "synthetic": 1,
            "source": _SOURCE,
            "rlhab_recipe": json.dumps(rec),
            "Conventions": "CF-1.7",
        },
    )
    assert ds.sizes == {"valid_time": T, "pressure_level": Z, "latitude": Y, "longitude": X}
    return ds


def build_truth(forecast=None):
    """Truth = forecast + correlated perturbations, written back in the CDS layout."""
    forecast = build_forecast() if forecast is None else forecast
    canon = perturb_dataset(forecast, PerturbationSpec())
    out = forecast.copy()
    for var in ("u", "v"):
        # canonical order is latitude ascending; the CDS layout is descending
        out[var] = (CDS_DIMS, canon[var].values[:, :, ::-1, :])
        out[var].attrs = dict(forecast[var].attrs)
    out.attrs = dict(forecast.attrs)
    out.attrs["title"] = "rlhab embedded default: SYNTHETIC July Southwestern-US stratospheric winds (truth)"
    out.attrs["truth_of"] = "embedded-sw-us-july"
    return out


def _write(ds, store: Store, name: str, recipe_role: str) -> Path:
    manifest = {"source": "embedded", "synthetic": True, "recipe": {**_recipe(), "role": recipe_role}}
    return write_dataset(ds, store, name, manifest, band_km=default_band_km(), compress=False)


def ensure_embedded(which: str, store: Store) -> Path:
    """Path of an embedded dataset in the store, generating both halves on first use.

    Each use checks the files' sha256 against their manifests (~25 ms each): a damaged or
    replaced half, or a corrupt manifest, is rebuilt from the recipe, never used.
    """
    if which not in EMBEDDED:
        raise StoreError(f"wind source embedded:{which}: unknown embedded dataset (have: {', '.join('embedded:' + e for e in EMBEDDED)})")
    names = {w: f"embedded-{w}" for w in EMBEDDED}

    def current(name: str) -> bool:  # whole (sha256 as its manifest says) and of this recipe; else rebuilt
        if not store.has_dataset(name, verify=True):
            return False
        try:
            return store.read_manifest(name).get("recipe", {}).get("recipe_version") == RECIPE_VERSION
        except StoreError:
            return False

    if not all(current(n) for n in names.values()):
        forecast = build_forecast()
        _write(forecast, store, names["sw-us-july"], "forecast")
        _write(build_truth(forecast), store, names["sw-us-july-truth"], "truth")
    return store.dataset_path(names[which])
