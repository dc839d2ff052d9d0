"""`rlhab baseline`: fly the Voronoi/Lloyd baseline over seeded episodes and write a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import ProfileOpt, SetOpt, console, err_console, fail, guarded, load_profile_cli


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
    ) -> None:
        """Voronoi partition + Lloyd's relaxation waypoints with greedy forecast-only altitude control."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
        from rich.table import Table

        from rlhab.baseline import run_baseline
        from rlhab.metrics import METRIC_COLUMNS

        prof = load_profile_cli(profile, set_)
        if animate is not None and animate.suffix.lower() != ".gif":
            fail(f"--animate {animate}: the file name must end in .gif")
        run_dir: list[Path] = []
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
        with Progress(*columns, console=err_console, transient=False) as bar:
            task = bar.add_task(f"baseline {prof.agents} agents: loading winds", total=None)

            def started(folder: Path, total: int) -> None:
                run_dir.append(folder)
                bar.update(task, total=total, description=f"baseline {prof.agents} agents (episode-steps)")

            try:
                result = run_baseline(
                    prof, episodes, seed, out, batch_size, grid_km,
                    progress=lambda k: bar.advance(task, k), started=started,
                )
            except KeyboardInterrupt:
                if run_dir:
                    err_console.print(f"finished batches are kept; rerun with --out {run_dir[0]} to resume", highlight=False)
                raise

        console.print(f"baseline: {prof.name}, {prof.agents} agents, {episodes} episodes of seed {result.rows[0]['seed']}", highlight=False)
        table = Table()
        table.add_column("metric")
        table.add_column("mean ± std", justify="right")
        table.add_column("median", justify="right")
        for name in METRIC_COLUMNS:
            s = result.summary[name]
            fmt = "{:,.0f}" if name == "episode_reward" else "{:.3f}" if s["mean"] < 10 else "{:.1f}"
            table.add_row(name, f"{fmt.format(s['mean'])} ± {fmt.format(s['std'])}", fmt.format(s["median"]))
        console.print(table)
        rate = 60.0 * episodes / result.wall_s if result.wall_s > 0 else float("inf")
        console.print(f"{result.wall_s:.1f} s ({rate:.0f} episodes/min); run written to {result.run_dir}", highlight=False)
        if animate is not None:
            from rlhab.report.animate import animate_episode
            from rlhab.runs import load_run

            run = load_run(result.run_dir)
            console.print(f"animation of episode 0 written to {animate_episode(run.trajectories(), run.profile, animate, episode=0)}", highlight=False)
