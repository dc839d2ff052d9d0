"""Local observations and the global state: sizes, bounds, hand-checked entries, forecast only."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rlhab.observe import obs_high, state_high
from rlhab.profile import load_profile
from rlhab.rewards import reward_function, team_terms
from rlhab.sim import Simulator
from rlhab.store import Store
from rlhab.winds import load_winds
from wind_builders import tiny_overrides, write_era5_like

from baseline_helpers import observer_of

R_KM = 150.0
LEVELS_KM = np.linspace(15.0, 25.0, 6)


def make_sim(tmp_path, forecast, truth=None, **overrides):
    p = load_profile("six_agents.yaml", tiny_overrides(forecast, truth, **overrides))
    return Simulator(p, load_winds(p, Store(tmp_path / "home")))


def at(sim, x_km, y_km, alt_km):
    """Episode 0 with its balloons put at given places (one value per balloon, or one for all)."""
    st = sim.reset(0, [0])
    x, y, h = (np.broadcast_to(np.asarray(a, dtype=np.float64), st.x_km.shape).copy() for a in (x_km, y_km, alt_km))
    return replace(st, x_km=x, y_km=y, alt_km=h)


@pytest.fixture(scope="module")
def westward(tmp_path_factory):
    """A forecast blowing 10 m/s due west everywhere; the truth (unused by observations) is calm."""
    tmp = tmp_path_factory.mktemp("west")
    return make_sim(tmp, write_era5_like(tmp / "west.nc", u_mps=-10.0), write_era5_like(tmp / "calm.nc"))


# ---- sizes ------------------------------------------------------------------------------------
@pytest.mark.parametrize("agents", [1, 3, 6, 11])
def test_sizes_follow_the_papers_formulas(tmp_path, agents):
    sim = make_sim(tmp_path, write_era5_like(tmp_path / "w.nc", u_mps=3.0), **{"agents": agents, "observation.levels": 37})
    ob = observer_of(sim)(sim.reset(0, range(4)))
    L = 37
    assert ob.obs.shape == (4, agents, 6 + 3 * L + 5 * (agents - 1))
    assert ob.state.shape == (4, agents * (6 + 3 * L) + 4)
    assert ob.obs.dtype == np.float32 and ob.state.dtype == np.float32
    assert obs_high(sim.profile).shape == (sim.profile.obs_size(),)
    assert state_high(sim.profile).shape == (sim.profile.state_size(),)
    if agents == 3:
        assert ob.obs.shape[-1] == 127 and ob.state.shape[-1] == 355  # the paper's figures


# ---- hand-checked entries ---------------------------------------------------------------------
def test_own_entries_by_hand(westward):
    ob = observer_of(westward)(at(westward, [75.0, 0.0, -200.0], [0.0, 75.0, 0.0], [20.0, 15.0, 25.0]))
    o = ob.obs[0]
    # [altitude, x, y, inside, distance / R, bearing to the centre / 2 pi]
    # (75, 0) km at 20 km: x (75 / 150 + 1) / 2 = 0.75; the centre lies west (270 deg) -> 0.75
    np.testing.assert_allclose(o[0, :6], [0.5, 0.75, 0.5, 1.0, 0.5, 0.75], atol=1e-6)
    # (0, 75) at 15 km: the centre lies south -> 0.5
    np.testing.assert_allclose(o[1, :6], [0.0, 0.5, 0.75, 1.0, 0.5, 0.5], atol=1e-6)
    # (-200, 0) at 25 km: outside, x clipped to 0, distance 4/3, the centre lies east -> 0.25
    np.testing.assert_allclose(o[2, :6], [1.0, 0.0, 0.5, 0.0, 200.0 / 150.0, 0.25], atol=1e-6)
    np.testing.assert_allclose(ob.team.distance_km[0], [75.0, 75.0, 200.0])
    np.testing.assert_array_equal(ob.team.inside[0], [True, True, False])


def test_wind_column_entries_by_hand(westward):
    ob = observer_of(westward)(at(westward, [75.0, 0.0, -200.0], [0.0, 75.0, 0.0], [20.0, 15.0, 25.0]))
    wind = ob.obs[0, :, 6 : 6 + 18].reshape(3, 6, 3)  # per balloon, per level: (altitude, bearing, speed)
    # the level's altitude relative to the balloon: 0.5 + (h_k - h) / (2 * 10 km)
    np.testing.assert_allclose(wind[0, :, 0], 0.5 + (LEVELS_KM - 20.0) / 20.0, atol=1e-6)
    np.testing.assert_allclose(wind[1, :, 0], [0.5, 0.6, 0.7, 0.8, 0.9, 1.0], atol=1e-6)
    np.testing.assert_allclose(wind[2, :, 0], [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], atol=1e-6)
    # angle between the wind's heading (west) and the way home / pi:
    # east of the centre it blows straight home -> 0; north of it, across -> 0.5; west, away -> 1
    np.testing.assert_allclose(wind[0, :, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(wind[1, :, 1], 0.5, atol=1e-6)
    np.testing.assert_allclose(wind[2, :, 1], 1.0, atol=1e-6)
    np.testing.assert_allclose(wind[:, :, 2], 10.0 / 30.0, atol=1e-6)  # speed / 30 m/s


@pytest.mark.parametrize("u, v, bearing", [(10.0, 0.0, 1.0), (0.0, 10.0, 0.5), (0.0, -7.0, 0.5), (-10.0, -10.0, 0.25), (-3.0, 3.0, 0.25)])
def test_relative_wind_bearing_at_75_km_east(tmp_path, u, v, bearing):
    sim = make_sim(tmp_path, write_era5_like(tmp_path / "w.nc", u_mps=u, v_mps=v))
    wind = observer_of(sim)(at(sim, [75.0, 0.0, 0.0], [0.0, 10.0, -10.0], 20.0)).obs[0, 0, 6:24].reshape(6, 3)
    np.testing.assert_allclose(wind[:, 1], bearing, atol=1e-6)
    np.testing.assert_allclose(wind[:, 2], math.hypot(u, v) / 30.0, atol=1e-6)


def test_fast_wind_speed_is_clipped_to_one(tmp_path):
    sim = make_sim(tmp_path, write_era5_like(tmp_path / "jet.nc", u_mps=45.0))
    wind = observer_of(sim)(sim.reset(0, range(3))).obs[..., 6:24].reshape(3, 3, 6, 3)
    np.testing.assert_allclose(wind[..., 2], 1.0)


def test_teammate_entries_by_hand(westward):
    ob = observer_of(westward)(at(westward, [75.0, 0.0, -200.0], [0.0, 75.0, 0.0], [20.0, 15.0, 25.0]))
    mates = ob.obs[0, :, 24:].reshape(3, 2, 5)  # per balloon, per other balloon in index order
    # [x, y, distance to me / 2R, altitude, its distance to the centre / R]
    np.testing.assert_allclose(mates[0, 0], [0.5, 0.75, math.hypot(75, 75) / 300.0, 0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(mates[0, 1], [0.0, 0.5, 275.0 / 300.0, 1.0, 4.0 / 3.0], atol=1e-6)
    np.testing.assert_allclose(mates[2, 0], [0.75, 0.5, 275.0 / 300.0, 0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(mates[2, 1], [0.5, 0.75, math.hypot(200, 75) / 300.0, 0.0, 0.5], atol=1e-6)


def test_global_state_by_hand(westward):
    st = at(westward, [75.0, 0.0, -200.0], [0.0, 75.0, 0.0], [20.0, 15.0, 25.0])
    ob = observer_of(westward)(st)
    s = ob.state[0]
    per = s[: 3 * 24].reshape(3, 24)
    # per balloon [altitude, x, y, distance, inside, bearing] + its wind column
    np.testing.assert_allclose(per[0, :6], [0.5, 0.75, 0.5, 0.5, 1.0, 0.75], atol=1e-6)
    np.testing.assert_allclose(per[2, :6], [1.0, 0.0, 0.5, 4.0 / 3.0, 0.0, 0.25], atol=1e-6)
    np.testing.assert_array_equal(per[:, 6:], ob.obs[0, :, 6:24])
    # goal (0.5, 0.5), coverage 2/3, dispersion min(106.07 km / 86.60 km, 1) = 1
    np.testing.assert_allclose(s[-4:], [0.5, 0.5, 2.0 / 3.0, 1.0], atol=1e-6)
    assert reward_function(westward.profile.reward)(ob.team)[0] == pytest.approx(10.0 * 2.0 / 3.0 + 3.0)


# ---- bounds and consistency over random episodes -----------------------------------------------
@pytest.fixture(scope="module")
def stormy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stormy")
    path = write_era5_like(
        tmp / "stormy.nc",
        u_mps=lambda t, h, la, lo: 45.0 * np.tanh((18.5 - h) / 1.5) + 5 * np.sin(3 * la + t),
        v_mps=lambda t, h, la, lo: 35.0 * np.sin(h + lo),
    )
    return make_sim(tmp, path, **{"agents": 4, "episode.steps": 40})


def _run(sim, seed, episodes, steps=40, observer=None):
    observer = observer or observer_of(sim)
    rng = np.random.default_rng(seed)
    st = sim.reset(seed, episodes)
    seen = [observer(st)]
    for _ in range(steps):
        st = sim.step(st, rng.integers(0, 3, st.x_km.shape))
        seen.append(observer(st))
    return seen, st


def test_every_value_stays_inside_the_box_bounds(stormy):
    seen, _ = _run(stormy, 0, range(32))
    hi_o, hi_s = obs_high(stormy.profile), state_high(stormy.profile)
    obs = np.stack([s.obs for s in seen])
    state = np.stack([s.state for s in seen])
    assert np.isfinite(obs).all() and np.isfinite(state).all()
    assert obs.min() >= 0.0 and (obs <= hi_o).all()
    assert state.min() >= 0.0 and (state <= hi_s).all()
    # the episodes really went places: some balloons left the circle and some distances clipped
    inside = np.stack([s.team.inside for s in seen])
    assert inside.any() and not inside.all()


def test_the_state_carries_the_rewards_team_terms(stormy):
    seen, _ = _run(stormy, 1, range(16))
    st = stormy.reset(1, range(16))
    ob = observer_of(stormy)(st)
    team = team_terms(st.x_km, st.y_km, st.alt_km, R_KM)
    np.testing.assert_array_equal(ob.team.coverage, team.coverage)
    np.testing.assert_array_equal(ob.team.dispersion, team.dispersion)
    for s in seen:
        np.testing.assert_allclose(s.state[:, -2], s.team.coverage, atol=1e-6)
        np.testing.assert_allclose(s.state[:, -1], s.team.dispersion, atol=1e-6)


def test_reward_weights_come_from_the_profile(tmp_path):
    sim = make_sim(tmp_path, write_era5_like(tmp_path / "w.nc"), **{"reward.coverage_weight": 1.0, "reward.dispersion_weight": 0.0})
    ob = observer_of(sim)(at(sim, [0.0, 10.0, 300.0], [0.0, 0.0, 0.0], 20.0))
    assert reward_function(sim.profile.reward)(ob.team)[0] == pytest.approx(2.0 / 3.0)


def test_observations_are_the_same_whatever_the_batch(stormy):
    def per_episode(episodes, idx):
        observer, seen = observer_of(stormy), []
        st = stormy.reset(5, episodes)
        acts = np.stack([np.random.default_rng(100 + i).integers(0, 3, (20, 4)) for i in episodes], axis=1)
        for k in range(20):
            st = stormy.step(st, acts[k])
            seen.append(observer(st).obs[idx])
        return np.stack(seen)

    np.testing.assert_array_equal(per_episode([3], 0), per_episode(list(range(8)), 3))
    np.testing.assert_array_equal(per_episode([3], 0), per_episode([9, 3], 1))


def test_an_observer_with_history_sees_what_a_fresh_one_sees(stormy):
    long_lived = observer_of(stormy)
    rng = np.random.default_rng(2)
    st = stormy.reset(2, range(8))
    for _ in range(40):
        st = stormy.step(st, rng.integers(0, 3, (8, 4)))
        np.testing.assert_array_equal(long_lived(st).obs, observer_of(stormy)(st).obs)


def test_observations_use_the_forecast_and_never_the_truth(tmp_path):
    fc = write_era5_like(tmp_path / "fc.nc", u_mps=lambda t, h, la, lo: 9.0 * np.tanh(18.5 - h), v_mps=2.0)
    a = make_sim(tmp_path, fc, write_era5_like(tmp_path / "t1.nc", u_mps=-30.0))
    b = make_sim(tmp_path, fc, write_era5_like(tmp_path / "t2.nc", u_mps=25.0, v_mps=-9.0))
    st = a.reset(3, range(5))
    np.testing.assert_array_equal(observer_of(a)(st).obs, observer_of(b)(st).obs)
    np.testing.assert_array_equal(observer_of(a)(st).state, observer_of(b)(st).state)
    c = make_sim(tmp_path, write_era5_like(tmp_path / "fc2.nc", u_mps=1.0))
    assert not np.array_equal(observer_of(a)(st).obs, observer_of(c)(st).obs)
