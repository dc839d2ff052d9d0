"""Issue 24, defect 5: the lookahead planner's steps are bounded at load, and its arrays by planning
episodes and plans in chunks that fit PLAN_MEMORY_BYTES, with results bit-identical to one pass."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from typer.testing import CliRunner

import rlhab.controllers.lookahead as lookahead
from rlhab.cli.main import app
from rlhab.controllers import LookaheadController
from rlhab.errors import ProfileError
from rlhab.profile import load_profile
from rlhab.profile import limits
from rlhab.rollout import rollout
from rlhab.sim import Simulator
from rlhab.views import ForecastView

from baseline_helpers import tiny_profile


@pytest.mark.parametrize(("horizon_h", "plan_step_s"), [(4.0, 0.01), (4.0, 1e-300), (48.0, 1.0), (48.0, 59.9)])
def test_too_many_plan_steps_are_refused_at_load(horizon_h, plan_step_s):
    with pytest.raises(ProfileError) as err:
        load_profile("six_agents.yaml", {"baseline.lookahead.horizon_h": horizon_h, "baseline.lookahead.plan_step_s": plan_step_s})
    msg = str(err.value)
    assert msg.startswith("profile six_agents.yaml: baseline.lookahead.plan_step_s = ") and f"at most {limits.MAX_PLAN_STEPS:,}" in msg
    assert "\n" not in msg


def test_the_bound_admits_48_hours_at_60_s_and_the_cli_refuses_in_one_line(tmp_path):
    assert load_profile("six_agents.yaml", {"baseline.lookahead.horizon_h": 48, "baseline.lookahead.plan_step_s": 60}).baseline.lookahead.plan_steps() == 2880
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["baseline", "-n", "1", "--controller", "lookahead", "--set", "baseline.lookahead.plan_step_s=0.01", "--out", str(out)])
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1 and not out.exists(), result.output


def test_chunks_stay_within_the_memory_bound_for_every_setting():
    for agents in (1, 6, 64):
        for plans in (4 + 3, 216 + 3, 4096 + 3):
            for steps in (1, 24, limits.MAX_PLAN_STEPS):
                for team in (False, True):
                    rows, cols = limits.plan_chunks(4096, agents, plans, steps, team)
                    assert rows * min(cols, plans) * limits.plan_bytes(agents, steps, team) <= limits.PLAN_MEMORY_BYTES
                    assert rows >= 1 and cols >= 2
    # today's defaults (6 agents, 6 ** 3 + 3 plans, 24 steps): a batch of 128 in one pass
    assert limits.plan_chunks(128, 6, 219, 24, False) == (128, 219)
    # 64 agents, team objective: 219 plans x 24 steps x (8 x 24 + 768 + 24 x 64) B x 64 = 35.0 MB an episode: 15 at once
    assert limits.plan_bytes(64, 24, True) * 219 == 34_983_936 and limits.plan_chunks(4096, 64, 219, 24, True) == (15, 219)


@pytest.mark.parametrize("objective", ["waypoint", "team"])
@pytest.mark.parametrize("chunks", [(1, 60), (2, 219), (3, 40)])
def test_chunked_plans_are_bit_identical_to_one_pass(winds6, monkeypatch, objective, chunks):
    profile = tiny_profile(**{"episode.steps": 50, "baseline.lookahead.replan_interval_steps": 20, "baseline.lookahead.objective": objective})
    whole = rollout(profile, winds6, LookaheadController(profile), 1, range(4), batch_size=4)
    monkeypatch.setattr(lookahead, "plan_chunks", lambda *a: chunks)
    parts = rollout(profile, winds6, LookaheadController(profile), 1, range(4), batch_size=4)
    for name, value in whole.arrays().items():
        np.testing.assert_array_equal(value, parts.arrays()[name], err_msg=name)


def test_a_team_of_64_plans_within_the_bound(winds6, monkeypatch):
    """With the bound at 10 MiB, a plan for 64 balloons x 4 episodes (team objective, 4.6 MiB an
    episode by the estimate) peaks within the bound; in one pass it peaks at 13.4 MiB (measured)."""
    monkeypatch.setattr(limits, "PLAN_MEMORY_BYTES", 10 * 2**20)
    profile = load_profile("six_agents.yaml", {"agents": 64, "baseline.lookahead.objective": "team", "baseline.lookahead.altitudes": 3})
    sim = Simulator(profile, winds6)
    view = ForecastView.of(sim).at(sim.reset(0, list(range(4))))
    planner = LookaheadController(profile)
    waypoints = planner.greedy.assign_waypoints(view.x_km, view.y_km)
    planner.candidates(view, waypoints, None)  # warm the column cache outside the measurement
    tracemalloc.start()
    plan = planner.plan(view, waypoints, None)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert plan.shape == (4, 64, 24) and peak < 10 * 2**20, peak
