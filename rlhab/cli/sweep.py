"""`rlhab sweep`: many seeds, profiles and grid points of baseline/train/evaluate, on Ray or in-process."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import SetOpt, console, err_console, guarded
from rlhab.profile import DEFAULT_EPISODES


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded(params={"override": "set_"})  # the library's names that are not the flags'
    def sweep(
        profile: Optional[list[str]] = typer.Option(None, "--profile", "-p", help="bundled profile name or a YAML path (repeatable; default six_agents.yaml)"),
        seeds: str = typer.Option(..., "--seeds", help="seeds, e.g. 0-4 or 0,2,5"),
        jobs: str = typer.Option("baseline,train,evaluate", "--jobs", help="comma-separated: baseline, train, evaluate (evaluate needs train)"),
        set_: Optional[list[str]] = SetOpt,
        grid: Optional[list[str]] = typer.Option(None, "--grid", help="a profile key and its values, e.g. --grid agents=4,6,11, or the training algorithm, e.g. --grid algorithm=qmix,mappo (repeatable: the product)"),
        episodes: int = typer.Option(DEFAULT_EPISODES, "--episodes", "-n", help="episodes 0..n-1 of each seed for baseline and evaluate"),
        steps: Optional[int] = typer.Option(None, "--steps", help="training steps (default: the profile's qmix.total_steps)"),
        workers: Optional[int] = typer.Option(None, "--workers", help="CPUs of the local Ray instance (default: all cores)"),
        address: Optional[str] = typer.Option(None, "--address", help="host:port of a Ray cluster (default: $RAY_ADDRESS, else a local instance); local: a local instance even so; none: in this process, without Ray"),
        retries: int = typer.Option(2, "--retries", help="retries of a trial whose worker dies"),
        out: Optional[Path] = typer.Option(None, "--out", help="sweep folder (default: a new one under the store's runs/sweep/); rerun into it to resume"),
    ) -> None:
        """Run every (profile, grid point, seed, job) trial into its own run folder; rerunning resumes."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        from rlhab.profile import parse_override
        from rlhab.sweep import parse_grid_item, run_sweep

        sets = dict(parse_override(s) for s in (set_ or []))
        grid_values = dict(parse_grid_item(g) for g in (grid or []))
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[failed]} failed"),
                   TimeElapsedColumn(), TimeRemainingColumn())  # fmt: skip
        with Progress(*columns, console=err_console, transient=True) as bar:
            task = bar.add_task("sweep (trials)", total=None, failed=0)

            def opened(state, todo: int) -> None:
                bar.update(task, total=len(state.trials), completed=len(state.trials) - todo, failed=state.count("failed"))
                bar.console.print(f"sweep {state.dir}: {len(state.trials)} trials, {todo} to run", highlight=False, markup=False)

            def progress(ev) -> None:
                if ev.event != "end":
                    return
                t = ev.trial
                bar.update(task, advance=1, failed=ev.state.count("failed"))
                tail = f"{t.wall_s:.1f} s" if t.status == "done" else t.error
                bar.console.print(f"{t.status:6} {t.run}  ({tail}; attempts {t.attempts})", highlight=False, markup=False)

            result = run_sweep(profile or ["six_agents.yaml"], seeds, jobs, sets, grid_values, episodes, steps, workers, address,
                               retries, out, progress=progress, opened=opened)  # fmt: skip
        state = result.state
        total_s = sum(t.wall_s or 0.0 for t in state.trials)
        if result.ran == 0:
            console.print(f"sweep {state.dir}: all {len(state.trials)} trials are done; nothing to run", highlight=False)
        else:
            console.print(f"{state.count('done')} of {len(state.trials)} trials done, {len(result.failed)} failed; "
                          f"{result.wall_s:.1f} s wall, {total_s:.1f} s of trial time; sweep.json in {state.dir}", highlight=False)  # fmt: skip
        if result.failed:
            raise typer.Exit(1)
