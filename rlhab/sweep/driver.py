"""`run_sweep`: the library call behind `rlhab sweep`.

It checks the arguments, opens (or refuses) the sweep's folder, skips trials whose run folders
are finished, runs the rest in-process or on Ray, and keeps sweep.json up to date as trials start
and end. A finished sweep returns at once, starting nothing (not even Ray).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from rlhab.errors import RlhabError
from rlhab.profile import check_int
from rlhab.runs import check_out_dir, folder_lock
from rlhab.store import Store
from rlhab.sweep.execute import Outcome, Task, execute_inline, execute_ray, ray_available
from rlhab.sweep.jobs import finished
from rlhab.sweep.spec import JOBS, SweepSpec, make_spec
from rlhab.sweep.state import SweepState, TrialState, count_attempts, open_sweep

MAX_WORKERS = 4096
MAX_RETRIES = 100
RAY_HINT = "Ray is not installed; install it with: pip install 'rlhab[ray]' (or run in-process with address none)"


@dataclass(frozen=True)
class SweepResult:
    state: SweepState
    ran: int  # trials run (or resumed) by this call; 0 for a finished sweep
    wall_s: float

    @property
    def failed(self) -> list[TrialState]:
        return [t for t in self.state.trials if t.status == "failed"]


@dataclass(frozen=True)
class SweepEvent:
    """What `progress` gets: a trial started ("start") or ended ("end"), and the sweep's counts."""

    event: str
    trial: TrialState
    state: SweepState


def run_sweep(
    profiles: str | Sequence[str],
    seeds: str | Sequence[int],
    jobs: str | Sequence[str] = JOBS,
    sets: Mapping[str, Any] | None = None,
    grid: Mapping[str, Sequence[Any]] | None = None,
    episodes: int = 100,
    steps: int | None = None,
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
    out: Path | None = None,
    store: Store | None = None,
    progress: Callable[[SweepEvent], None] | None = None,
    opened: Callable[[SweepState, int], None] | None = None,
) -> SweepResult:
    """Run every (profile, grid point, seed, job) trial into its run folder under `out`.

    `address`: None starts a local Ray instance with `workers` CPUs (default: all cores) unless
    RAY_ADDRESS names a cluster; "host:port" joins a cluster; "none" runs in this process,
    without Ray. A worker that dies is retried up to `retries` times; a user error fails its trial
    once. `opened(state, todo)` is called once the folder is known, before any work.
    """
    spec = make_spec(profiles, seeds, jobs, sets, grid, episodes, steps)
    workers = (os.cpu_count() or 1) if workers is None else check_int("workers", workers, 1, MAX_WORKERS)
    check_int("retries", retries, 0, MAX_RETRIES)
    out = check_out_dir(out, "out")
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None and address.strip().lower() in ("none", "local"):
        address = address.strip().lower()
    inline = address == "none"
    if not inline and not ray_available():
        raise RlhabError(f"address: {RAY_HINT}")
    store = store or Store.default()
    sweep_dir = out if out is not None else store.new_run_dir("sweep", _label(spec.profiles))
    with folder_lock(sweep_dir, "out"):  # one driver per sweep folder; each trial locks its own run folder
        return _run(open_sweep(sweep_dir, spec), spec, store, inline, address, workers, int(retries), progress, opened)


def _run(state: SweepState, spec: SweepSpec, store: Store, inline: bool, address: str | None, workers: int, retries: int,
         progress: Callable[[SweepEvent], None] | None, opened: Callable[[SweepState, int], None] | None) -> SweepResult:  # fmt: skip
    """The trials still to run, in-process or on Ray, with sweep.json kept up to date."""
    t0 = time.perf_counter()
    for t in state.trials:  # a run folder that finished after the driver stopped counts as done
        if finished(t.job, state.path(t)) and t.status != "done":
            t.status, t.error = "done", None
    todo = [t for t in state.trials if t.status != "done"]
    if opened is not None:
        opened(state, len(todo))
    if not todo:
        return SweepResult(state, 0, 0.0)
    for t in todo:
        t.status, t.error = "pending", None
    state.save()
    tasks = _tasks(state, todo, spec, store)
    by_id = {t.run: t for t in state.trials}

    def emit(event: str, trial: TrialState) -> None:
        if progress is not None:
            progress(SweepEvent(event, trial, state))

    def started(task: Task) -> None:
        trial = by_id[task["id"]]
        trial.status, trial.attempts = "running", count_attempts(state.attempts_file(trial)) + 1
        state.save()
        emit("start", trial)

    def poll() -> None:
        changed = []
        for t in todo:
            n = count_attempts(state.attempts_file(t))
            if n != t.attempts:
                t.attempts = n
                if t.status == "pending":
                    t.status = "running"
                    changed.append(t)
        if changed:
            state.save()
        for t in changed:
            emit("start", t)

    def ended(task: Task, outcome: Outcome) -> None:
        poll()
        trial = by_id[task["id"]]
        after = by_id.get(task["after"] or "")
        trial.status, trial.wall_s = outcome["status"], round(float(outcome["wall_s"]), 3)
        trial.error = outcome["error"] if outcome["status"] == "failed" else None
        if trial.status == "failed" and after is not None and after.status == "failed":
            trial.error = "its train trial failed"
        trial.attempts = count_attempts(state.attempts_file(trial))
        state.save()
        emit("end", trial)

    if inline:
        execute_inline(tasks, started, ended)
    else:
        execute_ray(tasks, None if address == "local" else address, workers, retries, store, ended, poll)
    return SweepResult(state, len(todo), time.perf_counter() - t0)


def _tasks(state: SweepState, todo: list[TrialState], spec: SweepSpec, store: Store) -> list[Task]:
    """Each trial to run as plain data; an evaluate names the train trial it waits for (if that runs too)."""
    runs = {t.run for t in todo}
    tasks = []
    for t in todo:
        trial = t.trial
        tasks.append({
            "id": t.run, "job": t.job, "profile": t.profile, "overrides": spec.overrides(trial), "seed": t.seed,
            "episodes": spec.episodes, "steps": spec.steps, "run_dir": str(state.path(t)),
            "train_dir": str(state.dir / trial.train_run) if t.job == "evaluate" else None,
            "after": trial.train_run if t.job == "evaluate" and trial.train_run in runs else None,
            "store": str(store.root.resolve()), "attempts_file": str(state.attempts_file(t)),
        })  # fmt: skip
    return tasks


def _label(profiles: Sequence[str]) -> str:
    return "-".join(Path(p).stem for p in profiles)
