"""`rlhab build-synthetic-winds`: soundings -> bins -> grid -> smoothing -> ERA5 layout -> simulator."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from igra2_helpers import ALBUQUERQUE, FLAGSTAFF, TUCSON, ArchiveStub, sounding, wind_levels, write_station
from loopback_helpers import one_error_line
from rlhab.cli.main import app
from rlhab.winds.atmosphere import pressure_pa
from rlhab.winds.build.igra2 import SondeCounts, Sounding
from rlhab.winds.areas import DataRegion
from rlhab.winds.build.gridding import SondeGridSpec, bin_sounding, grid_soundings
from rlhab.store import Store

runner = CliRunner()
BOX = DataRegion("box", "test box", 40.0, -115.0, 30.0, -95.0, 35.0, -105.0)
T0 = np.datetime64("2023-07-01T00:00", "s")


def snd(lat, lon, u, v=0.0, heights_m=np.arange(13000.0, 28001.0, 500.0), when=T0, sid="X"):
    h = np.asarray(heights_m, dtype=np.float64)
    return Sounding(sid, when, lat, lon, h, np.broadcast_to(np.asarray(u, float), h.shape).copy(), np.broadcast_to(np.asarray(v, float), h.shape).copy())


def grid(soundings, **spec):
    args = {"grid_deg": 1.0, "sigma_deg": 0.0, "band_km": (15.0, 25.0)}
    args.update(spec)
    counts = SondeCounts()
    arrays, stats = grid_soundings(soundings, BOX, SondeGridSpec(**args), counts)
    return arrays, stats, counts


def at(arrays, comp, lat, lon, alt_km=20.0, t=0):
    k = int(np.argmin(np.abs(arrays["alt_km"] - alt_km)))
    return float(arrays[comp][t, k, list(arrays["lat"]).index(lat), list(arrays["lon"]).index(lon)])


# ---- binning ------------------------------------------------------------------------------------
def test_bins_take_the_mean_of_their_levels_and_bridge_small_gaps_linearly():
    alt = SondeGridSpec(band_km=(15.0, 25.0)).altitudes_km()
    assert alt[0] == 14.0 and alt[-1] == 26.0 and len(alt) == 49  # 250 m bins over 15-25 km + 1 km margin
    s = Sounding("X", T0, 35.0, -105.0, np.array([15010.0, 15090.0, 16000.0, 21000.0]), np.array([4.0, 6.0, 9.0, 1.0]), np.zeros(4))
    u, v = bin_sounding(s, alt, 250.0, max_gap_km=3.0)
    k = {round(a, 2): i for i, a in enumerate(alt)}
    assert u[k[15.0]] == pytest.approx(5.0)  # mean of 4 and 6, both within 15.0 +- 0.125 km
    assert u[k[16.0]] == pytest.approx(9.0)
    assert u[k[15.5]] == pytest.approx(7.0)  # halfway between the 15.0 bin (5) and the 16.0 bin (9)
    assert np.isnan(u[k[18.0]])  # 16 -> 21 km is a 5 km gap: wider than max_gap_km
    assert np.isnan(u[k[14.0]]) and np.isnan(u[k[22.0]])  # below and above the sounding
    assert np.all(v[np.isfinite(v)] == 0.0)


def test_a_sounding_that_never_reaches_the_band_is_skipped_and_counted():
    arrays, _, counts = grid([snd(35.0, -110.0, 10.0), snd(35.0, -100.0, 5.0, heights_m=np.arange(8000.0, 14001.0, 500.0))])
    assert counts.skipped_never_reach_band == 1 and counts.soundings_used == 1
    assert at(arrays, "u", 35.0, -100.0) == 10.0  # only the first station is left, so it fills the grid


# ---- gridding -------------------------------------------------------------------------------------
def test_nearest_station_gridding_between_two_stations():
    # a westerly of 10 m/s at 110 W, an easterly of 10 m/s at 99 W: the boundary is 104.5 W on 35 N
    arrays, _, _ = grid([snd(35.0, -110.0, 10.0), snd(35.0, -99.0, -10.0)])
    assert at(arrays, "u", 35.0, -105.0) == 10.0 and at(arrays, "u", 35.0, -104.0) == -10.0
    assert at(arrays, "u", 35.0, -115.0) == 10.0 and at(arrays, "u", 35.0, -95.0) == -10.0
    assert arrays["u"].shape == (1, 49, 11, 21)  # 30-40 N, 115-95 W at 1 deg


def test_inverse_distance_gridding_is_the_mean_halfway():
    arrays, _, _ = grid([snd(35.0, -110.0, 10.0), snd(35.0, -100.0, -10.0)], method="idw")
    assert at(arrays, "u", 35.0, -105.0) == pytest.approx(0.0, abs=1e-9)  # equally far from both
    assert at(arrays, "u", 38.0, -105.0) == pytest.approx(0.0, abs=1e-9)
    assert at(arrays, "u", 35.0, -110.0) > 9.9  # 1 km floor: on top of a station, nearly its value


def test_gaussian_smoothing_of_a_step_hand_checked():
    sigma_cells = 2.0  # sigma 2 deg on a 1 deg grid; scipy truncates the kernel at 4 sigma = 8 cells
    arrays, _, _ = grid([snd(35.0, -110.0, 10.0), snd(35.0, -99.0, -10.0)], sigma_deg=2.0)
    d = np.arange(-8, 9)
    w0 = 1.0 / np.exp(-(d**2) / (2 * sigma_cells**2)).sum()  # the kernel's central weight, 0.1995
    # the cell just west of the step keeps +10 w0 (the rest of the kernel cancels out)
    assert at(arrays, "u", 35.0, -105.0) == pytest.approx(10.0 * w0, abs=1e-4)
    assert at(arrays, "u", 35.0, -104.0) == pytest.approx(-10.0 * w0, abs=1e-4)
    assert at(arrays, "u", 35.0, -114.0) == pytest.approx(10.0, abs=1e-5)  # more than 8 cells away: untouched
    unsmoothed, _, _ = grid([snd(35.0, -110.0, 10.0), snd(35.0, -99.0, -10.0)], sigma_deg=0.0)
    assert np.isin(unsmoothed["u"], [10.0, -10.0]).all()  # sigma 0: no smoothing at all


def test_missing_layers_are_filled_in_time_then_in_height():
    t1 = T0 + np.timedelta64(12, "h")
    t2 = T0 + np.timedelta64(24, "h")
    full = np.arange(13000.0, 24001.0, 250.0)  # nobody reaches above 24 km
    arrays, stats, _ = grid([
        snd(35.0, -105.0, 4.0, heights_m=full, when=T0),
        snd(35.0, -105.0, 6.0, heights_m=np.arange(13000.0, 20001.0, 250.0), when=t1),  # stops at 20 km
        snd(35.0, -105.0, 8.0, heights_m=full, when=t2),
    ])
    assert at(arrays, "u", 35.0, -105.0, alt_km=19.0, t=1) == 6.0
    assert at(arrays, "u", 35.0, -105.0, alt_km=22.0, t=1) == pytest.approx(6.0)  # halfway between 4 and 8 in time
    assert at(arrays, "u", 35.0, -105.0, alt_km=25.5, t=2) == 8.0  # above every sounding: the 24 km value
    assert stats["layers_filled_in_height"] == 8 and stats["layer_times_filled_in_time"] == 16


# ---- the command ------------------------------------------------------------------------------------
def _uniform_folder(folder, u=10.0, v=0.0, stations=(ALBUQUERQUE, FLAGSTAFF, TUCSON)):
    heights = np.arange(12000.0, 28001.0, 500.0)
    for st in stations:
        write_station(folder, st[0], sounding(st, "2023-07-01T00", wind_levels(u, v, heights)) + sounding(st, "2023-07-01T12", wind_levels(u, v, heights)), zipped=st is FLAGSTAFF)


def build(tmp_path, *args):
    return runner.invoke(app, ["build-synthetic-winds", "--month", "7", "--year", "2023", "--grid-deg", "1.0", *args])


def test_built_truth_round_trips_through_a_profile_into_the_simulator(tmp_path, monkeypatch):
    """Soundings of a 10 m/s wind from 270 deg: 30 one-minute steps carry every balloon 18 km east."""
    from rlhab.profile import load_profile
    from rlhab.sim import Simulator
    from rlhab.winds import load_winds

    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    _uniform_folder(tmp_path / "sondes")
    result = build(tmp_path, "--sondes", str(tmp_path / "sondes"), "--name", "july-sondes")
    assert result.exit_code == 0, result.output
    assert "july-sondes: 2 times x 49 layers" in result.stdout and "winds.truth=store:july-sondes" in result.stdout
    result = build(tmp_path, "--from", "store:july-sondes", "--perturb", "--name", "july-forecast")
    assert result.exit_code == 0, result.output

    store = Store(tmp_path / "rlhab")
    man = store.read_manifest("july-sondes")
    assert man["source"] == "igra2" and man["counts"]["soundings_used"] == 6 and len(man["station_files"]) == 3
    ds = xr.open_dataset(store.dataset_path("july-sondes"))
    assert list(ds.dims) == ["valid_time", "pressure_level", "latitude", "longitude"] and ds["latitude"].values[0] == 45.0
    assert ds["pressure_level"].values[0] == pytest.approx(pressure_pa(14.0) / 100.0)  # 141.7 hPa at the lowest bin
    assert np.allclose(ds["u"].values, 10.0, atol=1e-5) and np.allclose(ds["v"].values, 0.0, atol=1e-5)
    ds.close()

    profile = load_profile("six_agents.yaml", {"episode.steps": 30, "agents": 3, "winds.truth": "store:july-sondes", "winds.forecast": "store:july-forecast"})
    sim = Simulator(profile, load_winds(profile, store))
    state = sim.reset(0, [0, 1])
    x0, y0 = state.x_km.copy(), state.y_km.copy()
    for k in range(30):
        state = sim.step(state, np.full((2, 3), k % 3))
    # 10 m/s x 1800 s = 18 km over the ground; the region frame stretches east-west by cos(35)/cos(lat)
    lat, _ = sim.latlon(state)
    assert state.y_km - y0 == pytest.approx(np.zeros((2, 3)), abs=1e-6)
    assert state.x_km - x0 == pytest.approx(18.0 * np.cos(np.deg2rad(35.0)) / np.cos(np.deg2rad(lat)), abs=1e-3)


def test_perturbed_truth_is_forecast_plus_seeded_correlated_noise(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    _uniform_folder(tmp_path / "sondes")
    assert build(tmp_path, "--sondes", str(tmp_path / "sondes"), "--name", "base").exit_code == 0
    for name in ("p1", "p2"):
        result = build(tmp_path, "--from", "store:base", "--perturb", "--amplitude-mps", "3", "--seed", "7", "--name", name)
        assert result.exit_code == 0, result.output
    store = Store(tmp_path / "rlhab")
    p1, p2 = (xr.open_dataset(store.dataset_path(n)) for n in ("p1", "p2"))
    du = p1["u"].values - 10.0
    assert np.array_equal(p1["u"].values, p2["u"].values)  # same seed, same field
    assert 1.5 < float(du.std()) < 4.5 and abs(float(du.mean())) < 1.5  # rms ~3 m/s around the base
    assert int(p1.attrs["synthetic"]) == 1 and p1.attrs["truth_of"] == "store:base"
    assert store.read_manifest("p1")["perturbation"]["amplitude_mps"] == 3.0
    p1.close(), p2.close()


def test_a_folder_without_a_usable_sounding_for_the_month_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    folder = tmp_path / "sondes"
    write_station(folder, ALBUQUERQUE[0], sounding(ALBUQUERQUE, "2023-06-30T12", wind_levels(10.0, 0.0, [15000, 20000, 25000])))
    line = one_error_line(build(tmp_path, "--sondes", str(folder)))
    assert "no usable 00Z/12Z sounding for 2023-07" in line and "1 station files read" in line


@pytest.mark.parametrize(
    "args, says",
    [
        (["--method", "kriging"], "--method kriging: unknown (allowed: nearest, idw)"),
        (["--sigma-deg", "-1"], "--sigma-deg -1"),
        (["--bin-m", "1"], "--bin-m 1"),
        (["--from", "store:nothing"], "--from and --perturb go together"),
        (["--region", "atlantis"], "region 'atlantis': unknown (known: sw-us"),
    ],
)
def test_bad_options_are_one_line(tmp_path, monkeypatch, args, says):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    (tmp_path / "sondes").mkdir()
    assert says in one_error_line(build(tmp_path, "--sondes", str(tmp_path / "sondes"), *args))


def test_library_parameters_are_named_as_flags(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    assert "--month is required" in one_error_line(runner.invoke(app, ["build-synthetic-winds", "--sondes", str(tmp_path)]))
    assert "--sondes is required" in one_error_line(runner.invoke(app, ["build-synthetic-winds", "--month", "7"]))
    perturb = ["build-synthetic-winds", "--from", "store:x", "--perturb", "--amplitude-mps", "0"]
    assert "--amplitude-mps 0: must be positive" in one_error_line(runner.invoke(app, perturb))


def test_perturbing_a_dataset_that_is_not_there_names_it(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    assert "no dataset 'ghost'" in one_error_line(build(tmp_path, "--from", "store:ghost", "--perturb"))


def test_download_then_build_from_a_stand_in_archive(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    _uniform_folder(tmp_path / "served", u=0.0, v=-5.0)  # 5 m/s from the north
    files = {}
    for p in (tmp_path / "served").iterdir():
        if p.suffix == ".zip":
            files[p.name] = p.read_bytes()
        else:  # the archive serves zips only
            import io
            import zipfile

            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w") as zf:
                zf.writestr(p.name, p.read_text())
            files[p.name + ".zip"] = buf.getvalue()
    with ArchiveStub(files) as archive:
        result = build(tmp_path, "--download", "--igra2-url", archive.url, "--sondes", str(tmp_path / "got"))
    assert result.exit_code == 0, result.output
    assert "the archive has no file for" in result.stderr  # 8 of the 11 listed stations are not served
    assert sorted(p.name for p in (tmp_path / "got").iterdir()) == sorted(files)
    ds = xr.open_dataset(Store(tmp_path / "rlhab").dataset_path("sondes-sw-us-2023-07"))
    assert np.allclose(ds["v"].values, -5.0, atol=1e-5) and np.allclose(ds["u"].values, 0.0, atol=1e-5)
    ds.close()
