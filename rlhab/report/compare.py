"""`rlhab report --compare baseline`: gather runs, pair them, write figures, tables and report.html.

    DIR/report.html          self-contained page (figures embedded), written last
    DIR/<figure>.png, .svg   every figure in both formats, for papers
    DIR/summary.csv          mean, median, quartiles of every metric per team and controller
                             (runs of several seeds: per seed and pooled, with 95 % intervals)
    DIR/paired.csv           controller - reference per metric on identical episodes, bootstrap CI
                             (several seeds: per seed and pooled, with P(controller > reference))
    DIR/episodes.csv         every compared episode's row, with its team, controller and run
    DIR/report.json          what was compared: runs per team, issues, missing runs, settings

Every file is written to a temporary name and renamed, so a reader never sees half a figure; a
report.html present means the report is complete.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from rlhab.version import __version__
from rlhab.errors import RlhabError, StoreError
from rlhab.metrics import check_grid_km, coverage_heatmap
from rlhab.profile import DEFAULT_GRID_KM, check_int, check_seed
from rlhab.regions import build_region
from rlhab.report import figures as F
from rlhab.report.html import report_html
from rlhab.report.labels import METRICS, controller_name
from rlhab.report.pooled import (
    POOLED_PAIRED_COLUMNS, POOLED_SUMMARY_COLUMNS, curve_band, pooled_paired_rows, pooled_summary_rows, pooled_tables, pools,
)
from rlhab.report.select import BASELINE_KIND, Selection, Team, select_runs
from rlhab.report.tables import (
    PAIRED_COLUMNS, SUMMARY_COLUMNS, DisplayTable, display_tables, episode_rows, metric_values, paired_rows, summary_rows,
)
from rlhab.runs import check_claim, check_out_dir, csv_text, owned_folder
from rlhab.store import Store, atomic_write_bytes, atomic_write_json, atomic_write_text, new_stamped_dir, utc_now
from rlhab.sweep.state import load_sweep

SCATTERS = (  # (file stem, y metric, title)
    ("twr_vs_separation", "separation_ratio_d", "Mean group TWR vs normalised separation ratio"),
    ("twr_vs_area", "area_covered_pct", "Mean group TWR vs group area covered"),
    ("twr_vs_agent_area", "agent_area_covered_pct", "Mean group TWR vs area covered per agent"),
    ("twr_vs_coverage_over_time", "coverage_over_time", "Mean group TWR vs mean group coverage over time"),
)
VORONOI_TEAM_SIZES = (4, 5, 6, 12)  # the paper's Voronoi figure
SNAPSHOTS = 5  # panels of the baseline partitions-over-time figure
MAX_SHOWN_EPISODES = 32
MAX_RESAMPLES = 1_000_000


@dataclass(frozen=True)
class ReportResult:
    out_dir: Path
    html_path: Path
    files: list[Path]
    selection: Selection
    tables: list[DisplayTable]
    summary: list[dict]
    paired: list[dict]
    skipped: list[str]  # figures that could not be drawn, and why
    seed_tables: list[DisplayTable] = field(default_factory=list)  # runs of several seeds: each seed's differences


def default_report_dir(store: Store, reference: str) -> Path:
    """reports/compare-<reference>-<UTC stamp>[-k]/ under the store, created empty."""
    return new_stamped_dir(store.root / "reports", f"compare-{reference}")


def pick_episodes(team: Team, reference: str, k: int) -> list[tuple[int, int]]:
    """k compared episodes spread evenly over the reference's group TWR (worst to best)."""
    ctrl = reference if reference in team.rows else team.controllers[0]
    twr = np.array([float(r["group_twr"]) for r in team.rows[ctrl]])
    order = np.argsort(twr, kind="stable")
    ranks = np.unique(np.round(np.linspace(0, len(order) - 1, min(k, len(order)))).astype(int))
    return [team.keys[i] for i in order[ranks]]


def _trajectory_figure(team: Team, reference: str, k: int, grid_km: float) -> F.RenderedFigure:
    p = team.profile
    R, sensor, T = build_region(p.region), p.region.sensor_radius_km, p.episode.steps
    keys = pick_episodes(team, reference, k)
    rows = []
    for controller, run in team.runs.items():
        tracks = run.tracks([e for _, e in keys], ("x_km", "y_km"))
        by_key = dict(zip(team.keys, team.rows[controller]))
        views = []
        for key in keys:
            x, y = tracks[key[1]]["x_km"], tracks[key[1]]["y_km"]
            heat, gx, gy, in_circle = coverage_heatmap(x[1:], y[1:], R, sensor, grid_km, cap=T)
            twr = METRICS["group_twr"].show(by_key[key]["group_twr"])
            views.append(F.EpisodeView(f"episode {key[1]}: TWR {twr}%", x, y, heat, gx, gy, in_circle))
        rows.append((controller, views))
    fig = F.trajectories_heatmaps(rows, R, cap=T)
    names = " vs ".join(controller_name(c) for c in team.controllers)
    return F.render(
        fig, f"trajectories_{team.agents}agents_{_stem(team.profile_name)}", f"Trajectories and coverage heatmaps, {team.label}",
        f"{names} on the same episodes (seed {keys[0][0]}; columns chosen from the lowest to the highest "
        f"{controller_name(reference if reference in team.rows else team.controllers[0])} group TWR). Each step every balloon covers "
        f"a {sensor:g} km ground radius; cell counts are capped at the episode length ({T} steps). Open circles: start; dots: end.",
    )


def _partitions_figure(team: Team, reference: str, k: int) -> F.RenderedFigure:
    p = team.profile
    T = p.episode.steps
    key = pick_episodes(team, reference, k)[-1]  # the best of the episodes shown beside QMIX
    tr = team.runs[reference].tracks([key[1]], ("x_km", "y_km", "waypoint_x_km", "waypoint_y_km"))[key[1]]
    if "waypoint_x_km" not in tr:
        raise RlhabError(f"run {team.runs[reference].dir}: trajectories.nc has no waypoints (waypoint_x_km, waypoint_y_km)")
    steps = sorted({int(s) for s in np.round(np.linspace(0, T - 1, SNAPSHOTS))})
    fig = F.partitions_over_time(tr["x_km"], tr["y_km"], tr["waypoint_x_km"], tr["waypoint_y_km"], build_region(p.region), steps, p.episode.dt_s)
    return F.render(
        fig, f"baseline_partitions_over_time_{team.agents}agents", f"Voronoi partitions and waypoints over time, {team.label}",
        f"One baseline episode (seed {key[0]}, episode {key[1]}): the Voronoi cells of the waypoints in force at each step "
        "(each waypoint is the centroid of its balloon's cell after Lloyd's relaxation), the tracks so far, and a dotted "
        "line from each balloon to its waypoint (star).",
    )


def _stem(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in Path(name).stem).strip("-") or "profile"


LEVELS_CAPTION = ("Grey horizontal lines: the references' means over the compared episodes (Baseline, the greedy "
                  "Voronoi controller, dotted; Lookahead, the planner, dash-dotted), flown on the report's episodes, not "
                  "on the training's evaluation episodes.")


def reference_levels(selection: Selection) -> list[F.Level]:
    """Per profile and team size, each reference controller's (greedy's, the planner's: kind
    baseline) mean of the learning-curve metrics over every compared episode of every seed."""
    levels = []
    for teams in [p.teams for p in pools(selection)] if selection.pooled else [[t] for t in selection.teams]:
        for c in dict.fromkeys(c for t in teams for c in t.controllers):
            rows = [r for t in teams if c in t.runs and t.runs[c].kind == BASELINE_KIND for r in t.rows[c]]
            if rows:
                values = {m: float(np.nanmean(metric_values(rows, m))) for m, _, _ in F.LEARNING_PANELS}
                levels.append(F.Level(f"{teams[0].label}, {controller_name(c)} level", c, values))
    return levels


def _banded_learning_curves(selection: Selection, skipped: list[str]) -> F.RenderedFigure | None:
    """Runs of several seeds: per team and controller, the mean over seeds of the learning curves in a min-max band."""
    bands = []
    for pool in pools(selection):
        for c in pool.controllers(selection.reference):
            logs = []
            for team in pool.teams:
                if c in team.train_runs:
                    try:
                        logs.append(team.train_runs[c].metrics())
                    except RlhabError as err:
                        skipped.append(f"learning curve of {team.label}, seed {team.seed}: {err}")
            if logs:
                bands.append(curve_band(f"{pool.label}, {controller_name(c)}", logs))
    if not bands:
        return None
    return F.render(
        F.learning_curves_banded(bands, reference_levels(selection)), "learning_curves", "Learning curves, mean over seeds",
        "Training episode reward, mean group TWR and separation ratio (the reward's form, d / (R/√N) capped at 1) "
        "against environment steps: solid line the mean over training seeds of each seed's moving average, dashed "
        "markers the mean of the greedy policy on held-out evaluation episodes; bands run from the lowest to the "
        "highest seed (min–max: with 3–5 seeds a bootstrap band would say no more than the range), on the steps "
        f"every seed reached. {LEVELS_CAPTION}",
    )


def _learning_curves(selection: Selection, skipped: list[str]) -> F.RenderedFigure | None:
    """The learning-curve figure (runs of several seeds: banded), or None without a training run."""
    if selection.pooled:
        return _banded_learning_curves(selection, skipped)
    curves = []
    for team in selection.teams:
        for c, train in team.train_runs.items():
            try:
                curves.append(F.Curve(f"{team.label}, {controller_name(c)}", train.metrics()))
            except RlhabError as err:
                skipped.append(f"learning curve of {team.label}: {err}")
    if not curves:
        return None
    return F.render(
        F.learning_curves(curves, reference_levels(selection)), "learning_curves", "Learning curves",
        "Training episode reward, mean group TWR and separation ratio (the reward's form, d / (R/√N) capped at 1) "
        "against environment steps: thin line raw log rows, thick line their moving average; dashed markers: the "
        f"greedy policy on held-out evaluation episodes. {LEVELS_CAPTION}",
    )


def build_figures(selection: Selection, shown_episodes: int, grid_km: float, progress: Callable[[str], None]) -> tuple[list[F.RenderedFigure], list[str]]:
    """Every figure the runs allow, and a line for each one that could not be drawn."""
    figs: list[F.RenderedFigure] = []
    skipped: list[str] = []
    ref = selection.reference
    teams = selection.teams
    shown = [pool.teams[0] for pool in pools(selection)] if selection.pooled else teams  # a seed's episodes per team

    progress("learning curves")
    curves = _learning_curves(selection, skipped)
    if curves is not None:
        figs.append(curves)
    else:
        skipped.append("learning curves: no training run found for any compared evaluation (`rlhab train` writes one)")

    progress("scatter plots")
    series = [F.Series(c, t.agents, rows) for t in teams for c, rows in t.rows.items()]
    sizes = ", ".join(str(n) for n in sorted({t.agents for t in teams}))
    for stem, metric, title in SCATTERS:
        figs.append(F.render(
            F.scatter_twr(series, metric), stem, title,
            f"One point per episode; colour: controller, marker: team size ({sizes} agents); y: {METRICS[metric].label}.",
        ))

    for team in shown:
        progress(f"trajectories, {team.label}")
        try:
            figs.append(_trajectory_figure(team, ref, shown_episodes, grid_km))
        except RlhabError as err:
            skipped.append(f"trajectories of {team.label}: {err}")

    progress("Voronoi partitions")
    base = next((t.profile for t in teams if ref in t.runs), teams[0].profile)
    region, iters = build_region(base.region), base.baseline.lloyd_iterations
    clipped = f"exactly to the {region.size_km:g} km circle" if region.shape == "circle" and not region.has_no_fly else "to the region (outline black, no-fly zones hatched red, cut out)"
    figs.append(F.render(
        F.voronoi_partitions(list(VORONOI_TEAM_SIZES), region, iters, seed=0), "voronoi_partitions",
        "Voronoi partitions after Lloyd's relaxation",
        f"Random starts (×, seeded) moved by {iters} iterations of Lloyd's relaxation (●) with cells clipped {clipped}, "
        f"for {', '.join(str(n) for n in VORONOI_TEAM_SIZES)} agents.",
    ))

    with_ref = [t for t in shown if ref in t.runs and t.runs[ref].kind == BASELINE_KIND]
    if with_ref:
        team = min(with_ref, key=lambda t: abs(t.agents - 6))  # the paper shows 6 agents
        progress(f"partitions over time, {team.label}")
        try:
            figs.append(_partitions_figure(team, ref, shown_episodes))
        except RlhabError as err:
            skipped.append(f"partitions over time: {err}")
    else:
        skipped.append("partitions over time: no baseline run")
    return figs, skipped


@dataclass(frozen=True)
class ReportContent:
    """Everything a comparison report holds, computed before any file is written (`write_report`)."""

    selection: Selection
    summary: list[dict]
    paired: list[dict]
    tables: list[DisplayTable]
    seed_tables: list[DisplayTable]
    figures: list[F.RenderedFigure]
    skipped: list[str]  # figures that could not be drawn, and why
    csvs: dict[str, str]  # file name -> its text
    method: list[str]  # how the numbers were made (the page's method list)
    manifest: dict  # report.json, but for its "created" stamp (set when written)
    title: str


def compare_report(
    store: Store,
    out_dir: Path | None = None,
    run_specs: list[str] | None = None,
    reference: str = "baseline",
    shown_episodes: int = 4,
    resamples: int = 10_000,
    seed: int = 0,
    grid_km: float = DEFAULT_GRID_KM,
    progress: Callable[[str], None] | None = None,
    sweep: Path | None = None,
) -> ReportResult:
    """Build the whole comparison report into `out_dir` (default: a new folder under the store's reports/),
    from the runs given and the finished trials of the sweep folder `sweep`."""
    check_int("shown_episodes", shown_episodes, 1, MAX_SHOWN_EPISODES)
    check_int("resamples", resamples, 100, MAX_RESAMPLES)
    check_seed(seed)
    out_dir = check_out_dir(out_dir)
    command = {"runs": [_spec_key(s) for s in run_specs or []], "sweep": None if sweep is None else _spec_key(str(sweep)),
               "reference": reference, "shown_episodes": shown_episodes, "resamples": resamples, "seed": seed, "grid_km": grid_km}  # fmt: skip
    check_claim(out_dir, "report", command, "out_dir")  # refused before any work; claimed when written
    progress = progress or (lambda stage: None)
    content = report_content(store, run_specs, reference, shown_episodes, resamples, seed, grid_km, progress, sweep)
    progress("writing")
    out = out_dir if out_dir is not None else default_report_dir(store, reference)
    with owned_folder(out, "report", command, "out_dir"):
        files, html_path = write_report(content, out)
    c = content
    return ReportResult(out, html_path, files, c.selection, c.tables, c.summary, c.paired, c.skipped, c.seed_tables)


def report_content(
    store: Store, run_specs: list[str] | None, reference: str, shown_episodes: int, resamples: int, seed: int, grid_km: float,
    progress: Callable[[str], None], sweep: Path | None = None,
) -> ReportContent:
    """Select and pair the runs, then compute every table, figure and text of the report (nothing written)."""
    progress("reading runs")
    trial_specs, unfinished = sweep_run_specs(sweep) if sweep is not None else ([], [])
    selection = select_runs(store, [*(run_specs or []), *trial_specs] or None, reference)
    selection.missing.extend(unfinished)
    for team in selection.teams:
        check_grid_km(grid_km, team.profile.region.coverage_radius_km)
    seed_tables: list[DisplayTable] = []
    if selection.pooled:
        pool_list = pools(selection)
        summary = pooled_summary_rows(pool_list, reference, resamples=resamples, seed=seed)
        paired = pooled_paired_rows(pool_list, reference, resamples=resamples, seed=seed)
        tables, seed_tables = pooled_tables(pool_list, summary, paired, reference)
    else:
        summary = summary_rows(selection.teams)
        paired = paired_rows(selection.teams, reference, resamples=resamples, seed=seed)
        tables = display_tables(selection.teams, summary, paired, reference)
    figs, skipped = build_figures(selection, shown_episodes, grid_km, progress)
    csvs = {
        "summary.csv": csv_text(summary, POOLED_SUMMARY_COLUMNS if selection.pooled else SUMMARY_COLUMNS),
        "paired.csv": csv_text(paired, POOLED_PAIRED_COLUMNS if selection.pooled else PAIRED_COLUMNS),
        "episodes.csv": csv_text(episode_rows(selection.teams), ["team", "agents", "profile", "controller", "run", "episode", "seed", "start_time"]),
    }
    others = sorted({c for t in selection.teams for c in t.controllers if c != reference})
    title = "rlhab: " + " and ".join([controller_name(reference), *[controller_name(c) for c in others]]) + " compared"
    return ReportContent(
        selection, summary, paired, tables, seed_tables, figs, skipped, csvs, _method(selection, others, resamples, seed, grid_km),
        _manifest(selection, figs, skipped, resamples, seed, grid_km, sweep), title,
    )


def write_report(content: ReportContent, out: Path) -> tuple[list[Path], Path]:
    """Write a computed report into the folder `out`, report.html last: (every file written, the page)."""
    files: list[Path] = []
    for f in content.figures:
        atomic_write_bytes(out / f"{f.name}.png", f.png)
        atomic_write_text(out / f"{f.name}.svg", f.svg)
        files += [out / f"{f.name}.png", out / f"{f.name}.svg"]
    for name, text in content.csvs.items():
        atomic_write_text(out / name, text)
        files.append(out / name)
    atomic_write_json(out / "report.json", {**content.manifest, "created": utc_now()})
    files.append(out / "report.json")
    c = content
    html = report_html(c.title, c.selection, c.tables, c.figures, c.method, utc_now(), __version__, list(c.csvs), c.skipped, c.seed_tables)
    html_path = out / "report.html"
    atomic_write_text(html_path, html)
    files.append(html_path)
    return files, html_path


def _method(selection: Selection, others: list[str], resamples: int, seed: int, grid_km: float) -> list[str]:
    """How the report's numbers were made, one paragraph each (the page's method list)."""
    reference = selection.reference
    vs = " and ".join(controller_name(c) for c in others) or "(no other controller)"
    method = [
        f"Episodes are paired by (seed, episode): {controller_name(reference)} and {vs} flew identical start positions, "
        "start times and vertical-rate draws; only episodes every run of a team holds are compared.",
        f"Differences are {vs} − {controller_name(reference)} episode by episode; the interval is a percentile bootstrap "
        f"of the mean difference ({resamples:,} resamples, seed {seed}).",
        "TWR: fraction of steps inside the circle, averaged over balloons. Normalised separation: mean pairwise "
        "distance of the balloons inside over D = 2R, so team sizes compare. Areas on a "
        f"{grid_km:g} km grid. TWR and coverage over time are shown in percent; the CSV files keep fractions.",
    ]
    return method + pooled_method(resamples, seed) if selection.pooled else method


def _manifest(selection: Selection, figs: list[F.RenderedFigure], skipped: list[str], resamples: int, seed: int, grid_km: float, sweep: Path | None) -> dict:
    """report.json: what was compared (its "created" stamp is set when it is written)."""
    manifest = {
        "rlhab_version": __version__,
        "created": None,
        "reference": selection.reference,
        "bootstrap": {"resamples": resamples, "seed": seed, "level": 0.95},
        "grid_km": grid_km,
        "teams": [
            {"team": t.label, "profile": t.profile_name, "agents": t.agents, "episodes": len(t.keys),
             "runs": {c: str(r.dir) for c, r in t.runs.items()}, "train_runs": {c: str(r.dir) for c, r in t.train_runs.items()},
             "notes": t.notes}  # fmt: skip
            for t in selection.teams
        ],
        "issues": selection.issues,
        "missing": selection.missing,
        "skipped_figures": skipped,
        "figures": [f.name for f in figs],
    }
    if selection.pooled:
        for entry, team in zip(manifest["teams"], selection.teams):
            entry["seed"] = team.seed
        manifest["pooled"] = {"interval": "two-stage bootstrap: seeds, then episodes within each seed", "learning_curve_band": "min-max over seeds"}
    if sweep is not None:
        manifest["sweep"] = str(Path(sweep).expanduser().resolve())
    return manifest


def _spec_key(spec: str) -> str:
    """A run or sweep as the report's command records it: a folder by its absolute path, else as given."""
    path = Path(spec).expanduser()
    return str(path.resolve()) if path.is_dir() else spec


def sweep_run_specs(sweep: Path) -> tuple[list[str], list[str]]:
    """The run folders of a sweep's finished trials, and a line for each trial that is not finished."""
    try:
        state = load_sweep(sweep)
    except StoreError as err:
        raise StoreError(str(err), param="sweep") from None
    if not state.done():
        raise RlhabError(f"sweep {state.dir}: no finished trial yet ({len(state.trials)} trials)", param="sweep")
    unfinished = []
    for t in state.trials:
        if t.status == "failed":
            unfinished.append(f"sweep trial {t.run} failed ({t.error or 'no error recorded'}); not in the report")
        elif t.status != "done":
            unfinished.append(f"sweep trial {t.run} is {t.status}; not in the report (run the sweep's command again to finish it)")
    return [str(state.path(t)) for t in state.done()], unfinished


def pooled_method(resamples: int, seed: int) -> list[str]:
    """How a report over several seeds pools them (the method list of the page)."""
    return [
        "Several training seeds: each seed's runs are paired as above (seed S: the baseline flies the episodes of seed S, "
        "the policy trained with seed S flies the same ones). A pooled value is the mean over seeds of each seed's mean "
        "over its episodes, so every seed weighs the same.",
        "95 % intervals across seeds are a two-stage (stratified) percentile bootstrap of that mean: draw the seeds with "
        f"replacement, then each drawn seed's episodes with replacement ({resamples:,} resamples, seed {seed}); the seed "
        "stage carries training-seed luck, the episode stage the finite evaluation. A per-seed interval is its episodes' "
        "bootstrap alone. Chosen over rliable's interquartile mean because with 3–5 seeds an IQM trims away most seeds, "
        "and the episodes are paired within each seed, so the mean of paired differences is the natural statistic.",
        "P(better) is the probability that the controller beats the reference on a paired episode (ties count half): per "
        "seed the share of such episodes, pooled as its mean over seeds, with the same bootstrap.",
    ]
