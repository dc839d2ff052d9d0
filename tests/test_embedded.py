"""The embedded default: a synthetic July Southwestern-US pair with the July climatology of docs/winds.md."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from rlhab.winds.build.embedded import CENTER_LAT, CENTER_LON, RECIPE_VERSION, build_forecast, build_truth, ensure_embedded
from rlhab.store import Store

# a 1-degree sample of the domain +-8 deg around the centre
LATS = CENTER_LAT + np.arange(-8.0, 8.01, 1.0)
LONS = CENTER_LON + np.arange(-8.0, 8.01, 1.0)


@pytest.fixture(scope="module")
def forecast_u(winds6):
    """Forecast u [T, lat, lon, K] on the sample grid, every data time, on the 37 observation levels."""
    f = winds6.forecast
    la, lo = np.meshgrid(LATS, LONS, indexing="ij")
    cols = np.stack([f.column(t, la, lo)[0] for t in f.time_s])
    return cols.real, cols.imag, f.alt_km


def _layer(u, alt_km, lo, hi):
    return u[..., (alt_km >= lo - 1e-9) & (alt_km <= hi + 1e-9)]


# ---- the grid and its labels --------------------------------------------------------------------
def test_grid_time_and_domain(winds6):
    for f in (winds6.forecast, winds6.truth):
        assert f.span_s >= 10 * 86400  # at least 10 days
        step_h = np.unique(np.diff(f.time_s)) / 3600.0
        assert len(step_h) == 1 and step_h[0] in (1.0, 3.0)  # hourly or 3-hourly
        assert 0.25 <= f.dlat <= 0.5 and 0.25 <= f.dlon <= 0.5
        # +-8 deg around the centre: balloons can drift > 1,000 km in 48 h
        assert f.lat0 <= CENTER_LAT - 8 and f.lat_max >= CENTER_LAT + 8
        assert f.lon0 <= CENTER_LON - 8 and f.lon_max >= CENTER_LON + 8
    assert np.all(winds6.forecast.time_s == winds6.truth.time_s)
    month = np.datetime64("1970-01-01") + winds6.forecast.time_s.astype("timedelta64[s]")
    assert all(str(m).startswith("2023-07") for m in month[:-1])


def test_marked_synthetic_in_data_and_manifest(embedded_home, winds6):
    store = Store(embedded_home)
    for name in ("embedded-sw-us-july", "embedded-sw-us-july-truth"):
        man = store.read_manifest(name)
        assert man["synthetic"] is True and man["source"] == "embedded"
        assert man["recipe"]["recipe_version"] == RECIPE_VERSION
        assert store.has_dataset(name, verify=True)
        with xr.open_dataset(store.dataset_path(name)) as ds:
            assert int(ds.attrs["synthetic"]) == 1 and "SYNTHETIC" in ds.attrs["title"]
            assert ds["u"].dims == ("valid_time", "pressure_level", "latitude", "longitude")  # the CDS layout
            assert ds["latitude"].values[0] > ds["latitude"].values[-1]
            assert {"u", "v", "z", "t"} <= set(ds.data_vars) and ds["u"].dtype == np.float32
    assert winds6.forecast.synthetic and winds6.truth.synthetic


# ---- the July structure (docs/winds.md, 'July winds over the Southwestern US') -------------------
def test_july_structure_at_the_centre(winds6):
    f = winds6.forecast
    col = np.stack([f.column(t, CENTER_LAT, CENTER_LON)[0] for t in f.time_s])  # [T, K]
    u, h = col.real.mean(axis=0), f.alt_km
    low, rev, high = _layer(u, h, 15.0, 17.0), _layer(u, h, 18.0, 19.0), _layer(u, h, 20.0, 25.0)
    assert np.all((low >= 5.0) & (low <= 15.0)), low  # west(-north-)westerlies 5-15 m/s
    assert np.abs(rev).min() < 5.0, rev  # a weak reversal layer near 18-19 km
    assert -12.0 <= high.mean() <= -5.0, high  # easterlies 5-12 m/s at 20-25 km
    assert np.all(_layer(u, h, 21.0, 25.0) < -3.0)
    # day to day: nearly every sounding easterly above 20.5 km and westerly at 15-17 km
    assert (_layer(col.real, h, 20.5, 25.0) < 0).mean() >= 0.9
    assert (_layer(col.real, h, 15.0, 17.0) > 0).mean() >= 0.9


def test_july_structure_across_the_domain(forecast_u):
    u, _, h = forecast_u
    mean = u.mean(axis=0)  # [lat, lon, K] time mean
    low = _layer(mean, h, 15.0, 17.0).mean(axis=-1)
    rev = np.abs(_layer(mean, h, 18.0, 19.0)).min(axis=-1)
    high = _layer(mean, h, 20.0, 25.0).mean(axis=-1)
    assert low.min() >= 4.0 and low.max() <= 15.0
    assert rev.max() < 5.0
    assert high.min() >= -12.0 and high.max() <= -5.0


def test_winds_vary_in_space_and_time(forecast_u):
    u, v, h = forecast_u
    k16 = np.argmin(np.abs(h - 16.0))
    assert u[:, 8, 8, k16].std() > 0.5  # temporal variability at the centre
    assert u.mean(axis=0)[..., k16].std() > 0.5  # spatial variability of the July mean
    assert np.corrcoef(u[:-1, 8, 8, k16], u[1:, 8, 8, k16])[0, 1] > 0.7  # smooth over 3 h
    # north-south control: most columns have a layer blowing north and one blowing south
    both = (v.max(axis=-1) > 0.5) & (v.min(axis=-1) < -0.5)
    assert both.mean() > 0.5


def test_truth_is_the_forecast_plus_a_correlated_error(winds6):
    f, t = winds6.forecast, winds6.truth
    la, lo = np.meshgrid(LATS, LONS, indexing="ij")
    diffs, fcs = [], []
    for ts in f.time_s[::8]:
        fc = f.column(ts, la, lo)[0]  # on the 37 observation levels
        tr_u, tr_v, _ = t.at(ts, f.alt_km[None, None, :], la[..., None], lo[..., None])
        diffs.append(np.stack([tr_u - fc.real, tr_v - fc.imag]))
        fcs.append(np.stack([fc.real, fc.imag]))
    d, fc = np.stack(diffs), np.stack(fcs)
    rms = np.sqrt((d**2).mean())
    assert 1.0 <= rms <= 5.0, rms  # wrong by a few m/s ...
    assert np.corrcoef((fc + d).ravel(), fc.ravel())[0, 1] > 0.8  # ... but useful
    # the error is smooth (correlated over hundreds of km), not white noise
    du = d[:, 0]  # [times, lat, lon, K]
    assert np.corrcoef(du[:, :-1].ravel(), du[:, 1:].ravel())[0, 1] > 0.5  # neighbours 1 deg apart


# ---- generation -----------------------------------------------------------------------------------
def test_generation_is_deterministic(embedded_home):
    store = Store(embedded_home)
    fc = build_forecast()
    with xr.open_dataset(store.dataset_path("embedded-sw-us-july")) as ds:
        assert fc["u"].values.tobytes() == ds["u"].values.tobytes()
        assert fc["z"].values.tobytes() == ds["z"].values.tobytes()
    truth = build_truth(fc)
    with xr.open_dataset(store.dataset_path("embedded-sw-us-july-truth")) as ds:
        assert truth["u"].values.tobytes() == ds["u"].values.tobytes()
        assert truth["v"].values.tobytes() == ds["v"].values.tobytes()


def test_existing_datasets_are_reused(embedded_home):
    store = Store(embedded_home)
    before = {n: store.dataset_path(n).stat().st_mtime_ns for n in ("embedded-sw-us-july", "embedded-sw-us-july-truth")}
    assert ensure_embedded("sw-us-july-truth", store) == store.dataset_path("embedded-sw-us-july-truth")
    assert {n: store.dataset_path(n).stat().st_mtime_ns for n in before} == before


def test_half_generated_or_stale_pairs_are_rebuilt(tmp_path):
    import json

    store = Store(tmp_path)
    ensure_embedded("sw-us-july", store)
    truth_sha = store.read_manifest("embedded-sw-us-july-truth")["sha256"]
    store.manifest_path("embedded-sw-us-july-truth").unlink()  # as if interrupted before the truth was done
    ensure_embedded("sw-us-july", store)
    assert store.has_dataset("embedded-sw-us-july-truth", verify=True)
    assert store.read_manifest("embedded-sw-us-july-truth")["sha256"] == truth_sha
    # a pair made by an older recipe is rebuilt with the current one
    man = store.read_manifest("embedded-sw-us-july")
    man["recipe"]["recipe_version"] = RECIPE_VERSION - 1
    store.manifest_path("embedded-sw-us-july").write_text(json.dumps(man))
    ensure_embedded("sw-us-july-truth", store)
    assert store.read_manifest("embedded-sw-us-july")["recipe"]["recipe_version"] == RECIPE_VERSION
    assert store.has_dataset("embedded-sw-us-july", verify=True)
    assert sorted(p.name for p in store.datasets_dir.iterdir()) == [
        "embedded-sw-us-july-truth.json", "embedded-sw-us-july-truth.nc", "embedded-sw-us-july.json", "embedded-sw-us-july.nc",
    ]
