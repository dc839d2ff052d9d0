"""A sweep's folder: its spec (sweep.json), its trials' states (an append-only log), read by the
driver and a report.

    DIR/sweep.json              format, arguments, rlhab_version, trials (their count); written
                                once, atomically, when the sweep is created, never rewritten
    DIR/events.jsonl            one JSON line per trial event {run, status, attempts, error,
                                wall_s}, appended by the driver only; the last line of a trial is
                                its state. Compacted (atomically) each time the driver opens the
                                sweep, so a line torn by a kill is dropped
    DIR/.attempts/<job>-<label> one line (the worker's pid) per start of a trial, written by the
                                worker; the driver counts them as the trial's attempts
    DIR/<job>/<label>/          each trial's ordinary run folder

The trials are always rebuilt from the arguments, never read from a file: a sweep.json that
disagrees with the command (or with itself) is refused, and no file can name a folder outside
the sweep's. A trial is done only when its run folder is a finished run of that trial, whatever
the log says, so a removed or replaced run folder is run again. Appending an event costs the same
for 10 trials as for 10,000.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rlhab.errors import RlhabError, StoreError, shown
from rlhab.runs import LOCK_FILE, OWNER_FILE, read_meta
from rlhab.store import atomic_write_json, atomic_write_text, fs_problem, make_dir
from rlhab.sweep.spec import SweepSpec, Trial, check_runs, spec_from_arguments
from rlhab.version import __version__

SWEEP_FILE = "sweep.json"
EVENTS_FILE = "events.jsonl"
ATTEMPTS_DIR = ".attempts"
FORMAT = 2  # sweep.json without a trial list (format 1, rlhab <= 0.4, listed and rewrote every trial)
STATUSES = ("pending", "running", "done", "failed")
_KEYS = {"format", "arguments", "rlhab_version", "trials"}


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

    def event(self) -> dict[str, Any]:
        return {"run": self.run, "status": self.status, "attempts": self.attempts, "error": self.error, "wall_s": self.wall_s}


@dataclass
class SweepState:
    """A sweep's folder, arguments and trials; `path(trial)` is a trial's absolute run folder.

    Change a trial's state through `update`, which appends it to the log and keeps the counts."""

    dir: Path
    arguments: dict[str, Any]
    rlhab_version: str
    trials: list[TrialState] = field(default_factory=list)
    _counts: Counter = field(default_factory=Counter, repr=False)

    def __post_init__(self) -> None:
        self._counts = Counter(t.status for t in self.trials)

    def path(self, trial: TrialState) -> Path:
        return self.dir / trial.run

    def done(self) -> list[TrialState]:
        return [t for t in self.trials if t.status == "done"]

    def count(self, status: str) -> int:
        return self._counts[status]

    def attempts_file(self, trial: TrialState) -> Path:
        return self.dir / ATTEMPTS_DIR / trial.run.replace("/", "-")

    def update(self, trial: TrialState, **changes: Any) -> None:
        """Change a trial's fields and append its new state to the log (one line, whatever the sweep's size)."""
        self._counts[trial.status] -= 1
        for k, v in changes.items():
            setattr(trial, k, v)
        self._counts[trial.status] += 1
        line = json.dumps(trial.event(), sort_keys=True) + "\n"
        path = self.dir / EVENTS_FILE
        try:
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(line)
        except OSError as err:
            raise StoreError(f"{path}: cannot be written ({fs_problem(err)})") from None

    def compact(self) -> None:
        """Rewrite the log as one line per trial that has a state (atomically)."""
        lines = [json.dumps(t.event(), sort_keys=True) for t in self.trials if t.status != "pending" or t.attempts]
        atomic_write_text(self.dir / EVENTS_FILE, "".join(f"{ln}\n" for ln in lines))


def finished(job: str, run_dir: Path, seed: int, episodes: int) -> bool:
    """Whether a trial's run folder holds its finished run: run.json (written last) of that job and
    seed (and episodes, or a training that says it finished)."""
    try:
        meta = read_meta(run_dir)
    except RlhabError:
        return False
    if meta.get("kind") != job or meta.get("seed") != seed:
        return False
    return FINISHED[job](meta, episodes)


# what says a job's run is whole: an episode run holds the sweep's episodes, a training says it finished
FINISHED = {"baseline": lambda meta, episodes: meta.get("episodes") == episodes,
            "train": lambda meta, episodes: meta.get("status") == "finished",
            "evaluate": lambda meta, episodes: meta.get("episodes") == episodes}  # fmt: skip


def _read_spec_file(sweep_dir: Path) -> dict[str, Any]:
    path = sweep_dir / SWEEP_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StoreError(f"sweep {sweep_dir}: no {SWEEP_FILE} (not a sweep folder)", param="sweep") from None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} is corrupt ({type(err).__name__})", param="sweep") from None
    if isinstance(data, dict) and data.get("format") is None and "trials" in data:
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} was written by an older rlhab (it lists its trials); "
                         "rerun the sweep into a new folder", param="sweep")  # fmt: skip
    if not isinstance(data, dict) or set(data) != _KEYS or data["format"] != FORMAT or not isinstance(data["arguments"], dict):
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} is corrupt or not written by this rlhab "
                         f"(expected format {FORMAT} with the keys {', '.join(sorted(_KEYS))})", param="sweep")  # fmt: skip
    return data


def _state(sweep_dir: Path, spec: SweepSpec, data: dict[str, Any]) -> SweepState:
    trials = [TrialState(t.job, t.profile, t.seed, dict(t.overrides), t.run) for t in spec.trials()]
    if data["trials"] != len(trials):
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE} says {shown(data['trials'], 20)} trials but its arguments make "
                         f"{len(trials)}; the file was edited, use another folder", param="sweep")  # fmt: skip
    by_run = {t.run: t for t in trials}
    for n, event in _events(sweep_dir / EVENTS_FILE):
        t = by_run.get(event.get("run")) if isinstance(event, dict) else None
        status, attempts = (event.get("status"), event.get("attempts")) if t is not None else (None, None)
        if t is None or status not in STATUSES or not isinstance(attempts, int) or isinstance(attempts, bool):
            raise StoreError(f"sweep {sweep_dir}: {EVENTS_FILE} line {n} names no trial of this sweep or no state; "
                             "the file was edited, use another folder", param="sweep")  # fmt: skip
        t.status, t.attempts = status, attempts
        t.error = str(event["error"])[:500] if event.get("error") is not None else None
        t.wall_s = float(event["wall_s"]) if isinstance(event.get("wall_s"), (int, float)) else None
    for t in trials:  # the run folder decides: a removed one reruns, one finished after the driver stopped is done
        ok = finished(t.job, sweep_dir / t.run, t.seed, spec.episodes)
        if ok != (t.status == "done"):
            t.status, t.error = ("done", None) if ok else ("pending", None)
    return SweepState(sweep_dir, data["arguments"], data["rlhab_version"], trials)


def _events(path: Path):
    """(line number, parsed event) of the log; a line that is not JSON (torn by a kill) is skipped."""
    try:
        fh = open(path, encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return
    with fh:
        for n, line in enumerate(fh, 1):
            try:
                yield n, json.loads(line)
            except ValueError:
                continue


def load_sweep(sweep_dir: Path) -> SweepState:
    """Read a sweep folder (e.g. for a report: `state.done()` and `state.path(t)`), or raise StoreError.

    The trials come from sweep.json's arguments; done means the trial's run folder is finished."""
    sweep_dir = Path(sweep_dir).expanduser().resolve()
    data = _read_spec_file(sweep_dir)
    try:
        spec = spec_from_arguments(data["arguments"])
        check_runs(spec)
    except RlhabError as err:
        raise StoreError(f"sweep {sweep_dir}: {SWEEP_FILE}'s arguments are not a sweep's ({err})", param="sweep") from None
    return _state(sweep_dir, spec, data)


def open_sweep(sweep_dir: Path, spec: SweepSpec) -> SweepState:
    """The sweep in `sweep_dir`: a new one (sweep.json written, every trial pending), or the same
    command's earlier one; a folder holding another sweep or other files is refused."""
    sweep_dir = Path(sweep_dir).expanduser().resolve()
    arguments = json.loads(json.dumps(spec.arguments()))  # as it reads back from JSON
    if (sweep_dir / SWEEP_FILE).is_file():
        data = _read_spec_file(sweep_dir)
        differ = [k for k in sorted(set(arguments) | set(data["arguments"])) if arguments.get(k) != data["arguments"].get(k)]
        if data["rlhab_version"] != __version__:
            differ.append(f"rlhab version ({shown(data['rlhab_version'], 40)}, here {__version__})")
        if differ:
            raise RlhabError(f"out {sweep_dir}: holds a different sweep (differs in {', '.join(differ)}); use another folder", param="out")
        state = _state(sweep_dir, spec, data)
        state.compact()
        return state
    if sweep_dir.is_dir() and any(p.name not in (LOCK_FILE, OWNER_FILE) for p in sweep_dir.iterdir()):
        raise RlhabError(f"out {sweep_dir}: not empty and holds no {SWEEP_FILE}; use a new or empty folder", param="out")
    make_dir(sweep_dir, "out")
    data = {"format": FORMAT, "arguments": arguments, "rlhab_version": __version__, "trials": len(spec.trials())}
    state = _state(sweep_dir, spec, data)
    atomic_write_json(sweep_dir / SWEEP_FILE, data)  # last: a folder with sweep.json is a whole sweep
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


class AttemptWatch:
    """Which trials' attempts files grew since the last look: one listing of the folder per look,
    and a read only of the files that changed (so a poll of 10,000 waiting trials stays cheap)."""

    def __init__(self, state: SweepState):
        self.dir = state.dir / ATTEMPTS_DIR
        self.sizes: dict[str, int] = {}

    def changed(self) -> dict[str, int]:
        """{attempts-file name: attempts} for the files that changed."""
        out = {}
        try:
            entries = list(os.scandir(self.dir))
        except FileNotFoundError:
            return out
        for e in entries:
            try:
                size = e.stat().st_size
            except OSError:
                continue
            if self.sizes.get(e.name) != size:
                self.sizes[e.name] = size
                out[e.name] = count_attempts(Path(e.path))
        return out
