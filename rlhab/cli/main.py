"""The `rlhab` executable: one typer app, one module per subcommand."""

from __future__ import annotations

import typer

from rlhab.cli import baseline, bench, evaluate, fetch, profile, report, sweep, train, winds
from rlhab.version import __version__

app = typer.Typer(
    name="rlhab",
    help="Multi-agent area coverage with altitude-controlled high-altitude balloons.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for module in (fetch, winds, train, evaluate, baseline, sweep, report, bench, profile):
    module.register(app)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rlhab {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version")) -> None:
    """rlhab: simulate, train, evaluate and compare balloon-fleet controllers."""


def main() -> None:
    app()
