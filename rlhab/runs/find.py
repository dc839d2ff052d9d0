"""Finding run folders in a store, and naming one from the command line (a path or a run name)."""

from __future__ import annotations

from pathlib import Path

from rlhab.errors import RlhabError, StoreError
from rlhab.runs.episodes import Run, load_run
from rlhab.runs.meta import read_meta
from rlhab.runs.train import TRAIN_KIND, TrainRun, load_train_run
from rlhab.store import Store, validate_name


def _by_created(runs: list) -> list:
    return sorted(runs, key=lambda r: (str(r.meta.get("created", "")), r.dir.name))


def find_runs(store: Store, kind: str | None = None) -> list[Run]:
    """Finished episode runs under the store's runs/ (of one kind, or all), oldest first, newest last."""
    if kind is not None:
        validate_name(kind, "run kind")
    runs = []
    for path in store.list_runs(kind):
        try:
            runs.append(load_run(path))
        except RlhabError:
            continue  # unfinished, damaged or training folders are not episode runs
    return _by_created(runs)


def find_train_runs(store: Store) -> list[TrainRun]:
    """Training runs under the store's runs/train/, oldest first (unreadable folders skipped)."""
    runs = []
    for path in store.list_runs(TRAIN_KIND):
        try:
            runs.append(load_train_run(path))
        except StoreError:
            continue
    return _by_created(runs)


def load_any(run_dir: Path) -> Run | TrainRun:
    """A finished run folder of any kind: a `TrainRun` for training, else a `Run` with its episodes."""
    run_dir = Path(run_dir)
    if read_meta(run_dir)["kind"] == TRAIN_KIND:
        return load_train_run(run_dir)
    return load_run(run_dir)


def resolve_run_dir(store: Store, spec: str) -> Path:
    """A run folder from a path, or from a run name (``<name>`` or ``<kind>/<name>``) under the store."""
    path = Path(spec).expanduser()
    if path.is_dir():
        return path
    parts = spec.strip("/").split("/")
    if len(parts) in (1, 2):
        try:
            names = [validate_name(p, "run name") for p in parts]
        except StoreError:
            names = []
        if len(names) == 2:
            cand = store.runs_dir / names[0] / names[1]
            if cand.is_dir():
                return cand
        elif len(names) == 1:
            hits = [d / names[0] for d in sorted(store.runs_dir.glob("*")) if (d / names[0]).is_dir()]
            if len(hits) == 1:
                return hits[0]
            if len(hits) > 1:
                raise StoreError(f"{spec}: several runs of that name ({', '.join(str(h) for h in hits)}); give <kind>/{spec}")
    raise StoreError(f"{spec}: no such run folder (give a path, or a run name under {store.runs_dir})")
