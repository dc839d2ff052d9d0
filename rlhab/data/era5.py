"""ERA5 pressure levels from the Climate Data Store (CDS), through the real `cdsapi` client.

`plan_era5` validates a request and splits it deterministically, before any network call and
without credentials (that is all ``--dry-run`` needs). `fetch_era5` then downloads the parts:

- A month of hourly u, v, z, t on 7 levels is ~21,000 fields, past the CDS cost limits, so each
  year is split into contiguous day blocks (by variable too when one day is already too much)
  of at most ``max_fields`` fields (variables x levels x days x hours) each.
- Each part is cached under ``$RLHAB_HOME/cache/era5/<hash of its request>.nc`` with a sidecar
  ``.json`` (request, sha256). It arrives in a temporary file, is unzipped if the CDS zipped it,
  checked (opens, has its variables, times and levels, no NaN) and only then renamed, so a
  re-run reuses every valid part and an interrupted fetch resumes where it stopped; a part's
  CDS job id waits in ``<hash>.job`` meanwhile, so a re-run picks a queued job up instead of
  queueing the request again.
- The parts of a year are merged into one dataset in the new CDS layout (valid_time,
  pressure_level, latitude descending, longitude), validated by `WindField.from_dataset`, and
  registered in the store with a manifest of the requests and the rlhab version. Several years
  give one dataset each: a time axis with an 11-month gap would be interpolated across.

Credentials follow the client's conventions (``~/.cdsapirc`` with ``url:`` and ``key:``, or
CDSAPI_URL / CDSAPI_KEY). The key is passed to the client only: it is redacted from every
message and never written anywhere.
"""

from __future__ import annotations

import calendar
import hashlib
import json
import math
import os
import tempfile
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Sequence

import numpy as np

from rlhab.data.atmosphere import G0_MPS2, altitude_km
from rlhab.data.regions import check_area, get_region
from rlhab.errors import RlhabError
from rlhab.store import Store, atomic_path, atomic_write_json, atomic_write_text, sha256_file, utc_now, validate_name

if TYPE_CHECKING:
    import xarray as xr

DATASET = "reanalysis-era5-pressure-levels"
VARIABLES = {"u": "u_component_of_wind", "v": "v_component_of_wind", "z": "geopotential", "t": "temperature"}
REQUIRED_VARIABLES = ("u", "v", "z")
DEFAULT_LEVELS_HPA = (150, 125, 100, 70, 50, 30, 20)
DEFAULT_MAX_FIELDS = 6000  # fields per request; the CDS refuses ~9,000 for this dataset, accepts ~6,000
GRID_DEG = 0.25  # ERA5's native grid
BYTES_PER_VALUE = 4  # float32, before netCDF compression


class CdsError(RlhabError):
    """The Climate Data Store could not deliver (network, server, job failure, bad delivery)."""


class CdsCredentialsError(CdsError):
    """Missing, malformed or rejected CDS credentials."""


class CdsRefusedError(CdsError):
    """The CDS refused a request as too large (its cost limits)."""


# ---------------------------------------------------------------------------------------------
# parsing CLI-style values
# ---------------------------------------------------------------------------------------------
def parse_hours(text: str) -> tuple[int, ...]:
    """'0-23', '0,6,12,18' or '0-23/3' -> sorted unique UTC hours."""
    out: set[int] = set()
    try:
        for item in str(text).split(","):
            item = item.strip()
            rng, _, step = item.partition("/")
            lo, _, hi = rng.partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            out.update(range(a, b + 1, int(step) if step else 1))
    except ValueError:
        raise RlhabError(f"--hours {text}: expected hours 0-23 like 0-23, 0,12 or 0-23/3") from None
    if not out or min(out) < 0 or max(out) > 23:
        raise RlhabError(f"--hours {text}: hours must lie in 0-23 (e.g. 0-23, 0,12 or 0-23/3)")
    return tuple(sorted(out))


def parse_years(items: Sequence[str]) -> tuple[int, ...]:
    """['2022,2023', '2021'] (repeated and/or comma-separated) -> sorted unique years."""
    try:
        years = {int(y) for item in items for y in str(item).split(",") if y.strip()}
    except ValueError:
        raise RlhabError(f"--year {' '.join(map(str, items))}: expected years like 2023 or 2021,2022") from None
    if not years:
        raise RlhabError("--year: give at least one year")
    return tuple(sorted(years))


def parse_levels(text: str) -> tuple[int, ...]:
    """'150,125,100' -> pressure levels in hPa, highest pressure (lowest altitude) first."""
    try:
        levels = {int(x) for x in str(text).split(",") if x.strip()}
    except ValueError:
        raise RlhabError(f"--levels {text}: expected integer pressure levels in hPa, e.g. 150,125,100,70,50,30,20") from None
    if len(levels) < 2 or min(levels) < 1 or max(levels) > 1000:
        raise RlhabError(f"--levels {text}: need at least 2 pressure levels between 1 and 1000 hPa")
    return tuple(sorted(levels, reverse=True))


def parse_area(text: str) -> tuple[float, float, float, float]:
    """'N,W,S,E' in degrees -> a checked box."""
    parts = str(text).split(",")
    if len(parts) != 4:
        raise RlhabError(f"--area {text}: expected N,W,S,E in degrees, e.g. 45,-125,25,-95")
    return check_area(parts, "--area")


def parse_band(text: str) -> tuple[float, float]:
    """'15,25' -> (min, max) altitude in km."""
    try:
        lo, hi = (float(x) for x in str(text).split(","))
    except ValueError:
        raise RlhabError(f"--band-km {text}: expected min,max altitude in km, e.g. 15,25") from None
    if not 0.0 <= lo < hi <= 60.0:
        raise RlhabError(f"--band-km {text}: need 0 <= min < max <= 60")
    return lo, hi


def default_band_km() -> tuple[float, float]:
    """The profiles' default flight band (one source of the number)."""
    from rlhab.profile import Episode

    lo, hi = Episode().altitude_km
    return float(lo), float(hi)


# ---------------------------------------------------------------------------------------------
# the plan: validated, split, named; no network
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Era5Part:
    """One CDS request: a block of days of one year and month, some variables, every level."""

    year: int
    month: int
    days: tuple[int, ...]
    hours: tuple[int, ...]
    variables: tuple[str, ...]  # short names: u, v, z, t
    levels_hpa: tuple[int, ...]
    area: tuple[float, float, float, float]  # N, W, S, E

    def request(self) -> dict:
        """The request body, in the keys and string forms the new CDS takes."""
        return {
            "product_type": ["reanalysis"],
            "variable": [VARIABLES[v] for v in self.variables],
            "year": [f"{self.year}"],
            "month": [f"{self.month:02d}"],
            "day": [f"{d:02d}" for d in self.days],
            "time": [f"{h:02d}:00" for h in self.hours],
            "pressure_level": [str(p) for p in self.levels_hpa],
            "data_format": "netcdf",
            "download_format": "unarchived",
            "area": [float(x) for x in self.area],
        }

    def key(self) -> str:
        """Content address of the request (names its cache file)."""
        return hashlib.sha256(json.dumps(self.request(), sort_keys=True).encode()).hexdigest()[:24]

    @property
    def fields(self) -> int:
        return len(self.variables) * len(self.levels_hpa) * len(self.days) * len(self.hours)

    def times(self) -> np.ndarray:
        """Every valid time the part must hold, datetime64[s], ascending."""
        return np.array(
            [np.datetime64(f"{self.year:04d}-{self.month:02d}-{d:02d}T{h:02d}:00", "s") for d in self.days for h in self.hours]
        )

    def label(self) -> str:
        days = f"{self.days[0]:02d}" if len(self.days) == 1 else f"{self.days[0]:02d}-{self.days[-1]:02d}"
        return f"{self.year}-{self.month:02d} days {days} of {','.join(self.variables)}"


def grid_size(area: tuple[float, float, float, float]) -> tuple[int, int]:
    """(latitudes, longitudes) of the 0.25 deg ERA5 grid inside [N, W, S, E]."""
    n, w, s, e = area
    return int(math.floor((n - s) / GRID_DEG + 1e-9)) + 1, int(math.floor((e - w) / GRID_DEG + 1e-9)) + 1


@dataclass(frozen=True)
class Era5Output:
    """One year of the plan: its parts and where the merged dataset goes."""

    year: int
    name: str
    out: Path | None  # a file instead of the store
    parts: tuple[Era5Part, ...]


@dataclass(frozen=True)
class Era5Plan:
    region: str
    area: tuple[float, float, float, float]
    month: int
    levels_hpa: tuple[int, ...]
    hours: tuple[int, ...]
    variables: tuple[str, ...]
    max_fields: int
    band_km: tuple[float, float]
    outputs: tuple[Era5Output, ...]

    @property
    def parts(self) -> list[Era5Part]:
        return [p for o in self.outputs for p in o.parts]

    def estimated_bytes(self, part: Era5Part) -> int:
        ny, nx = grid_size(part.area)
        return part.fields * ny * nx * BYTES_PER_VALUE

    @property
    def total_fields(self) -> int:
        return sum(p.fields for p in self.parts)

    @property
    def total_bytes(self) -> int:
        return sum(self.estimated_bytes(p) for p in self.parts)


def output_names(name: str | None, default: str, month: int, years: Sequence[int], out: Path | str | None) -> list[tuple[int, str, Path | None]]:
    """(year, dataset name, output file) per year: NAME, NAME-YEAR for several, or DEFAULT-YEAR-MM.

    One dataset per year: a time axis with a gap of eleven months would be interpolated across.
    """
    res = []
    for y in years:
        ds_name = validate_name((f"{name}-{y}" if len(years) > 1 else name) if name else f"{default}-{y}-{month:02d}")
        o = Path(out).expanduser() if out is not None else None
        if o is not None and len(years) > 1:
            o = o.with_name(f"{o.stem}-{y}{o.suffix}")
        res.append((y, ds_name, o))
    return res


def _split(n_days: int, per_day: int, max_fields: int) -> list[np.ndarray]:
    per_part = max(1, max_fields // per_day)
    n_parts = math.ceil(n_days / per_part)
    return np.array_split(np.arange(1, n_days + 1), n_parts)


def plan_era5(
    region: str,
    month: int | None,
    years: Sequence[int] = (2023,),
    *,
    area: tuple[float, float, float, float] | None = None,
    levels_hpa: Sequence[int] = DEFAULT_LEVELS_HPA,
    hours: Sequence[int] = tuple(range(24)),
    variables: Sequence[str] = ("u", "v", "z", "t"),
    max_fields: int = DEFAULT_MAX_FIELDS,
    band_km: tuple[float, float] | None = None,
    name: str | None = None,
    out: Path | str | None = None,
    home: Path | None = None,
) -> Era5Plan:
    """Check everything a request needs and split it into parts; raises RlhabError on bad input."""
    if month is None:
        raise RlhabError("--month is required: a month 1-12 (the paper's setting: 7)")
    if not 1 <= int(month) <= 12:
        raise RlhabError(f"--month {month}: must be 1-12")
    years = tuple(sorted(set(int(y) for y in years)))
    if not years or min(years) < 1940 or max(years) > 2100:
        raise RlhabError(f"--year {','.join(map(str, years))}: ERA5 starts in 1940; give years from 1940 on")
    reg = get_region(region, home)
    box = check_area(area, "--area") if area is not None else reg.area
    unknown = [v for v in variables if v not in VARIABLES]
    if unknown:
        raise RlhabError(f"--variables {','.join(variables)}: unknown {', '.join(unknown)} (allowed: {', '.join(VARIABLES)})")
    variables = tuple(v for v in VARIABLES if v in set(variables))
    lacking = [v for v in REQUIRED_VARIABLES if v not in variables]
    if lacking:
        raise RlhabError(f"--variables {','.join(variables)}: must include u, v and z (a wind field needs them), lacks {', '.join(lacking)}")
    levels_hpa = tuple(sorted({int(p) for p in levels_hpa}, reverse=True))
    band = band_km or default_band_km()
    lo_km, hi_km = float(altitude_km(levels_hpa[0] * 100.0)), float(altitude_km(levels_hpa[-1] * 100.0))
    if lo_km > band[0] or hi_km < band[1]:
        raise RlhabError(
            f"--levels {','.join(map(str, levels_hpa))}: span {lo_km:.1f}-{hi_km:.1f} km in the standard atmosphere, "
            f"which does not bracket the {band[0]:g}-{band[1]:g} km band (include 150 or 125 hPa and 20 hPa)"
        )
    hours = tuple(sorted(set(int(h) for h in hours)))
    if max_fields < 1:
        raise RlhabError(f"--max-fields {max_fields}: must be at least 1")
    ny, nx = grid_size(box)
    if ny < 2 or nx < 2:
        raise RlhabError(f"--area {','.join(f'{x:g}' for x in box)}: spans fewer than 2 grid points ({GRID_DEG} deg) in latitude or longitude")

    per_day = len(variables) * len(levels_hpa) * len(hours)
    if per_day <= max_fields:
        groups = [variables]
    else:
        groups = [(v,) for v in variables]
        per_day = len(levels_hpa) * len(hours)
        if per_day > max_fields:
            raise RlhabError(
                f"--max-fields {max_fields}: one day of one variable on {len(levels_hpa)} levels at {len(hours)} hours "
                f"is already {per_day} fields; ask for fewer --hours or --levels, or raise --max-fields"
            )
    names = {y: (n, o) for y, n, o in output_names(name, f"era5-{region}", int(month), years, out)}
    outputs = []
    for year in years:
        n_days = calendar.monthrange(year, int(month))[1]
        parts = tuple(
            Era5Part(year, int(month), tuple(int(d) for d in days), hours, group, levels_hpa, box)
            for group in groups
            for days in _split(n_days, per_day, max_fields)
        )
        outputs.append(Era5Output(year, names[year][0], names[year][1], parts))
    return Era5Plan(region, box, int(month), levels_hpa, hours, variables, max_fields, band, tuple(outputs))


# ---------------------------------------------------------------------------------------------
# credentials and the client
# ---------------------------------------------------------------------------------------------
def _rc_path() -> str:
    return os.environ.get("CDSAPI_RC", "~/.cdsapirc")


def cds_credentials() -> tuple[str, str]:
    """(url, key) the way cdsapi finds them, or a CdsCredentialsError saying what to do."""
    from cdsapi.api import get_url_key_verify

    try:
        url, key, _ = get_url_key_verify(None, None, None)
    except Exception:  # cdsapi raises a bare Exception for a missing/incomplete configuration
        raise CdsCredentialsError(
            f"no Climate Data Store credentials: create {_rc_path()} with the lines 'url: https://cds.climate.copernicus.eu/api' "
            "and 'key: <your personal access token>' (from your CDS profile page), or set CDSAPI_URL and CDSAPI_KEY"
        ) from None
    if ":" in key:
        raise CdsCredentialsError(
            f"the CDS key (from CDSAPI_KEY or {_rc_path()}) looks like an old 'UID:KEY' pair; the new Climate Data Store "
            "takes the personal access token shown on your CDS profile page"
        )
    return url, key


class _Redactor:
    def __init__(self, key: str):
        self.key = key

    def __call__(self, text: str) -> str:
        return text.replace(self.key, "***") if self.key else text


def make_client(url: str, key: str, *, progress: bool, retries: int, retry_wait_s: float, log: Callable[[str], None]):
    """The real cdsapi client, with its messages routed to `log` (redacted) and debug dropped.

    The client's debug messages print the key, so they are discarded, never logged. Its
    `retrieve` only submits (wait_until_complete=False): `_job` records the job id first.
    """
    import cdsapi

    redact = _Redactor(key)

    def relay(*args, **_kwargs) -> None:
        if not args:
            return
        msg = str(args[0])
        if len(args) > 1:
            try:
                msg = msg % args[1:]
            except (TypeError, ValueError):
                msg = " ".join(str(a) for a in args)
        log(redact(msg))

    with warnings.catch_warnings(record=True) as caught:  # start-up warnings become log lines
        warnings.simplefilter("always")
        client = cdsapi.Client(
            url=url,
            key=key,
            quiet=True,
            progress=progress,
            retry_max=retries + 1,
            sleep_max=retry_wait_s,
            delete=False,
            wait_until_complete=False,
            info_callback=relay,
            warning_callback=relay,
            error_callback=relay,
            debug_callback=lambda *a, **k: None,
        )
    for w in caught:
        relay(f"cdsapi: {w.message}")
    return client


# ---------------------------------------------------------------------------------------------
# downloading, checking and caching one part
# ---------------------------------------------------------------------------------------------
class _BadDelivery(Exception):
    """The download finished but is not the data asked for (truncated, wrong content)."""


def era5_cache_dir(store: Store) -> Path:
    return store.root / "cache" / "era5"


def _tidy(ds: "xr.Dataset") -> "xr.Dataset":
    """New CDS names (valid_time, pressure_level); ensemble/experiment markers dropped."""
    ren = {}
    if "time" in ds.coords and "valid_time" not in ds.coords:
        ren["time"] = "valid_time"
    if "level" in ds.coords and "pressure_level" not in ds.coords:
        ren["level"] = "pressure_level"
    ds = ds.rename(ren)
    expver = sorted({str(x) for x in np.atleast_1d(ds["expver"].values)}) if "expver" in ds.variables else []
    ds = ds.drop_vars([n for n in ("number", "expver") if n in ds.variables])
    if expver:
        ds.attrs["expver"] = ",".join(expver)
    return ds


def _open_nc(path: Path) -> "xr.Dataset":
    import xarray as xr

    ds = xr.open_dataset(path, engine="netcdf4", decode_timedelta=False)
    ds.load()
    ds.close()
    return ds


def _unzip_delivery(path: Path) -> None:
    """Replace a zipped delivery by one netCDF file merging its members (in place)."""
    import xarray as xr

    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".unzip-") as tmp:
        try:
            with zipfile.ZipFile(path) as zf:
                members = [m for m in zf.namelist() if m.endswith(".nc")]
                if not members:
                    raise _BadDelivery("a zip without netCDF files")
                files = []
                for i, m in enumerate(sorted(members)):
                    target = Path(tmp) / f"{i}.nc"  # never a member's own name: no path games
                    with zf.open(m) as src, open(target, "wb") as dst:
                        while block := src.read(1 << 20):
                            dst.write(block)
                    files.append(target)
        except (zipfile.BadZipFile, OSError, EOFError) as err:
            raise _BadDelivery(f"a damaged zip ({type(err).__name__})") from None
        try:
            merged = xr.merge([_tidy(_open_nc(f)) for f in files], compat="override", join="exact", combine_attrs="drop_conflicts")
        except Exception as err:  # xarray/netCDF raise many types for damaged or inconsistent files
            raise _BadDelivery(f"zip members that do not open or merge ({type(err).__name__})") from None
        merged.to_netcdf(path, engine="netcdf4")


def check_part(path: Path, part: Era5Part) -> None:
    """Raise _BadDelivery unless `path` opens and holds the part's variables, times and levels."""
    try:
        ds = _tidy(_open_nc(path))
    except Exception as err:  # a truncated or garbled file fails in many ways
        raise _BadDelivery(f"not a readable netCDF file ({type(err).__name__})") from None
    missing = [v for v in part.variables if v not in ds.data_vars]
    if missing:
        raise _BadDelivery(f"lacks variable(s) {', '.join(missing)}")
    if "valid_time" not in ds.coords or "pressure_level" not in ds.coords:
        raise _BadDelivery("lacks a valid_time or pressure_level coordinate")
    got = np.sort(ds["valid_time"].values.astype("datetime64[s]"))
    want = part.times()
    if got.shape != want.shape or np.any(got != want):
        raise _BadDelivery(f"holds {len(got)} times, {len(want)} were asked for")
    levels = sorted(float(p) for p in np.atleast_1d(ds["pressure_level"].values))
    if levels != sorted(float(p) for p in part.levels_hpa):
        raise _BadDelivery(f"holds levels {levels}, not {list(part.levels_hpa)}")
    if ds.sizes.get("latitude", 0) < 2 or ds.sizes.get("longitude", 0) < 2:
        raise _BadDelivery("covers fewer than 2 latitudes or longitudes")
    for v in part.variables:
        if not np.isfinite(ds[v].values).all():
            raise _BadDelivery(f"variable {v} has NaN values")


def _sidecar(path: Path) -> Path:
    return path.with_suffix(".json")


def cached_part(cache: Path, part: Era5Part) -> Path | None:
    """The cached file of `part` if it is complete (sidecar agrees on request and sha256)."""
    path = cache / f"{part.key()}.nc"
    side = _sidecar(path)
    if not (path.is_file() and side.is_file()):
        return None
    try:
        info = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(info, dict) or info.get("request") != part.request() or info.get("sha256") != sha256_file(path):
        return None
    return path


def _http_error(err, part_label: str, max_fields: int, retries: int, redact: _Redactor) -> CdsError:
    resp = getattr(err, "response", None)
    status = getattr(resp, "status_code", None)
    says = ""
    if resp is not None:
        try:
            body = resp.json()
            says = ": ".join(str(body[k]) for k in ("title", "detail") if isinstance(body, dict) and body.get(k))
        except ValueError:
            says = ""
        says = says or str(getattr(resp, "reason", "") or "")
    says = redact(" ".join(says.split()))
    low = says.lower()
    if status == 401:
        return CdsCredentialsError(
            f"the Climate Data Store rejected the API key (HTTP 401{': ' + says if says else ''}); check 'key:' in "
            f"{_rc_path()} or CDSAPI_KEY: it must be the personal access token from your CDS profile page"
        )
    if status in (400, 403, 413) and ("cost" in low or "too large" in low):
        return CdsRefusedError(
            f"the Climate Data Store refused {part_label} as too large (HTTP {status}: {says}); split it finer, "
            f"e.g. --max-fields {max(1, max_fields // 2)} (now {max_fields})"
        )
    if status == 403 and "licen" in low:
        return CdsError(
            f"the Climate Data Store wants the dataset licence accepted (HTTP 403: {says}); accept the terms of use "
            f"on the {DATASET} page (Download tab) while logged in, then run again"
        )
    if status is not None and status >= 500:
        return CdsError(
            f"the Climate Data Store answered HTTP {status} for {part_label} after {retries + 1} tries ({says}); "
            "finished parts are kept: run the same command again later to resume"
        )
    return CdsError(f"the Climate Data Store refused {part_label} (HTTP {status}: {says})")


def _job(client, part: Era5Part, job_file: Path, label: str, log: Callable[[str], None]):
    """The CDS job of a part: the one an interrupted run left queued, or a new submission.

    A month's parts can wait hours in the CDS queue; remembering the job id (in ``<key>.job``)
    lets a re-run pick a submitted job up instead of queueing the request again.
    """
    import requests

    if job_file.is_file():
        job_id = job_file.read_text(encoding="utf-8").strip()
        try:
            remote = client.client.get_remote(job_id)  # the datastores client inside cdsapi's
            log(f"{label}: picking up CDS job {job_id} from an earlier run")
            return remote
        except requests.HTTPError as err:
            if getattr(err.response, "status_code", None) not in (404, 410):
                raise
            job_file.unlink(missing_ok=True)  # expired or deleted on the server: submit again
    remote = client.retrieve(DATASET, part.request())  # submitted, not waited on (wait_until_complete=False)
    atomic_write_text(job_file, remote.request_id)
    return remote


def fetch_part(
    client, part: Era5Part, cache: Path, *, attempts: int, max_fields: int, retries: int, redact: _Redactor, log: Callable[[str], None], label: str
) -> tuple[Path, bool]:
    """(cached file, whether it was downloaded now) for one part; reuses a valid cached copy."""
    import requests
    from ecmwf.datastores.processing import DownloadError, LinkError, ProcessingFailedError

    found = cached_part(cache, part)
    if found is not None:
        return found, False
    final = cache / f"{part.key()}.nc"
    job_file = final.with_suffix(".job")
    problem = ""
    for attempt in range(1, attempts + 1):
        try:
            with atomic_path(final, suffix=".download") as tmp:
                _job(client, part, job_file, label, log).download(str(tmp))
                if zipfile.is_zipfile(tmp):
                    log(f"{label}: unpacking a zipped delivery")
                    _unzip_delivery(tmp)
                check_part(tmp, part)
            atomic_write_json(
                _sidecar(final),
                {"request": part.request(), "sha256": sha256_file(final), "bytes": final.stat().st_size, "downloaded": utc_now(), "dataset": DATASET},
            )
            job_file.unlink(missing_ok=True)
            return final, True
        except (_BadDelivery, DownloadError, AssertionError) as err:  # multiurl asserts on a size mismatch
            job_file.unlink(missing_ok=True)  # that job's result is bad: the next attempt asks anew
            problem = redact(str(err).splitlines()[0] if str(err) else type(err).__name__)
            log(f"{label}: bad delivery ({problem}); attempt {attempt}/{attempts}")
        except requests.HTTPError as err:
            raise _http_error(err, label, max_fields, retries, redact) from None
        except ProcessingFailedError as err:
            job_file.unlink(missing_ok=True)
            raise CdsError(f"the Climate Data Store job for {label} failed: {redact(' '.join(str(err).split()))}") from None
        except LinkError:
            raise CdsError(f"the Climate Data Store sent a reply without the links a job needs, for {label}") from None
        except (requests.ConnectionError, requests.Timeout, requests.exceptions.ChunkedEncodingError) as err:
            raise CdsError(
                f"cannot reach the Climate Data Store at {client.url} ({type(err).__name__}) after {retries + 1} tries; "
                "finished parts are kept: run again to resume"
            ) from None
    raise CdsError(f"{label}: the Climate Data Store's deliveries were unusable {attempts} times ({problem}); run again to retry")


# ---------------------------------------------------------------------------------------------
# the whole fetch
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Era5Result:
    year: int
    name: str
    path: Path
    in_store: bool
    parts_downloaded: int
    parts_reused: int
    times: int
    levels_span_km: tuple[float, float]


def merge_parts(files: Iterable[Path]) -> "xr.Dataset":
    """One dataset (new CDS layout) from parts split by time and/or variable."""
    import xarray as xr

    dsets = [_tidy(_open_nc(f)) for f in files]
    expver = sorted({e for d in dsets for e in d.attrs.get("expver", "").split(",") if e})
    try:
        merged = xr.combine_by_coords(dsets, combine_attrs="drop_conflicts", join="exact")
    except ValueError as err:
        raise CdsError(f"the downloaded parts do not line up into one dataset ({' '.join(str(err).split())[:200]})") from None
    merged = merged.sortby("valid_time").sortby("latitude", ascending=False).sortby("pressure_level", ascending=False)
    if expver:
        merged.attrs["expver"] = ",".join(expver)
    return merged


def save_wind_dataset(ds: "xr.Dataset", store: Store, name: str, out: Path | None, manifest: dict, band_km: tuple[float, float]) -> Path:
    """Validate a dataset as a wind field over the band, then write it into the store (or `out`).

    Validation is what loading it as ``winds.*: store:NAME`` will do, so a dataset that is
    written is one a profile can use. Writes are atomic; a store dataset gets its manifest last.
    """
    from rlhab.winds import WindField

    WindField.from_dataset(ds, np.array(band_km, dtype=np.float64), f"store:{name}" if out is None else str(out))
    encoding = {v: {"zlib": True, "complevel": 1} for v in ds.data_vars}
    if out is not None:
        with atomic_path(Path(out)) as tmp:
            ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
        return Path(out)
    with store.new_dataset_file(name) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
        return store.register_dataset(name, tmp, manifest)


def fetch_era5(
    plan: Era5Plan,
    store: Store | None = None,
    *,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    retries: int = 20,
    retry_wait_s: float = 30.0,
    attempts: int = 3,
) -> list[Era5Result]:
    """Download, check, cache, merge and register every year of `plan` (see the module doc)."""
    if retries < 0 or retry_wait_s < 0 or attempts < 1:
        raise RlhabError(f"--retries {retries} / --retry-wait-s {retry_wait_s:g}: must not be negative")
    store = store or Store.default()
    say = log or (lambda msg: None)
    url, key = cds_credentials()
    redact = _Redactor(key)
    client = make_client(url, key, progress=progress, retries=retries, retry_wait_s=retry_wait_s, log=say)
    cache = era5_cache_dir(store)
    cache.mkdir(parents=True, exist_ok=True)
    n_total = len(plan.parts)
    results, k = [], 0
    for output in plan.outputs:
        files, downloaded = [], 0
        for part in output.parts:
            k += 1
            label = f"part {k}/{n_total} ({part.label()})"
            path, fresh = fetch_part(
                client, part, cache, attempts=attempts, max_fields=plan.max_fields, retries=retries, redact=redact, log=say, label=label
            )
            say(f"{label}: {'downloaded' if fresh else 'already here'}, {path.stat().st_size / 1e6:.1f} MB")
            files.append(path)
            downloaded += fresh
        merged = merge_parts(files)
        requests_made = [{"request": p.request(), "file": f"{p.key()}.nc", "sha256": sha256_file(f)} for p, f in zip(output.parts, files)]
        from rlhab import __version__

        merged.attrs.update(
            {
                "title": f"ERA5 pressure levels, {plan.region} {output.year}-{plan.month:02d}",
                "source": f"ERA5 ({DATASET}) from the Climate Data Store via cdsapi, merged by rlhab",
                "synthetic": 0,
                "rlhab_version": __version__,
                "rlhab_requests": json.dumps([r["request"] for r in requests_made], sort_keys=True),
            }
        )
        manifest = {
            "source": "era5",
            "dataset": DATASET,
            "region": plan.region,
            "area": list(plan.area),
            "year": output.year,
            "month": plan.month,
            "synthetic": False,
            "cds_url": url,
            "requests": requests_made,
        }
        path = save_wind_dataset(merged, store, output.name, output.out, manifest, plan.band_km)
        z_km = merged["z"].values / G0_MPS2 / 1000.0
        results.append(
            Era5Result(
                output.year, output.name, path, output.out is None, downloaded, len(output.parts) - downloaded,
                merged.sizes["valid_time"], (float(z_km.min()), float(z_km.max())),
            )
        )
    return results


def plan_rows(plan: Era5Plan) -> list[dict]:
    """One row per part for a dry run: what will be asked and about how big it is."""
    return [
        {"part": i, "year": p.year, "days": f"{p.days[0]:02d}-{p.days[-1]:02d}", "variables": ",".join(p.variables),
         "fields": p.fields, "bytes": plan.estimated_bytes(p), "request": p.request()}
        for i, p in enumerate(plan.parts, start=1)
    ]

