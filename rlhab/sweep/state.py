"""sweep.json: a sweep's identity and the state of its trials, read by the driver and a report.

    DIR/sweep.json              arguments, rlhab_version, trials [{job, profile, seed, overrides,
                                status, run, attempts, error, wall_s}]; written atomically, by the
                                driver only, whenever a trial starts or ends
    DIR/.attempts/<job>-<label> one line (the worker's pid) per start of a trial, written by the
                                worker; the driver counts them as the trial's attempts
    DIR/<job>/<label>/          each trial's ordinary run folder
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rlhab.version import __version__
from rlhab.errors import RlhabError, StoreError
from rlhab.runs import LOCK_FILE
from rlhab.store import atomic_write_json
from rlhab.sweep.spec import SweepSpec, Trial

SWEEP_FILE = "sweep.json"
ATTEMPTS_DIR = ".attempts"
STATUSES = ("pending", "running", "done", "failed")


@dataclass
class TrialState:
    job: str
    profile: str
    seed: int
    overrides: dict[str, Any]
    run: str  # relative to the sweep's folder
    status: str = "pending"
    attempts: int = 0
    error: str | None = None
    wall_s: float | None = None

    @property
    def trial(self) -> Trial:
        return Trial(self.job, self.profile, self.seed, dict(self.overrides))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: v for k, v in d.items() if v is not None or k not in ("error", "wall_s")}


@dataclass
class SweepState:
    """A sweep's folder, arguments and trials; `path(trial)` is a trial's absolute run folder."""

    dir: Path
    arguments: dict[str, Any]
    rlhab_version: str
    trials: list[TrialState] = field(default_factory=list)

    def path(self, trial: TrialState) -> Path:
        return self.dir / trial.run

    def done(self) -> list[TrialState]:
        return [t for t in self.trials if t.status == "done"]

    def count(self, status: str) -> int:
        return sum(t.status == status for t in self.trials)

    def attempts_file(self, trial: TrialState) -> Path:
        return self.dir / ATTEMPTS_DIR / trial.run.replace("/", "-")

    def save(self) -> None:
        atomic_write_json(self.dir / SWEEP_FILE, {"arguments": self.arguments, "rlhab_version": self.rlhab_version,
                                                  "trials": [t.to_dict() for t in self.trials]})  # fmt: skip


def load_sweep(sweep_dir: Path) -> SweepState:
    """Read DIR/sweep.json (e.g. for a report: `state.done()` and `state.path(t)`), or raise StoreError."""
    sweep_dir = Path(sweep_dir).expanduser().resolve()
    path = sweep_dir / SWEEP_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        trials = [TrialState(**t) for t in data["trials"]]
        state = SweepState(sweep_dir, data["arguments"], data["rlhab_version"], trials)
    except FileNotFoundError:
        raise StoreError(f"sweep {sweep_dir}: no {SWEEP_FILE} (not a sweep folder)") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} is corrupt ({type(err).__name__})") from None
    if any(t.status not in STATUSES for t in trials):
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} has a trial status outside {', '.join(STATUSES)}")
    return state


def open_sweep(sweep_dir: Path, spec: SweepSpec) -> SweepState:
    """The sweep in `sweep_dir`: a new one (sweep.json written, every trial pending), or the same
    command's earlier one; a folder holding another sweep or other files is refused."""
    sweep_dir = Path(sweep_dir).expanduser().resolve()
    if sweep_dir.exists() and not sweep_dir.is_dir():
        raise RlhabError(f"out {sweep_dir}: exists and is not a folder")
    arguments = json.loads(json.dumps(spec.arguments()))  # as it reads back from JSON
    if (sweep_dir / SWEEP_FILE).is_file():
        state = load_sweep(sweep_dir)
        differ = [k for k in sorted(set(arguments) | set(state.arguments)) if arguments.get(k) != state.arguments.get(k)]
        if state.rlhab_version != __version__:
            differ.append(f"rlhab version ({state.rlhab_version}, here {__version__})")
        if differ:
            raise RlhabError(f"out {sweep_dir}: holds a different sweep (differs in {', '.join(differ)}); use another folder")
        return state
    if sweep_dir.is_dir() and any(p.name != LOCK_FILE for p in sweep_dir.iterdir()):
        raise RlhabError(f"out {sweep_dir}: not empty and holds no {SWEEP_FILE}; use a new or empty folder")
    trials = [TrialState(t.job, t.profile, t.seed, dict(t.overrides), t.run) for t in spec.trials()]
    state = SweepState(sweep_dir, arguments, __version__, trials)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    state.save()
    return state


def mark_attempt(path: Path) -> None:
    """Append this process's pid to a trial's attempts file (called by the worker as a trial starts)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(f"{os.getpid()}\n")


def count_attempts(path: Path) -> int:
    try:
        return len(path.read_text(encoding="utf-8").split())
    except FileNotFoundError:
        return 0
