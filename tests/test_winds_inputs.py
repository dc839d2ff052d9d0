"""Hostile or careless inputs to the wind tools (issue 10, classes 6, 7, 9, 10, 11), each refused
with one line before any work, skipped and counted, or adapted to; never a traceback."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cds_stub import cds  # noqa: F401 (the fixture)
from igra2_helpers import write_month
from loopback_helpers import one_error_line
from rlhab.cli.main import app
from rlhab.errors import RlhabError, StoreError
from rlhab.store import Store
from rlhab.winds import era5
from rlhab.winds.era5.credentials import Redactor
from rlhab.winds.sources import resolve_wind_path

runner = CliRunner()
AREA_ARG = "37,-109,33,-104"  # 17 x 21 points; at 00/06/12/18 UTC a July is 124 times, 3,472 fields


def fetch_cli(*args):
    return runner.invoke(app, ["fetch-era5", "--month", "7", "--area", AREA_ARG, "--hours", "0-23/6", "--retries", "1", "--retry-wait-s", "0.01", *args])


# ---- class 7: sizes checked before anything is built ------------------------------------------------
def test_hours_are_range_checked_before_they_are_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    t0 = time.perf_counter()
    line = one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--dry-run", "--hours", "0-10000000000"]))
    assert time.perf_counter() - t0 < 5.0  # refused, not expanded (a set of 10^10 hours would take minutes and GBs)
    assert line == "error: --hours 0-10000000000: hours must lie in 0-23 (e.g. 0-23, 0,12 or 0-23/3)"
    assert "step after '/' must be at least 1" in one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--dry-run", "--hours", "0-23/0"]))
    long = ",".join(["1"] * 500) + ",99"
    assert len(one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--dry-run", "--hours", long]))) < 200  # echo capped


@pytest.mark.parametrize(
    "area, says",
    [
        ("45,-125,25,400", "longitudes W and E must lie in [-180, 360]"),
        ("45,-500,25,-95", "longitudes W and E must lie in [-180, 360]"),
        ("45,nan,25,-95", "longitudes W and E must lie in [-180, 360]"),
        ("45,100,25,300", "need W < E once both are read in [-180, 180] (here W 100, E -60"),
        ("inf,-125,25,-95", "need -90 <= S < N <= 90"),
    ],
)
def test_longitudes_past_360_are_refused_not_wrapped(area, says, tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    line = one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--dry-run", "--area", area]))
    assert says in line


def test_longitudes_in_0_360_still_mean_the_same_box():
    assert era5.parse_area("45,235,25,265") == (45.0, -125.0, 25.0, -95.0)


# ---- class 9: secrets never in a message ----------------------------------------------------------
def test_the_redactor_takes_out_the_key_and_any_userinfo():
    redact = Redactor("tok-123456", "http://user:s3cr3t-pass@cds.example/api")
    text = redact("at http://user:s3cr3t-pass@cds.example/api, key tok-123456, again s3cr3t-pass and https://a:b@c.d/e")
    assert text == "at http://***@cds.example/api, key ***, again *** and https://***@c.d/e"


def test_credentials_in_the_url_never_reach_a_message_or_a_file(cds, tmp_path, monkeypatch):
    rc = tmp_path / "home" / ".cdsapirc"
    rc.parent.mkdir(parents=True, exist_ok=True)
    rc.write_text(f"url: http://user:{cds.key}@127.0.0.1:9/api\nkey: {cds.key}\n")  # the discard port: nothing listens
    monkeypatch.delenv("CDSAPI_URL")
    monkeypatch.delenv("CDSAPI_KEY")
    result = fetch_cli()
    line = one_error_line(result)
    assert "cannot reach the Climate Data Store at http://***@127.0.0.1:9/api" in line
    assert cds.key not in result.output and "user:" not in result.output


def test_a_fetched_manifest_records_the_url_without_its_userinfo(cds, tmp_path, monkeypatch):
    monkeypatch.setenv("CDSAPI_URL", cds.url.replace("http://", "http://someone:pw-99887766@"))
    result = fetch_cli()
    assert result.exit_code == 0, result.output
    manifest = Store(tmp_path / "rlhab").manifest_path("era5-sw-us-2023-07").read_text()
    assert "pw-99887766" not in manifest and "someone" not in manifest and cds.key not in manifest
    assert "pw-99887766" not in result.output


# ---- class 10: the culprit is named -----------------------------------------------------------------
@pytest.mark.parametrize("url", ["notaurl", "file:///etc/passwd", "ftp://host/api", "http://"])
def test_a_cds_url_that_is_not_http_is_one_line(cds, monkeypatch, url):
    monkeypatch.setenv("CDSAPI_URL", url)
    line = one_error_line(fetch_cli())
    assert f"the CDS url (from CDSAPI_URL or ~/.cdsapirc) '{url}' is not allowed: give an http:// or https:// URL" in line
    assert cds.hits == []


def test_an_igra2_url_that_is_not_http_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    line = one_error_line(runner.invoke(app, ["build-synthetic-winds", "--month", "7", "--download", "--igra2-url", "file:///etc"]))
    assert line == "error: --igra2-url 'file:///etc' is not allowed: give an http:// or https:// URL with a host, e.g. https://host/path"


def test_perturbing_a_file_with_nans_names_the_input_not_the_output(embedded_home, tmp_path):
    import numpy as np
    import xarray as xr

    src = tmp_path / "forecast-with-nans.nc"
    ds = xr.open_dataset(resolve_wind_path("embedded:sw-us-july", Store(embedded_home))).load()
    ds["u"][0, 0, 0, 0] = np.nan
    ds.to_netcdf(src)
    line = one_error_line(runner.invoke(app, ["build-synthetic-winds", "--perturb", "--from", str(src), "--name", "mine"]))
    assert f"wind file {src}: variable u has 1 NaN" in line and "mine" not in line
    assert not Store(embedded_home).has_dataset("mine")


# ---- class 6: damaged external inputs ---------------------------------------------------------------
def test_one_corrupt_igra2_zip_among_good_ones_is_skipped_and_counted(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    paths = write_month(tmp_path / "sondes", 2023, 7)
    damaged = bytearray(paths[1].read_bytes())
    for i in range(len(damaged) // 2, len(damaged) // 2 + 200):
        damaged[i] ^= 0x5A  # the deflate stream breaks half-way: zlib.error, once the file was already being parsed
    paths[1].write_bytes(bytes(damaged))
    result = runner.invoke(app, ["build-synthetic-winds", "--month", "7", "--sondes", str(tmp_path / "sondes")])
    assert result.exit_code == 0, result.output
    assert f"1 ({paths[1].name} (damaged compressed" in result.output
    counts = Store(tmp_path / "rlhab").read_manifest("sondes-sw-us-2023-07")["counts"]
    assert counts["files_read"] == len(paths) - 1 and counts["soundings_in_month"] == (len(paths) - 1) * 62  # nothing of the damaged file


def _store_with(tmp_path, embedded_home) -> Store:
    import shutil

    store = Store(tmp_path / "rlhab")
    store.datasets_dir.mkdir(parents=True)
    for f in Store(embedded_home).datasets_dir.glob("embedded-*"):
        shutil.copy(f, store.datasets_dir / f.name)
    return store


def test_a_swapped_store_dataset_is_refused(tmp_path, embedded_home):
    store = _store_with(tmp_path, embedded_home)
    for ext in ("nc", "json"):
        (store.datasets_dir / f"mine.{ext}").write_bytes((store.datasets_dir / f"embedded-sw-us-july.{ext}").read_bytes())
    assert resolve_wind_path("store:mine", store) == store.dataset_path("mine")
    (store.datasets_dir / "mine.nc").write_bytes((store.datasets_dir / "embedded-sw-us-july-truth.nc").read_bytes())
    with pytest.raises(StoreError, match="does not match the sha256 in its manifest"):
        resolve_wind_path("store:mine", store)
    for bad in ("{not json", '{"name": "mine"}', "[]"):
        store.manifest_path("mine").write_text(bad)
        with pytest.raises(StoreError, match=r"manifest .*mine.json is corrupt or not written by rlhab"):
            resolve_wind_path("store:mine", store)


def test_a_damaged_embedded_default_is_rebuilt_not_used(tmp_path, embedded_home):
    store = _store_with(tmp_path, embedded_home)
    path = store.dataset_path("embedded-sw-us-july")
    good = path.read_bytes()
    damaged = bytearray(good)
    damaged[len(damaged) // 2] ^= 0xFF
    path.write_bytes(bytes(damaged))
    assert resolve_wind_path("embedded:sw-us-july", store) == path
    assert path.read_bytes() == good  # rebuilt from its recipe, byte for byte
    store.manifest_path("embedded-sw-us-july-truth").write_text("{garbage")
    resolve_wind_path("embedded:sw-us-july-truth", store)
    assert store.has_dataset("embedded-sw-us-july-truth", verify=True)


# ---- class 11: the fetch adapts to the server's limit -------------------------------------------------
def test_a_refused_part_is_halved_until_the_cds_takes_it_and_the_limit_is_kept(cds, tmp_path):
    cds.max_fields = 1000  # the whole month is one request of 3,472 fields; a day of all four is 112
    result = fetch_cli()
    assert result.exit_code == 0, result.output
    # 31 days (3,472) refused, then days 1-16 (1,792); days 1-8 and 9-16 go, and 17-31 is asked in 8 and 7 days
    assert cds.refused == [3472, 1792]
    assert [(r["day"][0], r["day"][-1]) for r in cds.executions] == [("01", "08"), ("09", "16"), ("17", "24"), ("25", "31")]
    manifest = Store(tmp_path / "rlhab").read_manifest("era5-sw-us-2023-07")
    assert manifest["max_fields"] == 896 and manifest["refused_fields"] == 1792
    worked = manifest["max_fields"]
    # the next plan of the same dataset starts from what worked: nothing is refused again
    plan = era5.plan_era5("sw-us", 7, [2023], area=era5.parse_area(AREA_ARG), hours=(0, 6, 12, 18), home=tmp_path / "rlhab")
    assert plan.outputs[0].max_fields == worked and all(p.fields <= worked for p in plan.parts)
    before = len(cds.refused)
    assert fetch_cli().exit_code == 0
    assert len(cds.refused) == before
    # --max-fields stays the first guess whatever was learned
    assert era5.plan_era5("sw-us", 7, [2023], area=(37, -109, 33, -104), hours=(0, 6, 12, 18), max_fields=6000, home=tmp_path / "rlhab").parts[0].fields == 3472


def test_a_rerun_of_a_finished_fetch_to_a_file_sends_nothing(cds, tmp_path):
    cds.max_fields = 1000  # the first try of the whole month (3,472 fields) is refused, then days 1-16
    out = tmp_path / "july.nc"
    assert fetch_cli("--out", str(out)).exit_code == 0
    sent = (len(cds.executions), len(cds.refused))
    assert sent == (4, 2)
    first = out.read_bytes()
    result = fetch_cli("--out", str(out))
    assert result.exit_code == 0, result.output
    assert (len(cds.executions), len(cds.refused)) == sent  # the learned limit splits it alike: every part is cached
    assert out.read_bytes() == first


def test_halving_goes_by_variable_once_a_part_is_one_day(cds, tmp_path):
    cds.max_fields = 60  # a day of all four variables is 112 fields, of two 56, of one 28
    result = fetch_cli()
    assert result.exit_code == 0, result.output
    first = cds.executions[0]
    assert first["day"] == ["01"] and first["variable"] == ["u_component_of_wind", "v_component_of_wind"]
    asked = [(d, v) for r in cds.executions for d in r["day"] for v in r["variable"]]
    assert len(asked) == len(set(asked)) == 31 * 4  # every day of every variable, once
    assert all(len(r["day"]) * len(r["variable"]) * 7 * 4 <= 60 for r in cds.executions)
    assert Store(tmp_path / "rlhab").read_manifest("era5-sw-us-2023-07")["max_fields"] == 56


def test_halving_and_splitting_cover_every_day_and_variable_exactly_once():
    part = era5.plan_era5("sw-us", 7, [2023], max_fields=30000).parts[0]
    a, b = era5.request.halve(part)
    assert a.days + b.days == part.days and a.variables == b.variables == part.variables
    one = era5.request.split_part(part, 672)[0]
    assert one.days == (1,) and era5.request.halve(one)[0].variables == ("u", "v")
    single = era5.request.split_part(part, 168)[0]
    assert single.fields == 168 and era5.request.halve(single) is None
    with pytest.raises(RlhabError, match="max_fields 100: one day of one variable"):
        era5.request.split_part(part, 100)


def test_a_learned_limit_is_read_only_from_a_sound_manifest(tmp_path):
    (tmp_path / "datasets").mkdir()
    man = tmp_path / "datasets" / "era5-x.json"
    for text, want in (('{"max_fields": 2000}', 2000), ('{"max_fields": 0}', None), ('{"max_fields": true}', None), ("[1]", None), ("{bad", None)):
        man.write_text(text)
        assert era5.request.learned_max_fields(tmp_path, "era5-x") == want
    assert era5.request.learned_max_fields(Path(tmp_path / "nowhere"), "era5-x") is None
