"""A sweep's trial as data (`Task`), and the job it runs, through the job registry (`rlhab.jobs.JOBS`).

`rlhab baseline`, `rlhab train` and `rlhab evaluate` (rlhab/cli/) call the same job functions with
the same defaults (batch size, grid, checkpoint "best", device cpu), so a trial's run folder is the
one the command writes. This module is the only place a sweep calls into the jobs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from rlhab.jobs import JOBS
from rlhab.profile import load_profile
from rlhab.store import Store


@dataclass(frozen=True)
class Task:
    """One trial's arguments, as plain data that pickles to a Ray worker."""

    id: str  # the trial's run folder, relative to the sweep's
    job: str
    profile: str
    overrides: dict[str, Any]  # the profile keys of the sweep's sets and the trial's grid point
    seed: int
    episodes: int
    steps: int | None
    run_dir: str
    store: str
    attempts_file: str
    train_dir: str | None = None  # an evaluate trial's training run
    after: str | None = None  # the train trial an evaluate trial waits for, if it runs too
    algorithm: str | None = None  # a train trial's algorithm (None: the default)


def _baseline(task: Task) -> dict[str, Any]:
    return {"profile": load_profile(task.profile, task.overrides), "episodes": task.episodes, "seed": task.seed, "out_dir": Path(task.run_dir)}


def _train(task: Task) -> dict[str, Any]:
    """A new training, or the continuation of the one its run folder holds (from its last checkpoint)."""
    if (Path(task.run_dir) / "run.json").is_file():
        return {"steps": task.steps, "resume": Path(task.run_dir), "algorithm": task.algorithm}
    return {"profile": load_profile(task.profile, task.overrides), "algorithm": task.algorithm, "steps": task.steps, "seed": task.seed,
            "out_dir": Path(task.run_dir)}  # fmt: skip


def _evaluate(task: Task) -> dict[str, Any]:
    return {"train_dir": Path(task.train_dir), "checkpoint": "best", "episodes": task.episodes, "seed": task.seed, "out_dir": Path(task.run_dir)}


# each job's keyword arguments from a trial (all but the store, which every job takes)
ARGUMENTS: dict[str, Callable[[Task], dict[str, Any]]] = {"baseline": _baseline, "train": _train, "evaluate": _evaluate}


def run_job(task: Task) -> None:
    """Run (or resume) one trial's job into its run folder: baseline and evaluate resume from their
    finished batches, a training from its last checkpoint."""
    JOBS[task.job](**ARGUMENTS[task.job](task), store=Store(Path(task.store)))
