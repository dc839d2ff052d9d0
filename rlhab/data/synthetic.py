"""Truth winds for a region: gridded from radiosondes, or forecast + correlated perturbations.

From soundings (the method of the single-agent RL-HAB simulator, NOTES §2, made explicit):

1. every 00Z/12Z sounding of the month from the region's IGRA2 stations (`rlhab.data.igra2`);
   heights are geopotential heights, winds u = -s sin(dir), v = -s cos(dir);
2. binned by altitude: bins of ``bin_m`` (250 m) centred from band - margin to band + margin;
   a bin with levels takes their mean, an empty bin is interpolated linearly in height between
   the nearest known heights when they are at most ``max_gap_km`` apart, else stays unknown; a
   sounding with no known bin inside the band is skipped and counted;
3. gridded per layer and time on a ``grid_deg`` (0.25 deg) lat/lon grid over the region: each
   cell takes the nearest station that knows that layer at that time (great-circle distance),
   or with ``method="idw"`` the inverse-distance-squared mean of them;
4. a layer no station knows at some time is interpolated in time from that layer's other times,
   and a layer never known at all from the layers above and below;
5. u and v smoothed horizontally by a Gaussian of ``sigma_deg`` (3 deg, i.e. 12 cells; 0: none);
6. written in the ERA5 layout: pressure_level = US Standard Atmosphere 1976 pressure of each
   bin's altitude, z = altitude x g0, latitude descending.

``--from store:NAME --perturb`` instead adds `rlhab.data.perturb` noise to an existing field
(the embedded default's method) for when no soundings are at hand.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from rlhab.data.atmosphere import G0_MPS2, pressure_pa
from rlhab.data.era5 import default_band_km, output_names, save_wind_dataset
from rlhab.data.igra2 import (
    IGRA2_POR_URL,
    SondeCounts,
    SondeDataError,
    Sounding,
    Station,
    download_station_files,
    read_soundings,
    read_station_list,
)
from rlhab.data.perturb import PerturbationSpec, perturb_dataset
from rlhab.data.regions import DataRegion, get_region
from rlhab.errors import RlhabError
from rlhab.geometry.frame import EARTH_RADIUS_KM
from rlhab.store import Store, sha256_file, validate_name

if TYPE_CHECKING:
    import xarray as xr

METHODS = ("nearest", "idw")
IDW_FLOOR_KM = 1.0  # distances below this count as this (a cell on top of a station)


@dataclass(frozen=True)
class SondeGridSpec:
    """How soundings become a gridded field (defaults: the single-agent simulator's recipe)."""

    band_km: tuple[float, float] = field(default_factory=default_band_km)
    margin_km: float = 1.0  # bins extend this far beyond the band on both sides
    bin_m: float = 250.0
    grid_deg: float = 0.25
    method: str = "nearest"
    sigma_deg: float = 3.0  # Gaussian smoothing, in degrees of lat/lon; 0 = none
    max_gap_km: float = 3.0  # widest height gap bridged inside one sounding

    def check(self) -> "SondeGridSpec":
        lo, hi = self.band_km
        if not 0.0 <= lo < hi <= 60.0:
            raise RlhabError(f"--band-km {lo:g},{hi:g}: need 0 <= min < max <= 60")
        if not 10.0 <= self.bin_m <= 5000.0:
            raise RlhabError(f"--bin-m {self.bin_m:g}: must be 10-5000 m")
        if not 0.0 <= self.margin_km <= 10.0 or lo - self.margin_km < 0:
            raise RlhabError(f"--margin-km {self.margin_km:g}: must be 0-10 km and keep the lowest bin above 0 km")
        if not 0.01 <= self.grid_deg <= 5.0:
            raise RlhabError(f"--grid-deg {self.grid_deg:g}: must be 0.01-5 degrees")
        if self.method not in METHODS:
            raise RlhabError(f"--method {self.method}: unknown (allowed: {', '.join(METHODS)})")
        if not 0.0 <= self.sigma_deg <= 20.0:
            raise RlhabError(f"--sigma-deg {self.sigma_deg:g}: must be 0-20 degrees (0 = no smoothing)")
        if self.max_gap_km <= 0:
            raise RlhabError(f"--max-gap-km {self.max_gap_km:g}: must be positive")
        return self

    def altitudes_km(self) -> np.ndarray:
        """Bin centres [K], km: band +- margin in steps of bin_m."""
        step = self.bin_m / 1000.0
        lo, hi = self.band_km[0] - self.margin_km, self.band_km[1] + self.margin_km
        n = int(np.floor((hi - lo) / step + 1e-9)) + 1
        return np.round(lo + step * np.arange(n), 6)


# ---------------------------------------------------------------------------------------------
# steps 2-5
# ---------------------------------------------------------------------------------------------
def bin_sounding(s: Sounding, alt_km: np.ndarray, bin_m: float, max_gap_km: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) [K] of one sounding on the bin centres `alt_km`; NaN where unknown (step 2)."""
    h_km = s.height_m / 1000.0
    step = bin_m / 1000.0
    k = np.rint((h_km - alt_km[0]) / step).astype(np.int64)
    inbin = (k >= 0) & (k < len(alt_km))
    cnt = np.bincount(k[inbin], minlength=len(alt_km))
    out = []
    filled = cnt > 0
    for comp in (s.u_mps, s.v_mps):
        mean = np.bincount(k[inbin], weights=comp[inbin], minlength=len(alt_km)) / np.maximum(cnt, 1)
        # support for the empty bins: the filled bins' means plus raw levels beyond the bins
        xs = np.concatenate([alt_km[filled], h_km[~inbin]])
        ys = np.concatenate([mean[filled], comp[~inbin]])
        order = np.argsort(xs, kind="stable")
        xs, ys = xs[order], ys[order]
        val = np.where(filled, mean, np.nan)
        empty = ~filled
        if len(xs) >= 2 and empty.any():
            j = np.searchsorted(xs, alt_km[empty])
            ok = (j > 0) & (j < len(xs))
            jj = np.clip(j, 1, len(xs) - 1)
            ok &= (xs[jj] - xs[jj - 1]) <= max_gap_km + 1e-9
            interp = np.interp(alt_km[empty], xs, ys)
            val[np.flatnonzero(empty)[ok]] = interp[ok]
        out.append(val)
    return out[0], out[1]


def great_circle_km(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Haversine distance in km; broadcasts."""
    p1, p2 = np.deg2rad(lat1), np.deg2rad(lat2)
    dp, dl = p2 - p1, np.deg2rad(np.asarray(lon2) - np.asarray(lon1))
    a = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_KM * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def grid_axes(region: DataRegion, grid_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat ascending [NY], lon ascending [NX]) from the region's south-west corner."""
    ny = int(np.floor((region.north - region.south) / grid_deg + 1e-9)) + 1
    nx = int(np.floor((region.east - region.west) / grid_deg + 1e-9)) + 1
    if ny < 2 or nx < 2:
        raise RlhabError(f"--grid-deg {grid_deg:g}: region {region.name} spans fewer than 2 grid cells")
    return np.round(region.south + grid_deg * np.arange(ny), 6), np.round(region.west + grid_deg * np.arange(nx), 6)


def _grid_one_time(lat_c, lon_c, sondes_lat, sondes_lon, bu, bv, method):
    """u, v [K, C] on cells (lat_c, lon_c) [C] from S soundings' binned winds bu, bv [S, K].

    Layers that the same stations know share one set of weights, so the work is per pattern of
    availability (usually a handful), not per layer.
    """
    d = great_circle_km(lat_c[:, None], lon_c[:, None], sondes_lat[None, :], sondes_lon[None, :])  # [C, S]
    avail = np.isfinite(bu).T  # [K, S]
    K, C = avail.shape[0], len(lat_c)
    u = np.full((K, C), np.nan)
    v = np.full((K, C), np.nan)
    patterns, which = np.unique(avail, axis=0, return_inverse=True)
    for pi, pattern in enumerate(patterns):
        if not pattern.any():
            continue
        ks = np.flatnonzero(which.reshape(-1) == pi)
        if method == "nearest":
            j = np.argmin(np.where(pattern[None, :], d, np.inf), axis=1)  # [C] nearest knowing station
            u[ks] = bu[j][:, ks].T
            v[ks] = bv[j][:, ks].T
        else:
            w = np.where(pattern[None, :], 1.0 / np.maximum(d, IDW_FLOOR_KM) ** 2, 0.0)  # [C, S]
            w /= w.sum(axis=1, keepdims=True)
            u[ks] = (w @ np.nan_to_num(bu[:, ks])).T
            v[ks] = (w @ np.nan_to_num(bv[:, ks])).T
    return u, v, avail.any(axis=1)


def smooth_horizontal(a: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Gaussian filter (scipy's, mode 'nearest') over the last two axes of a [..., NY, NX] array.

    The 1-d filter is linear, so it is applied as a matrix (the filter of the identity) and
    the whole stack is smoothed by two float32 matrix products (each one 2-d GEMM): the same
    numbers to ~1e-6 m/s in a fraction of the time.
    """
    from scipy.ndimage import gaussian_filter1d

    *lead, ny, nx = a.shape
    gy = gaussian_filter1d(np.eye(ny), sigma_cells, axis=0, mode="nearest").astype(np.float32)  # [NY, NY]
    gx = gaussian_filter1d(np.eye(nx), sigma_cells, axis=0, mode="nearest").astype(np.float32)  # [NX, NX]
    along_x = (np.asarray(a, dtype=np.float32).reshape(-1, nx) @ gx.T).reshape(-1, ny, nx)  # [B, NY, NX]
    along_y = gy @ np.moveaxis(along_x, 1, 0).reshape(ny, -1)  # [NY, B * NX]
    return np.moveaxis(along_y.reshape(ny, -1, nx), 0, 1).reshape(*lead, ny, nx)


def _fill_missing_layers(a: np.ndarray, known: np.ndarray, t_s: np.ndarray, alt_km: np.ndarray) -> tuple[int, int]:
    """Fill a[T, K, ...] where known[T, K] is False: in time per layer, then in height (step 4).

    Returns (layer-times filled in time, layers filled in height). In place.
    """
    T, K = known.shape
    in_time = 0
    layer_ok = known.any(axis=0)
    for k in np.flatnonzero(layer_ok & ~known.all(axis=0)):
        good = np.flatnonzero(known[:, k])
        for t in np.flatnonzero(~known[:, k]):
            j = np.searchsorted(t_s[good], t_s[t])
            if j == 0:
                a[t, k] = a[good[0], k]
            elif j == len(good):
                a[t, k] = a[good[-1], k]
            else:
                t0, t1 = good[j - 1], good[j]
                w = (t_s[t] - t_s[t0]) / (t_s[t1] - t_s[t0])
                a[t, k] = (1 - w) * a[t0, k] + w * a[t1, k]
            in_time += 1
    good_k = np.flatnonzero(layer_ok)
    for k in np.flatnonzero(~layer_ok):
        j = np.searchsorted(alt_km[good_k], alt_km[k])
        if j == 0:
            a[:, k] = a[:, good_k[0]]
        elif j == len(good_k):
            a[:, k] = a[:, good_k[-1]]
        else:
            k0, k1 = good_k[j - 1], good_k[j]
            w = (alt_km[k] - alt_km[k0]) / (alt_km[k1] - alt_km[k0])
            a[:, k] = (1 - w) * a[:, k0] + w * a[:, k1]
    return in_time, int((~layer_ok).sum())


def grid_soundings(
    soundings: Sequence[Sounding], region: DataRegion, spec: SondeGridSpec, counts: SondeCounts
) -> tuple[dict, dict]:
    """Steps 2-5: arrays {time, alt_km, lat, lon, u, v [T, K, NY, NX]} and gridding statistics."""
    alt = spec.altitudes_km()
    in_band = (alt >= spec.band_km[0] - 1e-9) & (alt <= spec.band_km[1] + 1e-9)
    binned = []
    for s in soundings:
        bu, bv = bin_sounding(s, alt, spec.bin_m, spec.max_gap_km)
        if not np.isfinite(bu[in_band]).any():
            counts.skipped_never_reach_band += 1
            continue
        binned.append((s, bu, bv))
    counts.soundings_used = len(binned)
    counts.stations_used = sorted({s.station_id for s, _, _ in binned})
    if not binned:
        return {}, {}
    lat, lon = grid_axes(region, spec.grid_deg)
    lat_c, lon_c = (g.reshape(-1) for g in np.meshgrid(lat, lon, indexing="ij"))
    times = np.array(sorted({s.time for s, _, _ in binned}), dtype="datetime64[s]")
    T, K, NY, NX = len(times), len(alt), len(lat), len(lon)
    u = np.empty((T, K, NY * NX), dtype=np.float32)
    v = np.empty_like(u)
    known = np.zeros((T, K), dtype=bool)
    for ti, t in enumerate(times):
        group = [(s, bu, bv) for s, bu, bv in binned if s.time == t]
        slat = np.array([s.lat for s, _, _ in group])
        slon = np.array([s.lon for s, _, _ in group])
        gu, gv, ok = _grid_one_time(lat_c, lon_c, slat, slon, np.array([g[1] for g in group]), np.array([g[2] for g in group]), spec.method)
        u[ti], v[ti], known[ti] = gu, gv, ok
    t_s = (times - np.datetime64(0, "s")).astype(np.float64)
    filled_in_time, filled_in_height = _fill_missing_layers(u, known, t_s, alt)
    _fill_missing_layers(v, known, t_s, alt)
    u = u.reshape(T, K, NY, NX)
    v = v.reshape(T, K, NY, NX)
    if spec.sigma_deg > 0:
        u = smooth_horizontal(u, spec.sigma_deg / spec.grid_deg)
        v = smooth_horizontal(v, spec.sigma_deg / spec.grid_deg)
    stats = {
        "times": T,
        "layers": K,
        "layer_times_filled_in_time": filled_in_time,
        "layers_filled_in_height": filled_in_height,
        "soundings_per_time_min": int(min(sum(1 for s, _, _ in binned if s.time == t) for t in times)),
    }
    return {"time": times, "alt_km": alt, "lat": lat, "lon": lon, "u": u, "v": v}, stats


def era5_layout(time, alt_km, lat, lon, u, v, attrs: dict) -> "xr.Dataset":
    """u, v [T, K, NY, NX] on altitude bins (lat ascending) -> a dataset in the CDS netCDF layout."""
    import xarray as xr

    T, K, NY, NX = u.shape
    z = np.broadcast_to((np.asarray(alt_km) * 1000.0 * G0_MPS2)[None, :, None, None], u.shape)
    dims = ("valid_time", "pressure_level", "latitude", "longitude")

    def da(a, units, long_name, std):
        return xr.DataArray(np.ascontiguousarray(a[:, :, ::-1, :], dtype=np.float32), dims=dims, attrs={"units": units, "long_name": long_name, "standard_name": std})

    return xr.Dataset(
        {
            "u": da(u, "m s**-1", "U component of wind", "eastward_wind"),
            "v": da(v, "m s**-1", "V component of wind", "northward_wind"),
            "z": da(z, "m**2 s**-2", "Geopotential", "geopotential"),
        },
        coords={
            "valid_time": np.asarray(time).astype("datetime64[ns]"),
            "pressure_level": ("pressure_level", pressure_pa(np.asarray(alt_km)) / 100.0, {"units": "hPa", "long_name": "US Standard Atmosphere 1976 pressure of the altitude bin"}),
            "latitude": ("latitude", np.asarray(lat)[::-1], {"units": "degrees_north"}),
            "longitude": ("longitude", np.asarray(lon), {"units": "degrees_east"}),
        },
        attrs={"Conventions": "CF-1.7", **attrs},
    )


# ---------------------------------------------------------------------------------------------
# the two commands' library functions
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TruthResult:
    name: str
    path: Path
    in_store: bool
    times: int
    layers: int
    counts: dict  # what was read and skipped (sondes), or {} (perturb)
    stats: dict


def region_stations(region: DataRegion, stations_file: Path | str | None) -> list[Station]:
    """The stations of a station list (the region's, or `stations_file`) that lie in the region."""
    source = stations_file or region.stations
    if source is None:
        raise SondeDataError(f"region {region.name} names no station list; give one with --stations FILE.csv (id,name,lat,lon,elev_m)")
    listed = read_station_list(source, region.base_dir if stations_file is None else None)
    inside = [s for s in listed if bool(region.contains(s.lat, s.lon))]
    if not inside:
        raise SondeDataError(f"station list {source}: none of its {len(listed)} stations lies in region {region.name} {list(region.area)}")
    return inside


def build_sonde_truth(
    region: str,
    month: int,
    years: Sequence[int],
    sondes: Path | str | None,
    *,
    store: Store | None = None,
    spec: SondeGridSpec | None = None,
    stations_file: Path | str | None = None,
    name: str | None = None,
    out: Path | str | None = None,
    download: bool = False,
    igra2_url: str = IGRA2_POR_URL,
    progress: Callable[[str, int, int | None], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> list[TruthResult]:
    """Truth fields from IGRA2 soundings, one dataset per year (see the module doc)."""
    store = store or Store.default()
    say = log or (lambda msg: None)
    spec = (spec or SondeGridSpec()).check()
    if not 1 <= int(month) <= 12:
        raise RlhabError(f"--month {month}: must be 1-12")
    years = sorted(set(int(y) for y in years))
    if not years:
        raise RlhabError("--year: give at least one year")
    reg = get_region(region, store.root)
    stations = region_stations(reg, stations_file)
    folder = Path(sondes).expanduser() if sondes else store.root / "cache" / "igra2"
    if download:
        files, lacking = download_station_files([s.id for s in stations], folder, igra2_url, progress=progress, log=say)
        if lacking:
            say(f"the archive has no file for {', '.join(lacking)}")
        if not files:
            raise SondeDataError(f"--download {igra2_url}: none of the {len(stations)} station files could be fetched")
    elif sondes is None:
        raise RlhabError("--sondes DIR is required (a folder of IGRA2 *-data.txt or .zip station files), or use --download")
    results = []
    for year, ds_name, out_path in output_names(name, f"sondes-{region}", int(month), years, out):
        soundings, counts = read_soundings(folder, stations, lambda la, lo: bool(reg.contains(la, lo)), [year], int(month))
        arrays, stats = grid_soundings(soundings, reg, spec, counts)
        if not arrays:
            raise SondeDataError(
                f"--sondes {folder}: no usable 00Z/12Z sounding for {year}-{int(month):02d} from the {len(stations)} stations of "
                f"{reg.name} ({counts.files_read} station files read, {counts.soundings_in_month} soundings in the month, "
                f"{counts.skipped_never_reach_band} never reached {spec.band_km[0]:g} km, {counts.skipped_no_wind} without wind)"
            )
        recipe = {**asdict(spec), "region": reg.name, "area": list(reg.area), "year": year, "month": int(month)}
        attrs = {
            "title": f"Truth winds from IGRA2 radiosondes, {reg.name} {year}-{int(month):02d}",
            "source": f"IGRA2 soundings of {len(counts.stations_used)} stations gridded by rlhab.data.synthetic",
            "synthetic": 0,
            "rlhab_recipe": json.dumps(recipe, sort_keys=True),
        }
        ds = era5_layout(arrays["time"], arrays["alt_km"], arrays["lat"], arrays["lon"], arrays["u"], arrays["v"], attrs)
        files_used = sorted({p.name for p in folder.iterdir() if p.name.split("-data")[0] in counts.stations_used})
        manifest = {
            "source": "igra2",
            "synthetic": False,
            "recipe": recipe,
            "counts": counts.as_dict(),
            "stats": stats,
            "station_files": [{"file": f, "sha256": sha256_file(folder / f)} for f in files_used],
        }
        path = save_wind_dataset(ds, store, ds_name, out_path, manifest, spec.band_km)
        results.append(TruthResult(ds_name, path, out_path is None, stats["times"], stats["layers"], counts.as_dict(), stats))
    return results


def build_perturbed_truth(
    source: str,
    *,
    store: Store | None = None,
    perturbation: PerturbationSpec | None = None,
    name: str | None = None,
    out: Path | str | None = None,
    band_km: tuple[float, float] | None = None,
) -> TruthResult:
    """Truth = a stored (or file, or embedded) field + correlated perturbations, in the ERA5 layout."""
    from rlhab.winds import open_wind_dataset, resolve_wind_path

    store = store or Store.default()
    spec = perturbation or PerturbationSpec()
    for label, value in (("--amplitude-mps", spec.amplitude_mps), ("--length-km", spec.length_km), ("--vertical-km", spec.vertical_km), ("--time-h", spec.time_h)):
        if not value > 0:
            raise RlhabError(f"{label} {value:g}: must be positive")
    if spec.seed < 0:
        raise RlhabError(f"--seed {spec.seed}: must be 0 or more")
    path = resolve_wind_path(source, store)
    ds = open_wind_dataset(path, source)
    try:
        ds.load()
    finally:
        ds.close()
    canon = perturb_dataset(ds, spec)
    base = source.split(":", 1)[1] if source.startswith(("store:", "embedded:")) else Path(source).stem
    ds_name = validate_name(name or f"{base}-perturbed")
    out_ds = canon.rename(time="valid_time").isel(latitude=slice(None, None, -1))
    out_ds.attrs = {
        **{k: v for k, v in ds.attrs.items() if k not in ("title", "synthetic")},
        "title": f"Truth winds: {source} + correlated perturbations",
        "synthetic": 1,
        "truth_of": source,
        "rlhab_perturbation": json.dumps(spec.as_dict(), sort_keys=True),
    }
    manifest = {"source": "perturbed", "synthetic": True, "truth_of": source, "perturbation": spec.as_dict()}
    if source.startswith("store:") and store.has_dataset(source[6:]):
        manifest["truth_of_sha256"] = store.read_manifest(source[6:]).get("sha256")
    band = band_km or default_band_km()
    written = save_wind_dataset(out_ds, store, ds_name, Path(out).expanduser() if out else None, manifest, band)
    return TruthResult(ds_name, written, out is None, out_ds.sizes["valid_time"], out_ds.sizes["pressure_level"], {}, {})


def perturbation_spec(**kwargs) -> PerturbationSpec:
    """A PerturbationSpec with the given fields changed (None leaves the default)."""
    return replace(PerturbationSpec(), **{k: v for k, v in kwargs.items() if v is not None})
