"""`rlhab baseline`: fly the Voronoi/Lloyd baseline (greedy or lookahead) over seeded episodes and write a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import (
    ProfileOpt,
    SetOpt,
    check_gif,
    console,
    err_console,
    guarded,
    load_profile_cli,
    print_summary,
    progress_columns,
    write_animation,
)


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def baseline(
        profile: str = ProfileOpt,
        set_: Optional[list[str]] = SetOpt,
        episodes: int = typer.Option(100, "--episodes", "-n", help="episodes 0..n-1 of the seed"),
        seed: Optional[int] = typer.Option(None, "--seed", help="episode seed (default: the profile's seed)"),
        out: Optional[Path] = typer.Option(None, "--out", help="run folder (default: a new one under the store's runs/baseline/); an interrupted run into it resumes"),
        batch_size: int = typer.Option(128, "--batch-size", help="episodes simulated at once (results do not depend on it)"),
        grid_km: float = typer.Option(5.0, "--grid-km", help="cell size of the coverage metrics' grid"),
        animate: Optional[Path] = typer.Option(None, "--animate", help="also write episode 0 as an animated GIF (e.g. out.gif)"),
        controller: Optional[str] = typer.Option(None, "--controller", help="greedy or lookahead (shortcut for --set baseline.controller=...)"),
    ) -> None:
        """Voronoi partition + Lloyd's relaxation waypoints with forecast-only altitude control (greedy or lookahead)."""
        from rich.progress import Progress

        from rlhab.baseline import run_baseline  # imports torch (baseline.lookahead.value's networks): not for `rlhab --help`

        sets = [*(set_ or []), *([f"baseline.controller={controller}"] if controller is not None else [])]
        prof = load_profile_cli(profile, sets)
        check_gif(animate)
        run_dir: list[Path] = []
        with Progress(*progress_columns(), console=err_console, transient=True) as bar:
            name = prof.baseline.controller
            task = bar.add_task(f"{name} {prof.agents} agents: loading winds", total=None)

            def started(folder: Path, total: int) -> None:
                run_dir.append(folder)
                bar.update(task, total=total, description=f"{name} {prof.agents} agents (episode-steps)")

            try:
                result = run_baseline(
                    prof, episodes, seed, out, batch_size, grid_km,
                    progress=lambda k: bar.advance(task, k), started=started,
                )
            except KeyboardInterrupt:
                if run_dir:
                    err_console.print(f"finished batches are kept; rerun with --out {run_dir[0]} to resume", highlight=False)
                raise

        console.print(f"baseline ({name}): {prof.name}, {prof.agents} agents, {episodes} episodes of seed {result.rows[0]['seed']}", highlight=False)
        print_summary(result.summary)
        rate = 60.0 * episodes / result.wall_s if result.wall_s > 0 else float("inf")
        console.print(f"{result.wall_s:.1f} s ({rate:.0f} episodes/min); run written to {result.run_dir}", highlight=False)
        if animate is not None:
            write_animation(result.run_dir, animate)
