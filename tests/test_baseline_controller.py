"""The greedy forecast-only altitude controller and its Voronoi/Lloyd waypoints."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rlhab.baseline import VoronoiController, lloyd_relaxation
from rlhab.controllers import CONTROLLERS, make_controller
from rlhab.errors import RlhabError
from rlhab.metrics import episode_metrics
from rlhab.rollout import rollout
from rlhab.sim import ASCEND, DESCEND, MAINTAIN, Simulator
from rlhab.views import ForecastView
from rlhab.winds import observation_levels_km

from baseline_helpers import hand_winds, tiny_profile

LEVELS = observation_levels_km(tiny_profile())  # 37 levels, 15..25 km, 0.2778 km apart


def _state_at(sim, x_km, y_km, alt_km, step=0):
    """The view of episodes 0.. of seed 0 with their balloons put at given places."""
    x = np.asarray(x_km, np.float64)
    state = sim.reset(0, range(x.shape[0]))
    state = replace(state, x_km=x, y_km=np.asarray(y_km, np.float64), alt_km=np.asarray(alt_km, np.float64), step=np.full(x.shape[0], step))
    return ForecastView.of(sim).at(state)


def test_climbs_or_sinks_to_the_level_whose_forecast_blows_toward_the_waypoint():
    profile = tiny_profile(agents=1)
    heading = np.full(len(LEVELS), 90.0)  # every level blows north ...
    heading[30] = 0.0  # ... except 23.33 km, which blows east
    sim = Simulator(profile, hand_winds(profile, heading))
    ctrl = VoronoiController(profile)
    # one balloon 100 km west of the centre: its waypoint is the centre (the whole disc's centroid)
    state = _state_at(sim, [[-100.0], [-100.0], [-100.0]], [[0.0], [0.0], [0.0]], [[16.0], [23.3], [24.5]])
    ctrl.reset(state, None)
    actions = ctrl.act(state, None)
    np.testing.assert_array_equal(actions[:, 0], [ASCEND, MAINTAIN, DESCEND])
    extras = ctrl.extras()
    np.testing.assert_allclose(extras["target_altitude_km"], 15.0 + 30 * 10.0 / 36, atol=1e-5)
    np.testing.assert_allclose(extras["waypoint_x_km"], 0.0, atol=1e-6)
    np.testing.assert_allclose(extras["waypoint_y_km"], 0.0, atol=1e-6)


def test_hysteresis_keeps_the_target_until_another_level_heads_clearly_better():
    profile = tiny_profile(agents=1)
    heading = np.full(len(LEVELS), 180.0)  # away from any waypoint east of the balloon
    heading[5], heading[20] = 0.0, 20.0
    sim = Simulator(profile, hand_winds(profile, heading))

    def toward(phi_deg, step):  # a balloon 80 km from the centre whose way home points at phi
        phi = np.deg2rad(phi_deg)
        return _state_at(sim, [[-80.0 * np.cos(phi)]], [[-80.0 * np.sin(phi)]], [[20.0]], step)

    ctrl = VoronoiController(profile)  # hysteresis 15 degrees
    ctrl.reset(toward(0.0, 0), None)
    ctrl.act(toward(0.0, 0), None)
    assert ctrl.extras()["target_altitude_km"][0, 0] == pytest.approx(LEVELS[5], abs=1e-5)
    ctrl.act(toward(12.0, 1), None)  # level 20 now misses by 8 deg vs 12: only 4 deg better
    assert ctrl.extras()["target_altitude_km"][0, 0] == pytest.approx(LEVELS[5], abs=1e-5)
    ctrl.act(toward(40.0, 2), None)  # 20 deg vs 40: clearly better, switch
    assert ctrl.extras()["target_altitude_km"][0, 0] == pytest.approx(LEVELS[20], abs=1e-5)

    eager = VoronoiController(tiny_profile(agents=1, **{"baseline.hysteresis_deg": 0.0}))
    eager.reset(toward(0.0, 0), None)
    eager.act(toward(0.0, 0), None)
    eager.act(toward(12.0, 1), None)
    assert eager.extras()["target_altitude_km"][0, 0] == pytest.approx(LEVELS[20], abs=1e-5)


def test_waypoints_are_lloyd_centroids_reassigned_every_interval(winds6):
    profile = tiny_profile(**{"baseline.reassign_interval_steps": 5, "baseline.lloyd_iterations": 7})
    traj = rollout(profile, winds6, VoronoiController(profile), seed=2, episodes=[0, 1])
    wx, wy = traj.extras["waypoint_x_km"], traj.extras["waypoint_y_km"]
    T = profile.episode.steps
    for t in range(T):
        k = t - t % 5  # the last re-assignment
        expected = lloyd_relaxation(np.stack([traj.x_km[:, k], traj.y_km[:, k]], -1).astype(np.float64), 150.0, 8)
        np.testing.assert_allclose(wx[:, t], expected[..., 0], atol=1e-3)
        np.testing.assert_allclose(wy[:, t], expected[..., 1], atol=1e-3)
    assert np.all(np.isnan(wx[:, T]))
    # the balloons drift, so re-assignment moves the waypoints
    assert np.abs(wx[:, 25] - wx[:, 0]).max() > 0.01


def test_controller_flies_on_the_forecast_only(winds6):
    profile = tiny_profile()
    state = Simulator(profile, winds6).reset(0, [0, 1, 2])

    def first_actions(winds):
        ctrl, now = VoronoiController(profile), ForecastView.of(Simulator(profile, winds)).at(state)
        ctrl.reset(now, None)
        return ctrl.act(now, None)

    # another truth changes nothing it sees; a different forecast changes its decisions
    calm = replace(winds6, truth=replace(winds6.truth, uv=np.zeros_like(winds6.truth.uv)))
    flipped = replace(winds6, forecast=replace(winds6.forecast, uv=-winds6.forecast.uv))
    np.testing.assert_array_equal(first_actions(calm), first_actions(winds6))
    assert not np.array_equal(first_actions(flipped), first_actions(winds6))


def test_the_registry_builds_controllers_by_name(winds6):
    profile = tiny_profile()
    assert isinstance(make_controller("greedy", profile), VoronoiController)
    assert set(CONTROLLERS) >= {"greedy", "qmix"}
    with pytest.raises(RlhabError, match=r"controller 'nope' is not known \(allowed: greedy, lookahead, qmix"):
        make_controller("nope", profile)


class _Constant:
    def __init__(self, action):
        self.name = f"constant-{action}"
        self.action = action

    def reset(self, view, observed):
        pass

    def act(self, view, observed):
        return np.full(view.x_km.shape, self.action)

    def extras(self):
        return {}


def test_baseline_keeps_the_team_inside_far_better_than_any_fixed_action(winds6):
    # six simulated hours, three balloons, eight episodes of the embedded July winds
    profile = tiny_profile(**{"episode.steps": 360})
    episodes = range(8)

    def mean_twr(ctrl):
        return np.mean([r["group_twr"] for r in episode_metrics(rollout(profile, winds6, ctrl, 0, episodes), profile)])

    baseline = mean_twr(VoronoiController(profile))
    fixed = max(mean_twr(_Constant(a)) for a in (DESCEND, MAINTAIN, ASCEND))
    assert baseline > 0.85
    assert baseline > fixed + 0.2
