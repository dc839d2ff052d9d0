"""`run_sweep`: the library call behind `rlhab sweep`.

It checks the arguments (the Ray address too, by connecting), claims (or refuses) the sweep's
folder, skips trials whose run folders are finished, runs the rest in-process or on Ray, and logs
each trial's start and end. A finished sweep returns at once, starting nothing (not even Ray).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from rlhab.errors import RlhabError
from rlhab.profile import DEFAULT_EPISODES, check_int
from rlhab.runs import check_out_dir, owned_folder
from rlhab.store import Store
from rlhab.sweep.address import resolve_address
from rlhab.sweep.execute import Outcome, execute_inline, execute_ray, ray_available
from rlhab.sweep.jobs import Task
from rlhab.sweep.spec import JOBS, NEEDS, SweepSpec, make_spec
from rlhab.sweep.state import AttemptWatch, SweepState, TrialState, count_attempts, open_sweep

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
    episodes: int = DEFAULT_EPISODES,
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
    addr = resolve_address(address)  # its form, then a short connection: before the folder is touched
    if addr.mode != "none" and not ray_available():
        raise RlhabError(f"address: {RAY_HINT}", param="address")
    store = store or Store.default()
    sweep_dir = out if out is not None else store.new_run_dir("sweep", _label(spec.profiles))
    arguments = json.loads(json.dumps(spec.arguments()))
    with owned_folder(sweep_dir, "sweep", arguments, "out"):  # one driver per sweep folder; each trial locks its own run folder
        return _run(open_sweep(sweep_dir, spec), spec, store, addr.mode == "none", addr.ray_address, workers, int(retries),
                    progress, opened)  # fmt: skip


def _run(state: SweepState, spec: SweepSpec, store: Store, inline: bool, address: str | None, workers: int, retries: int,
         progress: Callable[[SweepEvent], None] | None, opened: Callable[[SweepState, int], None] | None) -> SweepResult:  # fmt: skip
    """The trials still to run, in-process or on Ray, each start and end appended to the sweep's log."""
    t0 = time.perf_counter()
    todo = [t for t in state.trials if t.status != "done"]  # open_sweep checked every run folder
    if opened is not None:
        opened(state, len(todo))
    if not todo:
        return SweepResult(state, 0, 0.0)
    for t in todo:
        if t.status != "pending":
            state.update(t, status="pending", error=None)
    tasks = _tasks(state, todo, spec, store)
    by_id = {t.run: t for t in state.trials}
    by_file = {state.attempts_file(t).name: t for t in todo}
    watch = AttemptWatch(state)

    def emit(event: str, trial: TrialState) -> None:
        if progress is not None:
            progress(SweepEvent(event, trial, state))

    def started(task: Task) -> None:
        trial = by_id[task.id]
        state.update(trial, status="running", attempts=count_attempts(state.attempts_file(trial)) + 1)
        emit("start", trial)

    def poll() -> None:
        for name, n in watch.changed().items():
            t = by_file.get(name)
            if t is None or n == t.attempts:
                continue
            was = t.status
            state.update(t, attempts=n, status="running" if was == "pending" else was)
            if was == "pending":
                emit("start", t)

    def ended(task: Task, outcome: Outcome) -> None:
        poll()
        trial = by_id[task.id]
        after = by_id.get(task.after or "")
        error = outcome["error"] if outcome["status"] == "failed" else None
        if outcome["status"] == "failed" and after is not None and after.status == "failed":
            error = "its train trial failed"
        state.update(trial, status=outcome["status"], wall_s=round(float(outcome["wall_s"]), 3), error=error,
                     attempts=count_attempts(state.attempts_file(trial)))  # fmt: skip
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
        flies = NEEDS.get(t.job) is not None  # an evaluate: it flies its train trial's run
        tasks.append(Task(
            id=t.run, job=t.job, profile=t.profile, overrides=spec.overrides(trial), seed=t.seed, episodes=spec.episodes, steps=spec.steps,
            run_dir=str(state.path(t)), store=str(store.root.resolve()), attempts_file=str(state.attempts_file(t)),
            train_dir=str(state.dir / trial.train_run) if flies else None,
            after=trial.train_run if flies and trial.train_run in runs else None,
            **spec.job_arguments(trial),
        ))  # fmt: skip
    return tasks


def _label(profiles: Sequence[str]) -> str:
    return "-".join(Path(p).stem for p in profiles)
