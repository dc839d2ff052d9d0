"""Which command a folder belongs to: the one check every job that writes a run, report or sweep
folder makes before it writes anything.

    <folder>/.owner.json    {"kind", "command"}: the job and the arguments that decide its results,
                            written when the folder is first claimed

A job claims its folder with its lock held (`owned_folder`). The claim holds when the folder is
new, or when the same kind of job with the same `command` claimed it before: that is the
interrupted (or finished) run of this very command, which resumes or is redone identically. A
folder that another command claimed, or that holds a run's files without a claim (written
before claims existed, or by hand), is refused with one line before any work, so `--out` never
replaces another run's files.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path
from typing import Any, Iterator

from rlhab.errors import StoreError
from rlhab.runs.lock import folder_lock
from rlhab.store import atomic_write_json

OWNER_FILE = ".owner.json"
# the file each kind writes last: a folder holding it holds a finished run, report or sweep
FINAL_FILE = {"baseline": "run.json", "evaluate": "run.json", "train": "run.json", "report": "report.json", "sweep": "sweep.json"}
# files and folders only rlhab's jobs write: a folder holding any of them is some job's
RUN_FILES = ("run.json", "sweep.json", "report.json", "report.html", "episodes.csv", "episodes.json", "trajectories.nc",
             "metrics.csv", "checkpoints", "tb", ".partial")  # fmt: skip
_NOUN = {"report": "report"}


def profile_digest(profile) -> str:
    """The sha256 of a resolved profile's YAML: a command's profile, as far as its results go."""
    return hashlib.sha256(profile.to_yaml().encode("utf-8")).hexdigest()


def _what(kind: str, finished: bool) -> str:
    if kind == "sweep":  # a sweep's sweep.json is written first: it says nothing of its trials
        return "a sweep"
    noun = _NOUN.get(kind, f"{kind} run")
    return f"{'a finished' if finished else 'an unfinished'} {noun}"


def _read_owner(path: Path) -> dict | None:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError):
        rec = None
    if not isinstance(rec, dict) or rec.get("kind") not in FINAL_FILE or not isinstance(rec.get("command"), dict):
        raise StoreError(f"{path}: corrupt or not written by rlhab; the folder is left as it is (choose another folder)")
    return rec


def _legacy_kind(folder: Path) -> str | None:
    """The kind an unclaimed folder's run.json names, where it names one."""
    try:
        kind = json.loads((folder / "run.json").read_text(encoding="utf-8")).get("kind")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        return None
    return kind if isinstance(kind, str) and kind in FINAL_FILE else None


def claim_folder(folder: Path, kind: str, command: dict[str, Any] | None, param: str, write: bool = True) -> None:
    """Make `folder` this command's, or StoreError (`param` names the flag) if another's.

    `command` holds the arguments that decide the results, as JSON (seed, episodes, the profile's
    digest, ...); None claims a folder of this kind for whichever command made it (`train
    --resume`, which takes its arguments from the folder). write=False only checks (a job that
    checks before its work and claims when it writes)."""
    folder = Path(folder)
    if kind not in FINAL_FILE:
        raise ValueError(f"unknown folder kind {kind!r}")
    rec = _read_owner(folder / OWNER_FILE)
    if rec is not None:
        finished = (folder / FINAL_FILE[rec["kind"]]).exists()
        if rec["kind"] == kind and (command is None or rec["command"] == _as_json(command)):
            return
        differ = "" if rec["kind"] != kind else " (it differs in " + ", ".join(_differ(rec["command"], _as_json(command))) + ")"
        raise StoreError(f"{param} {folder}: holds {_what(rec['kind'], finished)} of another command{differ}; "
                         "choose another folder (nothing was written)", param=param)  # fmt: skip
    held = [name for name in RUN_FILES if (folder / name).exists() or (folder / name).is_symlink()]
    legacy = _legacy_kind(folder)
    if command is None and legacy in (kind, None):
        return  # resumed from its own files (from before claims existed), which the job checks itself
    if held and not (held == [".partial"] and command is not None):  # a lone .partial: an interrupted run, checked by its key
        what = _what(legacy, True) if legacy else "another run's files"
        raise StoreError(f"{param} {folder}: already holds {what} ({', '.join(held)}); choose another folder (nothing was written)",
                         param=param)  # fmt: skip
    if write:
        atomic_write_json(folder / OWNER_FILE, {"kind": kind, "command": _as_json(command)})


def check_claim(folder: Path | None, kind: str, command: dict[str, Any] | None, param: str) -> None:
    """`claim_folder` without writing, for an existing folder: a job's refusal before its work
    (reading winds, computing a report); it claims the folder when it starts writing."""
    if folder is not None and Path(folder).is_dir():
        claim_folder(folder, kind, command, param, write=False)


@contextlib.contextmanager
def owned_folder(folder: Path, kind: str, command: dict[str, Any] | None, param: str) -> Iterator[Path]:
    """`folder_lock` and `claim_folder` together: the folder, locked and this command's, for the block."""
    with folder_lock(folder, param) as lock:
        claim_folder(folder, kind, command, param)
        yield lock


def _as_json(command: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if command is None else json.loads(json.dumps(command, sort_keys=True, default=str))


def _differ(a: dict, b: dict | None) -> list[str]:
    b = b or {}
    return [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)] or ["nothing it records"]
