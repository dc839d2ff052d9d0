"""The three jobs a sweep runs, each the very library call its single command makes.

`rlhab baseline`, `rlhab train` and `rlhab evaluate` (rlhab/cli/) call these functions with the
same arguments and the same defaults (batch size, grid, checkpoint "best", device cpu), so a
trial's run folder is the one the command writes. This module is the only place a sweep calls
into the jobs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlhab.baseline import run_baseline
from rlhab.marl.evaluate import evaluate_run
from rlhab.marl.run import train_run
from rlhab.profile import load_profile
from rlhab.store import Store


def run_job(job: str, profile: str, overrides: dict[str, Any], seed: int, episodes: int, steps: int | None,
            run_dir: Path, train_dir: Path | None, store: Store) -> None:  # fmt: skip
    """Run (or resume) one job into `run_dir`: baseline and evaluate resume from their finished
    batches, a training from its last checkpoint."""
    if job == "baseline":
        run_baseline(load_profile(profile, overrides), episodes, seed, run_dir, store=store)
    elif job == "train":
        if (run_dir / "run.json").is_file():
            train_run(steps=steps, resume=run_dir, store=store)
        else:
            train_run(load_profile(profile, overrides), steps=steps, seed=seed, out=run_dir, store=store)
    elif job == "evaluate":
        evaluate_run(train_dir, "best", episodes, seed, run_dir, store=store)
    else:
        raise ValueError(f"unknown job {job!r}")
