"""`rlhab build-synthetic-winds`: a truth field from IGRA2 radiosondes (or forecast + noise)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape

from rlhab.cli.common import console, err_console, guarded, is_tty
from rlhab.errors import RlhabError
from rlhab.store import Store, check_out_file
from rlhab.winds.build.gridding import SondeGridSpec
from rlhab.winds.build.perturb import PerturbationSpec, perturbation_spec
from rlhab.winds.build.sondes import build_sonde_truth
from rlhab.winds.era5 import parse_band, parse_years
from rlhab.winds.sources import build_perturbed_truth

_P, _G = PerturbationSpec(), SondeGridSpec()  # one source of the defaults

_COUNT_LABELS = {
    "files_read": "station files read",
    "files_other_stations": "files of stations outside the list/region",
    "soundings_in_month": "soundings in the month",
    "soundings_used": "soundings used",
    "skipped_off_synoptic_hour": "skipped: not 00Z/12Z",
    "skipped_outside_region": "skipped: outside the region",
    "skipped_duplicate": "skipped: duplicates",
    "skipped_no_wind": "skipped: no wind level with a height",
    "skipped_never_reach_band": "skipped: no wind inside the band",
    "malformed_lines": "malformed lines",
    "levels_missing_wind": "levels without wind (-9999/-8888)",
    "levels_missing_height": "wind levels without a height",
    "heights_from_pressure": "heights interpolated from pressure",
}


def register(app: typer.Typer) -> None:
    @app.command("build-synthetic-winds")
    @guarded(params={"years": "year", "stations_file": "stations"})  # the library's names that are not the flags'
    def build_synthetic_winds(
        month: Optional[int] = typer.Option(None, "--month", help="month 1-12 (required with --sondes/--download)"),
        region: str = typer.Option("sw-us", "--region", help="named region (rlhab/winds/regions.json, or $RLHAB_HOME/regions.json)"),
        year: list[str] = typer.Option(["2023"], "--year", help="year(s): repeat or comma-separate; one dataset per year"),
        sondes: Optional[Path] = typer.Option(None, "--sondes", help="folder of IGRA2 station files (*-data.txt or .zip)"),
        stations: Optional[Path] = typer.Option(None, "--stations", help="station list CSV (id,name,lat,lon,elev_m) instead of the region's"),
        download: bool = typer.Option(False, "--download", help="fetch the stations' files from the IGRA2 archive first (into --sondes, or the store's cache)"),
        igra2_url: Optional[str] = typer.Option(None, "--igra2-url", help="base URL of the station files (default: NOAA's period-of-record folder)"),
        bin_m: float = typer.Option(_G.bin_m, "--bin-m", help="altitude bin, m"),
        band_km: Optional[str] = typer.Option(None, "--band-km", help="flight band min,max km (default: the profiles')"),
        margin_km: float = typer.Option(_G.margin_km, "--margin-km", help="bins extend this far beyond the band"),
        grid_deg: float = typer.Option(_G.grid_deg, "--grid-deg", help="lat/lon grid spacing, degrees"),
        method: str = typer.Option(_G.method, "--method", help="gridding: nearest (station) or idw (inverse distance squared)"),
        sigma_deg: float = typer.Option(_G.sigma_deg, "--sigma-deg", help="Gaussian smoothing, degrees; 0 = none"),
        from_: Optional[str] = typer.Option(None, "--from", help="with --perturb: the field to perturb (store:NAME, embedded:NAME or a path)"),
        perturb: bool = typer.Option(False, "--perturb", help="truth = --from field + correlated perturbations"),
        amplitude_mps: Optional[float] = typer.Option(None, "--amplitude-mps", help=f"perturbation rms per component, m/s (default {_P.amplitude_mps:g})"),
        length_km: Optional[float] = typer.Option(None, "--length-km", help=f"horizontal correlation length, km (default {_P.length_km:g})"),
        vertical_km: Optional[float] = typer.Option(None, "--vertical-km", help=f"vertical correlation length, km (default {_P.vertical_km:g})"),
        time_h: Optional[float] = typer.Option(None, "--time-h", help=f"correlation time, h (default {_P.time_h:g})"),
        seed: Optional[int] = typer.Option(None, "--seed", help=f"perturbation seed (default {_P.seed})"),
        name: Optional[str] = typer.Option(None, "--name", help="dataset name (default sondes-<region>-<year>-<month>, or <from>-perturbed)"),
        out: Optional[Path] = typer.Option(None, "--out", help="write the netCDF file here instead of the store"),
    ) -> None:
        """Build truth winds in the ERA5 layout, for `winds.truth: store:NAME`."""
        store = Store.default()
        out = check_out_file(out)
        band = parse_band(band_km) if band_km else None
        if perturb or from_:
            if not (perturb and from_):
                raise RlhabError("--from and --perturb go together: --from store:NAME --perturb")
            if sondes or download:
                raise RlhabError("--perturb builds from --from, not from soundings: drop --sondes/--download")
            spec = perturbation_spec(amplitude_mps=amplitude_mps, length_km=length_km, vertical_km=vertical_km, time_h=time_h, seed=seed)
            _done([build_perturbed_truth(from_, store=store, perturbation=spec, name=name, out=out, band_km=band)])
            return
        spec = SondeGridSpec(bin_m=bin_m, margin_km=margin_km, grid_deg=grid_deg, method=method, sigma_deg=sigma_deg, **({"band_km": band} if band else {}))
        with _DownloadProgress(enabled=download and is_tty()) as bar:
            results = build_sonde_truth(
                region, month, parse_years(year), sondes, store=store, spec=spec, stations_file=stations,
                name=name, out=out, download=download, progress=bar.update if download else None,
                log=lambda m: err_console.print(f"[dim]{escape(m)}[/]", highlight=False, soft_wrap=True),
                **({"igra2_url": igra2_url} if igra2_url else {}),
            )
        _done(results)


def _done(results) -> None:
    from rich.table import Table

    for r in results:
        if r.counts:
            table = Table(title=f"{r.name}: soundings", show_header=False)
            table.add_column("what")
            table.add_column("count", justify="right")
            for key, label in _COUNT_LABELS.items():
                table.add_row(label, str(r.counts[key]))
            table.add_row("layer-times no station knew, filled in time", str(r.stats["layer_times_filled_in_time"]))
            table.add_row("layers no sounding reached, filled in height", str(r.stats["layers_filled_in_height"]))
            table.add_row("stations used", ", ".join(r.counts["stations_used"]))
            unreadable = r.counts["files_unreadable"]
            table.add_row("skipped: unreadable files", f"{len(unreadable)}" + (f" ({', '.join(unreadable)})" if unreadable else ""))
            console.print(table)
        where = f"store:{r.name}" if r.in_store else str(r.path)
        console.print(f"[bold]{r.name}[/]: {r.times} times x {r.layers} layers -> {r.path}", highlight=False, soft_wrap=True)
        console.print(f"use it with --set winds.truth={where}", highlight=False, soft_wrap=True)


class _DownloadProgress:
    """A rich progress bar per station file while --download runs (nothing when not a terminal)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.tasks: dict[str, int] = {}
        self.bar = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), DownloadColumn(), console=err_console)
            self.bar.start()
        return self

    def update(self, station: str, done: int, total: int | None) -> None:
        if self.bar is None:
            return
        if station not in self.tasks:
            self.tasks[station] = self.bar.add_task(station, total=total)
        self.bar.update(self.tasks[station], completed=done, total=total)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False
