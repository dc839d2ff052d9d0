"""The ERA5 / Climate Data Store netCDF layout: read any variant of it, write one.

Ingest (`canonicalize`) accepts what the CDS delivers for ERA5 pressure levels (u, v, z on
``valid_time`` or ``time``, ``pressure_level`` or ``level``, ``latitude``, ``longitude``, in any
sort order, longitudes in [-180, 180) or [0, 360)) and returns one canonical schema, which
`field_from_dataset` turns into a `WindField`.

Output is the new CDS layout (valid_time, pressure_level, latitude descending, longitude):
`cds_dataset` builds it from arrays, `to_cds` from a canonical dataset, and `write_dataset` is
the one writer of every wind dataset rlhab makes (the embedded default, the sonde and perturbed
truths, ERA5 downloads): it checks the dataset loads as a wind field over the flight band, then
writes it atomically into the store with its manifest, or to a file.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from rlhab.errors import RlhabError, StoreError, WindDataError
from rlhab.profile import Episode
from rlhab.store import Store, atomic_path, validate_name
from rlhab.winds.field import WindField

if TYPE_CHECKING:
    import xarray as xr

CDS_DIMS = ("valid_time", "pressure_level", "latitude", "longitude")
CANONICAL_DIMS = ("time", "pressure_level", "latitude", "longitude")
# units, long_name, standard_name of each variable, as the CDS writes them
VARIABLE_ATTRS = {
    "u": ("m s**-1", "U component of wind", "eastward_wind"),
    "v": ("m s**-1", "V component of wind", "northward_wind"),
    "z": ("m**2 s**-2", "Geopotential", "geopotential"),
    "t": ("K", "Temperature", "air_temperature"),
}
_TIME_NAMES = ("valid_time", "time")
_LEVEL_NAMES = ("pressure_level", "level", "isobaricInhPa")
_LAT_NAMES = ("latitude", "lat")
_LON_NAMES = ("longitude", "lon")


# ---------------------------------------------------------------------------------------------
# ingest: any ERA5-like layout -> canonical (time, pressure_level, latitude, longitude)
# ---------------------------------------------------------------------------------------------
def _pick(ds: "xr.Dataset", names: tuple[str, ...], what: str, source: str) -> str:
    for n in names:
        if n in ds.dims or n in ds.coords:
            return n
    raise WindDataError(f"wind file {source}: no {what} coordinate (expected one of {', '.join(names)})")


def canonicalize(ds: "xr.Dataset", source: str) -> "xr.Dataset":
    """Rename, sort and check an ERA5-layout dataset. Variables u, v, z (m/s, m/s, m^2/s^2).

    Returns dims (time, pressure_level, latitude, longitude): time ascending, pressure
    descending (altitude ascending), latitude and longitude ascending, longitude in [-180, 180).
    """
    missing = [v for v in ("u", "v", "z") if v not in ds.data_vars]
    if missing:
        raise WindDataError(
            f"wind file {source}: missing variable(s) {', '.join(missing)} "
            "(ERA5 pressure levels need u, v and z: u_component_of_wind, v_component_of_wind, geopotential)"
        )
    tn = _pick(ds, _TIME_NAMES, "time", source)
    ln = _pick(ds, _LEVEL_NAMES, "pressure level", source)
    la = _pick(ds, _LAT_NAMES, "latitude", source)
    lo = _pick(ds, _LON_NAMES, "longitude", source)
    ds = ds[["u", "v", "z"]]
    for var in ("u", "v", "z"):
        lacking = [name for name in (tn, ln, la, lo) if name not in ds[var].dims]
        if lacking:
            raise WindDataError(
                f"wind file {source}: variable {var} lacks the {', '.join(lacking)} axis "
                f"(it has {', '.join(ds[var].dims) or 'none'}; ERA5 pressure levels need time, level, latitude, longitude)"
            )
    # ERA5 ensemble/experiment dimensions of length 1 (number, expver) are dropped
    for d in list(ds.dims):
        if d not in (tn, ln, la, lo):
            if ds.sizes[d] != 1:
                raise WindDataError(f"wind file {source}: unexpected dimension {d!r} of size {ds.sizes[d]}")
            ds = ds.isel({d: 0}, drop=True)
    ds = ds.rename({tn: "time", ln: "pressure_level", la: "latitude", lo: "longitude"})
    drop = [c for c in ds.coords if c not in CANONICAL_DIMS]
    ds = ds.drop_vars(drop)
    ds = ds.transpose(*CANONICAL_DIMS)
    lon = ds["longitude"].values.astype(np.float64)
    lon = (lon + 180.0) % 360.0 - 180.0
    ds = ds.assign_coords(longitude=lon)
    ds = ds.sortby("time").sortby("pressure_level", ascending=False).sortby("latitude").sortby("longitude")
    for name in ("time", "latitude", "longitude", "pressure_level"):
        vals = ds[name].values
        if len(vals) != len(np.unique(vals)):
            raise WindDataError(f"wind file {source}: duplicate values on the {name} axis")
    return ds


def field_from_dataset(ds: "xr.Dataset", alt_grid_km: np.ndarray, source: str) -> WindField:
    """A dataset in any ERA5 layout, resampled onto `alt_grid_km` (see `WindField.from_levels`)."""
    ds = canonicalize(ds, source)
    return WindField.from_levels(
        source, ds["time"].values, ds["latitude"].values, ds["longitude"].values,
        ds["u"].values, ds["v"].values, ds["z"].values, alt_grid_km, dict(ds.attrs),
    )


# ---------------------------------------------------------------------------------------------
# output: the CDS layout, and the one writer
# ---------------------------------------------------------------------------------------------
def cds_dataset(
    time, p_hpa, lat, lon, values: Mapping[str, np.ndarray], *, level_attrs: dict, attrs: dict, coords: dict | None = None
) -> "xr.Dataset":
    """A dataset in the CDS layout from arrays [T, L, NY, NX] given with latitude ascending.

    `values` maps short names (u, v, z, t) to arrays, written float32 in that order with the
    CDS's attributes; `coords` adds scalar coordinates (e.g. ERA5's number and expver).
    """
    import xarray as xr

    def da(name: str, a: np.ndarray) -> "xr.DataArray":
        units, long_name, std = VARIABLE_ATTRS[name]
        return xr.DataArray(
            np.ascontiguousarray(np.asarray(a)[:, :, ::-1, :], dtype=np.float32),
            dims=CDS_DIMS,
            attrs={"units": units, "long_name": long_name, "standard_name": std},
        )

    return xr.Dataset(
        {name: da(name, a) for name, a in values.items()},
        coords={
            "valid_time": np.asarray(time).astype("datetime64[ns]"),
            "pressure_level": ("pressure_level", np.asarray(p_hpa, dtype=np.float64), level_attrs),
            "latitude": ("latitude", np.asarray(lat)[::-1], {"units": "degrees_north"}),
            "longitude": ("longitude", np.asarray(lon), {"units": "degrees_east"}),
            **(coords or {}),
        },
        attrs=attrs,
    )


def to_cds(canon: "xr.Dataset") -> "xr.Dataset":
    """A canonical dataset (`canonicalize`) back in the CDS layout: valid_time, latitude descending."""
    return canon.rename(time="valid_time").isel(latitude=slice(None, None, -1))


def default_band_km() -> tuple[float, float]:
    """The profiles' default flight band, which every written dataset must cover."""
    lo, hi = Episode().altitude_km
    return float(lo), float(hi)


def write_dataset(
    ds: "xr.Dataset",
    store: Store,
    name: str,
    manifest: dict,
    *,
    band_km: tuple[float, float],
    out: Path | None = None,
    compress: bool = True,
) -> Path:
    """Check `ds` loads as a wind field over `band_km`, then write it into the store (or to `out`).

    The check is what loading it as ``winds.*: store:NAME`` will do, so a dataset that is
    written is one a profile can use. Writes are atomic; a store dataset gets its manifest
    last. `compress` (zlib level 1) is off only for the embedded default, written so since 0.1.0.
    """
    field_from_dataset(ds, np.array(band_km, dtype=np.float64), f"store:{name}" if out is None else str(out))
    encoding = {v: {"zlib": True, "complevel": 1} for v in ds.data_vars} if compress else None
    if out is not None:
        with atomic_path(Path(out)) as tmp:
            _write_netcdf(ds, tmp, Path(out).name, encoding)
        return Path(out)
    with store.new_dataset_file(name) as tmp:
        _write_netcdf(ds, tmp, f"dataset {name}", encoding)
        return store.register_dataset(name, tmp, manifest)


DISK_FULL_BYTES = 16 * 2**20  # free space below this after a failed write: the disk is taken to be full


def free_bytes(folder: Path) -> int | None:
    """Bytes free to an unprivileged writer on the disk holding `folder` (None: unknown)."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    return st.f_bavail * st.f_frsize


def _write_netcdf(ds: "xr.Dataset", tmp: Path, what: str, encoding=None) -> None:
    """ds.to_netcdf(tmp), a failure as one line: netCDF4 reports a write that ran out of disk as
    RuntimeError('NetCDF: HDF error'), without its errno, so the disk's free space tells."""
    try:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    except (RuntimeError, OSError) as err:
        free = free_bytes(tmp.parent)
        if getattr(err, "errno", None) in (errno.ENOSPC, errno.EDQUOT) or (free is not None and free < DISK_FULL_BYTES):
            raise StoreError(f"{tmp.parent}: the disk is full (No space left on device) while writing {what}; free some space and run again") from None
        if isinstance(err, OSError):
            raise  # atomic_path or the CLI names the file system's other failures
        raise StoreError(f"{tmp.parent}: {what} cannot be written (the netCDF library failed: {str(err)[:80]})") from None


# ---------------------------------------------------------------------------------------------
# what a month of data is asked for and named
# ---------------------------------------------------------------------------------------------
def check_month(month: int | None) -> int:
    """The month 1-12 of a data request, or an RlhabError naming `month`."""
    if month is None:
        raise RlhabError("month is required: a month 1-12 (the paper's setting: 7)", param="month")
    if not 1 <= int(month) <= 12:
        raise RlhabError(f"month {month}: must be 1-12", param="month")
    return int(month)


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
