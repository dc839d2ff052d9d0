"""run.json and profile.yaml: what every run folder (baseline, evaluate, train) says about itself.

    <run>/run.json      schema, kind, controller, profile, agents, seed, episodes, rlhab_version,
                        winds, created, machine (`rlhab.runs.machine`), then the kind's own fields
    <run>/profile.yaml  the resolved profile the run was made with

`schema` is the layout's version (SCHEMA). Folders written before it existed (rlhab 0.1.0) lack
the key and have the same layout, so they read as schema 1; a newer schema is refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import yaml

from rlhab.version import __version__
from rlhab.errors import StoreError
from rlhab.profile import Profile, profile_from_dict
from rlhab.runs.machine import machine_info
from rlhab.store import atomic_write_json, utc_now

SCHEMA = 1
KINDS = ("baseline", "evaluate", "train")
META_FILE = "run.json"
PROFILE_FILE = "profile.yaml"


def run_header(kind: str, controller: str, profile_name: str, agents: int, seed: int, episodes: int, winds: dict, created: str | None = None) -> dict:
    """The fields every run.json starts with (a caller adds its kind's own after them)."""
    return {
        "schema": SCHEMA,
        "kind": kind,
        "controller": controller,
        "profile": profile_name,
        "agents": int(agents),
        "seed": int(seed),
        "episodes": int(episodes),
        "rlhab_version": __version__,
        "winds": dict(winds),
        "created": created or utc_now(),
        "machine": machine_info(),
    }


def _check(meta, path: Path) -> dict:
    """`meta` if it is a run.json rlhab can read, else StoreError naming the file."""
    if not isinstance(meta, dict):
        raise StoreError(f"{path}: corrupt or not written by rlhab (not a JSON object)")
    schema = meta.get("schema", 1)
    if not isinstance(schema, int) or isinstance(schema, bool) or schema < 1:
        raise StoreError(f"{path}: corrupt or not written by rlhab (schema {schema!r})")
    if schema > SCHEMA:
        raise StoreError(f"{path}: schema {schema} is newer than this rlhab {__version__} reads ({SCHEMA}); upgrade rlhab")
    if meta.get("kind") not in KINDS:
        raise StoreError(f"{path}: corrupt or not written by rlhab (kind {str(meta.get('kind'))[:40]!r}; known: {', '.join(KINDS)})")
    for key, kind in _HEADER_TYPES.items():
        value = meta.get(key)
        if key in meta and (not isinstance(value, kind) or isinstance(value, bool)):
            raise StoreError(f"{path}: corrupt or not written by rlhab ({key} {str(value)[:40]!r} is not {_TYPE_NAMES[kind]})")
    return meta


_TYPE_NAMES = {str: "text", int: "a whole number", dict: "a mapping"}
_HEADER_TYPES = {"controller": str, "profile": str, "agents": int, "seed": int, "episodes": int, "winds": dict, "created": str,
                 "machine": dict}  # fmt: skip


def read_text_file(path: Path, parse: Callable[[str], Any], missing: str) -> Any:
    """`parse` of a run file's text; StoreError `missing` if absent, naming the file if unreadable."""
    try:
        return parse(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StoreError(missing) from None
    except (OSError, UnicodeDecodeError, ValueError, yaml.YAMLError) as err:  # JSONDecodeError is a ValueError
        raise StoreError(f"{path}: corrupt or not written by rlhab ({type(err).__name__})") from None


def write_meta(run_dir: Path, meta: dict) -> None:
    """Replace run.json atomically (validated first, so rlhab never writes what it cannot read)."""
    path = Path(run_dir) / META_FILE
    atomic_write_json(path, _check(meta, path))


def read_meta(run_dir: Path) -> dict:
    """A run folder's run.json, validated, or StoreError naming the file."""
    path = Path(run_dir) / META_FILE
    meta = read_text_file(path, json.loads, f"{run_dir}: no run.json (not a run folder, or the run did not finish)")
    return _check(meta, path)


def read_profile(run_dir: Path) -> Profile:
    """The resolved profile a run folder was made with, under its original name."""
    path = Path(run_dir) / PROFILE_FILE
    data = read_text_file(path, yaml.safe_load, f"{run_dir}: no profile.yaml (not a run folder)")
    return profile_from_dict(data, str(path))


class RunMeta:
    """Accessors for what run.json says (mixed into `Run` and `TrainRun`)."""

    meta: dict

    @property
    def kind(self) -> str:
        return self.meta.get("kind", "")

    @property
    def controller(self) -> str:
        return self.meta.get("controller", "")
