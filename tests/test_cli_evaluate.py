"""`rlhab evaluate`: the trained policy, decentralised, on the baseline's episodes and files."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from tiny import TINY, tiny_profile
from rlhab.cli.main import app
from rlhab.marl.policy import load_policy
from rlhab.jobs import run_train
from rlhab.observe import Observer
from rlhab.runs import load_run
from rlhab.sim import Simulator
from rlhab.views import ForecastView


@pytest.fixture(scope="module")
def trained(tmp_path_factory, winds6):
    out = tmp_path_factory.mktemp("train") / "run"
    run_train(profile=tiny_profile(), out_dir=out, winds=winds6)
    return out


def _csv(path):
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return reader.fieldnames, list(reader)


def test_evaluate_writes_what_baseline_writes_on_the_same_episodes(shared_winds, trained, tmp_path):
    ev, base = tmp_path / "eval", tmp_path / "base"
    r = CliRunner().invoke(app, ["evaluate", "--run", str(trained), "--episodes", "3", "--seed", "0", "--out", str(ev)])
    assert r.exit_code == 0, r.output
    physics = ["--set", f"agents={TINY['agents']}", "--set", f"episode.steps={TINY['episode.steps']}"]
    r = CliRunner().invoke(app, ["baseline", *physics, "--episodes", "3", "--seed", "0", "--out", str(base)])
    assert r.exit_code == 0, r.output
    (ev_cols, ev_rows), (b_cols, b_rows) = _csv(ev / "episodes.csv"), _csv(base / "episodes.csv")
    assert ev_cols == b_cols
    assert [(r["episode"], r["seed"], r["start_time"]) for r in ev_rows] == [(r["episode"], r["seed"], r["start_time"]) for r in b_rows]
    run = load_run(ev)
    assert run.meta["schema"] == 1 and run.meta["kind"] == "evaluate" and run.meta["controller"] == "qmix"
    assert run.meta["train_run"] == str(trained) and run.meta["checkpoint"] == "best"
    assert len(json.loads((ev / "episodes.json").read_text())) == 3
    with xr.open_dataset(ev / "trajectories.nc") as a, xr.open_dataset(base / "trajectories.nc") as b:
        assert a.sizes == b.sizes
        np.testing.assert_array_equal(a["x_km"][:, 0].values, b["x_km"][:, 0].values)  # the same start states
        actions = a["action"].values
    # decentralised: each balloon's first action is the policy's on its own observation, then held
    profile = tiny_profile()
    sim = Simulator(profile, shared_winds)
    view = ForecastView.of(sim)
    obs = Observer(view, profile)(view.at(sim.reset(0, [0, 1, 2]))).obs
    policy = load_policy(trained / "checkpoints" / "best.pt")
    np.testing.assert_array_equal(actions[:, 0], policy.act_batch(obs))
    k = TINY["qmix.decision_interval_steps"]
    assert (actions[:, 1:k] == actions[:, :1]).all()


def test_last_checkpoint_and_batch_size_do_not_change_the_episodes(shared_winds, trained, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["evaluate", "--run", str(trained), "--checkpoint", "last", "-n", "2", "--seed", "4"]
    assert CliRunner().invoke(app, [*args, "--out", str(a)]).exit_code == 0
    assert CliRunner().invoke(app, [*args, "--out", str(b), "--batch-size", "1"]).exit_code == 0
    assert _csv(a / "episodes.csv") == _csv(b / "episodes.csv")


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--checkpoint", "middle"], "--checkpoint middle"),
        (["--episodes", "0"], "--episodes 0"),
        (["--seed", "-1"], "--seed -1"),
        (["--device", "tpu"], "--device tpu"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(shared_winds, trained, tmp_path, args, culprit):
    r = CliRunner().invoke(app, ["evaluate", "--run", str(trained), "--out", str(tmp_path / "e"), *args])
    assert r.exit_code == 2, r.output
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("error:") and culprit in last and "Traceback" not in r.output


def test_a_folder_that_is_not_a_training_run_is_one_line(shared_winds, tmp_path):
    r = CliRunner().invoke(app, ["evaluate", "--run", str(tmp_path / "nothing")])
    assert r.exit_code == 2 and "no such folder" in r.output
    (tmp_path / "empty").mkdir()
    r = CliRunner().invoke(app, ["evaluate", "--run", str(tmp_path / "empty")])
    assert r.exit_code == 2 and "no best checkpoint (has: none)" in " ".join(r.output.split())


def test_animate_writes_the_evaluated_episode_zero_as_a_gif(shared_winds, trained, tmp_path):
    from PIL import Image

    gif = tmp_path / "qmix.gif"
    r = CliRunner().invoke(app, ["evaluate", "--run", str(trained), "-n", "2", "--out", str(tmp_path / "ev"), "--animate", str(gif)])
    assert r.exit_code == 0, r.output
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames > 1


def test_animate_needs_a_gif_name_before_anything_runs(shared_winds, trained, tmp_path):
    r = CliRunner().invoke(app, ["evaluate", "--run", str(trained), "--out", str(tmp_path / "ev"), "--animate", str(tmp_path / "a.png")])
    assert r.exit_code == 2
    assert "must end in .gif" in r.output
    assert not (tmp_path / "ev").exists()
