"""Run folders of every kind (baseline, evaluate, train): their files written, read, found, validated.

    meta      run.json (schema version, validation) and profile.yaml, common to every kind
    episodes  baseline/evaluate folders: episodes.csv/json, trajectories.nc, resumable partials
    train     training folders: metrics.csv, checkpoint paths, run.json
    find      runs in a store, and a run named on the command line
    csvtext   CSV with exact floats (run folders and the report)
    lock      one writer per folder (`.lock`), and output folders checked before any work
    machine   run.json's `machine` block: what decides a run's floating-point numbers
    owner     which command a folder belongs to (`.owner.json`): no job writes into another's folder
"""

from rlhab.runs.csvtext import csv_text
from rlhab.runs.episodes import (
    EPISODE_KINDS, PARTIAL_DIR, Run, load_run, partial_dir, trajectories_dataset, trajectories_from_dataset, write_run,
)
from rlhab.runs.find import find_runs, find_train_runs, load_any, resolve_run_dir
from rlhab.runs.lock import LOCK_FILE, check_out_dir, folder_lock
from rlhab.runs.machine import describe_signature, machine_info, resumed_machines, run_signatures
from rlhab.runs.owner import OWNER_FILE, check_claim, claim_folder, owned_folder, profile_digest
from rlhab.runs.meta import KINDS, SCHEMA, RunMeta, read_meta, read_profile, run_header, write_meta
from rlhab.runs.train import (
    CHECKPOINTS, METRICS_COLUMNS, TRAIN_KIND, MetricsLog, TrainRun, checkpoint_path, create_train_folder,
    existing_checkpoint, load_train_run, open_train_folder, peak_rss_mb, read_train_metrics, tb_dir, write_train_meta,
)

__all__ = [
    "CHECKPOINTS", "EPISODE_KINDS", "KINDS", "LOCK_FILE", "METRICS_COLUMNS", "OWNER_FILE", "PARTIAL_DIR", "SCHEMA", "TRAIN_KIND",
    "MetricsLog", "Run", "RunMeta", "TrainRun", "check_claim", "check_out_dir", "checkpoint_path", "claim_folder", "create_train_folder", "csv_text",
    "existing_checkpoint", "find_runs", "folder_lock", "find_train_runs", "load_any", "load_run", "load_train_run",
    "open_train_folder", "owned_folder", "partial_dir", "profile_digest", "peak_rss_mb", "read_meta", "read_profile", "read_train_metrics", "resolve_run_dir",
    "run_header", "tb_dir", "describe_signature", "machine_info", "resumed_machines", "run_signatures", "trajectories_dataset", "trajectories_from_dataset", "write_meta", "write_run",
    "write_train_meta",
]  # fmt: skip
