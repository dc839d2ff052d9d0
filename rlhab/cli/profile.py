"""`rlhab profile`: list the bundled profiles and show one resolved."""

from __future__ import annotations

from typing import Optional

import typer

from rlhab.cli.common import PROFILE_HELP, SetOpt, console, guarded, load_profile_cli
from rlhab.profile import DEFAULT_PROFILE, bundled_profiles


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        help="Mission profiles: list the bundled ones, show one with defaults filled in. A bare name (six_agents.yaml) is a "
        "bundled profile, even where this folder holds a file of that name; a path (./six_agents.yaml) is a file.",
        no_args_is_help=True,
    )

    @group.command("list")
    @guarded
    def list_() -> None:
        """Names of the bundled profiles."""
        for name in bundled_profiles():
            console.print(name)

    @group.command("show")
    @guarded(params={"override": "set_"})
    def show(profile: str = typer.Argument(DEFAULT_PROFILE, help=PROFILE_HELP), set_: Optional[list[str]] = SetOpt) -> None:
        """Print a profile as rlhab resolves it (YAML)."""
        console.print(load_profile_cli(profile, set_).to_yaml(), highlight=False, end="")

    app.add_typer(group, name="profile")
