"""`rlhab baseline`: the table, the run folder, reproducible reruns, one-line errors, resume."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

import rlhab.baseline.run as baseline_run
from rlhab.baseline import VoronoiController, run_baseline
from rlhab.cli.main import app
from rlhab.controllers import CONTROLLERS
from rlhab.metrics import METRIC_COLUMNS
from rlhab.runs import load_run
from rlhab.store import Store

from baseline_helpers import tiny_profile

TINY_SETS = ["--set", "episode.steps=30", "--set", "agents=3"]


@pytest.fixture()
def shared_winds(embedded_home, winds6, monkeypatch):
    """The CLI loads the session's already-loaded embedded winds instead of reading them again."""
    monkeypatch.setattr(baseline_run, "load_winds", lambda profile, store=None: winds6)
    return winds6


def _files(run_dir):
    return {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name != "run.json"}


def test_baseline_prints_the_summary_and_writes_a_reproducible_run(shared_winds, tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS, "--episodes", "3", "--seed", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in METRIC_COLUMNS:
        assert name in result.stdout
    assert "mean ± std" in result.stdout and "episodes/min" in result.stdout
    run = load_run(out)
    assert [r["episode"] for r in run.rows] == [0, 1, 2] and {r["seed"] for r in run.rows} == {2}
    assert (run.meta["kind"], run.meta["controller"], run.meta["agents"]) == ("baseline", "baseline", 3)
    first, meta = _files(out), run.meta
    # a rerun, even with another batch size, writes the same bytes (run.json differs in time only)
    again = CliRunner().invoke(app, ["baseline", *TINY_SETS, "-n", "3", "--seed", "2", "--out", str(out), "--batch-size", "1"])
    assert again.exit_code == 0, again.output
    assert _files(out) == first
    meta2 = json.loads((out / "run.json").read_text())
    drop = ("created", "wall_s")
    assert {k: v for k, v in meta2.items() if k not in drop} == {k: v for k, v in meta.items() if k not in drop}


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--episodes", "0"], "--episodes 0"),
        (["--batch-size", "0"], "--batch-size 0"),
        (["--grid-km", "0"], "--grid-km 0"),
        (["--seed", "-1"], "--seed -1"),
        (["--set", "baseline.lloyd_iterations=-1"], "baseline.lloyd_iterations"),
        (["--set", "baseline.reassign_interval_steps=0"], "baseline.reassign_interval_steps"),
        (["--profile", "no_such_profile.yaml"], "no_such_profile.yaml"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(shared_winds, tmp_path, args, culprit):
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS, "--out", str(tmp_path / "run"), *args])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith("error:") and culprit in lines[-1]
    assert "Traceback" not in result.output
    assert not (tmp_path / "run" / "run.json").exists()


def test_out_that_is_a_file_is_refused(shared_winds, tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep me")
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS, "--out", str(target)])
    assert result.exit_code == 2 and "not a folder" in result.output
    assert target.read_text() == "keep me"


def test_default_run_folder_is_in_the_store(winds6, tmp_path):
    store = Store(tmp_path / "home")
    result = run_baseline(tiny_profile(), episodes=2, store=store, winds=winds6)
    assert result.run_dir.parent == store.runs_dir / "baseline"
    assert result.run_dir.name.startswith("six_agents-")
    assert set(result.summary) == set(METRIC_COLUMNS)


def test_an_interrupted_baseline_resumes_into_the_same_folder(winds6, tmp_path, monkeypatch):
    profile = tiny_profile()

    class CtrlC(VoronoiController):
        resets = 0

        def reset(self, view, observed):
            CtrlC.resets += 1
            if CtrlC.resets == 2:
                raise KeyboardInterrupt
            super().reset(view, observed)

    store = Store(tmp_path / "home")
    monkeypatch.setitem(CONTROLLERS, "greedy", CtrlC)
    with pytest.raises(KeyboardInterrupt):
        run_baseline(profile, episodes=3, out_dir=tmp_path / "run", batch_size=2, store=store, winds=winds6)
    assert not (tmp_path / "run" / "run.json").exists()
    assert len(list((tmp_path / "run" / ".partial").glob("batch-*.npz"))) == 1
    run_baseline(profile, episodes=3, out_dir=tmp_path / "run", batch_size=2, store=store, winds=winds6)
    assert CtrlC.resets == 3  # the resumed run flew only the second batch
    monkeypatch.undo()
    run_baseline(profile, episodes=3, out_dir=tmp_path / "fresh", store=store, winds=winds6)
    assert _files(tmp_path / "run") == _files(tmp_path / "fresh")


def test_animate_writes_episode_zero_as_a_gif(shared_winds, tmp_path):
    from PIL import Image

    gif = tmp_path / "ep0.gif"
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS, "-n", "2", "--out", str(tmp_path / "run"), "--animate", str(gif)])
    assert result.exit_code == 0, result.output
    with Image.open(gif) as im:
        assert im.n_frames == 31  # steps 0..30 of the tiny episode


def test_animate_needs_a_gif_name_before_anything_runs(shared_winds, tmp_path):
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS, "--out", str(tmp_path / "run"), "--animate", str(tmp_path / "a.png")])
    assert result.exit_code == 2 and "must end in .gif" in result.output
    assert not (tmp_path / "run").exists()


def test_ctrl_c_says_how_to_resume(shared_winds, tmp_path, monkeypatch):
    def interrupted(profile, episodes, seed, out, batch_size, grid_km, progress, started):
        started(tmp_path / "runs" / "baseline" / "six_agents-x", episodes * profile.episode.steps)
        raise KeyboardInterrupt

    monkeypatch.setattr("rlhab.baseline.run_baseline", interrupted)  # the command imports it when it runs
    result = CliRunner().invoke(app, ["baseline", *TINY_SETS])
    assert result.exit_code == 130
    assert f"--out {tmp_path / 'runs' / 'baseline' / 'six_agents-x'}" in result.output.replace("\n", "")
