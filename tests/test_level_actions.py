"""`qmix.action: level` (issue 22, plan memory): a target altitude as the policy's action, steered
to at every simulator step as greedy and the planner steer (rlhab.actions, docs/learners.md)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from rlhab.actions import LevelActions, MoveActions, policy_actions
from rlhab.cli.main import app
from rlhab.controllers import make_controller
from rlhab.controllers.greedy import action_toward
from rlhab.errors import RlhabError
from rlhab.jobs import run_evaluate, run_train
from rlhab.marl.demos import _demo_env, fly_demonstrations
from rlhab.marl.qmix import QMIXConfig, Trainer
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import DEMO_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import load_profile
from rlhab.runs import load_run
from rlhab.sim import Simulator
from rlhab.views import ForecastView
from tiny import pins_profile

LEVEL = {"qmix.action": "level"}
LEVELS_KM = [15.0, 17.0, 19.0, 21.0, 23.0, 25.0]  # 6 levels over a 15-25 km band: 2 km apart


def test_level_actions_by_hand():
    """6 levels over 15-25 km and a 7th action that holds; tolerance 0.15 km."""
    space = LevelActions(np.array(LEVELS_KM), 0.15)
    assert space.n == 7
    alt = np.array([[18.0, 18.0, 18.0, 25.1]])
    held = space.decide(np.array([[0, 5, 6, 5]]), alt)
    assert held.tolist() == [[15.0, 25.0, 18.0, 25.0]]
    # 18 km toward 15: descend (0); toward 25: ascend (2); hold: maintain (1); 25.1 toward 25, within 0.15: maintain
    assert space.moves(held, alt).tolist() == [[0, 2, 1, 1]]
    assert space.moves(held, np.array([[15.1, 24.9, 18.2, 24.8]])).tolist() == [[1, 1, 0, 2]]
    # a controller's target as the nearest action: 16.1 -> 17 km (1); 18.05 -> hold 18 km (6); 24 km, a tie of 23 and 25 -> 23 (4)
    assert space.label(np.array([[16.1, 18.05, 24.0, 25.0]]), alt, None).tolist() == [[1, 6, 4, 5]]
    with pytest.raises(ValueError, match="0 .. 6"):
        space.decide(np.array([[7, 0, 0, 0]]), alt)
    move = MoveActions()
    assert move.n == 3 and move.moves(move.decide(np.array([[2, 0]]), None), None).tolist() == [[2, 0]]


def test_the_profile_makes_the_levels_from_its_band():
    profile = load_profile("six_agents.yaml", {**LEVEL, "qmix.action_levels": 6})
    lo, hi = profile.episode.altitude_km
    space = policy_actions(profile)
    assert np.allclose(space.levels_km, np.linspace(lo, hi, 6)) and space.tolerance_km == profile.baseline.altitude_tolerance_km
    assert isinstance(policy_actions(load_profile("six_agents.yaml")), MoveActions)
    assert policy_actions(profile, "move").n == 3 and policy_actions(load_profile("six_agents.yaml"), "level", 4).n == 5
    # written to profile.yaml where set, and only there
    assert {k: profile.to_dict()["qmix"][k] for k in ("action",)} == {"action": "level"}
    assert "action" not in load_profile("six_agents.yaml").to_dict()["qmix"]


def test_a_level_decision_steers_to_its_target_at_every_step(winds6):
    """One 5-step decision of the pins profile's vec env: the simulator steps it flies are those of
    `action_toward(target)` re-decided each step; a balloon sent to the top rises ~5 x 60 s x 1.8
    m/s = 0.54 km, and one that holds stays within the tolerance and one step's drift."""
    profile = pins_profile(**LEVEL)
    sim = Simulator(profile, winds6)
    env = coverage_vec_env(sim, 4, 7, profile.qmix.decision_interval_steps)
    assert env.n_actions == 7
    s0 = env.state
    actions = np.tile([5, 6, 0], (4, 1))  # the top level, hold, the bottom level
    env.step(actions)
    s, target = s0, np.stack([np.full(4, 25.0), s0.alt_km[:, 1], np.full(4, 15.0)], axis=1)
    lo, hi = profile.episode.altitude_km
    target[:, 0], target[:, 2] = hi, lo
    for _ in range(profile.qmix.decision_interval_steps):
        s = sim.step(s, action_toward(target, s.alt_km, profile.baseline.altitude_tolerance_km))
    assert np.array_equal(env.state.alt_km, s.alt_km) and np.array_equal(env.state.x_km, s.x_km)
    rose = env.state.alt_km[:, 0] - s0.alt_km[:, 0]
    far = s0.alt_km[:, 0] < hi - 0.7
    assert far.any() and np.allclose(rose[far], 0.54, atol=0.05), rose
    assert np.all(np.abs(env.state.alt_km[:, 1] - s0.alt_km[:, 1]) <= 0.15 + 0.2)


def test_demonstrations_label_the_target_nearest_the_controllers(winds6):
    """Greedy demonstrations with level actions: each row's action is the level (or hold) nearest
    greedy's target altitude at the decision's first step, and that is what the env flies."""
    profile = pins_profile(**LEVEL, **{"qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4})
    cfg = QMIXConfig.from_profile(profile, seed=3)
    tr = Trainer(cfg, coverage_vec_env(Simulator(profile, winds6), cfg.num_envs, TRAIN_SEED_OFFSET + 3, cfg.decision_interval_steps), overlap="none")
    env = _demo_env(tr, tr.venv.sim)
    start = env.state
    fly_demonstrations(tr, env)
    sim = Simulator(profile, winds6)
    greedy = make_controller("greedy", profile)
    view = ForecastView.of(sim).at(sim.reset(DEMO_SEED_OFFSET + 3, range(4)))
    greedy.reset(view, None)
    greedy.act(view, None)
    want = env.actions.label(greedy.extras()["target_altitude_km"], view.alt_km, None)
    assert np.array_equal(tr.replay.data["action"][:4].astype(np.int64), want) and np.array_equal(start.alt_km, view.alt_km)
    assert set(np.unique(tr.replay.data["action"][: tr.replay.kept])) <= set(range(7))


def test_a_level_policy_trains_evaluates_and_records_its_action(winds6, tmp_path):
    profile = pins_profile(**LEVEL, **{"qmix.action_levels": 4, "qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4,
                                       "qmix.demo_loss": "margin", "qmix.bc_pretrain_updates": 20, "qmix.dagger_rounds": 1,
                                       "qmix.total_steps": 960})  # fmt: skip
    run = run_train(profile=profile, out_dir=tmp_path / "run", winds=winds6).run_dir
    meta = json.loads((run / "run.json").read_text())
    assert meta["config"]["action"] == "level" and meta["config"]["action_levels"] == 4
    ev = run_evaluate(train_dir=run, episodes=2, seed=5, out_dir=tmp_path / "ev", winds=winds6).run_dir
    rows = load_run(ev).rows
    assert [r["episode"] for r in rows] == [0, 1] and all(0.0 <= r["group_twr"] <= 1.0 for r in rows)
    # a checkpoint whose config was edited apart from its network (5 targets + hold = 6 actions, 5 outputs) is one error
    edited = tmp_path / "edited"
    shutil.copytree(run, edited)
    sd = torch.load(edited / "checkpoints" / "best.pt", weights_only=True)
    sd["config"]["action_levels"] = 5
    torch.save(sd, edited / "checkpoints" / "best.pt")
    with pytest.raises(RlhabError, match="qmix.action level gives 6 actions but its network has 5 outputs"):
        run_evaluate(train_dir=edited, episodes=2, seed=5, out_dir=tmp_path / "ev2", winds=winds6)
    assert not (tmp_path / "ev2").exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["--set", "qmix.action=target"], ["qmix.action", "unknown action (allowed: move, level)"]),
        (["--set", "qmix.action_levels=8"], ["qmix.action_levels", "needs qmix.action level"]),
        (["--set", "qmix.action=level", "--set", "qmix.action_levels=1"], ["qmix.action_levels", "greater than or equal to 2"]),
        (["--algorithm", "mappo", "--set", "qmix.action=level"], ["qmix.action level", "only rlhab's own QMIX", "qmix.action move"]),
    ],
)
def test_a_bad_action_setting_is_one_line_and_exit_2(embedded_home, tmp_path, args, words):
    result = CliRunner().invoke(app, ["train", *args, "--steps", "10", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "r").exists()
