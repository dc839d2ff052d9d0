"""Checking a delivered part and merging the parts of a year into one dataset in the CDS layout."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from rlhab.version import __version__
from rlhab.store import sha256_file
from rlhab.winds.era5.errors import CdsError
from rlhab.winds.era5.request import DATASET, Era5Output, Era5Part, Era5Plan

if TYPE_CHECKING:
    import xarray as xr


class BadDelivery(Exception):
    """The download finished but is not the data asked for (truncated, wrong content)."""


def tidy(ds: "xr.Dataset") -> "xr.Dataset":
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


def open_nc(path: Path) -> "xr.Dataset":
    import xarray as xr

    ds = xr.open_dataset(path, engine="netcdf4", decode_timedelta=False)
    ds.load()
    ds.close()
    return ds


def check_part(path: Path, part: Era5Part) -> None:
    """Raise BadDelivery unless `path` opens and holds the part's variables, times and levels."""
    try:
        ds = tidy(open_nc(path))
    except Exception as err:  # a truncated or garbled file fails in many ways
        raise BadDelivery(f"not a readable netCDF file ({type(err).__name__})") from None
    missing = [v for v in part.variables if v not in ds.data_vars]
    if missing:
        raise BadDelivery(f"lacks variable(s) {', '.join(missing)}")
    if "valid_time" not in ds.coords or "pressure_level" not in ds.coords:
        raise BadDelivery("lacks a valid_time or pressure_level coordinate")
    got = np.sort(ds["valid_time"].values.astype("datetime64[s]"))
    want = part.times()
    if got.shape != want.shape or np.any(got != want):
        raise BadDelivery(f"holds {len(got)} times, {len(want)} were asked for")
    levels = sorted(float(p) for p in np.atleast_1d(ds["pressure_level"].values))
    if levels != sorted(float(p) for p in part.levels_hpa):
        raise BadDelivery(f"holds levels {levels}, not {list(part.levels_hpa)}")
    if ds.sizes.get("latitude", 0) < 2 or ds.sizes.get("longitude", 0) < 2:
        raise BadDelivery("covers fewer than 2 latitudes or longitudes")
    for v in part.variables:
        if not np.isfinite(ds[v].values).all():
            raise BadDelivery(f"variable {v} has NaN values")


def merge_parts(files: Iterable[Path]) -> "xr.Dataset":
    """One dataset (new CDS layout) from parts split by time and/or variable."""
    import xarray as xr

    dsets = [tidy(open_nc(f)) for f in files]
    expver = sorted({e for d in dsets for e in d.attrs.get("expver", "").split(",") if e})
    names = list(dict.fromkeys(v for d in dsets for v in d.data_vars))
    try:  # variable by variable: a halved part may have split some days by variable and not others
        merged = xr.merge(
            [xr.combine_by_coords([d[[v]] for d in dsets if v in d.data_vars], combine_attrs="drop_conflicts", join="exact") for v in names],
            join="exact", combine_attrs="drop_conflicts",
        )
    except ValueError as err:
        raise CdsError(f"the downloaded parts do not line up into one dataset ({' '.join(str(err).split())[:200]})") from None
    merged = merged.sortby("valid_time").sortby("latitude", ascending=False).sortby("pressure_level", ascending=False)
    if expver:
        merged.attrs["expver"] = ",".join(expver)
    return merged


def describe_merged(merged: "xr.Dataset", plan: Era5Plan, output: Era5Output, files: list[Path], url: str) -> dict:
    """Stamp a merged year with its provenance (in place); return its store manifest."""
    requests_made = [{"request": p.request(), "file": f"{p.key()}.nc", "sha256": sha256_file(f)} for p, f in zip(output.parts, files)]
    merged.attrs.update(
        {
            "title": f"ERA5 pressure levels, {plan.region} {output.year}-{plan.month:02d}",
            "source": f"ERA5 ({DATASET}) from the Climate Data Store via cdsapi, merged by rlhab",
            "synthetic": 0,
            "rlhab_version": __version__,
            "rlhab_requests": json.dumps([r["request"] for r in requests_made], sort_keys=True),
        }
    )
    return {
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
