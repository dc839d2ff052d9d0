"""The forecast-only view: what controllers and observations are handed, and that the truth wind
and the episodes' pre-drawn noise cannot be reached from it."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest

from rlhab.controllers import QMIXController, VoronoiController
from rlhab.observe import Observer
from rlhab.sim import Simulator
from rlhab.views import ForecastView

from baseline_helpers import hand_winds, tiny_profile

SKIP = (types.ModuleType, type, types.FunctionType, types.BuiltinFunctionType, types.MethodType, str, bytes, int, float, bool)


def reachable(root) -> dict[int, object]:
    """Every object reachable from `root` through attributes, slots, dataclass fields, containers and
    array bases (modules, classes and functions are not followed): id -> object."""
    seen: dict[int, object] = {}
    todo = [root]
    while todo:
        obj = todo.pop()
        if id(obj) in seen or obj is None or isinstance(obj, SKIP):
            continue
        seen[id(obj)] = obj
        if isinstance(obj, np.ndarray):
            todo.append(obj.base)
            continue
        if isinstance(obj, dict):
            todo += list(obj.keys()) + list(obj.values())
            continue
        if isinstance(obj, (list, tuple, set, frozenset)):
            todo += list(obj)
            continue
        if dataclasses.is_dataclass(obj):
            todo += [getattr(obj, f.name) for f in dataclasses.fields(obj)]
        for cls in type(obj).__mro__:
            todo += [getattr(obj, s) for s in getattr(cls, "__slots__", ()) if hasattr(obj, s)]
        todo += list(getattr(obj, "__dict__", {}).values())
    return seen


def assert_blind(root, sim, state) -> None:
    found = reachable(root)
    assert id(sim.winds.truth) not in found, "the truth wind field is reachable"
    assert id(sim) not in found and id(state) not in found, "the simulator or its state is reachable"
    arrays = [a for a in found.values() if isinstance(a, np.ndarray)]
    assert not any(np.shares_memory(a, state.noise) for a in arrays), "the pre-drawn noise is reachable"
    assert not any(np.shares_memory(a, sim.winds.truth.uv) for a in arrays), "the truth wind's data is reachable"


@pytest.fixture(scope="module")
def flying(winds6):
    profile = tiny_profile()
    sim = Simulator(profile, winds6)
    state = sim.step(sim.reset(0, [0, 1]), np.ones((2, 3), dtype=np.int64))
    return profile, sim, state


def test_the_truth_and_the_noise_cannot_be_reached_from_the_view(flying):
    profile, sim, state = flying
    view = ForecastView.of(sim)
    now = view.at(state)
    found = reachable(now)
    assert id(sim.winds.forecast) in found and any(a is state.x_km for a in found.values())  # the walk does reach things
    assert id(sim.winds.truth) in reachable(sim)  # ... and would find the truth where it is
    assert_blind(now, sim, state)
    # nor from the observation code and the controllers once they have flown a step
    observer = Observer(view, profile)
    observed = observer(now)
    greedy = VoronoiController(profile)
    greedy.reset(now, observed)
    greedy.act(now, observed)
    for thing in (observer, observed, greedy):
        assert_blind(thing, sim, state)


def test_the_view_is_frozen_and_holds_nothing_else(flying):
    _, sim, state = flying
    now = ForecastView.of(sim).at(state)
    assert not hasattr(now, "__dict__")
    with pytest.raises(dataclasses.FrozenInstanceError):
        now.x_km = None
    with pytest.raises(ValueError):
        now.rate_mean_mps[0] = 0.0
    np.testing.assert_array_equal(now.rate_mean_mps, [-2.8, 0.0, 1.8])
    np.testing.assert_array_equal(now.time_s, state.time_s)
    assert (now.alt_min_km, now.alt_max_km, now.dt_s, now.steps, now.n_agents) == (15.0, 25.0, 60.0, 30, 3)
    assert (now.radius_km, now.sensor_radius_km) == (150.0, 50.0)


def test_batched_forecast_lookups_by_hand():
    profile = tiny_profile(agents=1)
    heading = np.full(profile.observation.levels, 90.0)  # 10 m/s north at every level ...
    heading[-1] = 0.0  # ... east at the top (25 km)
    view = ForecastView.of(Simulator(profile, hand_winds(profile, heading)))
    shape = (4, 5, 7)  # e.g. episodes x balloons x candidate plans
    x, y, t = np.linspace(-100, 100, 140).reshape(shape), np.zeros(shape), np.full(shape, 3600.0)
    u, v, outside = view.forecast_uv(t, x, y, np.full(shape, 20.0))
    assert u.shape == shape and not outside.any()
    np.testing.assert_allclose(u, 0.0, atol=1e-5)
    np.testing.assert_allclose(v, 10.0, atol=1e-5)
    vx, vy, _ = view.forecast_velocity_kmps(t, x, y, np.full(shape, 25.0))
    lat, _ = view.latlon(x, y)
    np.testing.assert_allclose(vx, 0.01 * np.cos(np.deg2rad(35.0)) / np.cos(np.deg2rad(lat)), rtol=1e-5)  # frame scale
    np.testing.assert_allclose(vy, 0.0, atol=1e-8)
    uv, _ = view.forecast_column(t, x, y)
    assert uv.shape == (*shape, len(view.levels_km))
    np.testing.assert_allclose(uv[..., -1], 10.0, atol=1e-5)


def test_the_policy_controller_needs_only_observations_and_the_step(flying):
    profile, sim, state = flying
    view = ForecastView.of(sim)

    class Policy:
        def __init__(self):
            self.calls = 0

        def act_batch(self, obs):
            self.calls += 1
            return np.full(obs.shape[:2], self.calls % 3)

    ctrl = QMIXController(Policy(), fingerprint="fixed", decision_steps=2)
    now = view.at(state)  # step 1: not a decision step, but the first call decides
    observed = Observer(view, profile)(now)
    ctrl.reset(now, observed)
    np.testing.assert_array_equal(ctrl.act(now, observed), 1)
    np.testing.assert_array_equal(ctrl.act(now, observed), 1)  # held
    again = dataclasses.replace(now, step=now.step + 1)
    np.testing.assert_array_equal(ctrl.act(again, observed), 2)  # step 2 decides afresh
    assert_blind(ctrl, sim, state)
