"""Truth winds for a region from real radiosondes: IGRA2 soundings gridded in the ERA5 layout.

The method of the single-agent RL-HAB simulator (Schuler et al., arXiv:2502.05014; docs/winds.md, 'Truth winds
from radiosondes'), made explicit:

1. every 00Z/12Z sounding of the month from the region's IGRA2 stations (`build.igra2`);
   heights are geopotential heights, winds u = -s sin(dir), v = -s cos(dir);
2.-5. binned by altitude, gridded per layer and time, gaps filled, smoothed (`build.gridding`);
6. written in the ERA5 layout: pressure_level = US Standard Atmosphere 1976 pressure of each
   bin's altitude, z = altitude x g0, latitude descending.

(The CLI keeps its first name, ``rlhab build-synthetic-winds``; ``--from --perturb``
there is `rlhab.winds.sources.build_perturbed_truth`.)
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from rlhab.errors import RlhabError
from rlhab.store import Store, sha256_file
from rlhab.winds.areas import DataRegion, get_region
from rlhab.winds.atmosphere import G0_MPS2, pressure_pa
from rlhab.winds.build import TruthResult
from rlhab.winds.build.gridding import SondeGridSpec, grid_soundings
from rlhab.winds.build.igra2 import IGRA2_POR_URL, SondeDataError, Station, download_station_files, read_soundings, read_station_list
from rlhab.winds.layout import cds_dataset, check_month, output_names, write_dataset

if TYPE_CHECKING:
    import xarray as xr

# the provenance written into every sonde dataset since 0.1.0 (kept: the files stay byte-identical)
_SOURCE = "IGRA2 soundings of {n} stations gridded by rlhab.data.synthetic"


def sonde_dataset(time, alt_km, lat, lon, u, v, attrs: dict) -> "xr.Dataset":
    """u, v [T, K, NY, NX] on altitude bins (lat ascending) -> a dataset in the CDS netCDF layout (step 6)."""
    alt_km = np.asarray(alt_km)
    z = np.broadcast_to((alt_km * 1000.0 * G0_MPS2)[None, :, None, None], np.shape(u))
    return cds_dataset(
        time, pressure_pa(alt_km) / 100.0, lat, lon, {"u": u, "v": v, "z": z},
        level_attrs={"units": "hPa", "long_name": "US Standard Atmosphere 1976 pressure of the altitude bin"},
        attrs={"Conventions": "CF-1.7", **attrs},
    )


def region_stations(region: DataRegion, stations_file: Path | str | None) -> list[Station]:
    """The stations of a station list (the region's, or `stations_file`) that lie in the region."""
    source = stations_file or region.stations
    if source is None:
        raise SondeDataError(f"region {region.name} names no station list; give a station list file (a CSV id,name,lat,lon,elev_m)", param="region")
    listed = read_station_list(source, region.base_dir if stations_file is None else None)
    inside = [s for s in listed if bool(region.contains(s.lat, s.lon))]
    if not inside:
        raise SondeDataError(f"station list {source}: none of its {len(listed)} stations lies in region {region.name} {list(region.area)}")
    return inside


def build_sonde_truth(
    region: str,
    month: int | None,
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
    month = check_month(month)
    spec = (spec or SondeGridSpec()).check()
    years = sorted(set(int(y) for y in years))
    if not years:
        raise RlhabError("years: give at least one year", param="years")
    reg = get_region(region, store.root)
    stations = region_stations(reg, stations_file)
    folder = Path(sondes).expanduser() if sondes else store.root / "cache" / "igra2"
    if download:
        files, lacking = download_station_files([s.id for s in stations], folder, igra2_url, progress=progress, log=say)
        if lacking:
            say(f"the archive has no file for {', '.join(lacking)}")
        if not files:
            raise SondeDataError(f"igra2_url {igra2_url}: none of the {len(stations)} station files could be fetched", param="igra2_url")
    elif sondes is None:
        raise RlhabError("sondes is required (a folder of IGRA2 *-data.txt or .zip station files), or have them downloaded", param="sondes")
    results = []
    for year, ds_name, out_path in output_names(name, f"sondes-{region}", month, years, out):
        soundings, counts = read_soundings(folder, stations, lambda la, lo: bool(reg.contains(la, lo)), [year], month)
        arrays, stats = grid_soundings(soundings, reg, spec, counts)
        if not arrays:
            raise SondeDataError(
                f"sondes {folder}: no usable 00Z/12Z sounding for {year}-{month:02d} from the {len(stations)} stations of "
                f"{reg.name} ({counts.files_read} station files read, {counts.soundings_in_month} soundings in the month, "
                f"{counts.skipped_never_reach_band} never reached {spec.band_km[0]:g} km, {counts.skipped_no_wind} without wind)"
            , param="sondes")
        recipe = {**asdict(spec), "region": reg.name, "area": list(reg.area), "year": year, "month": month}
        attrs = {
            "title": f"Truth winds from IGRA2 radiosondes, {reg.name} {year}-{month:02d}",
            "source": _SOURCE.format(n=len(counts.stations_used)),
            "synthetic": 0,
            "rlhab_recipe": json.dumps(recipe, sort_keys=True),
        }
        ds = sonde_dataset(arrays["time"], arrays["alt_km"], arrays["lat"], arrays["lon"], arrays["u"], arrays["v"], attrs)
        files_used = sorted({p.name for p in folder.iterdir() if p.name.split("-data")[0] in counts.stations_used})
        manifest = {
            "source": "igra2",
            "synthetic": False,
            "recipe": recipe,
            "counts": counts.as_dict(),
            "stats": stats,
            "station_files": [{"file": f, "sha256": sha256_file(folder / f)} for f in files_used],
        }
        path = write_dataset(ds, store, ds_name, manifest, band_km=spec.band_km, out=out_path)
        results.append(TruthResult(ds_name, path, out_path is None, stats["times"], stats["layers"], counts.as_dict(), stats))
    return results
