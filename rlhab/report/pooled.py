"""A report over several training seeds: each profile and team size pooled over its seeds.

    pools                 the selection's per-seed teams, grouped by profile and team size
    pooled_summary_rows   every metric per seed and pooled: mean, median, quartiles, 95 % interval
    pooled_paired_rows    controller - reference per seed and pooled, with P(controller > reference)
    pooled_tables         the same for the terminal and the page: pooled, then per seed
    curve_band            a controller's learning curves: mean over seeds, min-max band

Within a seed, controllers are compared on identical episodes as in a single-seed report. A
pooled value is the mean over seeds of each seed's mean, so every seed weighs the same; its 95 %
interval is the two-stage bootstrap of `stats.seeds_bootstrap_ci` (seeds, then episodes within
each seed). A per-seed interval is that bootstrap with one seed: the episodes' alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlhab.metrics import METRIC_COLUMNS
from rlhab.report.figures import LEARNING_PANELS, CurveBand, moving_average
from rlhab.report.labels import METRICS, controller_name
from rlhab.report.select import MACHINES_NOTE, Selection, Team, machines_note
from rlhab.report.stats import mean_over_seeds, pooled_difference, seeds_bootstrap_ci, summarize
from rlhab.report.tables import DisplayTable, bootstrap_seed, metric_values

POOLED = "pooled"  # the `seed` of a pooled row
POOLED_SUMMARY_COLUMNS = [
    "team", "agents", "profile", "controller", "seed", "seeds", "run", "metric", "n", "mean", "median", "q25", "q75",
    "iqr", "ci_low", "ci_high", "ci_level",
]  # fmt: skip
POOLED_PAIRED_COLUMNS = [
    "team", "agents", "profile", "controller", "reference", "seed", "seeds", "metric", "n_pairs", "reference_mean",
    "controller_mean", "mean_diff", "median_diff", "ci_low", "ci_high", "ci_level", "p_improvement", "p_ci_low", "p_ci_high",
]  # fmt: skip


@dataclass(frozen=True)
class Pool:
    """One profile and team size over its seeds: a team per seed, in seed order."""

    teams: list[Team]

    @property
    def label(self) -> str:
        return self.teams[0].label

    def controllers(self, reference: str) -> list[str]:
        """Every controller of any seed, the reference first."""
        found = list(dict.fromkeys(c for t in self.teams for c in t.controllers))
        return sorted(found, key=lambda c: c != reference)


def pools(selection: Selection) -> list[Pool]:
    """The selection's teams grouped by profile and team size, in the selection's order."""
    groups: dict[tuple[str, int], list[Team]] = {}
    for team in selection.teams:
        groups.setdefault((team.profile_name, team.agents), []).append(team)
    return [Pool(sorted(ts, key=lambda t: int(t.seed))) for ts in groups.values()]


def _head(pool: Pool, controller: str) -> dict:
    t = pool.teams[0]
    return {"team": t.label, "agents": t.agents, "profile": t.profile_name, "controller": controller}


def pooled_summary_rows(pools_: list[Pool], reference: str, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> list[dict]:
    """Per team, controller and metric: a row per seed, then the pooled row (seed 'pooled')."""
    out = []
    for pool in pools_:
        for controller in pool.controllers(reference):
            teams = [t for t in pool.teams if controller in t.rows]
            for metric in METRIC_COLUMNS:
                groups = []
                for t in teams:
                    v = metric_values(t.rows[controller], metric)
                    groups.append(v)
                    lo, hi = seeds_bootstrap_ci([v], resamples, level, bootstrap_seed(seed, t, controller, metric, f"seed {t.seed}"))
                    s = summarize(v)
                    out.append({**_head(pool, controller), "seed": t.seed, "seeds": 1, "run": str(t.runs[controller].dir), "metric": metric,
                                "n": s.n, "mean": s.mean, "median": s.median, "q25": s.q25, "q75": s.q75, "iqr": s.iqr,
                                "ci_low": lo, "ci_high": hi, "ci_level": level})  # fmt: skip
                lo, hi = seeds_bootstrap_ci(groups, resamples, level, bootstrap_seed(seed, teams[0], controller, metric, POOLED))
                s = summarize(np.concatenate(groups))
                out.append({**_head(pool, controller), "seed": POOLED, "seeds": len(teams), "run": "", "metric": metric,
                            "n": s.n, "mean": mean_over_seeds(groups), "median": s.median, "q25": s.q25, "q75": s.q75,
                            "iqr": s.iqr, "ci_low": lo, "ci_high": hi, "ci_level": level})  # fmt: skip
    return out


def pooled_paired_rows(pools_: list[Pool], reference: str, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> list[dict]:
    """controller - reference on each seed's identical episodes, then pooled over the seeds both flew."""
    out = []
    for pool in pools_:
        for controller in pool.controllers(reference)[1:]:
            teams = [t for t in pool.teams if reference in t.rows and controller in t.rows]
            if not teams:
                continue
            for metric in METRIC_COLUMNS:
                a_groups = [metric_values(t.rows[reference], metric) for t in teams]
                b_groups = [metric_values(t.rows[controller], metric) for t in teams]
                parts = [(t.seed, [a], [b], f"seed {t.seed}") for t, a, b in zip(teams, a_groups, b_groups)]
                for which, a, b, tag in [*parts, (POOLED, a_groups, b_groups, POOLED)]:
                    d = pooled_difference(a, b, resamples, level, bootstrap_seed(seed, teams[0], controller, metric, tag))
                    out.append({**_head(pool, controller), "reference": reference, "seed": which, "seeds": len(a),
                                "metric": metric, "n_pairs": d.n_pairs, "reference_mean": mean_over_seeds(a),
                                "controller_mean": mean_over_seeds(b), "mean_diff": d.mean_diff, "median_diff": d.median_diff,
                                "ci_low": d.ci_low, "ci_high": d.ci_high, "ci_level": level, "p_improvement": d.p_improvement,
                                "p_ci_low": d.p_ci_low, "p_ci_high": d.p_ci_high})  # fmt: skip
    return out


def pooled_tables(pools_: list[Pool], summary: list[dict], paired: list[dict], reference: str) -> tuple[list[DisplayTable], list[DisplayTable]]:
    """Per team: the pooled table (mean over seeds, Δ, P(better), intervals), and the per-seed Δ table."""
    stats = {(r["team"], r["controller"], r["metric"], r["seed"]): r for r in summary}
    diffs = {(r["team"], r["controller"], r["metric"], r["seed"]): r for r in paired}
    ref_name = controller_name(reference)
    pooled, per_seed = [], []
    for pool in pools_:
        controllers = pool.controllers(reference)
        compared = [c for c in controllers[1:] if (pool.label, c, METRIC_COLUMNS[0], POOLED) in diffs]
        cols = ["metric", "controller", "seeds", "mean", "95% CI"] + (["Δ mean", "95% CI", "P(better)", "95% CI"] if compared else [])
        rows, seed_rows = [], []
        for metric in METRIC_COLUMNS:
            info = METRICS[metric]
            for k, c in enumerate(controllers):
                s = stats[(pool.label, c, metric, POOLED)]
                row = [info.short if k == 0 else "", controller_name(c), str(s["seeds"]), info.show(s["mean"]), f"{info.show(s['ci_low'])}, {info.show(s['ci_high'])}"]
                d = diffs.get((pool.label, c, metric, POOLED))
                if compared:
                    row += ["", "", "", ""] if d is None else [
                        info.show_diff(d["mean_diff"]), f"{info.show_diff(d['ci_low'])}, {info.show_diff(d['ci_high'])}",
                        f"{d['p_improvement']:.2f}", f"{d['p_ci_low']:.2f}, {d['p_ci_high']:.2f}",
                    ]  # fmt: skip
                rows.append(row)
            first = len(seed_rows)
            for c in compared:
                for d in (diffs[k] for t in pool.teams if (k := (pool.label, c, metric, t.seed)) in diffs):
                    seed_rows.append([
                        info.short if len(seed_rows) == first else "", controller_name(c), str(d["seed"]), str(d["n_pairs"]),
                        info.show(d["controller_mean"]), info.show(d["reference_mean"]), info.show_diff(d["mean_diff"]),
                        f"{info.show_diff(d['ci_low'])}, {info.show_diff(d['ci_high'])}", f"{d['p_improvement']:.2f}",
                    ])  # fmt: skip
        notes = [f"seed {t.seed}: {n}" for t in pool.teams for n in t.notes if not n.startswith(MACHINES_NOTE)]
        if note := machines_note([r for t in pool.teams for r in [*t.runs.values(), *t.train_runs.values()]]):
            notes.append(note)  # once for the pool, across its seeds
        episodes = sorted({len(t.keys) for t in pool.teams})
        n_ep = "/".join(str(n) for n in episodes)
        what = f"{n_ep} paired episodes each, Δ = controller − {ref_name}" if compared else f"{n_ep} episodes each"
        pooled.append(DisplayTable(f"{pool.label}: {len(pool.teams)} seeds × {what}; mean over seeds", cols, rows, notes))
        if seed_rows:
            seed_cols = ["metric", "controller", "seed", "pairs", "mean", f"{ref_name} mean", "Δ mean", "95% CI", "P(better)"]
            per_seed.append(DisplayTable(f"{pool.label}: per seed, Δ = controller − {ref_name}", seed_cols, seed_rows, []))
    return pooled, per_seed


def curve_band(label: str, logs: list[dict[str, np.ndarray]]) -> CurveBand:
    """Learning curves of one controller over seeds (their metrics.csv columns): per curve the mean
    over seeds and the lowest and highest seed, on the steps every seed reached (the shortest
    log's). Training curves are each seed's moving average (as drawn for one seed), greedy
    evaluations their raw values."""
    lines = {}
    for metric, _, _ in LEARNING_PANELS:
        for column in (f"charts/{metric}", f"eval/{metric}"):
            curves = []
            for log in logs:
                y = log.get(column)
                ok = np.isfinite(y) if y is not None else None
                if ok is None or not ok.any():
                    break
                x, y = log["env_steps"][ok], y[ok]
                curves.append((x, moving_average(y, max(1, int(ok.sum()) // 25)) if column.startswith("charts/") else y))
            else:
                x0, _ = min(curves, key=lambda c: c[0][-1])
                grid = x0[(x0 >= max(c[0][0] for c in curves))]
                if grid.size:
                    ys = np.stack([np.interp(grid, x, y) for x, y in curves])
                    lines[column] = (grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0))
    return CurveBand(label, len(logs), lines)
