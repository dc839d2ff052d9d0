"""`rlhab evaluate`: fly a trained QMIX policy, decentralised, over the baseline's episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import console, err_console, guarded


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def evaluate(
        run: Path = typer.Option(..., "--run", help="a training run folder (from rlhab train)"),
        checkpoint: str = typer.Option("best", "--checkpoint", help="best or last"),
        episodes: int = typer.Option(100, "--episodes", "-n", help="episodes 0..n-1 of the seed"),
        seed: Optional[int] = typer.Option(None, "--seed", help="episode seed (default: the profile's seed)"),
        out: Optional[Path] = typer.Option(None, "--out", help="run folder (default: a new one under the store's runs/evaluate/); an interrupted run into it resumes"),
        batch_size: int = typer.Option(128, "--batch-size", help="episodes simulated at once (results do not depend on it)"),
        grid_km: float = typer.Option(5.0, "--grid-km", help="cell size of the coverage metrics' grid"),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
    ) -> None:
        """Score a trained policy on the same episodes and files as rlhab baseline (episodes.csv, JSON, trajectories.nc)."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
        from rich.table import Table

        from rlhab.marl.evaluate import evaluate_run
        from rlhab.metrics import METRIC_COLUMNS

        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
        with Progress(*columns, console=err_console) as bar:
            task = bar.add_task("evaluate (episode-steps)", total=None)

            def progress(k: int) -> None:
                if bar.tasks[0].total is None:
                    bar.update(task, total=episodes * _steps(run))
                bar.advance(task, k)

            result = evaluate_run(run, checkpoint, episodes, seed, out, batch_size, grid_km, device, progress)
        console.print(f"evaluate: {run} ({checkpoint}), {episodes} episodes of seed {result.rows[0]['seed']}", highlight=False)
        table = Table()
        table.add_column("metric")
        table.add_column("mean ± std", justify="right")
        table.add_column("median", justify="right")
        for name in METRIC_COLUMNS:
            s = result.summary[name]
            fmt = "{:,.0f}" if name == "episode_reward" else "{:.3f}" if s["mean"] < 10 else "{:.1f}"
            table.add_row(name, f"{fmt.format(s['mean'])} ± {fmt.format(s['std'])}", fmt.format(s["median"]))
        console.print(table)
        console.print(f"{result.wall_s:.1f} s; run written to {result.run_dir}", highlight=False)


def _steps(run: Path) -> int:
    from rlhab.marl.policy import run_profile

    return run_profile(run).episode.steps
