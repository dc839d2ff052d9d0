"""Wind fields: ERA5-layout ingest, geopotential heights per column, batched linear lookups, bad files."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rlhab.errors import StoreError, WindDataError
from rlhab.profile import load_profile
from rlhab.store import Store
import rlhab.winds
from rlhab.errors import RlhabError
from rlhab.winds import field_from_dataset, load_wind_field, load_winds, observation_levels_km, truth_grid_km
from wind_builders import CENTER_LAT, CENTER_LON, axis, hourly, tiny_overrides, write_era5_like

# levels at exact heights 14, 16, ..., 26 km in every column, so the field's altitude grid holds
# the data's own values (resampling is exact) and a plain quadrilinear reference applies
EXACT_H_KM = np.arange(14.0, 26.1, 2.0)
EXACT_P_HPA = (160.0, 110.0, 80.0, 55.0, 35.0, 25.0, 15.0)
GRID_KM = np.arange(15.0, 25.01, 0.5)
LAT = axis(CENTER_LAT, 2.0, 0.5)
LON = axis(CENTER_LON, 2.0, 0.5)
TIMES = hourly(5, step_h=3.0)
T_S = (TIMES - np.datetime64("1970-01-01", "ns")) / np.timedelta64(1, "s")


def _exact_heights(t_h, h, lat, lon):
    return EXACT_H_KM[None, :, None, None] + 0 * lat


@pytest.fixture(scope="module")
def random_field(tmp_path_factory):
    """(WindField, u [T, L, Y, X], v) with random winds at exact level heights."""
    rng = np.random.default_rng(7)
    shape = (len(TIMES), len(EXACT_H_KM), len(LAT), len(LON))
    u = rng.normal(0.0, 10.0, shape).astype(np.float32)
    v = rng.normal(0.0, 10.0, shape).astype(np.float32)
    path = write_era5_like(
        tmp_path_factory.mktemp("w") / "random.nc", u_mps=u, v_mps=v, lat=LAT, lon=LON, times=TIMES,
        levels_hpa=EXACT_P_HPA, height_km=_exact_heights,
    )
    with xr.open_dataset(path) as ds:
        field = field_from_dataset(ds.load(), GRID_KM, str(path))
    return field, u.astype(np.float64), v.astype(np.float64)


def _quadrilinear(a, t_s, alt_km, lat, lon):
    """Brute force: sum over the 16 corners of each point's cell, weights from each axis."""
    axes = (T_S, EXACT_H_KM, LAT, LON)
    idx, frac = [], []
    for ax, x in zip(axes, (t_s, alt_km, lat, lon)):
        i = np.clip(np.searchsorted(ax, x, side="right") - 1, 0, len(ax) - 2)
        idx.append(i)
        frac.append((x - ax[i]) / (ax[i + 1] - ax[i]))
    out = np.zeros_like(np.asarray(t_s, dtype=np.float64))
    for corner in itertools.product((0, 1), repeat=4):
        w = np.ones_like(out)
        for c, f in zip(corner, frac):
            w = w * (f if c else 1.0 - f)
        out += w * a[idx[0] + corner[0], idx[1] + corner[1], idx[2] + corner[2], idx[3] + corner[3]]
    return out


def _random_points(n, seed=3):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(T_S[0], T_S[-1], n),
        rng.uniform(15.0, 25.0, n),
        rng.uniform(LAT[0], LAT[-1], n),
        rng.uniform(LON[0], LON[-1], n),
    )


# ---- lookups ------------------------------------------------------------------------------------
def test_at_equals_brute_force_quadrilinear_interpolation(random_field):
    field, u, v = random_field
    t, h, la, lo = _random_points(2000)
    fu, fv, out = field.at(t, h, la, lo)
    np.testing.assert_allclose(fu, _quadrilinear(u, t, h, la, lo), rtol=1e-5, atol=2e-4)
    np.testing.assert_allclose(fv, _quadrilinear(v, t, h, la, lo), rtol=1e-5, atol=2e-4)
    assert not out.any()


def test_at_on_grid_nodes_returns_the_data(random_field):
    field, u, _ = random_field
    fu, _, _ = field.at(T_S[2], 18.0, LAT[5], LON[1])
    assert fu == pytest.approx(u[2, 2, 5, 1], abs=1e-5)  # 18 km is level 2 (14, 16, 18, ...)


def test_column_equals_brute_force_at_every_grid_altitude(random_field):
    field, u, v = random_field
    t, _, la, lo = _random_points(300, seed=4)
    col, out = field.column(t, la, lo)
    assert col.shape == (300, len(GRID_KM)) and col.dtype == np.complex64
    tt, hh = np.broadcast_arrays(t[:, None], GRID_KM[None, :])
    ref_u = _quadrilinear(u, tt, hh, la[:, None] + 0 * hh, lo[:, None] + 0 * hh)
    ref_v = _quadrilinear(v, tt, hh, la[:, None] + 0 * hh, lo[:, None] + 0 * hh)
    np.testing.assert_allclose(col.real, ref_u, rtol=1e-5, atol=2e-4)
    np.testing.assert_allclose(col.imag, ref_v, rtol=1e-5, atol=2e-4)
    assert not out.any()


def test_column_agrees_with_at(random_field):
    field, _, _ = random_field
    t, _, la, lo = _random_points(50, seed=5)
    col, _ = field.column(t, la, lo)
    fu, fv, _ = field.at(t[:, None], GRID_KM[None, :], la[:, None], lo[:, None])
    np.testing.assert_allclose(col.real, fu, atol=1e-4)
    np.testing.assert_allclose(col.imag, fv, atol=1e-4)


def test_lookups_are_batched_over_any_shape(random_field):
    field, _, _ = random_field
    t, h, la, lo = (a.reshape(4, 5, 6) for a in _random_points(120, seed=6))
    fu, fv, out = field.at(t, h, la, lo)
    assert fu.shape == fv.shape == out.shape == (4, 5, 6)
    flat_u, _, _ = field.at(t.ravel(), h.ravel(), la.ravel(), lo.ravel())
    np.testing.assert_array_equal(fu.ravel(), flat_u)
    # time broadcasts against positions, as the simulator passes it ([E, 1] against [E, A])
    fu2, _, _ = field.at(t[:, :1, :1], h, la, lo)
    ref, _, _ = field.at(np.broadcast_to(t[:, :1, :1], h.shape), h, la, lo)
    np.testing.assert_array_equal(fu2, ref)
    col, cout = field.column(t[:, :1, :1], la, lo)
    assert col.shape == (4, 5, 6, len(GRID_KM)) and cout.shape == (4, 5, 6)


def test_longitudes_in_0_360_look_up_the_same_winds(random_field):
    field, _, _ = random_field
    t, h, la, lo = _random_points(100, seed=8)
    a = field.at(t, h, la, lo)
    b = field.at(t, h, la, lo + 360.0)
    np.testing.assert_array_equal(a[0], b[0])
    assert not b[2].any()


@pytest.mark.parametrize(
    "where",
    [
        {"lat": LAT[-1] + 0.7},
        {"lat": LAT[0] - 3.0},
        {"lon": LON[-1] + 1.1},
        {"lon": LON[0] - 0.2},
        {"t": T_S[-1] + 7200.0},
        {"t": T_S[0] - 60.0},
        {"lat": LAT[-1] + 2.0, "lon": LON[0] - 2.0, "t": T_S[-1] + 1e6},
    ],
)
def test_past_the_edge_holds_edge_values_and_flags_outside(random_field, where):
    field, _, _ = random_field
    point = {"t": T_S[1] + 1000.0, "alt": 19.3, "lat": 35.2, "lon": -106.3, **where}
    edge = {
        "t": np.clip(point["t"], T_S[0], T_S[-1]),
        "alt": point["alt"],
        "lat": np.clip(point["lat"], LAT[0], LAT[-1]),
        "lon": np.clip(point["lon"], LON[0], LON[-1]),
    }
    u, v, out = field.at(point["t"], point["alt"], point["lat"], point["lon"])
    eu, ev, eout = field.at(edge["t"], edge["alt"], edge["lat"], edge["lon"])
    assert (u, v) == (eu, ev)  # held at the edge, never wrapped or extrapolated
    assert bool(out) and not bool(eout)
    col, cout = field.column(point["t"], point["lat"], point["lon"])
    ecol, _ = field.column(edge["t"], edge["lat"], edge["lon"])
    np.testing.assert_array_equal(col, ecol)
    assert bool(cout)


def test_points_on_the_edge_are_inside(random_field):
    field, _, _ = random_field
    _, _, out = field.at(np.array([T_S[0], T_S[-1]]), 20.0, np.array([LAT[0], LAT[-1]]), np.array([LON[-1], LON[0]]))
    assert not out.any()


def test_times_are_seconds_since_1970_shared_by_all_fields(random_field):
    field, _, _ = random_field
    assert field.time_s[0] == (np.datetime64("2023-07-01T00:00") - np.datetime64("1970-01-01T00:00")) / np.timedelta64(1, "s")
    np.testing.assert_array_equal(np.diff(field.time_s), 3 * 3600.0)


# ---- ingest: layouts, orders, heights -----------------------------------------------------------
@pytest.fixture(scope="module")
def sheared_files(tmp_path_factory):
    """The same winds written in every layout and order the ingest must accept."""
    folder = tmp_path_factory.mktemp("layouts")

    def u(t_h, h, lat, lon):
        return 10.0 * np.tanh((18.5 - h) / 1.6) + 0.3 * (lat - 35.0) - 0.2 * (lon + 106.6) + 0.1 * t_h

    def v(t_h, h, lat, lon):
        return np.sin(h) + 0.5 * (lon + 106.6) * (lat - 34.0)

    variants = {
        "cds": {},
        "old": {"layout": "old"},
        "shuffled": {"shuffle": True},
        "lon360": {"lon360": True},
        "old_shuffled_lon360": {"layout": "old", "shuffle": True, "lon360": True},
    }
    return {k: write_era5_like(folder / f"{k}.nc", u_mps=u, v_mps=v, **kw) for k, kw in variants.items()}


def _field(path, grid=np.linspace(15.0, 25.0, 11)):
    with xr.open_dataset(path) as ds:
        return field_from_dataset(ds.load(), grid, str(path))


def test_builder_writes_the_cds_layout(sheared_files):
    with xr.open_dataset(sheared_files["cds"]) as ds:
        assert ds["u"].dims == ("valid_time", "pressure_level", "latitude", "longitude")
        assert ds["latitude"].values[0] > ds["latitude"].values[-1]  # descending, as the CDS delivers
        assert all(ds[k].dtype == np.float32 for k in ("u", "v", "z", "t"))
    with xr.open_dataset(sheared_files["old"]) as ds:
        assert ds["u"].dims == ("time", "level", "latitude", "longitude")


@pytest.mark.parametrize("variant", ["old", "shuffled", "lon360", "old_shuffled_lon360"])
def test_any_layout_sort_order_or_longitude_convention_gives_the_same_field(sheared_files, variant):
    ref, other = _field(sheared_files["cds"]), _field(sheared_files[variant])
    np.testing.assert_array_equal(other.uv, ref.uv)
    np.testing.assert_array_equal(other.time_s, ref.time_s)
    assert (other.lat0, other.dlat, other.nlat) == (ref.lat0, ref.dlat, ref.nlat)
    assert other.nlon == ref.nlon
    assert (other.lon0, other.dlon) == pytest.approx((ref.lon0, ref.dlon), abs=1e-9)  # 0-360 -> -180-180 rounds
    assert ref.lon0 == pytest.approx(CENTER_LON - 2.0) and ref.lat0 == pytest.approx(CENTER_LAT - 2.0)


def test_altitude_comes_from_geopotential_per_column(tmp_path):
    # one column (35 N, 106.6 W) has every level 1 km higher at the third time only
    u_levels = np.array([0.0, 3.0, -2.0, 8.0, 1.0, 5.0, -4.0])
    iy, ix, it = 4, 4, 2

    def heights(t_h, h, lat, lon):
        h = EXACT_H_KM[None, :, None, None] + 0 * lat + 0 * lon + 0 * t_h
        h[it, :, iy, ix] += 1.0
        return h

    path = write_era5_like(
        tmp_path / "raised.nc", u_mps=u_levels[None, :, None, None], lat=LAT, lon=LON, times=TIMES,
        levels_hpa=EXACT_P_HPA, height_km=heights,
    )
    grid = np.arange(15.0, 25.01, 0.25)
    field = _field(path, grid)
    u_raised, _, _ = field.at(T_S[it], grid, LAT[iy], LON[ix])
    u_normal, _, _ = field.at(T_S[it - 1], grid, LAT[iy], LON[ix])
    u_neighbour, _, _ = field.at(T_S[it], grid, LAT[iy], LON[ix + 1])
    np.testing.assert_allclose(u_raised, np.interp(grid, EXACT_H_KM + 1.0, u_levels), atol=1e-5)
    np.testing.assert_allclose(u_normal, np.interp(grid, EXACT_H_KM, u_levels), atol=1e-5)
    np.testing.assert_allclose(u_neighbour, u_normal, atol=1e-5)
    # e.g. at 19 km: normal column halfway between 18 km (-2) and 20 km (8) -> 3;
    # raised column: halfway between 17 km (3) and 19 km (-2) -> -2
    assert u_normal[grid == 19.0][0] == pytest.approx(3.0, abs=1e-5)
    assert u_raised[grid == 19.0][0] == pytest.approx(-2.0, abs=1e-5)


def test_standard_atmosphere_levels_are_placed_by_geopotential(tmp_path):
    # u = 2 (h - 15) m/s with h the level's height: linear in height, so exact at any altitude
    path = write_era5_like(tmp_path / "shear.nc", u_mps=lambda t, h, la, lo: 2.0 * (h - 15.0))
    field = _field(path, np.arange(15.0, 25.01, 0.25))
    u, _, _ = field.at(field.time_s[1], np.array([15.0, 16.1, 18.6, 24.9]), CENTER_LAT, CENTER_LON)
    np.testing.assert_allclose(u, [0.0, 2.2, 7.2, 19.8], atol=1e-4)


# ---- loading a profile's pair -------------------------------------------------------------------
def test_load_winds_puts_the_forecast_on_observation_levels_and_truth_on_a_fine_grid(tmp_path):
    fc = write_era5_like(tmp_path / "f.nc", u_mps=5.0)
    tr = write_era5_like(tmp_path / "t.nc", u_mps=-5.0)
    p = load_profile("six_agents.yaml", tiny_overrides(fc, tr, **{"observation.levels": 11}))
    w = load_winds(p, Store(tmp_path / "home"))
    np.testing.assert_allclose(w.forecast.alt_km, np.linspace(15.0, 25.0, 11))
    np.testing.assert_allclose(w.forecast.alt_km, observation_levels_km(p))
    np.testing.assert_allclose(w.truth.alt_km, np.arange(15.0, 25.01, 0.25))
    np.testing.assert_allclose(w.truth.alt_km, truth_grid_km(p))
    assert w.forecast.at(w.forecast.time_s[0], 20.0, CENTER_LAT, CENTER_LON)[0] == pytest.approx(5.0)
    assert w.truth.at(w.truth.time_s[0], 20.0, CENTER_LAT, CENTER_LON)[0] == pytest.approx(-5.0)


def test_store_names_resolve_to_registered_datasets(tmp_path):
    store = Store(tmp_path / "home")
    with store.new_dataset_file("my-winds") as tmp:
        write_era5_like(tmp, u_mps=7.0)
        store.register_dataset("my-winds", tmp, {"source": "test"})
    p = load_profile("six_agents.yaml", tiny_overrides("store:my-winds"))
    w = load_winds(p, store)
    assert w.truth.at(w.truth.time_s[0], 20.0, CENTER_LAT, CENTER_LON)[0] == pytest.approx(7.0)


@pytest.mark.parametrize("spec, says", [("store:absent", "no dataset 'absent'"), ("store:../etc/x", "not allowed"), ("embedded:mars", "unknown embedded")])
def test_bad_store_and_embedded_names_are_refused(tmp_path, spec, says):
    p = load_profile("six_agents.yaml", tiny_overrides(spec))
    with pytest.raises(StoreError) as info:
        load_winds(p, Store(tmp_path / "home"))
    assert says in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "etc").exists()


# ---- every bad wind file: WindDataError naming the file ------------------------------------------
def _bad_file(tmp_path, kind):
    path = tmp_path / f"{kind}.nc"
    if kind == "missing":
        return path, "no such file"
    if kind == "not_netcdf":
        path.write_text("this is not a netCDF file\n")
        return path, "not a readable netCDF"
    builders = {
        "no_z": ({"drop": ("z",)}, "missing variable(s) z"),
        "no_u_v": ({"drop": ("u", "v")}, "missing variable(s) u, v"),
        "nan": ({"nan_at": ("u", 3, 2, 4, 5)}, "NaN"),
        "short": ({"times": hourly(3)}, "covers 2.0 h"),
        "one_time": ({"times": hourly(1)}, "at least 2 times"),
        "small_area": ({"lat": axis(CENTER_LAT, 1.0, 0.25)}, "does not hold the coverage circle"),
        "off_centre": ({"lon": axis(CENTER_LON + 5.0, 2.0, 0.5)}, "does not hold the coverage circle"),
        "low_levels": ({"levels_hpa": (250.0, 200.0, 150.0, 100.0, 70.0)}, "levels span"),
        "high_levels": ({"levels_hpa": (70.0, 50.0, 30.0, 20.0)}, "levels span"),
        "uneven_lat": ({"lat": np.array([33.0, 33.5, 34.0, 35.0, 35.5, 36.0, 37.0])}, "not evenly spaced"),
        "duplicate_time": ({"times": np.concatenate([hourly(4), hourly(4)[-1:]])}, "duplicate"),
        "z_decreasing": ({"height_km": lambda t, h, la, lo: 40.0 - h}, "geopotential does not increase"),
    }
    kwargs, says = builders[kind]
    write_era5_like(path, u_mps=5.0, **kwargs)
    return path, says


BAD_KINDS = [
    "missing", "not_netcdf", "no_z", "no_u_v", "nan", "short", "one_time", "small_area", "off_centre",
    "low_levels", "high_levels", "uneven_lat", "duplicate_time", "z_decreasing",
]


@pytest.mark.parametrize("kind", BAD_KINDS)
@pytest.mark.parametrize("role", ["forecast", "truth"])
def test_bad_wind_file_is_refused_naming_the_file(tmp_path, kind, role):
    bad, says = _bad_file(tmp_path, kind)
    good = write_era5_like(tmp_path / "good.nc", u_mps=5.0)
    # episode of 3 h (180 steps of 60 s) and a 150 km circle at 35 N, 106.6 W
    files = {"forecast": good, "truth": good, role: bad}
    p = load_profile("six_agents.yaml", tiny_overrides(files["forecast"], files["truth"], **{"episode.steps": 180}))
    with pytest.raises(WindDataError) as info:
        load_winds(p, Store(tmp_path / "home"))
    msg = str(info.value)
    assert f"wind file {bad}" in msg and says in msg and "\n" not in msg, msg


def test_episode_longer_than_the_data_says_both_durations(tmp_path):
    path = write_era5_like(tmp_path / "six_hours.nc", u_mps=5.0)
    p = load_profile("six_agents.yaml", {**tiny_overrides(path), "episode.steps": 2880})
    with pytest.raises(WindDataError, match=r"covers 6\.0 h, an episode needs 48\.0 h"):
        load_winds(p, Store(tmp_path / "home"))


def test_load_wind_field_needs_a_grid_of_two_altitudes(tmp_path):
    path = write_era5_like(tmp_path / "w.nc")
    with pytest.raises(ValueError):
        load_wind_field(str(path), np.array([20.0]), Store(tmp_path))


def test_variables_without_a_pressure_level_axis_are_refused_naming_the_file(tmp_path):
    # e.g. a file cut down to one level with the level axis dropped: u, v, z on (time, lat, lon)
    full = write_era5_like(tmp_path / "full.nc", u_mps=5.0)
    with xr.open_dataset(full) as ds:
        flat = ds.load()
    flat["u"] = flat["u"].isel(pressure_level=0, drop=True)
    flat.to_netcdf(tmp_path / "flat.nc")
    p = load_profile("six_agents.yaml", tiny_overrides(tmp_path / "flat.nc"))
    with pytest.raises(WindDataError) as info:
        load_winds(p, Store(tmp_path / "home"))
    assert f"wind file {tmp_path / 'flat.nc'}" in str(info.value) and "\n" not in str(info.value)


# ---- the package's layers ------------------------------------------------------------------------
LAYERS = [
    "inputs", "atmosphere", "field", "layout", "areas",
    "build", "build.perturb", "build.embedded", "build.igra2", "build.gridding", "build.sondes",
    "era5.errors", "era5.request", "era5.credentials", "era5.merge", "era5.client", "era5.fetch", "era5",
    "sources", "",
]


def _winds_imports(path: Path) -> set[str]:
    """rlhab.winds modules a file imports anywhere (functions included), relative to rlhab.winds."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
        for name in names:
            if name == "rlhab.winds" or name.startswith("rlhab.winds."):
                found.add(name.removeprefix("rlhab.winds").lstrip("."))
    return found


def test_the_wind_layers_import_one_way():
    root = Path(rlhab.winds.__file__).parent
    files = {str(p.relative_to(root).with_suffix("")).replace("/", ".").removesuffix("__init__").rstrip("."): p for p in root.rglob("*.py")}
    assert set(files) == set(LAYERS), "a new module in rlhab.winds needs its place in LAYERS"
    for module, path in files.items():
        for imported in _winds_imports(path):
            assert LAYERS.index(imported) < LAYERS.index(module), f"rlhab.winds.{module} imports rlhab.winds.{imported}, a later layer"
    for module, path in files.items():  # the builders and the fetcher stand side by side
        other = "era5" if module.startswith("build") else "build" if module.startswith("era5") else None
        assert other is None or not any(i.split(".")[0] == other for i in _winds_imports(path)), module


def test_the_month_is_checked_in_one_place():
    from rlhab.winds.layout import check_month

    assert check_month(7) == 7 and check_month(12) == 12
    for month, says in ((None, "month is required"), (0, "month 0: must be 1-12"), (13, "month 13: must be 1-12")):
        with pytest.raises(RlhabError, match=says):
            check_month(month)
