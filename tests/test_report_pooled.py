"""`rlhab report --compare baseline` over several training seeds: pooled means with intervals across
seeds, per-seed rows, paired differences and P(improvement), banded learning curves, `--sweep DIR`.

The study is 3 seeds x (baseline, QMIX) of a 3-agent, 40-step profile on 4 episodes each. Each
seed's runs carry real trajectories (the baseline's flight of that seed) and hand-set values:

    group TWR, baseline     0.5 + 0.1 s + 0.01 e      (seed s, episode e)
    group TWR, QMIX         baseline + D[s][e]
    episode reward, QMIX    baseline + 5               (every episode better)
    other metrics           the rollout's, the same for both (every episode a tie)
"""

import numpy as np
import pytest
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.controllers.greedy import VoronoiController
from rlhab.metrics import METRIC_COLUMNS, episode_metrics
from rlhab.report.compare import compare_report
from rlhab.report.pooled import curve_band, pooled_summary_rows, pools
from rlhab.report.select import select_runs
from rlhab.report.stats import pooled_difference, seeds_bootstrap_ci
from rlhab.report.tables import PAIRED_COLUMNS, paired_rows
from rlhab.rollout import rollout
from rlhab.runs import read_train_metrics
from rlhab.store import Store
from rlhab.sweep.spec import Trial, spec_from_arguments
from rlhab.sweep.state import open_sweep
from report_helpers import chromium_path, load_in_chromium, read_csv, read_json, tiny_profile, write_train_run, write_valued_run

SEEDS = (0, 1, 2)
EPISODES = 4
D = {0: [0.04, 0.02, 0.0, -0.02], 1: [0.03, 0.03, 0.03, 0.03], 2: [-0.01, 0.05, 0.02, 0.02]}  # QMIX - baseline, group TWR
MEAN_D = {0: 0.01, 1: 0.03, 2: 0.02}
P_BETTER = {0: (1 + 1 + 0.5 + 0) / 4, 1: 1.0, 2: 3 / 4}  # ties count half
OFFSETS = {0: 0.0, 1: 0.1, 2: 0.05}  # training curves: group TWR 0.3 + 0.02 k + offset


def base_twr(s: int) -> list[float]:
    return [0.5 + 0.1 * s + 0.01 * e for e in range(EPISODES)]


def label(job: str, s: int) -> str:
    return f"{job}/{Trial(job, 'six_agents.yaml', s, {'agents': 3}).label}"


def study_spec(seeds):
    return spec_from_arguments({"profiles": ["six_agents.yaml"], "seeds": list(seeds), "jobs": ["baseline", "train", "evaluate"],
                                "sets": {}, "grid": {"agents": [3]}, "episodes": EPISODES, "steps": None})  # fmt: skip


def write_study(sweep_dir, winds, seeds=SEEDS, failed_seed=None) -> dict:
    """Baseline, training and evaluation folders of each seed under `sweep_dir`, its sweep.json,
    and (failed_seed) a seed whose evaluate trial failed and whose other trials never ran."""
    state = open_sweep(sweep_dir, study_spec([*seeds, *([failed_seed] if failed_seed is not None else [])]))
    p = tiny_profile(3)
    base = VoronoiController(p)
    runs = {}
    for s in seeds:
        traj = rollout(p, winds, base, s, list(range(EPISODES)))
        reward = [r["episode_reward"] for r in episode_metrics(traj, p)]
        twr = base_twr(s % 3)
        train = write_train_run(sweep_dir / label("train", s), p, seed=s, offset=OFFSETS[s % 3])
        runs[("baseline", s)] = write_valued_run(sweep_dir / label("baseline", s), "baseline", "baseline", p, traj, {"group_twr": twr})
        runs[("qmix", s)] = write_valued_run(
            sweep_dir / label("evaluate", s), "evaluate", "qmix", p, traj,
            {"group_twr": [t + d for t, d in zip(twr, D[s % 3])], "episode_reward": [r + 5.0 for r in reward]},
            {"train_run": str(train), "checkpoint": "best"},
        )  # fmt: skip
        runs[("train", s)] = train
    for t in state.trials:
        if t.seed == failed_seed and t.job == "evaluate":
            state.update(t, status="failed", attempts=1, error="qmix.lr 0: must be > 0")
    return runs


@pytest.fixture(scope="module")
def study(tmp_path_factory, winds6):
    """The 3-seed study as a sweep folder (plus one failed trial), and its report built through --sweep."""
    root = tmp_path_factory.mktemp("pooled")
    runs = write_study(root / "sweep", winds6, failed_seed=9)
    out = root / "report"
    result = compare_report(Store(root / "home"), out_dir=out, resamples=2000, sweep=root / "sweep")
    return runs, out, result, root


def rows_of(path, **match):
    return [r for r in read_csv(path) if all(r[k] == str(v) for k, v in match.items())]


def test_summary_has_a_row_per_seed_and_a_pooled_row_with_the_mean_over_seeds(study):
    runs, out, _, _ = study
    summary = out / "summary.csv"
    assert list(read_csv(summary)[0])[:7] == ["team", "agents", "profile", "controller", "seed", "seeds", "run"]
    assert len(read_csv(summary)) == 2 * len(METRIC_COLUMNS) * (len(SEEDS) + 1)
    for s in SEEDS:
        (r,) = rows_of(summary, controller="baseline", metric="group_twr", seed=s)
        assert r["run"] == str(runs[("baseline", s)]) and int(r["n"]) == EPISODES and r["seeds"] == "1"
        assert float(r["mean"]) == pytest.approx(np.mean(base_twr(s)))
        assert float(r["ci_low"]) <= float(r["mean"]) <= float(r["ci_high"])
    (b,) = rows_of(summary, controller="baseline", metric="group_twr", seed="pooled")
    (q,) = rows_of(summary, controller="qmix", metric="group_twr", seed="pooled")
    assert b["run"] == "" and b["seeds"] == "3" and int(b["n"]) == 12
    assert float(b["mean"]) == pytest.approx(0.615)  # mean over seeds of 0.515, 0.615, 0.715
    assert float(q["mean"]) == pytest.approx(0.615 + 0.02)
    for r in (b, q):
        assert float(r["ci_low"]) < float(r["mean"]) < float(r["ci_high"])
        assert float(r["ci_level"]) == 0.95


def test_paired_difference_per_seed_is_the_hand_computed_one_and_pooled_is_their_mean(study):
    paired = study[1] / "paired.csv"
    for s in SEEDS:
        (r,) = rows_of(paired, controller="qmix", metric="group_twr", seed=s)
        assert r["reference"] == "baseline" and int(r["n_pairs"]) == EPISODES
        assert float(r["mean_diff"]) == pytest.approx(MEAN_D[s])
        assert float(r["reference_mean"]) == pytest.approx(np.mean(base_twr(s)))
        assert float(r["p_improvement"]) == pytest.approx(P_BETTER[s])
        assert float(r["ci_low"]) <= float(r["mean_diff"]) <= float(r["ci_high"])
    (r,) = rows_of(paired, controller="qmix", metric="group_twr", seed="pooled")
    assert r["seeds"] == "3" and int(r["n_pairs"]) == 12
    assert float(r["mean_diff"]) == pytest.approx(0.02)
    assert float(r["median_diff"]) == pytest.approx(np.median([d for s in SEEDS for d in D[s]]))
    assert float(r["p_improvement"]) == pytest.approx(np.mean(list(P_BETTER.values())))
    assert float(r["ci_low"]) < 0.02 < float(r["ci_high"])
    assert 0.0 <= float(r["p_ci_low"]) <= float(r["p_improvement"]) <= float(r["p_ci_high"]) <= 1.0


def test_every_episode_better_is_probability_one_and_every_tie_one_half(study):
    paired = study[1] / "paired.csv"
    for s in (*SEEDS, "pooled"):
        (r,) = rows_of(paired, controller="qmix", metric="episode_reward", seed=s)
        assert float(r["mean_diff"]) == pytest.approx(5.0) and float(r["ci_low"]) == pytest.approx(5.0) == float(r["ci_high"])
        assert (float(r["p_improvement"]), float(r["p_ci_low"]), float(r["p_ci_high"])) == (1.0, 1.0, 1.0)
        (tie,) = rows_of(paired, controller="qmix", metric="area_covered_pct", seed=s)
        assert (float(tie["mean_diff"]), float(tie["p_improvement"])) == (0.0, 0.5)


def test_interval_across_seeds_shrinks_with_more_seeds():
    rng = np.random.default_rng(7)
    three = [m + 0.01 * rng.standard_normal(50) for m in (0.5, 0.6, 0.7)]
    six = three + [m + 0.01 * rng.standard_normal(50) for m in (0.5, 0.6, 0.7)]
    lo3, hi3 = seeds_bootstrap_ci(three, resamples=4000, seed=1)
    lo6, hi6 = seeds_bootstrap_ci(six, resamples=4000, seed=1)
    assert lo3 < 0.6 < hi3 and lo6 < 0.6 < hi6
    assert (hi6 - lo6) < 0.8 * (hi3 - lo3)  # between-seed spread / sqrt(seeds): about 1/sqrt(2)
    # the seed stage is what makes it wide: one seed of 150 episodes gives a far narrower interval
    lo1, hi1 = seeds_bootstrap_ci([np.concatenate(three)], resamples=4000, seed=1)
    assert (hi1 - lo1) < 0.5 * (hi3 - lo3)


def test_report_interval_shrinks_with_six_seeds_of_the_same_spread(study, winds6):
    root = study[3]
    six = root / "six"
    write_study(six, winds6, seeds=(0, 1, 2, 3, 4, 5))  # seeds 3-5 repeat the values of 0-2
    width = {}
    for n, folder in ((3, root / "sweep"), (6, six)):
        sel = select_runs(Store(root / "home"), [str(p) for p in folder.glob("*/*-seed*")])
        (row,) = [r for r in pooled_summary_rows(pools(sel), "baseline", 2000) if r["seed"] == "pooled" and r["controller"] == "baseline" and r["metric"] == "group_twr"]
        assert row["seeds"] == n and row["mean"] == pytest.approx(0.615)
        width[n] = row["ci_high"] - row["ci_low"]
    assert width[6] < width[3]


def test_pooled_difference_of_one_seed_is_the_paired_difference():
    d = pooled_difference([[1.0, 2.0, 3.0]], [[2.0, 2.0, 5.0]], resamples=500)
    assert (d.n_seeds, d.n_pairs, d.mean_diff, d.median_diff, d.p_improvement) == (1, 3, 1.0, 1.0, (1 + 0.5 + 1) / 3)
    same = pooled_difference([[1.0, 2.0, 3.0]], [[2.0, 2.0, 5.0]], resamples=500)
    assert (d.ci_low, d.ci_high, d.p_ci_low) == (same.ci_low, same.ci_high, same.p_ci_low)  # seeded: reproducible


def test_learning_curves_are_the_mean_over_seeds_in_a_min_max_band(study):
    runs = study[0]
    band = curve_band("QMIX", [read_train_metrics(runs[("train", s)] / "metrics.csv") for s in SEEDS])
    steps, mean, lo, hi = band.lines["charts/group_twr"]
    k = np.arange(30)
    assert band.seeds == 3 and np.array_equal(steps, 1000.0 * (k + 1))
    np.testing.assert_allclose(mean, 0.3 + 0.02 * k + 0.05)  # offsets 0, 0.1, 0.05; 30 rows: no smoothing
    np.testing.assert_allclose(lo, 0.3 + 0.02 * k)
    np.testing.assert_allclose(hi, 0.3 + 0.02 * k + 0.1)
    steps, mean, lo, hi = band.lines["eval/group_twr"]
    assert steps.tolist() == [10000.0, 20000.0, 30000.0]
    np.testing.assert_allclose(hi - lo, 0.1)


def test_learning_curves_draw_the_references_pooled_level_across_the_panels(study):
    from rlhab.report import figures as F
    from rlhab.report.compare import reference_levels

    result = study[2]
    (level,) = reference_levels(result.selection)  # QMIX is learned: only the baseline draws a level
    # base_twr: 0.5 + 0.1 s + 0.01 e over seeds 0-2 and episodes 0-3: 0.5 + 0.1 + 0.015
    assert level.controller == "baseline" and level.values["group_twr"] == pytest.approx(0.615)
    assert level.label == "3 agents (six_agents.yaml), Baseline level"
    band = curve_band("QMIX", [read_train_metrics(study[0][("train", s)] / "metrics.csv") for s in SEEDS])
    fig = F.learning_curves_banded([band], [level])
    twr_axis = fig.axes[[m for m, _, _ in F.LEARNING_PANELS].index("group_twr")]
    flat = [ln for ln in twr_axis.lines if ln.get_label() == level.label]
    assert len(flat) == 1 and np.allclose(flat[0].get_ydata(), 61.5) and flat[0].get_linestyle() == ":"
    assert level.label in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_a_seed_with_a_shorter_log_bands_only_the_steps_every_seed_reached(study):
    logs = [read_train_metrics(study[0][("train", s)] / "metrics.csv") for s in SEEDS]
    logs[1] = {c: v[:12] for c, v in logs[1].items()}
    steps = curve_band("QMIX", logs).lines["charts/group_twr"][0]
    assert steps[-1] == 12000.0 and len(steps) == 12


def test_sweep_report_lists_the_failed_trial_and_shows_pooled_tables_and_bands(study):
    _, out, result, _ = study
    assert result.selection.pooled and [t.seed for t in result.selection.teams] == list(SEEDS)
    *never_ran, line = result.selection.missing
    assert line == f"sweep trial {label('evaluate', 9)} failed (qmix.lr 0: must be > 0); not in the report"
    assert never_ran == [f"sweep trial {label(job, 9)} is pending; not in the report (run the sweep's command again to finish it)"
                         for job in ("baseline", "train")]  # fmt: skip
    manifest = read_json(out / "report.json")
    assert [t["seed"] for t in manifest["teams"]] == list(SEEDS) and manifest["sweep"].endswith("sweep")
    assert "learning_curves" in manifest["figures"] and "trajectories_3agents_six_agents" in manifest["figures"]
    (table,) = result.tables
    assert table.title == "3 agents (six_agents.yaml): 3 seeds × 4 paired episodes each, Δ = controller − Baseline; mean over seeds"
    assert table.columns == ["metric", "controller", "seeds", "mean", "95% CI", "Δ mean", "95% CI", "P(better)", "95% CI"]
    twr_qmix = table.rows[1]
    assert twr_qmix[:4] == ["", "QMIX", "3", "63.5"] and twr_qmix[5] == "+2.0" and twr_qmix[7] == f"{np.mean(list(P_BETTER.values())):.2f}"
    (per_seed,) = result.seed_tables
    assert [r[2] for r in per_seed.rows[:3]] == ["0", "1", "2"] and [r[6] for r in per_seed.rows[:3]] == ["+1.0", "+3.0", "+2.0"]
    html = (out / "report.html").read_text()
    assert "Learning curves, mean over seeds" in html and "<h2>Per seed</h2>" in html and "two-stage (stratified)" in html
    assert "P(better)" in html and "not in the report" in html


@pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_pooled_report_opens_in_headless_chromium(study, tmp_path):
    page = load_in_chromium(study[1] / "report.html", tmp_path / "chromium-profile")
    assert page["images"] and all(i["complete"] and i["width"] > 100 for i in page["images"]) and page["errors"] == []


def test_one_seed_from_a_sweep_is_an_ordinary_single_seed_selection(study, tmp_path):
    runs = study[0]
    sel = select_runs(Store(tmp_path), [str(runs[("baseline", 1)]), str(runs[("qmix", 1)])])
    assert not sel.pooled and [t.seed for t in sel.teams] == [None]
    (r,) = [r for r in paired_rows(sel.teams, "baseline", resamples=500) if r["metric"] == "group_twr"]
    assert list(r) == PAIRED_COLUMNS and r["mean_diff"] == pytest.approx(MEAN_D[1])


def test_cli_reports_a_sweep_and_names_its_failed_trial(study, monkeypatch, tmp_path):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    result = CliRunner().invoke(app, ["report", "--compare", "baseline", "--sweep", str(study[3] / "sweep"), "--out", str(tmp_path / "r"), "--bootstrap", "200"])
    assert result.exit_code == 0, result.output
    assert "3 seeds × 4 paired episodes each" in result.output and "per seed, Δ = controller − Baseline" in result.output
    assert "missing:" in result.output and "failed (qmix.lr 0: must be > 0)" in result.output


@pytest.mark.parametrize("make, message", [
    (lambda d: None, "no sweep.json (not a sweep folder)"),
    (lambda d: open_sweep(d, study_spec([0])), "no finished trial yet (3 trials)"),
])  # fmt: skip
def test_cli_bad_sweep_folder_is_one_line_and_exit_2(make, message, monkeypatch, tmp_path):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    folder = tmp_path / "s"
    folder.mkdir()
    make(folder)
    result = CliRunner().invoke(app, ["report", "--compare", "baseline", "--sweep", str(folder)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.output.startswith("error: --sweep ") and message in result.output and len(result.output.strip().splitlines()) == 1
