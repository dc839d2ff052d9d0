"""The hybrid (`baseline.lookahead.value`): the planner adds a learned team value at each plan's end.

Its default (none) is today's planner bit for bit (the pins in test_pins.py); a value of weight 0
flies the very same actions, a heavy one other actions; the value is Q_tot in per-step reward
units; its runs are recorded apart and pair with the plain planner's; bad run folders are one line.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from tiny import tiny_profile, tiny_set_args
from rlhab.cli.main import app
from rlhab.controllers import LookaheadController
from rlhab.controllers.value import PlanEndValue, _teams, per_step_value
from rlhab.marl.actor import ACTOR_FORMAT
from rlhab.marl.policy import load_checkpoint
from rlhab.jobs import run_baseline
from rlhab.jobs.qmix_run import run_qmix
from rlhab.jobs.value import QMIXTeamValue, load_value_run
from rlhab.observe import Observer
from rlhab.profile import load_profile
from rlhab.report.select import select_runs
from rlhab.rollout import rollout
from rlhab.runs import load_run
from rlhab.sim import Simulator
from rlhab.store import Store, sha256_file
from rlhab.views import ForecastView

PLANNED = {"baseline.controller": "lookahead"}


@pytest.fixture(scope="module")
def trained(tmp_path_factory, winds6):
    out = tmp_path_factory.mktemp("train") / "run"
    run_qmix(profile=tiny_profile(), out_dir=out, winds=winds6)
    return out


def _valued(trained, weight: float, **more):
    return tiny_profile(**PLANNED, **{"baseline.lookahead.value": str(trained), "baseline.lookahead.value_weight": weight}, **more)


def _fly(profile, winds, value=None, batch_size=3):
    return rollout(profile, winds, LookaheadController(profile, value=value), 1, range(3), batch_size=batch_size).action


def test_per_step_value_by_hand():
    # Q_tot = 50 of rewards scaled by 0.01, gamma 0.99, 5 steps a decision: 50 * 0.01 / (0.01 * 5) = 10 per step
    assert per_step_value(np.array([50.0]), 0.99, 0.01, 5)[0] == pytest.approx(10.0)
    assert per_step_value(np.array([50.0]), 0.99, 0.01, 1)[0] == pytest.approx(50.0)  # Q (1 - gamma) / reward_scale


class ConstantValue:
    """A stub network: Q_tot = 7 for every team; records what it was shown."""

    layout, gamma, reward_scale, decision_steps, fingerprint = "flat", 0.9, 0.5, 2, "stub"

    def __init__(self):
        self.shapes = []

    def __call__(self, obs, state):
        self.shapes.append((obs.shape, state.shape))
        return np.full(obs.shape[0], 7.0)


def test_a_constant_value_adds_weight_times_q_in_per_step_units(winds6):
    profile = tiny_profile(**PLANNED)
    sim = Simulator(profile, winds6)
    view = ForecastView.of(sim).at(sim.reset(0, [0, 1]))
    stub = ConstantValue()
    E, A, C = 2, profile.agents, 4
    x, y, alt = (np.broadcast_to(a[..., None], (E, A, C)) for a in (view.x_km, view.y_km, view.alt_km))
    got = PlanEndValue(stub, profile, weight=3.0)(view, x, y, alt, view.time_s + 3600.0)
    np.testing.assert_allclose(got, 3.0 * 7.0 * (1 - 0.9) / (0.5 * 2))  # 4.2 for every candidate
    assert stub.shapes[0] == ((E * A * C, A, profile.obs_size()), (E * A * C, profile.state_size()))  # one call, every candidate


def test_each_candidates_team_is_that_balloon_on_it_and_the_others_on_plan_zero():
    a = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)  # [E, A, C]
    teams = _teams(a).reshape(2, 3, 4, 3)
    assert teams[1, 2, 3].tolist() == [a[1, 0, 0], a[1, 1, 0], a[1, 2, 3]]
    assert teams[0, 0, 2].tolist() == [a[0, 0, 2], a[0, 1, 0], a[0, 2, 0]]


def test_the_value_is_q_tot_of_the_greedy_actions(trained, winds6):
    sd = load_checkpoint(trained / "checkpoints" / "best.pt")
    value = QMIXTeamValue(sd, "x")
    profile = tiny_profile()
    sim = Simulator(profile, winds6)
    seen = Observer(ForecastView.of(sim), profile)(ForecastView.of(sim).at(sim.reset(0, [0, 1, 2])))
    with torch.no_grad():
        q = value.agent(torch.as_tensor(seen.obs)).max(dim=-1).values
        want = value.mixer(q, torch.as_tensor(seen.state))[:, 0].double().numpy()
    np.testing.assert_array_equal(value(seen.obs, seen.state), want)
    assert (value.gamma, value.reward_scale, value.decision_steps) == (profile.qmix.gamma, profile.qmix.reward_scale, 5)


def test_weight_zero_flies_the_plain_planner_and_a_heavy_value_changes_the_plans(trained, winds6):
    plain = _fly(tiny_profile(**PLANNED), winds6)
    zero = _valued(trained, 0.0)
    assert np.array_equal(_fly(zero, winds6, load_value_run(zero).value), plain)
    heavy = _valued(trained, 1000.0)
    valued = _fly(heavy, winds6, load_value_run(heavy).value)
    assert not np.array_equal(valued, plain)
    # deterministic and independent of the batch size, as the plain planner
    assert np.array_equal(_fly(heavy, winds6, load_value_run(heavy).value, batch_size=2), valued)


def test_a_valued_run_is_recorded_apart_and_pairs_with_the_plain_planner(shared_winds, trained, tmp_path):
    store = Store(tmp_path / "home")
    plain = run_baseline(profile=tiny_profile(**PLANNED), episodes=2, seed=3, out_dir=tmp_path / "plain", store=store)
    valued = run_baseline(profile=_valued(trained, 2.0), episodes=2, seed=3, out_dir=tmp_path / "valued", store=store)
    run = load_run(valued.run_dir)
    assert run.controller == "lookahead+value" and load_run(plain.run_dir).controller == "lookahead"
    assert run.meta["value_run"] == str(trained.resolve())
    assert run.meta["value_checkpoint_sha256"] == sha256_file(trained / "checkpoints" / "best.pt")
    assert run.meta["value_weight"] == 2.0
    sel = select_runs(store, [str(plain.run_dir), str(valued.run_dir)], reference="lookahead")
    assert not sel.issues and [t.controllers for t in sel.teams] == [["lookahead", "lookahead+value"]]
    assert len(sel.teams[0].keys) == 2


def test_value_keys_at_their_defaults_are_not_written():
    assert "value" not in tiny_profile(**PLANNED).to_dict()["baseline"]["lookahead"]


def _baseline(tmp_path, *sets):
    args = ["baseline", *tiny_set_args(**PLANNED), "-n", "1", "--out", str(tmp_path / "out")]
    for s in sets:
        args += ["--set", s]
    return CliRunner().invoke(app, args, env={"COLUMNS": "1000"})


def _copy(trained, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(trained, run)
    return run


def _refused(result, tmp_path, *words):
    lines = [line for line in result.output.strip().splitlines() if line.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and "baseline.lookahead.value" in lines[0] and "Traceback" not in result.output
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "out").exists()  # refused before any episode is flown


def test_a_missing_folder_or_one_that_is_no_training_run_is_one_line(shared_winds, tmp_path):
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={tmp_path / 'nope'}"), tmp_path, "no such folder")
    (tmp_path / "empty").mkdir()
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={tmp_path / 'empty'}"), tmp_path, "not a training run")


def test_a_run_without_best_pt_is_one_line(shared_winds, trained, tmp_path):
    run = _copy(trained, tmp_path)
    (run / "checkpoints" / "best.pt").unlink()
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={run}"), tmp_path, "no best checkpoint")


def test_a_run_of_another_team_size_or_task_is_one_line(shared_winds, trained, tmp_path):
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={trained}", "agents=4"), tmp_path, "3 balloons")
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={trained}", "observation.kind=waypoint"), tmp_path, "observation.kind")
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={trained}", "episode.steps=40"), tmp_path, "episode.steps")
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={trained}", "region.coverage_radius_km=120"), tmp_path, "region.coverage_radius_km")


def test_a_benchmarl_run_has_no_team_value(shared_winds, trained, tmp_path):
    run = _copy(trained, tmp_path)
    torch.save({"format": ACTOR_FORMAT, "algorithm": "mappo"}, run / "checkpoints" / "best.pt")
    meta = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**meta, "controller": "mappo"}))
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={run}"), tmp_path, "mappo", "no team value")


def test_keys_that_need_another_are_refused(shared_winds, trained, tmp_path):
    result = _baseline(tmp_path, "baseline.lookahead.value_weight=2")
    assert result.exit_code == 2 and "baseline.lookahead.value_weight" in result.output and "needs baseline.lookahead.value" in result.output
    result = _baseline(tmp_path, f"baseline.lookahead.value={trained}", "baseline.controller=greedy")
    assert result.exit_code == 2 and "needs baseline.controller lookahead" in result.output
    with pytest.raises(Exception, match="value_weight"):
        load_profile(tiny_profile(), {"baseline.lookahead.value_weight": -1.0})


def test_an_independent_learners_run_has_no_team_value(shared_winds, tmp_path, winds6):
    run = tmp_path / "iql"
    run_qmix(profile=tiny_profile(**{"qmix.mixer": "none"}), out_dir=run, winds=winds6)
    _refused(_baseline(tmp_path, f"baseline.lookahead.value={run}"), tmp_path, "one value per balloon")


def test_a_set_policy_of_the_waypoint_observation_values_plans_too(tmp_path, winds6):
    run, kind = tmp_path / "set-waypoint", {"qmix.agent_net": "set", "observation.kind": "waypoint"}
    run_qmix(profile=tiny_profile(**kind), out_dir=run, winds=winds6)
    plain = _fly(tiny_profile(**PLANNED, **kind), winds6)
    for weight, same in ((0.0, True), (1000.0, False)):
        valued = _valued(run, weight, **kind)
        assert np.array_equal(_fly(valued, winds6, load_value_run(valued).value), plain) is same
