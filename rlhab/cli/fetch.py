"""`rlhab fetch-era5`: ERA5 pressure levels from the Climate Data Store into the store."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape

from rlhab.cli.common import console, err_console, guarded, is_tty
from rlhab.store import Store, check_out_file
from rlhab.winds import era5
from rlhab.winds.era5 import DEFAULT_LEVELS_HPA, DEFAULT_MAX_FIELDS, VARIABLES


def register(app: typer.Typer) -> None:
    @app.command("fetch-era5")
    @guarded(params={"years": "year", "levels_hpa": "levels"})  # the library's names that are not the flags'
    def fetch_era5(
        month: Optional[int] = typer.Option(None, "--month", help="month 1-12 (required; the paper: 7)"),
        region: str = typer.Option("sw-us", "--region", help="named region (rlhab/winds/regions.json, or $RLHAB_HOME/regions.json)"),
        year: list[str] = typer.Option(["2023"], "--year", help="year(s): repeat or comma-separate; one dataset per year"),
        area: Optional[str] = typer.Option(None, "--area", help="N,W,S,E in degrees instead of the region's box"),
        levels: str = typer.Option(",".join(map(str, DEFAULT_LEVELS_HPA)), "--levels", help="pressure levels, hPa"),
        hours: str = typer.Option("0-23", "--hours", help="UTC hours: 0-23, 0,12 or 0-23/3"),
        variables: str = typer.Option(",".join(VARIABLES), "--variables", help="of u,v,z,t (u, v and z are required)"),
        max_fields: Optional[int] = typer.Option(
            None, "--max-fields",
            help=f"fields (variables x levels x days x hours) per CDS request, the first guess: a refused part is halved "
            f"(default: what worked last time for the dataset, else {DEFAULT_MAX_FIELDS})",
        ),
        band_km: Optional[str] = typer.Option(None, "--band-km", help="flight band min,max km the levels must bracket (default: the profiles')"),
        name: Optional[str] = typer.Option(None, "--name", help="dataset name (default era5-<region>-<year>-<month>)"),
        out: Optional[Path] = typer.Option(None, "--out", help="write the netCDF file here instead of the store"),
        dry_run: bool = typer.Option(False, "--dry-run", help="print the requests and the estimated size; send nothing"),
        retries: int = typer.Option(20, "--retries", help="retries of a request after a 5xx reply or a dropped connection"),
        retry_wait_s: float = typer.Option(30.0, "--retry-wait-s", help="seconds between retries (and the longest wait between job polls)"),
    ) -> None:
        """Download ERA5 u, v, z (and t) with cdsapi, split to fit the CDS cost limits, resumable."""
        store = Store.default()
        plan = era5.plan_era5(
            region,
            month,
            era5.parse_years(year),
            area=era5.parse_area(area) if area else None,
            levels_hpa=era5.parse_levels(levels),
            hours=era5.parse_hours(hours),
            variables=[v.strip() for v in variables.split(",") if v.strip()],
            max_fields=max_fields,
            band_km=era5.parse_band(band_km) if band_km else None,
            name=name,
            out=check_out_file(out),
            home=store.root,
        )
        if dry_run:
            _print_plan(plan)
            return
        results = era5.fetch_era5(
            plan, store, progress=is_tty(), log=lambda m: err_console.print(f"[dim]{escape(m)}[/]", highlight=False, soft_wrap=True),
            retries=retries, retry_wait_s=retry_wait_s,
        )
        for r in results:
            where = f"store:{r.name}" if r.in_store else str(r.path)
            console.print(
                f"[bold]{r.name}[/]: {r.times} times, levels {r.levels_span_km[0]:.1f}-{r.levels_span_km[1]:.1f} km, "
                f"{r.parts_downloaded} part(s) downloaded, {r.parts_reused} reused -> {r.path}",
                highlight=False, soft_wrap=True,
            )
            console.print(f"use it with --set winds.forecast={where}", highlight=False, soft_wrap=True)


def _print_plan(plan) -> None:
    from rich.table import Table

    table = Table(title=f"ERA5 {era5.DATASET}: {plan.region} {list(plan.area)}, month {plan.month} (dry run: nothing sent)")
    for col in ("part", "dataset", "days", "variables", "fields", "≈ MB"):
        table.add_column(col, justify="right" if col in ("part", "fields", "≈ MB") else "left")
    k = 0
    for o in plan.outputs:
        for p in o.parts:
            k += 1
            table.add_row(str(k), o.name if o.out is None else str(o.out), f"{p.days[0]:02d}-{p.days[-1]:02d}", ",".join(p.variables), f"{p.fields:,}", f"{plan.estimated_bytes(p) / 1e6:,.1f}")
    console.print(table)
    for row in era5.plan_rows(plan):
        console.print(f"request {row['part']}: {json.dumps(row['request'], sort_keys=True)}", highlight=False, soft_wrap=True)
    console.print(
        f"total: {len(plan.parts)} request(s), {plan.total_fields:,} fields, ≈ {plan.total_bytes / 1e6:,.1f} MB "
        "(float32 before compression)",
        highlight=False,
    )
