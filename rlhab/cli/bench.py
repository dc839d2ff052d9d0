"""`rlhab bench`: throughput benchmarks (simulator, baseline, training)."""

from __future__ import annotations

import json
from typing import Optional

import typer

from rlhab.cli.common import console, fail, guarded


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded(params={"names": "only"})  # the library's name
    def bench(
        json_: bool = typer.Option(False, "--json", help="print one JSON object"),
        only: Optional[list[str]] = typer.Option(None, "--only", help="run just these benchmarks (sim, baseline, train, report, torchrl)"),
        quick: bool = typer.Option(False, "--quick", help="short timings, for a smoke run"),
        threads: Optional[int] = typer.Option(None, "--threads", help="torch CPU threads (default: 1, as rlhab train)"),
    ) -> None:
        """Measure simulator agent-steps/s (and the other hot paths) on this machine."""
        from rlhab.bench import run_benchmarks  # pulls in torch: only when benchmarking

        result = run_benchmarks(only, quick=quick, threads=threads, extra=_torchrl_bench(only))
        if json_:
            typer.echo(json.dumps(result, sort_keys=True))
            return
        from rich.table import Table

        table = Table(title="rlhab bench", show_header=True)
        table.add_column("figure")
        table.add_column("value", justify="right")
        for key, value in result.items():
            if isinstance(value, dict):
                for k, v in value.items():
                    table.add_row(f"{key}[{k}]", f"{v:,.0f}" if isinstance(v, float) else str(v))
            else:
                table.add_row(key, f"{value:,.1f}" if isinstance(value, float) else str(value))
        console.print(table)


def _torchrl_bench(only: list[str] | None) -> dict:
    """The torchrl benchmark where the benchmarl extra is installed; asked for without it, one line."""
    if only is not None and "torchrl" not in only:
        return {}
    try:
        from rlhab.integrations.bench import bench_torchrl
    except ImportError:
        if only is not None:
            fail("--only torchrl: needs the benchmarl extra (pip install 'rlhab[benchmarl]')")
        return {}
    return {"torchrl": bench_torchrl}
