"""What a sweep is: its arguments, checked, and the trials they expand to.

A trial is one (profile, grid point, seed, job). Its run folder, relative to the sweep's folder,
is ``<job>/<profile>[-<key>=<value>...]-seed<S>`` with the grid keys that job reads, so the same
arguments always name the same folders and an evaluate trial finds its train trial's folder under
``train/``. A grid key is a profile key, or one of JOB_ARGUMENTS (``algorithm``: the train job's
argument, which its evaluate trial inherits from the run it flies).
"""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from rlhab.errors import RlhabError, shown
from rlhab.jobs import JOBS as JOB_FUNCTIONS
from rlhab.jobs import check_algorithm
from rlhab.profile import DEFAULT_EPISODES, MAX_EPISODES, STEPS_MAX, check_int, check_seed, load_profile, read_yaml

JOBS = tuple(JOB_FUNCTIONS)  # baseline, train, evaluate: the order a grid point's trials run in
NEEDS = {"evaluate": "train"}  # a job that flies what another job of the sweep made
# grid keys that are job arguments, not profile keys, each with its check (before any work)
JOB_ARGUMENTS = {"algorithm": check_algorithm}
MAX_SEEDS = 10_000
MAX_TRIALS = 10_000  # one sweep's trials (profiles x grid points x seeds x jobs), checked before any work
MAX_LABEL_BYTES = 200  # a trial's run-folder name (file systems allow 255)
_UNSAFE = re.compile(r"[^A-Za-z0-9._=-]+")
# profile keys a job never reads: the baseline trains nothing and flies no observation layout (it
# reads observation.levels); a training and its evaluation fly the policy, not the baseline's
# controller (they do read baseline.lloyd_iterations, the waypoint observation's); the baseline
# trains with no algorithm
JOB_IGNORES = {"baseline": ("qmix", "observation.kind", "algorithm"), "train": ("baseline.controller", "baseline.lookahead"),
               "evaluate": ("baseline.controller", "baseline.lookahead")}  # fmt: skip


def job_reads(job: str, key: str) -> bool:
    """Whether a dotted profile key can change what `job` does."""
    return not any(key == k or key.startswith(k + ".") for k in JOB_IGNORES.get(job, ()))


def parse_seeds(text: str | Sequence[int]) -> tuple[int, ...]:
    """'0-4' -> 0..4, '0,2,5' -> 0, 2, 5 (ranges and lists mix: '0-2,7'); or a list of ints."""
    if not isinstance(text, str):
        seeds = [check_seed(s, "seeds") for s in text]
    else:
        seeds = []
        for part in text.replace(" ", "").split(","):
            m = re.fullmatch(r"(\d{1,19})(?:-(\d{1,19}))?", part)
            if not m or (m[2] is not None and int(m[2]) < int(m[1])):
                raise RlhabError(f"seeds {shown(text)}: expected seeds like 0-4 or 0,2,5 (non-negative, ranges low-high)", param="seeds")
            lo, hi = check_seed(int(m[1]), "seeds"), check_seed(int(m[2] if m[2] is not None else m[1]), "seeds")
            if len(seeds) + hi - lo + 1 > MAX_SEEDS:
                raise RlhabError(f"seeds {shown(text)}: at most {MAX_SEEDS:,} seeds in one sweep", param="seeds")
            seeds += range(lo, hi + 1)
    if not seeds or len(seeds) > MAX_SEEDS:
        raise RlhabError(f"seeds {shown(text)}: give from 1 to {MAX_SEEDS:,} seeds", param="seeds")
    if len(set(seeds)) != len(seeds):
        raise RlhabError(f"seeds {shown(text)}: a seed is given twice", param="seeds")
    return tuple(seeds)


def parse_jobs(text: str | Sequence[str]) -> tuple[str, ...]:
    """'baseline,train,evaluate' (any subset; evaluate needs train), in the order of JOBS."""
    items = [j.strip() for j in (text.split(",") if isinstance(text, str) else text) if j.strip()]
    bad = [j for j in items if j not in JOBS]
    if not items or bad:
        raise RlhabError(f"jobs {','.join(items) or text!r}: allowed are {', '.join(JOBS)} (comma-separated)", param="jobs")
    for job, needed in NEEDS.items():
        if job in items and needed not in items:
            raise RlhabError(f"jobs: {job} flies the sweep's own trained policies, so it needs {needed} too", param="jobs")
    return tuple(j for j in JOBS if j in items)


def parse_grid_item(item: str) -> tuple[str, list[Any]]:
    """'key=v1,v2' -> ('key', [v1, v2]), the values read as YAML like --set ('a=[16],[32,32]' works)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    try:
        values = read_yaml(f"[{raw}]", f"grid {shown(key, quote=False)}", "grid") if sep and key else None
    except yaml.YAMLError:
        values = None
    if not isinstance(values, list) or not values:
        raise RlhabError(f"grid {shown(item, quote=False)}: expected key=value1,value2,... (e.g. grid agents=4,6,11)", param="grid")
    return key, values


@dataclass(frozen=True)
class Trial:
    """One job on one profile, grid point and seed."""

    job: str
    profile: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)  # the grid point's dotted keys

    @property
    def label(self) -> str:
        point = "".join(f"-{k}={_slug(v)}" for k, v in self.overrides.items())
        return f"{Path(self.profile).stem}{point}-seed{self.seed}"

    @property
    def run(self) -> str:
        """The run folder, relative to the sweep's folder."""
        return f"{self.job}/{self.label}"

    @property
    def train_run(self) -> str:
        """The train trial's folder that an evaluate trial flies."""
        return f"train/{self.label}"


def _slug(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))
    return _UNSAFE.sub("_", text).strip("_") or "_"


@dataclass(frozen=True)
class SweepSpec:
    """A sweep's arguments, validated; `arguments()` is its identity in sweep.json."""

    profiles: tuple[str, ...]
    seeds: tuple[int, ...]
    jobs: tuple[str, ...]
    sets: dict[str, Any]
    grid: dict[str, list[Any]]
    episodes: int
    steps: int | None

    def arguments(self) -> dict[str, Any]:
        return {"profiles": list(self.profiles), "seeds": list(self.seeds), "jobs": list(self.jobs), "sets": dict(self.sets),
                "grid": {k: list(v) for k, v in self.grid.items()}, "episodes": self.episodes, "steps": self.steps}  # fmt: skip

    def trials(self) -> list[Trial]:
        """Every trial: per profile, grid point and seed, its jobs in the order of JOBS. A job's
        trial holds only the grid keys it reads (`job_reads`), so a grid the job ignores does not
        repeat it: `--grid baseline.controller=greedy,lookahead` flies both references beside one
        training per seed."""
        points = [dict(zip(self.grid, values)) for values in itertools.product(*self.grid.values())]
        trials = (Trial(job, p, s, {k: v for k, v in point.items() if job_reads(job, k)})
                  for p in self.profiles for point in points for s in self.seeds for job in self.jobs)  # fmt: skip
        unique = {(t.job, t.profile, t.seed, json.dumps(t.overrides, sort_keys=True)): t for t in trials}
        return list(unique.values())  # each trial once, in order (check_runs catches two sharing a folder)

    def overrides(self, trial: Trial) -> dict[str, Any]:
        """What a trial's profile is loaded with: the sweep's sets, then its grid point's profile keys."""
        return {k: v for k, v in {**self.sets, **trial.overrides}.items() if k not in JOB_ARGUMENTS}

    @staticmethod
    def job_arguments(trial: Trial) -> dict[str, Any]:
        """The trial's grid values that are job arguments (JOB_ARGUMENTS), e.g. {"algorithm": "mappo"}."""
        return {k: v for k, v in trial.overrides.items() if k in JOB_ARGUMENTS}


def make_spec(
    profiles: str | Sequence[str],
    seeds: str | Sequence[int],
    jobs: str | Sequence[str] = JOBS,
    sets: Mapping[str, Any] | None = None,
    grid: Mapping[str, Sequence[Any]] | None = None,
    episodes: int = DEFAULT_EPISODES,
    steps: int | None = None,
) -> SweepSpec:
    """Check a sweep's arguments before any work: the trial count first (MAX_TRIALS), then each
    profile with the sets, and each grid value on each profile (a value only a combination of grid
    values makes bad is its trials' failure)."""
    profiles = (profiles,) if isinstance(profiles, str) else tuple(profiles)
    if not profiles or len(set(profiles)) != len(profiles):
        raise RlhabError(f"profiles {', '.join(profiles) or '(none)'}: give one or more, each once")
    check_int("episodes", episodes, 1, MAX_EPISODES)
    if steps is not None:
        check_int("steps", steps, 1, STEPS_MAX)
    sets, grid = dict(sets or {}), {k: list(v) for k, v in (grid or {}).items()}
    seeds, jobs = parse_seeds(seeds), parse_jobs(jobs)
    n_trials = len(profiles) * len(seeds) * len(jobs) * math.prod(len(v) for v in grid.values())
    if n_trials > MAX_TRIALS:
        sizes = " x ".join([f"{len(profiles)} profiles", *(f"{len(v)} {k} values" for k, v in grid.items()), f"{len(seeds)} seeds",
                            f"{len(jobs)} jobs"])  # fmt: skip
        raise RlhabError(f"grid: {sizes} make {n_trials:,} trials; at most {MAX_TRIALS:,} in one sweep (split it into several sweeps)",
                         param="grid")  # fmt: skip
    for key, values in grid.items():
        if not key or not values:
            raise RlhabError(f"grid {key}: give a dotted key and at least one value", param="grid")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise RlhabError(f"grid {key}: a value is given twice", param="grid")
        if key in sets:
            raise RlhabError(f"grid {key}: also given in sets; give it in one of them", param="grid")
    for p in profiles:
        base = load_profile(p, sets)  # a bad profile or set value fails every trial: refuse it now
        for key, values in grid.items():
            for value in values:  # an unknown key or a bad value too
                try:
                    JOB_ARGUMENTS[key](value) if key in JOB_ARGUMENTS else load_profile(base, {key: value})
                except RlhabError as err:
                    raise RlhabError(f"grid {shown(key, quote=False)}={shown(value, 40)}: {err}", param="grid") from None
    spec = SweepSpec(profiles, seeds, jobs, sets, grid, int(episodes), None if steps is None else int(steps))
    check_runs(spec)
    return spec


def check_runs(spec: SweepSpec) -> None:
    """Every trial has its own run folder, a plain name inside the sweep's folder."""
    seen: set[str] = set()
    for t in spec.trials():
        label = t.label
        if len(label.encode("utf-8")) > MAX_LABEL_BYTES or label in ("", ".", "..") or "/" in label:
            raise RlhabError(f"profiles/grid: the run folder name {shown(label, 60)} is not a plain name of at most {MAX_LABEL_BYTES} "
                             "bytes; use shorter profile names or grid values")  # fmt: skip
        if t.run in seen:
            raise RlhabError(f"profiles/grid: two trials would share the run folder {t.run}; give values that differ in their letters and digits")
        seen.add(t.run)


def spec_from_arguments(arguments: dict[str, Any]) -> SweepSpec:
    """The spec sweep.json's arguments record, checked in form only (a report reads a sweep without
    its profiles at hand); RlhabError if they are not a sweep's."""
    a = arguments
    keys = {"profiles", "seeds", "jobs", "sets", "grid", "episodes", "steps"}
    if not isinstance(a, dict) or set(a) != keys:
        raise RlhabError(f"expected the arguments {', '.join(sorted(keys))}")
    ok = (isinstance(a["profiles"], list) and a["profiles"] and all(isinstance(p, str) for p in a["profiles"])
          and isinstance(a["sets"], dict) and isinstance(a["grid"], dict)
          and all(isinstance(v, list) and v for v in a["grid"].values())
          and isinstance(a["episodes"], int) and (a["steps"] is None or isinstance(a["steps"], int)))  # fmt: skip
    if not ok:
        raise RlhabError("profiles, sets, grid, episodes or steps of the wrong type")
    seeds, jobs = parse_seeds(a["seeds"]), parse_jobs(a["jobs"])
    if len(a["profiles"]) * len(seeds) * len(jobs) * math.prod(len(v) for v in a["grid"].values()) > MAX_TRIALS:
        raise RlhabError(f"more than {MAX_TRIALS:,} trials")
    return SweepSpec(tuple(a["profiles"]), seeds, jobs, dict(a["sets"]), {k: list(v) for k, v in a["grid"].items()},
                     check_int("episodes", a["episodes"], 1, MAX_EPISODES), a["steps"])  # fmt: skip
