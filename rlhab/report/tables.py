"""The report's tables as rows of plain values, and their CSV text.

Values keep the run folders' units (fractions for TWR and coverage over time, percent for
areas), so the CSVs join back onto `episodes.csv`; only figures and the terminal rescale.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

from rlhab.metrics import METRIC_COLUMNS
from rlhab.report.labels import METRICS, controller_name
from rlhab.report.select import Team
from rlhab.report.stats import paired_difference, summarize

SUMMARY_COLUMNS = ["team", "agents", "profile", "controller", "run", "metric", "n", "mean", "median", "q25", "q75", "iqr"]
PAIRED_COLUMNS = [
    "team", "agents", "profile", "controller", "reference", "metric", "n_pairs",
    "reference_mean", "controller_mean", "mean_diff", "median_diff", "ci_low", "ci_high", "ci_level",
]


def metric_values(rows: list[dict], metric: str) -> list[float]:
    return [float(r[metric]) if r.get(metric) is not None else float("nan") for r in rows]


def summary_rows(teams: list[Team]) -> list[dict]:
    """Mean, median and quartiles of every metric, per team and controller, over the compared episodes."""
    out = []
    for team in teams:
        for controller, rows in team.rows.items():
            for metric in METRIC_COLUMNS:
                s = summarize(metric_values(rows, metric))
                out.append({
                    "team": team.label, "agents": team.agents, "profile": team.profile_name, "controller": controller,
                    "run": str(team.runs[controller].dir), "metric": metric, "n": s.n, "mean": s.mean,
                    "median": s.median, "q25": s.q25, "q75": s.q75, "iqr": s.iqr,
                })
    return out


def bootstrap_seed(seed: int, team: Team, controller: str, metric: str, tag: str = "") -> int:
    """A seed per (team, controller, metric[, tag]): intervals do not shift when other teams are added."""
    return (int(seed) << 32) | zlib.crc32(f"{team.label}|{controller}|{metric}{'|' + tag if tag else ''}".encode("utf-8"))


def paired_rows(teams: list[Team], reference: str, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> list[dict]:
    """controller - reference on identical episodes, with a bootstrap interval of the mean."""
    out = []
    for team in teams:
        if reference not in team.rows:
            continue
        ref_rows = team.rows[reference]
        for controller, rows in team.rows.items():
            if controller == reference:
                continue
            for metric in METRIC_COLUMNS:
                a, b = metric_values(ref_rows, metric), metric_values(rows, metric)
                d = paired_difference(a, b, resamples=resamples, level=level, seed=bootstrap_seed(seed, team, controller, metric))
                out.append({
                    "team": team.label, "agents": team.agents, "profile": team.profile_name, "controller": controller,
                    "reference": reference, "metric": metric, "n_pairs": d.n_pairs,
                    "reference_mean": summarize(a).mean, "controller_mean": summarize(b).mean,
                    "mean_diff": d.mean_diff, "median_diff": d.median_diff, "ci_low": d.ci_low, "ci_high": d.ci_high,
                    "ci_level": level,
                })
    return out


def episode_rows(teams: list[Team]) -> list[dict]:
    """Every compared episode of every controller, with its team and run."""
    out = []
    for team in teams:
        for controller, rows in team.rows.items():
            run = str(team.runs[controller].dir)
            out.extend({"team": team.label, "agents": team.agents, "profile": team.profile_name, "controller": controller, "run": run, **r} for r in rows)
    return out


@dataclass(frozen=True)
class DisplayTable:
    """One team's summary as strings, in display units: what the terminal and the HTML show."""

    title: str
    columns: list[str]
    rows: list[list[str]]
    notes: list[str]


def display_tables(teams: list[Team], summary: list[dict], paired: list[dict], reference: str) -> list[DisplayTable]:
    """Per team, one row per metric and controller: mean, median, IQR and the paired difference."""
    stats = {(r["team"], r["controller"], r["metric"]): r for r in summary}
    diffs = {(r["team"], r["controller"], r["metric"]): r for r in paired}
    tables = []
    for team in teams:
        paired_team = reference in team.rows and len(team.rows) > 1
        cols = ["metric", "controller", "mean", "median", "IQR"]
        if paired_team:
            cols += ["Δ mean", "95% CI"]
        rows = []
        for metric in METRIC_COLUMNS:
            info = METRICS[metric]
            for k, c in enumerate(team.controllers):
                s = stats[(team.label, c, metric)]
                row = [info.short if k == 0 else "", controller_name(c), info.show(s["mean"]), info.show(s["median"]), f"{info.show(s['q25'])}–{info.show(s['q75'])}"]
                if paired_team:
                    d = diffs.get((team.label, c, metric))
                    row += ["", ""] if d is None else [info.show_diff(d["mean_diff"]), f"{info.show_diff(d['ci_low'])}, {info.show_diff(d['ci_high'])}"]
                rows.append(row)
        what = f"paired episodes, Δ = controller − {controller_name(reference)}" if paired_team else "episodes"
        tables.append(DisplayTable(title=f"{team.label}: {len(team.keys)} {what}", columns=cols, rows=rows, notes=list(team.notes)))
    return tables
