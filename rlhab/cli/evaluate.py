"""`rlhab evaluate`: fly a trained QMIX policy, decentralised, over the baseline's episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import check_gif, console, err_console, guarded, print_summary, progress_columns, write_animation
from rlhab.profile import DEFAULT_BATCH, DEFAULT_EPISODES, DEFAULT_GRID_KM, load_profile, parse_override
from rlhab.runs import read_profile


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded(params={"out_dir": "out", "train_dir": "run", "override": "set_"})  # the job's names that are not the flags'
    def evaluate(
        run: Path = typer.Option(..., "--run", help="a training run folder (from rlhab train)"),
        set_: Optional[list[str]] = typer.Option(None, "--set", help="override a key of the run's profile, e.g. --set agents=11 (a set policy flies any team size; repeatable)"),
        checkpoint: str = typer.Option("best", "--checkpoint", help="best or last"),
        episodes: int = typer.Option(DEFAULT_EPISODES, "--episodes", "-n", help="episodes 0..n-1 of the seed"),
        seed: Optional[int] = typer.Option(None, "--seed", help="episode seed (default: the profile's seed)"),
        out: Optional[Path] = typer.Option(None, "--out", help="run folder (default: a new one under the store's runs/evaluate/); an interrupted run into it resumes"),
        batch_size: int = typer.Option(DEFAULT_BATCH, "--batch-size", help="episodes simulated at once (results do not depend on it)"),
        grid_km: float = typer.Option(DEFAULT_GRID_KM, "--grid-km", help="cell size of the coverage metrics' grid"),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
        animate: Optional[Path] = typer.Option(None, "--animate", help="also write episode 0 as an animated GIF (e.g. out.gif)"),
    ) -> None:
        """Score a trained policy on the same episodes and files as rlhab baseline (episodes.csv, JSON, trajectories.nc)."""
        from rich.progress import Progress

        from rlhab.jobs.evaluate import run_evaluate  # imports torch: not for `rlhab --help`

        check_gif(animate)
        overrides = dict(parse_override(item) for item in set_ or [])
        with Progress(*progress_columns(), console=err_console, transient=True) as bar:
            task = bar.add_task("evaluate (episode-steps)", total=None)

            def progress(k: int) -> None:
                if bar.tasks[0].total is None:
                    bar.update(task, total=episodes * _steps(run, overrides))
                bar.advance(task, k)

            result = run_evaluate(train_dir=run, checkpoint=checkpoint, episodes=episodes, seed=seed, out_dir=out, batch_size=batch_size,
                              grid_km=grid_km, device=device, progress=progress, overrides=overrides)  # fmt: skip
        console.print(f"evaluate: {run} ({checkpoint}), {episodes} episodes of seed {result.rows[0]['seed']}", highlight=False)
        print_summary(result.summary)
        console.print(f"{result.wall_s:.1f} s; run written to {result.run_dir}", highlight=False)
        if animate is not None:
            write_animation(result.run_dir, animate)


def _steps(run: Path, overrides: dict) -> int:
    return load_profile(read_profile(run), overrides).episode.steps
