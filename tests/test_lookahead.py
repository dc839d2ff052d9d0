"""The lookahead planner: forecast-only, better than greedy where greedy ignores the climb and the
wind on the way, reproducible and independent of the batch size, and reachable from the CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.controllers import CONTROLLERS, LookaheadController, VoronoiController, make_controller
from rlhab.controllers.lookahead import predict
from rlhab.observe import Observer
from rlhab.profile import load_profile
from rlhab.report.labels import controller_name
from rlhab.report.select import select_runs
from rlhab.report.tables import paired_rows
from rlhab.rollout import rollout
from rlhab.runs import load_run
from rlhab.sim import Simulator
from rlhab.store import Store
from rlhab.views import ForecastView
from rlhab.winds import WindPair, observation_levels_km

from baseline_helpers import tiny_profile, uniform_field
from report_helpers import make_run, untrained_qmix
from test_views import assert_blind

STILL = {"dynamics.descend_mps": [-2.8, 0.0], "dynamics.maintain_mps": [0.0, 0.0], "dynamics.ascend_mps": [1.8, 0.0]}


def test_the_planner_sees_only_the_forecast_view(winds6):
    profile = tiny_profile(**{"episode.steps": 40})
    sim = Simulator(profile, winds6)
    state = sim.reset(0, [0, 1])
    view = ForecastView.of(sim)
    planner = make_controller("lookahead", profile)
    assert isinstance(planner, LookaheadController) and CONTROLLERS["lookahead"] is LookaheadController
    for _ in range(35):  # past a replan (every 30 steps by default)
        now = view.at(state)
        observed = Observer(view, profile)(now)
        if state.step[0] == 0:
            planner.reset(now, observed)
        state = sim.step(state, planner.act(now, observed))
    assert_blind(planner, sim, state)
    # another truth changes nothing it decides on; another forecast does

    def first_actions(winds):
        ctrl = LookaheadController(profile)
        placed = ForecastView.of(Simulator(profile, winds)).at(state)
        ctrl.reset(placed, None)
        return ctrl.act(placed, None)

    calm = dataclasses.replace(winds6, truth=dataclasses.replace(winds6.truth, uv=np.zeros_like(winds6.truth.uv)))
    flipped = dataclasses.replace(winds6, forecast=dataclasses.replace(winds6.forecast, uv=-winds6.forecast.uv))
    np.testing.assert_array_equal(first_actions(calm), first_actions(winds6))
    assert not np.array_equal(first_actions(flipped), first_actions(winds6))


def test_predicted_positions_by_hand():
    # one level everywhere east at 10 m/s: 600 s steps move 6 km east (times the frame's scale)
    profile = tiny_profile(agents=1)
    field = uniform_field(profile, np.zeros(profile.observation.levels), 10.0)
    sim = Simulator(profile, WindPair(forecast=field, truth=field))
    state = dataclasses.replace(sim.reset(0, [0]), x_km=np.zeros((1, 1)), y_km=np.zeros((1, 1)), alt_km=np.full((1, 1), 20.0))
    plans = np.full((1, 1, 2, 3), 20.0)
    plans[0, 0, 1] = [25.0, 25.0, 25.0]  # the second candidate climbs 1.08 km per step
    steps = list(predict(ForecastView.of(sim).at(state), plans, 600.0))
    assert len(steps) == 3
    x, y = steps[-1]
    np.testing.assert_allclose(x, 18.0, rtol=1e-3)  # 3 x 6 km, both candidates (the wind is the same at every level)
    np.testing.assert_allclose(y, 0.0, atol=1e-6)


def _fly(controller, profile, winds, x_km, y_km, alt_km):
    """One episode of seed 0 from a given start, flown step by step; the balloon's (x, y) [T + 1, 2]."""
    sim = Simulator(profile, winds)
    view = ForecastView.of(sim)
    state = dataclasses.replace(sim.reset(0, [0]), x_km=np.array([[x_km]]), y_km=np.array([[y_km]]), alt_km=np.array([[alt_km]]))
    track = [(state.x_km[0, 0], state.y_km[0, 0])]
    controller.reset(view.at(state), None)
    for _ in range(profile.episode.steps):
        state = sim.step(state, controller.act(view.at(state), None))
        track.append((state.x_km[0, 0], state.y_km[0, 0]))
    return np.array(track)


def test_on_a_sheared_wind_the_planner_reaches_the_waypoint_greedy_misses():
    # One balloon 100 km west of its waypoint (the centre), at 15 km. Forecast = truth, no rate
    # noise. The bottom layer (15-15.6 km) blows 15 m/s almost at the waypoint (5 deg off); the
    # top level (25 km) blows straight at it but at 1 m/s; in between 2 m/s away from it. Greedy
    # picks the top by heading and spends 1.5 h climbing against the wind; the planner rides the
    # bottom layer.
    profile = tiny_profile(agents=1, **{"episode.steps": 360}, **STILL)
    levels = observation_levels_km(profile)
    heading = np.where(levels < 15.6, 5.0, 180.0)
    speed = np.where(levels < 15.6, 15.0, 2.0)
    heading[-1], speed[-1] = 0.0, 1.0
    field = uniform_field(profile, heading, speed)
    winds = WindPair(forecast=field, truth=field)
    planned = np.hypot(*_fly(LookaheadController(profile), profile, winds, -100.0, 0.0, 15.0).T)
    greedy = np.hypot(*_fly(VoronoiController(profile), profile, winds, -100.0, 0.0, 15.0).T)
    assert planned.min() < 15.0  # within 15 km of the waypoint ...
    assert greedy.min() > 80.0  # ... which greedy never gets within 80 km of in these 6 hours


def test_results_are_reproducible_and_independent_of_the_batch_size(winds6):
    profile = tiny_profile(**{"episode.steps": 70, "baseline.lookahead.replan_interval_steps": 20})
    a = rollout(profile, winds6, LookaheadController(profile), 1, range(5), batch_size=5)
    b = rollout(profile, winds6, LookaheadController(profile), 1, range(5), batch_size=2)
    c = rollout(profile, winds6, LookaheadController(profile), 1, [3], batch_size=1)
    for name, value in a.arrays().items():
        np.testing.assert_array_equal(value, b.arrays()[name], err_msg=name)
        np.testing.assert_array_equal(value[3:4], c.arrays()[name], err_msg=name)
    assert "extra:target_altitude_km" in a.arrays() and "extra:waypoint_x_km" in a.arrays()


def test_the_cli_flies_the_planner_into_a_baseline_run_folder(shared_winds, tmp_path):
    out = tmp_path / "run"
    args = ["baseline", "--set", "episode.steps=40", "--set", "agents=3", "--episodes", "2", "--controller", "lookahead", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    run = load_run(out)
    assert (run.meta["kind"], run.meta["controller"]) == ("baseline", "lookahead")
    assert run.profile.baseline.controller == "lookahead" and len(run.rows) == 2


@pytest.mark.parametrize(
    "setting, culprit",
    [
        ("baseline.lookahead.horizon_h=0", "baseline.lookahead.horizon_h"),
        ("baseline.lookahead.objective=nearest", "baseline.lookahead.objective"),
        ("baseline.lookahead.segments=9", "baseline.lookahead.segments"),
        ("baseline.lookahead.replan_every=3", "baseline.lookahead.replan_every"),
        ("baseline.controller=clever", "baseline.controller"),
    ],
)
def test_a_bad_lookahead_setting_is_one_line_and_status_2(shared_winds, tmp_path, setting, culprit):
    result = CliRunner().invoke(app, ["baseline", "--set", setting, "--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and culprit in lines[0], result.output
    assert not (tmp_path / "run").exists()


def test_the_report_shows_every_controller_and_compares_with_either_reference(winds6, tmp_path):
    store = Store(tmp_path / "home")
    p = tiny_profile(**{"episode.steps": 40})
    runs = {
        "baseline": make_run(store, winds6, p, VoronoiController(p), "baseline"),
        "lookahead": make_run(store, winds6, load_profile(p, {"baseline.controller": "lookahead"}), LookaheadController(p), "baseline"),
        "qmix": make_run(store, winds6, p, untrained_qmix(p), "evaluate"),
    }
    for reference in ("baseline", "lookahead"):
        sel = select_runs(store, [str(r) for r in runs.values()], reference)
        (team,) = sel.teams
        assert team.controllers[0] == reference and set(team.controllers) == set(runs) and not sel.issues
        paired = paired_rows(sel.teams, reference, resamples=200)
        assert {r["controller"] for r in paired} == set(runs) - {reference}
    assert [controller_name(c) for c in runs] == ["Baseline", "Lookahead", "QMIX"]
    # without a planner run, --compare lookahead names the command that makes one
    sel = select_runs(store, [str(runs["baseline"]), str(runs["qmix"])], "lookahead")
    assert any("no lookahead run" in m and "--controller lookahead" in m for m in sel.missing)


def test_a_plan_step_in_a_no_fly_zone_costs_as_much_as_one_outside_the_region():
    from rlhab.controllers.lookahead import OUTSIDE_WEIGHT, LookaheadController

    profile = load_profile("new_mexico.yaml", {"baseline.controller": "lookahead"})
    planner = LookaheadController(profile)
    region = planner.region
    zone = np.asarray(region.no_fly_outlines_km()[0]).mean(axis=0)  # the box's centre, inside the state
    free = zone + np.array([0.0, 80.0])  # north of the zone, still in New Mexico
    assert region.no_fly_inside(*zone) and not region.no_fly_inside(*free) and region.inside(*free)
    waypoints = np.array([[[*zone]], [[*free]]])  # each candidate sits on its own waypoint: d = 0
    x = np.array([[[zone[0]]], [[free[0]]]])
    y = np.array([[[zone[1]]], [[free[1]]]])
    score = planner._score(x, y, waypoints)
    assert score[1, 0, 0] == 0.0 and score[0, 0, 0] == -OUTSIDE_WEIGHT
