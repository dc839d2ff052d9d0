"""rlhab CLI module 'baseline' (being written)."""

import typer


def register(app: typer.Typer) -> None:
    pass
