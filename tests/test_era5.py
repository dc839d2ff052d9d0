"""`rlhab fetch-era5`: the real cdsapi client against a stand-in CDS on 127.0.0.1 (tests/cds_stub.py).

Every fetch here is small: a 4 x 5 deg box (17 x 21 points) at 00/06/12/18 UTC, so a whole July
is 124 times and one request of 3,472 fields unless a test asks for a split.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from cds_stub import CdsStub, cds, expected_uv, level_height_km  # noqa: F401 (cds: the fixture)
from loopback_helpers import one_error_line
from rlhab.cli.main import app
from rlhab.winds import era5
from rlhab.errors import RlhabError
from rlhab.store import Store

AREA = (37.0, -109.0, 33.0, -104.0)  # holds the 150 km circle around 35.0 N, 106.6 W
HOURS = (0, 6, 12, 18)
AREA_ARG = "37,-109,33,-104"
runner = CliRunner()


def plan(**kw) -> era5.Era5Plan:
    args = {"area": AREA, "hours": HOURS, "max_fields": 6000}
    args.update(kw)
    return era5.plan_era5("sw-us", 7, [2023], **args)


def fetch(tmp_path, the_plan, logs=None, **kw):
    args = {"retries": 2, "retry_wait_s": 0.01, "log": (logs.append if logs is not None else None)}
    args.update(kw)
    return era5.fetch_era5(the_plan, Store(tmp_path / "rlhab"), **args)


def cli(*args):
    return runner.invoke(app, ["fetch-era5", "--month", "7", "--area", AREA_ARG, "--hours", "0-23/6", "--retries", "1", "--retry-wait-s", "0.01", *args])


def cache_files(tmp_path) -> list[str]:
    d = tmp_path / "rlhab" / "cache" / "era5"
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


# ---- the plan ---------------------------------------------------------------------------------
def test_a_default_month_splits_into_weeks_within_the_cost_limit():
    p = era5.plan_era5("sw-us", 7, [2023])
    assert [(q.days[0], q.days[-1]) for q in p.parts] == [(1, 8), (9, 16), (17, 24), (25, 31)]
    assert all(q.fields <= 6000 for q in p.parts)
    assert p.total_fields == 4 * 7 * 31 * 24 == 20832  # u, v, z, t x 7 levels x 31 days x 24 h
    assert p.outputs[0].name == "era5-sw-us-2023-07" and p.area == (45.0, -125.0, 25.0, -95.0)
    req = p.parts[0].request()
    assert req["variable"] == ["u_component_of_wind", "v_component_of_wind", "geopotential", "temperature"]
    assert req["pressure_level"] == ["150", "125", "100", "70", "50", "30", "20"]
    assert req["time"][:2] == ["00:00", "01:00"] and req["day"][0] == "01" and req["month"] == ["07"]
    assert req["area"] == [45.0, -125.0, 25.0, -95.0] and req["data_format"] == "netcdf"
    assert era5.grid_size(p.area) == (81, 121)  # 20 deg / 0.25 + 1, 30 deg / 0.25 + 1
    assert p.estimated_bytes(p.parts[0]) == 5376 * 81 * 121 * 4


def test_one_day_too_big_for_a_request_splits_by_variable_too():
    p = era5.plan_era5("sw-us", 7, [2023], max_fields=500)  # a day of all four is 672 fields
    assert {q.variables for q in p.parts} == {("u",), ("v",), ("z",), ("t",)}
    assert all(q.fields <= 500 for q in p.parts) and len(p.parts) == 4 * 16  # 168 fields/day -> 2 days
    assert sum(q.fields for q in p.parts) == 20832


def test_several_years_give_one_dataset_each():
    p = era5.plan_era5("sw-us", 7, [2023, 2022], name="jul")
    assert [(o.year, o.name) for o in p.outputs] == [(2022, "jul-2022"), (2023, "jul-2023")]


@pytest.mark.parametrize(
    "kwargs, says",
    [
        ({"month": 13}, "month 13: must be 1-12"),
        ({"levels_hpa": (100, 70, 50)}, "does not bracket the 15-25 km band"),
        ({"variables": ("u", "v")}, "must include u, v and z"),
        ({"variables": ("u", "v", "z", "q")}, "unknown q"),
        ({"area": (30, -100, 40, -90)}, "need -90 <= S < N <= 90"),
        ({"max_fields": 100}, "already 168 fields"),
        ({"years": [1900]}, "ERA5 starts in 1940"),
        ({"name": "../escape"}, "is not allowed"),
    ],
)
def test_bad_requests_are_refused_before_any_network_call(kwargs, says):
    args = {"region": "sw-us", "month": 7, "years": [2023], **kwargs}
    with pytest.raises(RlhabError) as info:
        era5.plan_era5(**args)
    assert says in str(info.value)


@pytest.mark.parametrize("text, hours", [("0-23", tuple(range(24))), ("0,12", (0, 12)), ("0-23/6", (0, 6, 12, 18)), ("12", (12,))])
def test_hours_are_parsed(text, hours):
    assert era5.parse_hours(text) == hours


def test_dry_run_prints_the_requests_and_size_without_credentials_or_network(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CDSAPI_URL", raising=False)
    monkeypatch.delenv("CDSAPI_KEY", raising=False)
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    with CdsStub() as stub:
        result = runner.invoke(app, ["fetch-era5", "--month", "7", "--dry-run"])
        assert stub.hits == []
    assert result.exit_code == 0, result.output
    assert "request 4:" in result.stdout and "request 5:" not in result.stdout
    assert '"u_component_of_wind"' in result.stdout
    assert "total: 4 request(s), 20,832 fields" in result.stdout and "816.7 MB" in result.stdout  # 20832 x 81 x 121 x 4 B
    assert not (tmp_path / "rlhab").exists()


def test_library_errors_name_parameters_and_the_cli_shows_flags(tmp_path, monkeypatch):
    from rlhab.cli.common import flag_message

    flags = {"month": "--month", "hours": "--hours", "levels": "--levels", "max_fields": "--max-fields", "levels_hpa": "--levels"}
    assert flag_message(RlhabError("month 13: must be 1-12", param="month"), flags) == "--month 13: must be 1-12"
    assert flag_message(RlhabError("levels_hpa 5: too few", param="levels_hpa"), flags) == "--levels 5: too few"
    assert flag_message(RlhabError("region 'x': unknown", param="region"), flags) == "region 'x': unknown"
    with pytest.raises(RlhabError) as err:
        era5.plan_era5("sw-us", 13, [2023])
    assert err.value.param == "month" and str(err.value).startswith("month 13")
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    with pytest.raises(RlhabError, match="^years 1900: ERA5 starts in 1940"):
        era5.plan_era5("sw-us", 7, [1900])
    assert "--year 1900: ERA5 starts in 1940" in one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--year", "1900", "--dry-run"]))
    assert "--month is required" in one_error_line(runner.invoke(app, ["fetch-era5", "--dry-run"]))
    assert "--hours 0-24: hours must lie in 0-23" in one_error_line(runner.invoke(app, ["fetch-era5", "--month", "7", "--hours", "0-24", "--dry-run"]))


# ---- fetching ---------------------------------------------------------------------------------
def test_fetch_registers_a_dataset_a_profile_can_use(cds, tmp_path):
    from rlhab.profile import load_profile
    from rlhab.winds import load_winds

    logs: list[str] = []
    [res] = fetch(tmp_path, plan(), logs)
    assert res.name == "era5-sw-us-2023-07" and res.in_store and res.parts_downloaded == 1 and res.times == 124
    store = Store(tmp_path / "rlhab")
    man = store.read_manifest(res.name)
    assert man["source"] == "era5" and man["rlhab_version"] and len(man["requests"]) == 1
    assert man["requests"][0]["request"] == plan().parts[0].request()
    assert store.has_dataset(res.name, verify=True)
    ds = xr.open_dataset(res.path)
    assert list(ds["latitude"].values[:2]) == [37.0, 36.75]  # the CDS layout: latitude descending
    assert {"u", "v", "z", "t"} <= set(ds.data_vars) and json.loads(ds.attrs["rlhab_requests"])[0]["day"][-1] == "31"
    # a hand-checkable value: 50 hPa sits at 20.58 + 0.25 km, so u = 9 tanh((18.6 - 20.83) / 1.6) = -7.95 m/s at 35 N
    u50 = float(ds["u"].sel(valid_time="2023-07-01T06:00", pressure_level=50.0, latitude=35.0, longitude=-106.0))
    assert u50 == pytest.approx(-7.95, abs=0.01)
    assert u50 == pytest.approx(float(expected_uv(6.0, 50.0, 35.0, -106.0)[0]), abs=1e-5)
    ds.close()
    # it loads as both forecast and truth of a profile
    profile = load_profile("six_agents.yaml", {"episode.steps": 30, "agents": 3, "winds.forecast": f"store:{res.name}", "winds.truth": f"store:{res.name}"})
    winds = load_winds(profile, store)
    # between the 70 and 50 hPa levels (18.69 and 20.83 km) a column is linear in height
    h70, h50 = level_height_km(70.0), level_height_km(50.0)
    u70 = float(expected_uv(6.0, 70.0, 35.0, -106.0)[0])
    u, v, out = winds.truth.at(winds.truth.time_s[1], 20.0, 35.0, -106.0)
    assert not out and float(u) == pytest.approx(u70 + (20.0 - h70) / (h50 - h70) * (u50 - u70), abs=1e-4)
    # the key is never written or logged
    for text in [*logs, res.path.read_bytes().decode("latin-1"), store.manifest_path(res.name).read_text()]:
        assert cds.key not in text


def test_a_split_request_is_merged_into_one_dataset(cds, tmp_path):
    cds.max_fields = 1000
    p = plan(max_fields=1000)  # 112 fields a day -> 8 days a part
    assert len(p.parts) == 4
    [res] = fetch(tmp_path, p)
    assert len(cds.executions) == 4 and all(len(r["day"]) <= 8 for r in cds.executions)
    ds = xr.open_dataset(res.path)
    assert ds.sizes["valid_time"] == 124 and np.all(np.diff(ds["valid_time"].values) == np.timedelta64(6, "h"))
    t_h = (ds["valid_time"].values - np.datetime64("2023-07-01")) / np.timedelta64(1, "h")
    u, v = expected_uv(t_h[:, None, None, None], ds["pressure_level"].values[None, :, None, None], ds["latitude"].values[None, None, :, None], ds["longitude"].values[None, None, None, :])
    assert np.allclose(ds["u"].values, u, atol=1e-5) and np.allclose(ds["v"].values, v, atol=1e-5)
    ds.close()


def test_parts_split_by_variable_and_time_merge_too(cds, tmp_path):
    p = plan(hours=(0, 12), max_fields=50)  # 56 fields a day > 50: one variable, 3 days a part
    assert len(p.parts) == 44
    [res] = fetch(tmp_path, p)
    ds = xr.open_dataset(res.path)
    assert ds.sizes["valid_time"] == 62 and {"u", "v", "z", "t"} <= set(ds.data_vars)
    assert np.isfinite(ds["t"].values).all()
    ds.close()


def test_an_interrupted_fetch_resumes_with_the_parts_it_had(cds, tmp_path):
    p = plan(max_fields=1000)
    cds.fail_next("execution", 503, times=10, after=2)  # parts 1 and 2 get through, then the CDS is down
    with pytest.raises(era5.CdsError) as info:
        fetch(tmp_path, p, retries=1)
    assert "HTTP 503" in str(info.value) and "run the same command again" in str(info.value)
    assert not Store(tmp_path / "rlhab").has_dataset("era5-sw-us-2023-07")
    assert len(cache_files(tmp_path)) == 4  # two parts, each a .nc and its .json; no temporary files
    cds.clear_faults()
    before = len(cds.executions)
    logs: list[str] = []
    [res] = fetch(tmp_path, p, logs)
    assert len(cds.executions) - before == 2  # only parts 3 and 4 are asked for again
    assert res.parts_reused == 2 and res.parts_downloaded == 2
    assert sum("already here" in m for m in logs) == 2


def test_a_job_submitted_before_an_interruption_is_picked_up_not_queued_again(cds, tmp_path):
    p = plan(max_fields=1000)
    cds.fail_next("results", 503, times=10, after=1)  # part 2's job is accepted, then its results fail
    with pytest.raises(era5.CdsError):
        fetch(tmp_path, p, retries=1)
    assert len(cds.executions) == 2 and any(name.endswith(".job") for name in cache_files(tmp_path))
    cds.clear_faults()
    logs: list[str] = []
    [res] = fetch(tmp_path, p, logs)
    assert len(cds.executions) == 4  # parts 3 and 4 only: part 2's job was picked up
    assert any("picking up CDS job" in m for m in logs) and res.parts_downloaded == 3
    assert not any(name.endswith(".job") for name in cache_files(tmp_path))


def test_a_dropped_connection_resumes_the_same_download(cds, tmp_path):
    cds.drop_next = 1
    [res] = fetch(tmp_path, plan())
    assert any(path.startswith("/download/") and rng.startswith("bytes=") for _, path, rng in cds.hits)
    assert len(cds.executions) == 1
    assert xr.open_dataset(res.path).sizes["valid_time"] == 124


def test_transient_server_errors_are_retried(cds, tmp_path):
    cds.fail_next("process", 502)
    cds.fail_next("execution", 503, times=2)
    cds.fail_next("job", 500)
    cds.fail_next("download", 504)
    [res] = fetch(tmp_path, plan(), retries=3)
    assert res.parts_downloaded == 1 and len(cds.executions) == 1
    assert sum(1 for m, path, _ in cds.hits if m == "POST") == 3


def test_an_unreachable_server_is_one_line(cds, monkeypatch):
    monkeypatch.setenv("CDSAPI_URL", "http://127.0.0.1:9/api")  # the discard port: nothing listens
    line = one_error_line(cli())
    assert "cannot reach the Climate Data Store at http://127.0.0.1:9/api" in line


def test_a_bad_key_is_one_line_that_never_shows_the_key(cds, monkeypatch):
    monkeypatch.setenv("CDSAPI_KEY", "wrong-token-5c1e")
    line = one_error_line(cli())
    assert "rejected the API key (HTTP 401" in line and "personal access token" in line
    assert "wrong-token-5c1e" not in line


def test_missing_credentials_say_what_to_do(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CDSAPI_URL", raising=False)
    monkeypatch.delenv("CDSAPI_KEY", raising=False)
    monkeypatch.delenv("CDSAPI_RC", raising=False)
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    line = one_error_line(cli())
    assert "no Climate Data Store credentials" in line and "~/.cdsapirc" in line and "CDSAPI_KEY" in line


def test_credentials_come_from_a_cdsapirc_too(cds, tmp_path, monkeypatch):
    rc = tmp_path / "home" / ".cdsapirc"
    rc.parent.mkdir(parents=True, exist_ok=True)
    rc.write_text(f"url: {cds.url}\nkey: {cds.key}\n")
    monkeypatch.delenv("CDSAPI_URL")
    monkeypatch.delenv("CDSAPI_KEY")
    result = cli()
    assert result.exit_code == 0, result.output
    assert "era5-sw-us-2023-07" in result.stdout and "winds.forecast=store:era5-sw-us-2023-07" in result.stdout
    assert cds.key not in result.output


def test_an_old_style_key_is_refused(cds, monkeypatch):
    monkeypatch.setenv("CDSAPI_KEY", "12345:abcdef")
    line = one_error_line(cli())
    assert "old 'UID:KEY' pair" in line and "abcdef" not in line


def test_a_request_refused_even_at_one_day_of_one_variable_is_one_line_saying_what_to_ask(cds, tmp_path):
    cds.max_fields = 20  # one day of one variable is 7 levels x 4 hours = 28 fields
    line = one_error_line(cli())
    assert "refused" in line and "cost limits exceeded" in line and "one day of one variable (28 fields)" in line
    assert "ask for fewer hours or pressure levels" in line
    assert not Store(tmp_path / "rlhab").has_dataset("era5-sw-us-2023-07")
    assert cds.executions == [] and min(cds.refused) == 28


def test_a_truncated_delivery_is_fetched_again(cds, tmp_path):
    cds.truncate_next = 1
    logs: list[str] = []
    [res] = fetch(tmp_path, plan(), logs)
    assert len(cds.executions) == 2
    assert any("bad delivery (not a readable netCDF file" in m for m in logs)
    assert xr.open_dataset(res.path).sizes["valid_time"] == 124


def test_deliveries_truncated_every_time_end_in_one_line_and_leave_nothing_half_written(cds, tmp_path):
    cds.truncate_next = 10
    line = one_error_line(cli())
    assert "unusable 3 times" in line and "not a readable netCDF file" in line
    assert cache_files(tmp_path) == []
    assert not (tmp_path / "rlhab" / "datasets").exists() or not list((tmp_path / "rlhab" / "datasets").iterdir())


def test_a_zipped_delivery_is_unpacked_and_merged(cds, tmp_path):
    cds.zip_deliveries = True
    logs: list[str] = []
    [res] = fetch(tmp_path, plan(), logs)
    assert any("zipped delivery" in m for m in logs)
    ds = xr.open_dataset(res.path)
    assert {"u", "v", "z", "t"} <= set(ds.data_vars) and ds.sizes["valid_time"] == 124
    ds.close()


def test_out_writes_a_file_instead_of_the_store(cds, tmp_path):
    target = tmp_path / "mine" / "july.nc"
    result = cli("--out", str(target))
    assert result.exit_code == 0, result.output
    assert target.is_file() and not Store(tmp_path / "rlhab").has_dataset("era5-sw-us-2023-07")
    assert f"winds.forecast={target}" in result.stdout
