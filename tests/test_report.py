"""`rlhab report --compare baseline` end to end on small real runs: files, numbers, the page in Chromium."""

import base64
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from rlhab.baseline import VoronoiController
from rlhab.cli.main import app
from rlhab.metrics import METRIC_COLUMNS
from rlhab.report.compare import SCATTERS, compare_report, report_content, write_report
from rlhab.store import Store
from report_helpers import untrained_qmix, chromium_path, load_in_chromium, make_run, make_train_run, read_csv, read_json, tiny_profile

FIGURES = [
    "learning_curves", *(s[0] for s in SCATTERS), "trajectories_3agents_six_agents", "trajectories_4agents_four_agents",
    "voronoi_partitions", "baseline_partitions_over_time_4agents",
]  # fmt: skip


@pytest.fixture(scope="module")
def built(tmp_path_factory, winds6):
    """Baseline and QMIX runs for 3 and 4 agents (40 steps, 4 episodes), a training log, and the report."""
    store = Store(tmp_path_factory.mktemp("report_home"))
    runs = {}
    for n in (3, 4):
        p = tiny_profile(n)
        runs[("baseline", n)] = make_run(store, winds6, p, VoronoiController(p), "baseline")
        runs[("qmix", n)] = make_run(store, winds6, p, untrained_qmix(p, seed=n), "evaluate")
    make_train_run(store, tiny_profile(3))
    out = tmp_path_factory.mktemp("report_out")
    result = compare_report(store, out_dir=out, resamples=2000)
    return store, runs, out, result


def test_every_figure_is_written_as_png_and_svg(built):
    out = built[2]
    for name in FIGURES:
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert ET.parse(out / f"{name}.svg").getroot().tag.endswith("svg"), name
    assert built[3].skipped == []
    assert [p.name for p in out.glob(".*")] == [".owner.json"]  # the folder's claim, and no temporary files left behind
    manifest = read_json(out / "report.json")
    assert manifest["figures"] == FIGURES and manifest["issues"] == [] and manifest["missing"] == []
    assert [t["runs"] for t in manifest["teams"]] == [
        {"baseline": str(built[1][("baseline", n)]), "qmix": str(built[1][("qmix", n)])} for n in (3, 4)
    ]


def test_the_report_is_computed_whole_before_a_file_is_written(built, tmp_path):
    store, _, out, result = built
    content = report_content(store, None, "baseline", 4, 2000, 0, 5.0, lambda stage: None)
    assert list(tmp_path.iterdir()) == []  # computing writes nothing
    assert (content.summary, content.paired, content.skipped) == (result.summary, result.paired, result.skipped)
    assert [f.name for f in content.figures] == FIGURES and content.manifest["created"] is None
    files, html_path = write_report(content, tmp_path)
    assert [f.name for f in files] == [f.name for f in result.files] and html_path == tmp_path / "report.html"
    for name in ("summary.csv", "paired.csv", "episodes.csv", "learning_curves.png"):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name
    written, before = read_json(tmp_path / "report.json"), read_json(out / "report.json")
    assert written["created"] and {**written, "created": None} == {**before, "created": None}


def test_summary_numbers_are_those_of_the_runs(built):
    _, runs, out, _ = built
    summary = read_csv(out / "summary.csv")
    assert len(summary) == 2 * 2 * len(METRIC_COLUMNS)
    for (controller, n), run_dir in runs.items():
        rows = read_json(run_dir / "episodes.json")
        for metric in METRIC_COLUMNS:
            (r,) = [s for s in summary if s["controller"] == controller and s["agents"] == str(n) and s["metric"] == metric]
            v = np.array([row[metric] for row in rows])
            assert int(r["n"]) == 4
            assert float(r["mean"]) == pytest.approx(v.mean())
            assert float(r["median"]) == pytest.approx(np.median(v))
            assert float(r["iqr"]) == pytest.approx(np.percentile(v, 75) - np.percentile(v, 25))


def test_group_twr_is_the_share_of_steps_inside_the_circle(built):
    # from the trajectories themselves: inside flags of steps 1..T averaged over balloons and episodes
    _, runs, out, _ = built
    summary = read_csv(out / "summary.csv")
    with xr.open_dataset(runs[("baseline", 4)] / "trajectories.nc") as ds:
        x, y = ds["x_km"].values[:, 1:], ds["y_km"].values[:, 1:]
    by_hand = (np.hypot(x, y) <= 150.0).mean()
    (r,) = [s for s in summary if s["controller"] == "baseline" and s["agents"] == "4" and s["metric"] == "group_twr"]
    assert float(r["mean"]) == pytest.approx(by_hand, abs=1e-6)


def test_paired_difference_is_qmix_minus_baseline_on_the_same_episodes(built):
    _, runs, out, _ = built
    paired = read_csv(out / "paired.csv")
    assert len(paired) == 2 * len(METRIC_COLUMNS)
    for n in (3, 4):
        b = read_json(runs[("baseline", n)] / "episodes.json")
        q = read_json(runs[("qmix", n)] / "episodes.json")
        assert [r["start_time"] for r in b] == [r["start_time"] for r in q]
        for metric in METRIC_COLUMNS:
            (r,) = [p for p in paired if p["agents"] == str(n) and p["metric"] == metric]
            d = np.array([qq[metric] - bb[metric] for bb, qq in zip(b, q)])
            assert int(r["n_pairs"]) == 4
            assert float(r["mean_diff"]) == pytest.approx(d.mean())
            assert d.min() - 1e-9 <= float(r["ci_low"]) <= float(r["mean_diff"]) <= float(r["ci_high"]) <= d.max() + 1e-9


def test_same_episode_same_start_for_both_controllers(built):
    runs = built[1]
    with xr.open_dataset(runs[("baseline", 3)] / "trajectories.nc") as b, xr.open_dataset(runs[("qmix", 3)] / "trajectories.nc") as q:
        for name in ("x_km", "y_km", "altitude_km"):
            np.testing.assert_array_equal(b[name].values[:, 0], q[name].values[:, 0])


def test_terminal_table_lists_every_metric_for_both_teams(built):
    tables = built[3].tables
    assert [t.title.split(":")[0] for t in tables] == ["3 agents (six_agents.yaml)", "4 agents (four_agents.yaml)"]
    for t in tables:
        assert t.columns == ["metric", "controller", "mean", "median", "IQR", "Δ mean", "95% CI"]
        assert len(t.rows) == 2 * len(METRIC_COLUMNS)


def test_html_is_self_contained_with_every_figure_embedded(built):
    out = built[2]
    html = (out / "report.html").read_text()
    for name in FIGURES:
        data = base64.b64encode((out / f"{name}.png").read_bytes()).decode()
        assert f"data:image/png;base64,{data}" in html, name
    assert "http://" not in html and "https://" not in html and "<script" not in html


@pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_report_opens_in_headless_chromium_with_every_figure_loaded(built, tmp_path):
    out = built[2]
    page = load_in_chromium(out / "report.html", tmp_path / "chromium-profile")
    assert page["title"].startswith("rlhab: Baseline and QMIX compared")
    assert len(page["images"]) == len(FIGURES)
    for img in page["images"]:
        assert img["complete"] and img["width"] > 100 and img["height"] > 100, img
    assert page["errors"] == []
    assert all(u.startswith(("file://", "data:")) for u in page["requests"]), [u[:80] for u in page["requests"]]


@pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_the_chromium_check_catches_a_broken_page(tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><head><link rel="icon" href="data:,"><title>bad</title></head><body>'
                   '<img src="missing.png"><script>console.error("boom")</script></body></html>')  # fmt: skip
    page = load_in_chromium(bad, tmp_path / "chromium-profile")
    assert page["images"][0]["width"] == 0
    assert any("boom" in e for e in page["errors"])


def test_cli_prints_the_summary_and_writes_the_report(built, monkeypatch, tmp_path):
    store, runs = built[0], built[1]
    monkeypatch.setenv("RLHAB_HOME", str(store.root))
    out = tmp_path / "cli-report"
    result = CliRunner().invoke(app, ["report", "--compare", "baseline", "--runs", str(runs[("baseline", 3)]), f"evaluate/{runs[('qmix', 3)].name}", "--out", str(out), "--bootstrap", "500"])
    assert result.exit_code == 0, result.output
    assert "3 agents (six_agents.yaml): 4 paired episodes" in result.output
    assert "group TWR (%)" in result.output and "episode reward" in result.output
    assert (out / "report.html").is_file() and (out / "trajectories_3agents_six_agents.svg").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--compare", "qmix"], "--compare qmix: the reference controller is one of baseline, lookahead"),
        (["--compare", "baseline", "--runs", "no-such-run"], "no-such-run: no such run folder"),
        (["--compare", "baseline", "--bootstrap", "5"], "--bootstrap 5: must be at least 100"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(built, monkeypatch, args, message):
    monkeypatch.setenv("RLHAB_HOME", str(built[0].root))
    result = CliRunner().invoke(app, ["report", *args])
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output


def test_cli_on_an_empty_store_names_the_commands(monkeypatch, tmp_path):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    result = CliRunner().invoke(app, ["report", "--compare", "baseline"])
    assert result.exit_code == 2 and "no baseline or evaluation runs" in result.output
