"""Which runs a comparison report uses, and which of them may be compared episode by episode.

A *team* is one profile flown by one team size: the reference controller's run (the baseline)
and every other controller's evaluation run that pairs with it. Two runs pair when they fly the
same episodes of the same world: the same episode-shaping profile sections (team, region,
episode, winds, dynamics, reward), the same seed, the same wind sources, and, episode by
episode, the same start time (which also catches wind files whose time span changed). Only the
episodes every run of a team holds are compared; the others are counted and named.

Runs that do not pair are never mixed into a team: they are reported with the reason, and a
controller that is missing altogether is named with the command that would produce it.

Runs given of one controller and profile with different seeds (a sweep's) are pooled: one team
per seed (`Team.seed`), `Selection.pooled` set; the report then pools the teams over seeds.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from rlhab.errors import RlhabError, StoreError
from rlhab.profile import DEFAULT_EPISODES, BaselineSection, Profile, load_profile
from rlhab.report.labels import REFERENCES
from rlhab.runs import (
    EPISODE_KINDS, TRAIN_KIND, Run, TrainRun, describe_signature, find_runs, find_train_runs, load_any, load_train_run,
    resolve_run_dir, run_signatures,
)
from rlhab.store import Store

ENV_SECTIONS = ("agents", "region", "episode", "winds", "dynamics", "reward")  # what shapes an episode
COMPARED_KINDS = EPISODE_KINDS  # the runs a report compares: those that hold episodes
BASELINE_KIND, EVALUATE_KIND = EPISODE_KINDS  # a controller's flight (`rlhab baseline`), a policy's evaluation
LEARNED_KINDS = (TRAIN_KIND, EVALUATE_KIND)  # runs whose numbers come from a trained network
# what `rlhab baseline` flies when no --controller is given (a profile's default baseline.controller)
DEFAULT_BASELINE_CONTROLLER = BaselineSection.model_fields["controller"].default


@dataclass(frozen=True)
class Team:
    """Runs of one profile and team size on identical episodes: what the report compares."""

    profile_name: str
    agents: int
    profile: Profile  # the reference run's (or only run's) profile
    runs: dict[str, Run]  # controller -> evaluation run, the reference first
    keys: list[tuple[int, int]]  # (seed, episode) held by every run, in the first run's order
    rows: dict[str, list[dict]]  # controller -> episode rows aligned with `keys`
    train_runs: dict[str, TrainRun] = field(default_factory=dict)  # controller -> training run (learning curves)
    notes: list[str] = field(default_factory=list)  # episodes left out, and why
    seed: int | None = None  # the seed of its runs, when it is one seed of a pooled selection

    @property
    def label(self) -> str:
        return f"{self.agents} agents ({self.profile_name})"

    @property
    def controllers(self) -> list[str]:
        return list(self.runs)


@dataclass(frozen=True)
class Selection:
    teams: list[Team]
    issues: list[str]  # runs that were not compared, and why
    missing: list[str]  # controllers absent for a profile, with the command that makes them
    reference: str
    pooled: bool = False  # some controller and profile came with several seeds: one team per seed


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: data}


RECORDED = ("geojson", "no_fly")  # region keys that may be a GeoJSON path, recorded as region.<key>_file


def env_settings(profile: Profile, *, by_content: bool = True) -> dict[str, Any]:
    """The profile keys that shape an episode, flattened ('episode.steps' -> 2880). A GeoJSON
    file counts by its content (by_content: its record's sha256 in place of its path), never by the
    path, which names different files from different folders; the records' own keys are left out."""
    data = profile.to_dict()
    flat = _flat({k: data[k] for k in ENV_SECTIONS})
    for key in RECORDED:
        record = data["region"].get(f"{key}_file")
        for part in ("path", "sha256", "geometry"):
            flat.pop(f"region.{key}_file.{part}", None)
        if record and by_content:
            flat[f"region.{key}"] = f"sha256:{record['sha256']}"
    return flat


def profile_differences(a: Profile, b: Profile, *, by_content: bool = True) -> list[tuple[str, Any, Any]]:
    fa, fb = env_settings(a, by_content=by_content), env_settings(b, by_content=by_content)
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def geometry_problem(a: Profile, b: Profile) -> str | None:
    """One line when the two profiles' region geometry differs, naming the GeoJSON contents' sha256."""
    fa, fb = env_settings(a), env_settings(b)
    keys = [f"region.{k}" for k in RECORDED if fa.get(f"region.{k}") != fb.get(f"region.{k}")]
    if not keys or not any(str(f.get(k, "")).startswith("sha256:") for k in keys for f in (fa, fb)):
        return None

    def digest(f: dict, k: str) -> str:
        v = f.get(k)
        return v[7:19] if isinstance(v, str) and v.startswith("sha256:") else repr(v)

    said = ", ".join(f"{k} (sha256 {digest(fa, k)} vs {digest(fb, k)})" for k in keys)
    return f"the region's geometry differs at {said}: the GeoJSON content is not the same"


def _episode_span(rows: list[dict]) -> str:
    eps = sorted(int(r["episode"]) for r in rows)
    if not eps:
        return "none"
    return f"{eps[0]}-{eps[-1]}" if eps == list(range(eps[0], eps[-1] + 1)) else f"{len(eps)} episodes from {eps[0]} to {eps[-1]}"


def _key(row: dict) -> tuple[int, int]:
    return int(row["seed"]), int(row["episode"])


def pairing_problems(ref: Run, other: Run) -> list[str]:
    """Why `other` cannot be compared episode by episode with `ref` (empty when it can)."""
    problems = []
    if ref.profile.agents != other.profile.agents:
        problems.append(f"team sizes differ ({ref.profile.agents} vs {other.profile.agents})")
    geometry = geometry_problem(ref.profile, other.profile)
    if geometry:
        problems.append(geometry)
    diffs = [d for d in profile_differences(ref.profile, other.profile) if not geometry or d[0] not in {f"region.{k}" for k in RECORDED}]
    if diffs:
        shown = ", ".join(f"{k} ({a!r} vs {b!r})" for k, a, b in diffs[:3])
        more = f" and {len(diffs) - 3} more" if len(diffs) > 3 else ""
        problems.append(f"profiles differ at {shown}{more}")
    if ref.meta.get("seed") != other.meta.get("seed"):
        problems.append(f"seeds differ ({ref.meta.get('seed')} vs {other.meta.get('seed')})")
    if ref.meta.get("winds") != other.meta.get("winds"):
        problems.append(f"wind data differ ({ref.meta.get('winds')} vs {other.meta.get('winds')})")
    if problems:
        return problems
    theirs = {_key(r): r for r in other.rows}
    common = [r for r in ref.rows if _key(r) in theirs]
    if not common:
        problems.append(f"no episode in common (episodes {_episode_span(ref.rows)} vs {_episode_span(other.rows)})")
    for r in common:
        if str(r.get("start_time")) != str(theirs[_key(r)].get("start_time")):
            problems.append(
                f"episode {r['episode']} starts at {r.get('start_time')} in one and {theirs[_key(r)].get('start_time')} "
                "in the other (the wind data differ)"
            )
            break
    return problems


def _shell(args: list[str]) -> str:
    return " ".join(shlex.quote(a) for a in args)


def _set_args(profile: Profile) -> list[str]:
    """--set overrides that rebuild `profile`'s episode-shaping keys from its named profile."""
    try:
        named = load_profile(profile.name)
    except RlhabError:
        return []
    out = []
    for key, _, value in profile_differences(named, profile, by_content=False):
        out += ["--set", f"{key}={_setting_text(value)}"]
    return out


def baseline_command(run: Run, controller: str = DEFAULT_BASELINE_CONTROLLER) -> str:
    """The `rlhab baseline` call (in backquotes) that flies the same episodes as `run` with `controller`."""
    n = len(run.rows) or int(run.meta.get("episodes", DEFAULT_EPISODES))
    episodes = sorted(int(r["episode"]) for r in run.rows)
    args = ["rlhab", "baseline", "--profile", run.profile.name, *_set_args(run.profile), "--episodes", str(n), "--seed", str(run.meta.get("seed", 0))]
    if controller != DEFAULT_BASELINE_CONTROLLER:
        args += ["--controller", controller]
    cmd = f"`{_shell(args)}`"
    if episodes and episodes != list(range(n)):
        cmd += f" (it flies episodes 0-{n - 1}; the {run.controller} run holds {_episode_span(run.rows)})"
    return cmd


def evaluate_command(ref: Run, train: TrainRun | None) -> str:
    """The `rlhab evaluate` call (after `rlhab train` when no training run exists) for `ref`'s episodes."""
    n = len(ref.rows) or int(ref.meta.get("episodes", DEFAULT_EPISODES))
    seed = str(ref.meta.get("seed", 0))
    if train is not None:
        return f"`{_shell(['rlhab', 'evaluate', '--run', str(train.dir), '--episodes', str(n), '--seed', seed])}`"
    train_cmd = _shell(["rlhab", "train", "--profile", ref.profile.name, *_set_args(ref.profile)])
    return f"`{train_cmd}` then `rlhab evaluate --run DIR --episodes {n} --seed {seed}`"


def _latest_by(runs: list[Run], key) -> dict:
    out: dict = {}
    for run in runs:  # oldest first, so the newest wins
        out[key(run)] = run
    return out


def _team_key(run: Run | TrainRun) -> tuple[str, int]:
    if isinstance(run, TrainRun):
        return str(run.meta.get("profile", "")), int(run.meta.get("agents", 0))
    return str(run.meta.get("profile", run.profile.name)), int(run.profile.agents)


def _train_run_for(ev: Run, trains: list[TrainRun]) -> TrainRun | None:
    """The training run an evaluation came from (its run.json names it), else the latest of its profile."""
    named = ev.meta.get("train_run")
    if named:
        path = Path(str(named)).expanduser()
        for t in trains:
            if t.dir.resolve() == path.resolve():
                return t
        try:
            return load_train_run(path)
        except StoreError:
            pass
    return _latest_train(trains, ev, ev.controller)


def _latest_train(trains: list[TrainRun], run: Run, controller: str | None = None, seed: int | None = None) -> TrainRun | None:
    same = [t for t in trains if _team_key(t) == _team_key(run) and (controller is None or t.controller == controller)
            and (seed is None or t.meta.get("seed") == seed)]  # fmt: skip
    return same[-1] if same else None


@dataclass(frozen=True)
class Gathered:
    """The runs a report looks at, before they are grouped into teams."""

    compared: list[Run]  # evaluation runs (kinds COMPARED_KINDS), oldest first
    trains: list[TrainRun]
    issues: list[str]  # runs that are not compared, and why


def select_runs(store: Store, run_specs: list[str] | None = None, reference: str = "baseline") -> Selection:
    """Gather runs (the given ones, or the newest of each profile and controller) into teams."""
    gathered = gather_runs(store, run_specs)
    issues, missing, teams = list(gathered.issues), [], []
    pooled, groups = _groups(gathered.compared)
    for group in groups:
        team, group_issues, group_missing = _pair_group(group, reference, gathered.trains)
        teams.append(team)
        issues += group_issues
        missing += group_missing
    return Selection(teams=teams, issues=issues, missing=missing, reference=reference, pooled=pooled)


def gather_runs(store: Store, run_specs: list[str] | None = None) -> Gathered:
    """The runs given (each loaded; two of one kind, controller, profile and seed refused), or the
    newest evaluation of each controller and profile in the store; RlhabError when none is left."""
    issues: list[str] = []
    if run_specs:
        runs, trains = _load_specs(store, run_specs)
    else:
        runs = find_runs(store)
        trains = find_train_runs(store)
    compared = [r for r in runs if r.kind in COMPARED_KINDS]
    for r in runs:
        if r.kind not in COMPARED_KINDS:
            issues.append(f"run {r.dir}: kind {r.kind!r} is not an evaluation; not compared")
    if not run_specs:
        compared = list(_latest_by(compared, lambda r: (r.controller, *_team_key(r))).values())
        compared.sort(key=lambda r: (str(r.meta.get("created", "")), r.dir.name))
    if not compared:
        where = ", ".join(run_specs) if run_specs else str(store.runs_dir)
        raise RlhabError(
            f"no baseline or evaluation runs in {where}: run `rlhab baseline --profile six_agents.yaml` "
            "and `rlhab evaluate --run DIR` first"
        )
    return Gathered(compared, trains, issues)


def _load_specs(store: Store, run_specs: list[str]) -> tuple[list[Run], list[TrainRun]]:
    runs, trains = [], []
    for spec in run_specs:
        try:
            run = load_any(resolve_run_dir(store, spec))
        except StoreError as err:
            raise StoreError(f"run_specs {err}", param="run_specs") from None
        (trains if isinstance(run, TrainRun) else runs).append(run)
    runs = _told_apart(runs)
    seen: dict[tuple, Run] = {}
    for run in runs:
        k = (run.kind, run.controller, *_team_key(run), run.meta.get("seed"))
        if k in seen:
            raise RlhabError(
                f"run_specs: {seen[k].dir} and {run.dir} are both {run.kind} runs of {run.controller} for "
                f"{k[2]} ({k[3]} agents) with seed {k[4]}, with the same settings: give one per controller, profile and seed",
                param="run_specs",
            )
        seen[k] = run
    return runs, trains


def _told_apart(runs: list[Run]) -> list[Run]:
    """Runs of one kind, controller and team that come more than one to a seed (two QMIX
    evaluations of one profile, trained with other settings) are named apart by the settings in
    which they differ there, e.g. `qmix (qmix.lr=0.001)`: each is then a controller of its own,
    named alike on every seed, so its seeds pool. Keys that differ only between seeds (the seed)
    name nothing; runs whose settings are the same keep their name (and are refused)."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault((run.kind, run.controller, *_team_key(run)), []).append(run)
    names: dict[int, str] = {}
    for (_, controller, _, _), group in groups.items():
        if len({r.meta.get("seed") for r in group}) == len(group):
            continue  # one run a seed: nothing to tell apart
        by_seed: dict[Any, list[dict]] = {}
        settings = {id(r): {**r.profile.settings(), "checkpoint": r.meta.get("checkpoint")} for r in group}
        for r in group:
            by_seed.setdefault(r.meta.get("seed"), []).append(settings[id(r)])
        keys = sorted({k for same_seed in by_seed.values() if len(same_seed) > 1 for k in set().union(*same_seed)
                       if len({repr(f.get(k)) for f in same_seed}) > 1})  # fmt: skip
        for r in group if keys else ():
            names[id(r)] = f"{controller} ({', '.join(f'{k}={_setting_text(settings[id(r)].get(k))}' for k in keys)})"
    return [replace(r, meta={**r.meta, "controller": names[id(r)]}) if id(r) in names else r for r in runs]


def _setting_text(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


@dataclass(frozen=True)
class _Group:
    """The runs of one would-be team: a profile, a team size, a seed (pooled selections) and a run per controller."""

    name: str
    agents: int
    seed: int | None
    by_controller: dict[str, Run]


def _groups(compared: list[Run]) -> tuple[bool, list[_Group]]:
    """(pooled, groups): by profile and team size (fewest agents first); one group per seed where
    some controller and profile came with several seeds (then every group is one seed's)."""
    by_team: dict[tuple[str, int], list[Run]] = {}
    for r in compared:
        by_team.setdefault(_team_key(r), []).append(r)
    pooled = any(len(rs) > len({r.controller for r in rs}) for rs in by_team.values())
    groups = []
    for (name, agents), team_runs in sorted(by_team.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        if not pooled:
            groups.append(_Group(name, agents, None, {r.controller: r for r in team_runs}))
            continue
        for s in sorted({int(r.meta.get("seed", 0)) for r in team_runs}):
            groups.append(_Group(name, agents, s, {r.controller: r for r in team_runs if int(r.meta.get("seed", 0)) == s}))
    return pooled, groups


def _pair_group(group: _Group, reference: str, trains: list[TrainRun]) -> tuple[Team, list[str], list[str]]:
    """(the team, runs left out and why, controllers missing and the command that makes them):
    every run that pairs with the reference's (without one: with the first run)."""
    name, agents, by_ctrl = group.name, group.agents, group.by_controller
    issues: list[str] = []
    missing: list[str] = []
    ref = by_ctrl.get(reference)
    others = {c: r for c, r in by_ctrl.items() if c != reference}
    if ref is None:
        for c, r in others.items():
            missing.append(f"no {reference} run for {name} ({agents} agents) to compare {c} with: run {baseline_command(r, REFERENCES.get(reference, DEFAULT_BASELINE_CONTROLLER))}")
    if not others and ref is not None:
        missing.append(f"no QMIX evaluation for {name} ({agents} agents): run {evaluate_command(ref, _latest_train(trains, ref, seed=group.seed))}")
    members: dict[str, Run] = {}
    if ref is not None:
        members[reference] = ref
        for c, r in others.items():
            why = pairing_problems(ref, r)
            if why:
                issues.append(f"{c} run {r.dir} does not pair with {reference} run {ref.dir} ({name}): {'; '.join(why)}; not compared")
            else:
                members[c] = r
    else:
        members = dict(others)
        if len(members) > 1:  # without the reference, controllers are only shown if they pair with each other
            first = next(iter(members.values()))
            for c, r in list(members.items())[1:]:
                why = pairing_problems(first, r)
                if why:
                    issues.append(f"{c} run {r.dir} does not pair with {first.controller} run {first.dir} ({name}): {'; '.join(why)}; not compared")
                    del members[c]
    return _make_team(name, agents, members, trains, group.seed), issues, missing


MACHINES_NOTE = "learned runs from different machines"


def machines_note(runs: list[Run | TrainRun]) -> str | None:
    """One line when the learned runs among `runs` (trainings and their evaluations) ran on more
    than one machine, whose float numbers then differ (`rlhab.runs.machine`); else None."""
    sigs = list(dict.fromkeys(s for r in runs if r.kind in LEARNED_KINDS for s in run_signatures(r.meta)))
    if len(sigs) < 2:
        return None
    return (f"{MACHINES_NOTE} ({'; '.join(describe_signature(s) for s in sigs)}): a training repeats bit for bit only on "
            "one CPU family with the same versions and threads (docs/reproducibility.md)")  # fmt: skip


def _make_team(name: str, agents: int, members: dict[str, Run], trains: list[TrainRun], seed: int | None = None) -> Team:
    first = next(iter(members.values()))
    keys = [_key(r) for r in first.rows]
    for run in list(members.values())[1:]:
        have = {_key(r) for r in run.rows}
        keys = [k for k in keys if k in have]
    keep = set(keys)
    notes = []
    rows: dict[str, list[dict]] = {}
    for c, run in members.items():
        by_key = {_key(r): r for r in run.rows}
        rows[c] = [by_key[k] for k in keys]
        dropped = len(run.rows) - len(keep)
        if dropped:
            notes.append(f"{c}: {dropped} of {len(run.rows)} episodes have no counterpart in every other run and are left out")
    train_runs = {}
    for c, run in members.items():
        if run.kind == EVALUATE_KIND:
            t = _train_run_for(run, trains)
            if t is not None:
                train_runs[c] = t
    for controller in dict.fromkeys(t.controller for t in trains):  # training not yet evaluated: curves all the same
        t = None if controller in train_runs else _latest_train(trains, first, controller, seed)
        if t is not None:
            train_runs[controller] = t
    if note := machines_note([*members.values(), *train_runs.values()]):
        notes.append(note)
    return Team(profile_name=name, agents=agents, profile=first.profile, runs=members, keys=keys, rows=rows, train_runs=train_runs,
                notes=notes, seed=seed)  # fmt: skip
