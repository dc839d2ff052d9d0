"""An ERA5 request, checked and split before any network call and without credentials.

`plan_era5` validates a request (all that ``--dry-run`` needs) and splits it deterministically:
a month of hourly u, v, z, t on 7 levels is ~21,000 fields, past the CDS cost limits, so each
year is split into contiguous day blocks (by variable too when one day is already too much)
of at most ``max_fields`` fields (variables x levels x days x hours) each. The CDS's limits
are per dataset and change without notice, so `max_fields` is a first guess: the fetch
`halve`s a refused part, and the limit that worked is kept in the dataset's manifest for the
next plan of the same dataset (`learned_max_fields`). The ``parse_*`` helpers read the CLI's
text forms of hours, years, levels, area and band.
"""

from __future__ import annotations

import calendar
import hashlib
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from rlhab.errors import RlhabError
from rlhab.winds.areas import check_area, get_region
from rlhab.winds.inputs import echo
from rlhab.winds.atmosphere import altitude_km
from rlhab.winds.layout import check_month, default_band_km, output_names

DATASET = "reanalysis-era5-pressure-levels"
VARIABLES = {"u": "u_component_of_wind", "v": "v_component_of_wind", "z": "geopotential", "t": "temperature"}
REQUIRED_VARIABLES = ("u", "v", "z")
DEFAULT_LEVELS_HPA = (150, 125, 100, 70, 50, 30, 20)
DEFAULT_MAX_FIELDS = 6000  # fields per request; the CDS refuses ~9,000 for this dataset, accepts ~6,000
GRID_DEG = 0.25  # ERA5's native grid
BYTES_PER_VALUE = 4  # float32, before netCDF compression


# ---------------------------------------------------------------------------------------------
# text forms of the request's values
# ---------------------------------------------------------------------------------------------
def parse_hours(text: str) -> tuple[int, ...]:
    """'0-23', '0,6,12,18' or '0-23/3' -> sorted unique UTC hours."""
    out: set[int] = set()
    shown = echo(str(text))
    try:
        for item in str(text).split(","):
            item = item.strip()
            rng, _, step = item.partition("/")
            lo, _, hi = rng.partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            by = int(step) if step else 1
            if not (0 <= a <= 23 and 0 <= b <= 23):  # checked before expanding: 0-10000000000 is refused, not built
                raise RlhabError(f"hours {shown}: hours must lie in 0-23 (e.g. 0-23, 0,12 or 0-23/3)", param="hours")
            if by < 1:
                raise RlhabError(f"hours {shown}: the step after '/' must be at least 1 (e.g. 0-23/3)", param="hours")
            out.update(range(a, b + 1, by))
    except ValueError:
        raise RlhabError(f"hours {shown}: expected hours 0-23 like 0-23, 0,12 or 0-23/3", param="hours") from None
    if not out:
        raise RlhabError(f"hours {shown}: no hour in it (e.g. 0-23, 0,12 or 0-23/3)", param="hours")
    return tuple(sorted(out))



def parse_years(items: Sequence[str]) -> tuple[int, ...]:
    """['2022,2023', '2021'] (repeated and/or comma-separated) -> sorted unique years."""
    try:
        years = {int(y) for item in items for y in str(item).split(",") if y.strip()}
    except ValueError:
        raise RlhabError(f"years {echo(' '.join(map(str, items)))}: expected years like 2023 or 2021,2022", param="years") from None
    if not years:
        raise RlhabError("years: give at least one year", param="years")
    return tuple(sorted(years))


def parse_levels(text: str) -> tuple[int, ...]:
    """'150,125,100' -> pressure levels in hPa, highest pressure (lowest altitude) first."""
    try:
        levels = {int(x) for x in str(text).split(",") if x.strip()}
    except ValueError:
        raise RlhabError(f"levels_hpa {echo(str(text))}: expected integer pressure levels in hPa, e.g. 150,125,100,70,50,30,20", param="levels_hpa") from None
    if len(levels) < 2 or min(levels) < 1 or max(levels) > 1000:
        raise RlhabError(f"levels_hpa {echo(str(text))}: need at least 2 pressure levels between 1 and 1000 hPa", param="levels_hpa")
    return tuple(sorted(levels, reverse=True))


def parse_area(text: str) -> tuple[float, float, float, float]:
    """'N,W,S,E' in degrees -> a checked box."""
    parts = str(text).split(",")
    if len(parts) != 4:
        raise RlhabError(f"area {echo(str(text))}: expected N,W,S,E in degrees, e.g. 45,-125,25,-95", param="area")
    return check_area(parts, "area", "area")


def parse_band(text: str) -> tuple[float, float]:
    """'15,25' -> (min, max) altitude in km."""
    try:
        lo, hi = (float(x) for x in str(text).split(","))
    except ValueError:
        raise RlhabError(f"band_km {echo(str(text))}: expected min,max altitude in km, e.g. 15,25", param="band_km") from None
    if not 0.0 <= lo < hi <= 60.0:
        raise RlhabError(f"band_km {echo(str(text))}: need 0 <= min < max <= 60", param="band_km")
    return lo, hi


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
    max_fields: int  # the fields per request its parts were split by (the first guess, or what worked last time)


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


def split_part(part: Era5Part, max_fields: int) -> tuple[Era5Part, ...]:
    """`part` as requests of at most `max_fields` fields: contiguous day blocks of all its
    variables, or of one variable each when one day of all of them is already too much."""
    if max_fields < 1:
        raise RlhabError(f"max_fields {max_fields}: must be at least 1", param="max_fields")
    groups, per_day = [part.variables], len(part.variables) * len(part.levels_hpa) * len(part.hours)
    if per_day > max_fields:
        groups, per_day = [(v,) for v in part.variables], len(part.levels_hpa) * len(part.hours)
        if per_day > max_fields:
            raise RlhabError(
                f"max_fields {max_fields}: one day of one variable on {len(part.levels_hpa)} levels at {len(part.hours)} hours "
                f"is already {per_day} fields; ask for fewer hours or pressure levels, or allow more fields per request",
                param="max_fields",
            )
    n_parts = math.ceil(len(part.days) / max(1, max_fields // per_day))
    return tuple(
        replace(part, days=tuple(int(d) for d in days), variables=group)
        for group in groups
        for days in np.array_split(np.array(part.days), n_parts)
    )


def halve(part: Era5Part) -> tuple[Era5Part, Era5Part] | None:
    """Two requests that hold `part`: its days in two halves, else its variables; None for one day of one variable."""
    if len(part.days) > 1:
        a, b = np.array_split(np.array(part.days), 2)
        return replace(part, days=tuple(int(d) for d in a)), replace(part, days=tuple(int(d) for d in b))
    if len(part.variables) > 1:
        k = (len(part.variables) + 1) // 2
        return replace(part, variables=part.variables[:k]), replace(part, variables=part.variables[k:])
    return None


# in the ERA5 part cache: the fields per request that worked, by dataset name, for every fetch
# (a store dataset's manifest says the same; a fetch written to --out FILE has only this)
CACHE_PARTS = ("cache", "era5")
LIMITS_FILE = "max_fields.json"


def _sound_limit(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 1 else None


def learned_max_fields(home: Path | None, name: str, manifest: bool = True) -> int | None:
    """The fields per request that worked when dataset `name` was last fetched: its store
    manifest's `max_fields` (`manifest`), else the ERA5 cache's record of it; None if neither vouches."""
    if home is None:
        return None
    sources = [Path(home) / "datasets" / f"{name}.json"] if manifest else []
    for path in [*sources, Path(home).joinpath(*CACHE_PARTS, LIMITS_FILE)]:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            found = _sound_limit(data.get("max_fields") if path.name != LIMITS_FILE else data.get(name))
        except (OSError, ValueError, AttributeError):  # no file, or one that vouches for nothing
            continue
        if found is not None:
            return found
    return None


def plan_era5(
    region: str,
    month: int | None,
    years: Sequence[int] = (2023,),
    *,
    area: tuple[float, float, float, float] | None = None,
    levels_hpa: Sequence[int] = DEFAULT_LEVELS_HPA,
    hours: Sequence[int] = tuple(range(24)),
    variables: Sequence[str] = ("u", "v", "z", "t"),
    max_fields: int | None = None,
    band_km: tuple[float, float] | None = None,
    name: str | None = None,
    out: Path | str | None = None,
    home: Path | None = None,
) -> Era5Plan:
    """Check everything a request needs and split it into parts; raises RlhabError on bad input.

    `max_fields` None: the limit that worked last time for the same store dataset (under
    `home`), else DEFAULT_MAX_FIELDS; a number is the first guess whatever was learned.
    """
    month = check_month(month)
    years = tuple(sorted(set(int(y) for y in years)))
    if not years or min(years) < 1940 or max(years) > 2100:
        raise RlhabError(f"years {echo(','.join(map(str, years)))}: ERA5 starts in 1940; give years from 1940 on", param="years")
    reg = get_region(region, home)
    box = check_area(area, "area") if area is not None else reg.area
    unknown = [v for v in variables if v not in VARIABLES]
    if unknown:
        raise RlhabError(f"variables {echo(','.join(variables))}: unknown {echo(', '.join(unknown))} (allowed: {', '.join(VARIABLES)})", param="variables")
    variables = tuple(v for v in VARIABLES if v in set(variables))
    lacking = [v for v in REQUIRED_VARIABLES if v not in variables]
    if lacking:
        raise RlhabError(f"variables {','.join(variables)}: must include u, v and z (a wind field needs them), lacks {', '.join(lacking)}", param="variables")
    levels_hpa = tuple(sorted({int(p) for p in levels_hpa}, reverse=True))
    band = band_km or default_band_km()
    lo_km, hi_km = float(altitude_km(levels_hpa[0] * 100.0)), float(altitude_km(levels_hpa[-1] * 100.0))
    if lo_km > band[0] or hi_km < band[1]:
        raise RlhabError(
            f"levels_hpa {echo(','.join(map(str, levels_hpa)))}: span {lo_km:.1f}-{hi_km:.1f} km in the standard atmosphere, "
            f"which does not bracket the {band[0]:g}-{band[1]:g} km band (include 150 or 125 hPa and 20 hPa)"
        , param="levels_hpa")
    hours = tuple(sorted(set(int(h) for h in hours)))
    if max_fields is not None and max_fields < 1:
        raise RlhabError(f"max_fields {max_fields}: must be at least 1", param="max_fields")
    ny, nx = grid_size(box)
    if ny < 2 or nx < 2:
        raise RlhabError(f"area {','.join(f'{x:g}' for x in box)}: spans fewer than 2 grid points ({GRID_DEG} deg) in latitude or longitude", param="area")

    outputs = []
    for year, ds_name, out_path in output_names(name, f"era5-{region}", month, years, out):
        limit = max_fields or learned_max_fields(home, ds_name, manifest=out_path is None) or DEFAULT_MAX_FIELDS
        whole = Era5Part(year, month, tuple(range(1, calendar.monthrange(year, month)[1] + 1)), hours, variables, levels_hpa, box)
        outputs.append(Era5Output(year, ds_name, out_path, split_part(whole, limit), limit))
    return Era5Plan(region, box, month, levels_hpa, hours, variables, max_fields or outputs[0].max_fields, band, tuple(outputs))


def plan_rows(plan: Era5Plan) -> list[dict]:
    """One row per part for a dry run: what will be asked and about how big it is."""
    return [
        {"part": i, "year": p.year, "days": f"{p.days[0]:02d}-{p.days[-1]:02d}", "variables": ",".join(p.variables),
         "fields": p.fields, "bytes": plan.estimated_bytes(p), "request": p.request()}
        for i, p in enumerate(plan.parts, start=1)
    ]
