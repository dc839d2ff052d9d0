"""Training run folders: run.json, metrics.csv, checkpoint paths, written and read.

    <run>/profile.yaml              the resolved profile
    <run>/run.json                  the header of `runs.meta` plus config, sizes, counters, status
    <run>/metrics.csv               one row per log interval (METRICS_COLUMNS; empty = not logged)
    <run>/tb/                       the same curves as TensorBoard event files
    <run>/checkpoints/last.pt       everything needed to continue exactly, replay included
    <run>/checkpoints/best.pt       the networks at the best held-out evaluation (no replay)

The checkpoints' contents and the TensorBoard events belong to the learner (`rlhab.marl`); this
module owns where they live and every other file. Every file is replaced atomically.
"""

from __future__ import annotations

import csv
import io
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import resource
except ImportError:  # not on POSIX: no peak memory figure
    resource = None

from rlhab.errors import StoreError
from rlhab.profile import Profile
from rlhab.runs.meta import META_FILE, PROFILE_FILE, RunMeta, read_meta, read_profile, write_meta
from rlhab.store import atomic_write_text, make_dir

TRAIN_KIND = "train"
METRICS_FILE = "metrics.csv"
TB_DIR = "tb"
CHECKPOINTS = ("best", "last")
METRICS_COLUMNS = [
    "env_steps", "episodes", "wall_s",
    "charts/episode_reward", "charts/group_twr", "charts/separation_ratio", "charts/epsilon",
    "losses/td_loss", "losses/q_mean",
    "eval/episode_reward", "eval/group_twr", "eval/separation_ratio",
    "diag/hyper_live_frac", "losses/demo_margin",
]  # fmt: skip


def peak_rss_mb() -> float | None:
    """This process's peak resident memory so far in MiB (run.json's `peak_rss_mb`), None where the
    OS does not say. A sweep worker that ran earlier trials reports the peak over all of them."""
    if resource is None:
        return None
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return round(kib / (2**20 if sys.platform == "darwin" else 2**10), 1)


@dataclass(frozen=True)
class TrainRun(RunMeta):
    """A training run folder: run.json, metrics.csv and checkpoints (no episodes, so not a `Run`)."""

    dir: Path
    meta: dict

    def metrics(self) -> dict[str, np.ndarray]:
        return read_train_metrics(self.dir / METRICS_FILE)


def load_train_run(run_dir: Path) -> TrainRun:
    """A training run folder's validated run.json, or StoreError naming the file."""
    run_dir = Path(run_dir)
    meta = read_meta(run_dir)
    if meta["kind"] != TRAIN_KIND:
        raise StoreError(f"{run_dir / META_FILE}: says kind {meta['kind']!r}, not a training run")
    return TrainRun(run_dir, meta)


def checkpoint_path(run_dir: Path, name: str) -> Path:
    """Where a training run keeps its `best` or `last` checkpoint."""
    if name not in CHECKPOINTS:
        raise StoreError(f"checkpoint {name}: not allowed (allowed: {', '.join(CHECKPOINTS)})", param="checkpoint")
    return Path(run_dir) / "checkpoints" / f"{name}.pt"


def existing_checkpoint(run_dir: Path, name: str) -> Path:
    """The path of a checkpoint that exists, or StoreError listing those the folder has."""
    path = checkpoint_path(run_dir, name)
    if not path.is_file():
        have = sorted(p.stem for p in path.parent.glob("*.pt"))
        raise StoreError(f"{run_dir}: no {name} checkpoint (has: {', '.join(have) or 'none'})")
    return path


def tb_dir(run_dir: Path) -> Path:
    return Path(run_dir) / TB_DIR


def create_train_folder(run_dir: Path, profile: Profile) -> None:
    """Set up a new training run folder (profile.yaml); refuses one that holds any of a run's files
    (run.json, metrics.csv, checkpoints, events), so a new run never overwrites an old one's."""
    run_dir = Path(run_dir)
    held = [name for name in (META_FILE, METRICS_FILE, "checkpoints", TB_DIR) if (run_dir / name).exists()]
    if held:
        raise StoreError(f"{run_dir}: already holds a run ({', '.join(held)})")
    make_dir(run_dir)
    atomic_write_text(run_dir / PROFILE_FILE, profile.to_yaml())


def open_train_folder(run_dir: Path) -> tuple[TrainRun, Profile]:
    """A training run folder to resume: its run and profile, or StoreError naming what is wrong."""
    run_dir = Path(run_dir)
    if not (run_dir / PROFILE_FILE).is_file() or not (run_dir / META_FILE).is_file():
        raise StoreError(f"{run_dir}: not a training run folder (needs profile.yaml and run.json)")
    run = load_train_run(run_dir)
    if not isinstance(run.meta.get("config"), dict):
        raise StoreError(f"{run_dir / META_FILE}: corrupt or not written by rlhab (a training run's has a config)")
    return run, read_profile(run_dir)


def write_train_meta(run_dir: Path, meta: dict) -> None:
    """Replace a training run's run.json (kind 'train', validated)."""
    if meta.get("kind") != TRAIN_KIND:
        raise StoreError(f"{run_dir}: a training run's run.json must say kind 'train'")
    write_meta(run_dir, meta)


class MetricsLog:
    """metrics.csv of a training run: one row per env_steps, rewritten atomically at every change."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        """A new log, or (resume_step given) the rows of an earlier session up to that step."""
        self.path = Path(run_dir) / METRICS_FILE
        self.rows: list[dict] = []
        if resume_step is not None and self.path.is_file():
            self.rows = [r for r in _read_rows(self.path) if r.get("env_steps") and _step(r["env_steps"], self.path) <= resume_step]
        self._write()

    def add(self, env_steps: int, values: dict) -> None:
        """A row for env_steps (values of None are not logged); a second call for it fills in the same row."""
        row = {"env_steps": env_steps}
        row.update({k: v for k, v in values.items() if v is not None})
        if self.rows and int(self.rows[-1]["env_steps"]) == env_steps:
            self.rows[-1].update(row)  # eval lands on the same row
        else:
            self.rows.append(row)
        self._write()

    def _write(self) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=METRICS_COLUMNS, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({k: ("" if r.get(k) is None else r[k]) for k in METRICS_COLUMNS})
        atomic_write_text(self.path, buf.getvalue())


def _read_rows(path: Path) -> list[dict]:
    """metrics.csv's rows as text, or StoreError naming the file."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            if reader.fieldnames is not None and "env_steps" not in reader.fieldnames:
                raise StoreError(f"{path}: corrupt or not written by rlhab (no rows with an env_steps column)")
            return rows
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as err:
        why = "not CSV: " + " ".join(str(err).split())[:60] if isinstance(err, csv.Error) else type(err).__name__
        raise StoreError(f"{path}: corrupt or not written by rlhab ({why})") from None


def _step(text: str, path: Path) -> int:
    """A row's env_steps, or StoreError naming the file (a resumed run must not drop rows it cannot read)."""
    try:
        return int(text)
    except ValueError:
        raise StoreError(f"{path}: corrupt or not written by rlhab (env_steps {text[:40]!r} is not a whole number)") from None


def read_train_metrics(path: Path) -> dict[str, np.ndarray]:
    """metrics.csv of a training run as float columns (empty or unreadable cells -> NaN), or StoreError."""
    rows = _read_rows(path)
    if not rows or "env_steps" not in rows[0]:
        raise StoreError(f"{path}: no rows with an env_steps column")

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "") else float("nan")
        except ValueError:
            return float("nan")

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}
