"""`rlhab report --compare baseline|lookahead`: the paper's comparison as figures, tables and an HTML page."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import console, err_console, fail, guarded
from rlhab.profile import DEFAULT_GRID_KM


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded(params={"out_dir": "out", "shown_episodes": "episodes_shown", "resamples": "bootstrap", "run_specs": "runs"})  # the library's names
    def report(
        more_runs: Optional[list[str]] = typer.Argument(None, metavar="RUN", help="more runs, after --runs (--runs A B C)"),
        compare: str = typer.Option(..., "--compare", help="the reference controller every other one is compared with: baseline (greedy) or lookahead"),
        runs: Optional[list[str]] = typer.Option(None, "--runs", help="run folders or names to use (default: the newest run of each profile and controller in the store); several seeds of one controller and profile are pooled"),
        sweep: Optional[Path] = typer.Option(None, "--sweep", help="a sweep folder (rlhab sweep --out DIR): its finished trials' runs, pooled over seeds"),
        out: Optional[Path] = typer.Option(None, "--out", help="report folder (default: a new one under the store's reports/)"),
        episodes_shown: int = typer.Option(4, "--episodes-shown", help="episodes drawn side by side in the trajectory figures"),
        bootstrap: int = typer.Option(10_000, "--bootstrap", help="bootstrap resamples for the confidence intervals"),
        seed: int = typer.Option(0, "--seed", help="seed of the bootstrap resampling"),
        grid_km: float = typer.Option(DEFAULT_GRID_KM, "--grid-km", help="cell size of the coverage heatmaps"),
    ) -> None:
        """Compare controllers on identical episodes: summary table, figures (PNG + SVG), CSVs, report.html.
        Runs of several seeds (a sweep's) are pooled: mean over seeds with 95 % intervals, per-seed rows."""
        from rich import box
        from rich.table import Table

        from rlhab.report.compare import compare_report
        from rlhab.report.labels import REFERENCES
        from rlhab.store import Store

        if compare not in REFERENCES:
            fail(f"--compare {compare}: the reference controller is one of {', '.join(REFERENCES)} (every other run is compared with it)")
        specs = [*(runs or []), *(more_runs or [])]
        if more_runs and not runs:
            fail(f"{more_runs[0]}: unexpected argument (list runs after --runs, e.g. --runs DIR1 DIR2)")
        with err_console.status("report: reading runs") as status:
            result = compare_report(
                Store.default(), out, specs or None, compare, episodes_shown, bootstrap, seed, grid_km,
                progress=lambda stage: status.update(f"report: {stage}"), sweep=sweep,
            )
        for t in [*result.tables, *result.seed_tables]:
            table = Table(title=t.title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True)
            for k, col in enumerate(t.columns):
                if k == 0:
                    table.add_column(col, justify="left", min_width=14, max_width=15)
                else:
                    table.add_column(col, justify="left" if k == 1 else "right", no_wrap=True)
            for row in t.rows:
                table.add_row(*row)
            console.print(table)
            for note in t.notes:
                console.print(f"  {note}", style="dim", highlight=False)
        for line in result.selection.issues:
            err_console.print(f"[bold red]not compared:[/] {line}", highlight=False, soft_wrap=True)
        for line in result.selection.missing:
            err_console.print(f"[yellow]missing:[/] {line}", highlight=False, soft_wrap=True)
        for line in result.skipped:
            err_console.print(f"[yellow]not drawn:[/] {line}", highlight=False, soft_wrap=True)
        n_fig = sum(1 for f in result.files if f.suffix == ".png")
        console.print(f"report: {result.html_path} ({n_fig} figures as PNG and SVG, tables as CSV)", highlight=False)
