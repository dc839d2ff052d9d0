"""`qmix.demonstration_winds: truth` (issue 22): the demonstrating controller plans on the winds
that move the balloons, a privileged expert possible only in training; the policy still observes
the forecast (docs/demonstrations.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.controllers import make_controller
from rlhab.marl.demos import _demo_env, fly_demonstrations
from rlhab.marl.qmix import QMIXConfig, Trainer
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import DEMO_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import load_profile
from rlhab.sim import Simulator
from rlhab.views import ForecastView
from tiny import pins_profile

TRUTH = {"qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4, "qmix.demonstration_winds": "truth"}


def _greedy_target_km(profile, view):
    greedy = make_controller("greedy", profile)
    greedy.reset(view, None)
    move = greedy.act(view, None)
    return greedy.extras()["target_altitude_km"], move


def test_truth_demonstrations_are_the_controller_on_the_truth_winds(winds6):
    """The demonstrations' first decisions are greedy's on a view whose wind is the truth (its
    target levels are the truth grid's, not the forecast's), while the observation the rows
    carry is the forecast's, as a policy's is."""
    profile = pins_profile(**TRUTH)
    cfg = QMIXConfig.from_profile(profile, seed=3)
    tr = Trainer(cfg, coverage_vec_env(Simulator(profile, winds6), cfg.num_envs, TRAIN_SEED_OFFSET + 3, cfg.decision_interval_steps), overlap="none")
    env = _demo_env(tr, tr.venv.sim)
    first_obs = env.obs.copy()
    done = fly_demonstrations(tr, env)
    assert done["winds"] == "truth" and done["episodes"] == 4
    sim = Simulator(profile, winds6)
    forecast_view = ForecastView.of(sim).at(sim.reset(DEMO_SEED_OFFSET + 3, range(4)))
    truth_view = replace(forecast_view, forecast=winds6.truth)
    truth_target, truth_move = _greedy_target_km(profile, truth_view)
    forecast_target, _ = _greedy_target_km(profile, forecast_view)
    assert np.array_equal(tr.replay.data["action"][:4].astype(np.int64), truth_move)
    assert np.isin(truth_target, winds6.truth.alt_km).all() and not np.array_equal(truth_target, forecast_target)
    # the replay's observation is the forecast-built one the policy sees
    obs0 = tr.venv.decode({k: a[:4] for k, a in tr.replay.data.items()})[0]
    assert np.allclose(obs0, first_obs, atol=1e-5)  # decoded again from positions (float32 rounding apart)


def test_truth_winds_without_demonstrations_are_refused(embedded_home, tmp_path):
    result = CliRunner().invoke(app, ["train", "--set", "qmix.demonstration_winds=truth", "--steps", "10", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert line.startswith("error:") and "qmix.demonstration_winds" in line and "needs qmix.demonstrations greedy or lookahead" in line
    assert "\n" not in line and not (tmp_path / "r").exists()


def test_the_default_is_written_nowhere_but_is_a_setting():
    """At its default the key stays out of profile.yaml (runs are what they were), while
    `Profile.settings()` (what the report names runs apart by) holds it."""
    default, truth = load_profile("six_agents.yaml"), load_profile("six_agents_learned.yaml")
    assert "demonstration_winds" not in default.to_dict()["qmix"] and default.settings()["qmix.demonstration_winds"] == "forecast"
    assert truth.to_dict()["qmix"]["demonstration_winds"] == "truth" and truth.settings()["qmix.demonstration_winds"] == "truth"
