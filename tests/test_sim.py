"""The batched simulator: drift and vertical motion against hand computation, seeds, start draws."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from rlhab.errors import WindDataError
from rlhab.geometry.frame import KM_PER_DEG, xy_to_latlon
from rlhab.profile import load_profile
from rlhab.sim import ASCEND, DESCEND, MAINTAIN, Simulator, episode_rng
from rlhab.store import Store
from rlhab.winds import load_winds
from wind_builders import CENTER_LAT, CENTER_LON, hourly, tiny_overrides, write_era5_like

DT_S = 60.0


def make_sim(tmp_path, name="w", forecast=None, truth=None, **overrides) -> Simulator:
    """A simulator over test files (truth defaults to the forecast); overrides on top of TINY."""
    forecast = forecast or write_era5_like(tmp_path / f"{name}.nc")
    p = load_profile("six_agents.yaml", tiny_overrides(forecast, truth, **overrides))
    return Simulator(p, load_winds(p, Store(tmp_path / "home")))


def placed(sim, x_km, y_km, alt_km, episodes=1, quiet=True):
    """A fresh state with balloons put where a hand computation wants them (noise zeroed if quiet)."""
    st = sim.reset(0, range(episodes))
    shape = st.x_km.shape
    st = replace(
        st,
        x_km=np.broadcast_to(np.asarray(x_km, dtype=np.float64), shape).copy(),
        y_km=np.broadcast_to(np.asarray(y_km, dtype=np.float64), shape).copy(),
        alt_km=np.broadcast_to(np.asarray(alt_km, dtype=np.float64), shape).copy(),
    )
    return replace(st, noise=np.zeros_like(st.noise)) if quiet else st


def fly(sim, state, actions_fn, steps):
    """Trajectory [steps + 1, E, A, 3] of (x, y, alt); actions_fn(k) -> [E, A]."""
    out = [np.stack([state.x_km, state.y_km, state.alt_km], axis=-1)]
    for k in range(steps):
        state = sim.step(state, actions_fn(k))
        out.append(np.stack([state.x_km, state.y_km, state.alt_km], axis=-1))
    return np.stack(out), state


# ---- horizontal drift against hand computation ---------------------------------------------------
@pytest.fixture(scope="module")
def uniform_sim(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("uniform")
    return make_sim(tmp, forecast=write_era5_like(tmp / "uniform.nc", u_mps=10.0, v_mps=-5.0))


def test_uniform_wind_drift_by_hand(uniform_sim):
    sim, n = uniform_sim, 30
    y0 = np.array([0.0, 100.0, -120.0])
    state = placed(sim, [0.0, 40.0, -90.0], y0, 20.0)
    traj, end = fly(sim, state, lambda k: np.full((1, 3), MAINTAIN), n)
    dy = end.y_km[0] - y0
    dx = end.x_km[0] - np.array([0.0, 40.0, -90.0])
    # dy = v dt n = -5 m/s * 60 s * 30 / 1000 = -9 km
    np.testing.assert_allclose(dy, -9.0, atol=1e-6)
    # dx = u dt n cos(lat0) / cos(lat): the frame's x is km at the centre's latitude; near the
    # centre ~ u dt n = 18 km, at y = 100 km (35.9 N) 18 * cos(35) / cos(35.9) = 18.2 km
    lat_mid = CENTER_LAT + (y0 + dy / 2) / KM_PER_DEG
    np.testing.assert_allclose(dx, 18.0 * np.cos(np.deg2rad(CENTER_LAT)) / np.cos(np.deg2rad(lat_mid)), atol=2e-4)
    assert dx[0] == pytest.approx(18.0, abs=0.01)
    assert dx[1] == pytest.approx(18.20, abs=0.01)
    # over the ground the balloon went exactly u dt n = 18 km east: the longitude change times
    # the length of a degree of longitude at its (mid) latitude
    lat0, lon0 = xy_to_latlon(traj[0, 0, :, 0], traj[0, 0, :, 1], CENTER_LAT, CENTER_LON)
    lat1, lon1 = xy_to_latlon(traj[-1, 0, :, 0], traj[-1, 0, :, 1], CENTER_LAT, CENTER_LON)
    ground_east_km = (lon1 - lon0) * KM_PER_DEG * np.cos(np.deg2rad((lat0 + lat1) / 2))
    np.testing.assert_allclose(ground_east_km, 18.0, atol=1e-3)


def test_drift_is_the_same_at_every_altitude_in_a_uniform_wind(uniform_sim):
    sim = uniform_sim
    state = placed(sim, 0.0, 0.0, [15.0, 20.0, 25.0])
    _, end = fly(sim, state, lambda k: np.array([[DESCEND, MAINTAIN, ASCEND]]), 10)
    np.testing.assert_allclose(end.x_km[0], end.x_km[0, 0], atol=1e-9)
    np.testing.assert_allclose(end.y_km[0], -3.0, atol=1e-6)


def test_rk2_uses_the_midpoint_altitude_in_a_sheared_wind(tmp_path):
    # u = 2 m/s per km above 15 km; one ascend step at 1.8 m/s from 20 km:
    # midpoint altitude 20 + 1.8 * 30 / 1000 = 20.054 km -> u = 10.108 m/s -> dx = 0.60648 km
    # (Euler at the start would give 0.600 km, the end altitude 0.61296 km)
    sim = make_sim(tmp_path, forecast=write_era5_like(tmp_path / "shear.nc", u_mps=lambda t, h, la, lo: 2.0 * (h - 15.0)))
    state = placed(sim, 0.0, 0.0, [20.0, 24.99, 20.0])
    end = sim.step(state, np.array([[ASCEND, ASCEND, DESCEND]]))
    assert end.x_km[0, 0] == pytest.approx(0.60648, abs=1e-5)
    assert end.alt_km[0, 0] == pytest.approx(20.108, abs=1e-12)
    # near the top the midpoint is clipped to 25 km: u = 20 m/s -> 1.2 km
    assert end.x_km[0, 1] == pytest.approx(1.2, abs=1e-5)
    assert end.alt_km[0, 1] == 25.0
    # descending at 2.8 m/s: midpoint 19.916 km -> u = 9.832 m/s -> 0.58992 km
    assert end.x_km[0, 2] == pytest.approx(0.58992, abs=1e-5)


def test_rk2_uses_the_midpoint_time_in_a_changing_wind(tmp_path):
    # u = 2 m/s per hour since the file starts; a 60 s step from t0 uses u(t0 + 30 s)
    sim = make_sim(tmp_path, forecast=write_era5_like(tmp_path / "ramp.nc", u_mps=lambda t, h, la, lo: 2.0 * t))
    state = placed(sim, 0.0, 0.0, 20.0)
    t0_h = (state.start_time_s[0] - sim.winds.truth.time_s[0]) / 3600.0
    end = sim.step(state, np.full((1, 3), MAINTAIN))
    np.testing.assert_allclose(end.x_km[0], 2.0 * (t0_h + 30.0 / 3600.0) * DT_S / 1000.0, atol=1e-6)
    assert end.time_s[0] == state.time_s[0] + DT_S


def test_the_forecast_never_moves_a_balloon(tmp_path):
    truth = write_era5_like(tmp_path / "truth.nc", u_mps=lambda t, h, la, lo: 8.0 * np.tanh((18.5 - h) / 1.5) + t, v_mps=lambda t, h, la, lo: 2.0 * np.sin(h))
    calm = write_era5_like(tmp_path / "calm.nc", u_mps=0.0)
    wild = write_era5_like(tmp_path / "wild.nc", u_mps=-40.0, v_mps=lambda t, h, la, lo: 30.0 * np.cos(3 * h) * lat_sign(la))
    a = make_sim(tmp_path, forecast=calm, truth=truth)
    b = make_sim(tmp_path, forecast=wild, truth=truth)
    assert not np.array_equal(a.winds.forecast.uv, b.winds.forecast.uv)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, (30, 8, 3))
    ta, _ = fly(a, a.reset(4, range(8)), lambda k: actions[k], 30)
    tb, _ = fly(b, b.reset(4, range(8)), lambda k: actions[k], 30)
    np.testing.assert_array_equal(ta, tb)
    assert np.abs(ta[-1, ..., 0] - ta[0, ..., 0]).max() > 1.0  # the truth did move them


def lat_sign(lat):
    return np.sign(lat - 35.0) + 0.5


# ---- vertical motion --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "action, start_km, mean_mps, std_mps",
    [(ASCEND, 20.0, 1.80, 0.14), (DESCEND, 21.0, -2.80, 0.30), (MAINTAIN, 20.0, 0.00, 1.25)],
)
def test_vertical_rates_follow_the_shabv_distributions(uniform_sim, action, start_km, mean_mps, std_mps):
    sim = uniform_sim
    state = placed(sim, 0.0, 0.0, start_km, episodes=100, quiet=False)
    traj, _ = fly(sim, state, lambda k: np.full((100, 3), action), 30)
    assert traj[..., 2].min() > 15.0 and traj[..., 2].max() < 25.0  # no clipping in this test
    rates = np.diff(traj[..., 2], axis=0) * 1000.0 / DT_S  # [30, 100, 3] m/s, 9,000 draws
    n = rates.size
    assert rates.mean() == pytest.approx(mean_mps, abs=4 * std_mps / np.sqrt(n))
    assert rates.std() == pytest.approx(std_mps, rel=0.05)
    # every step and balloon draws anew: no correlation from step to step or between balloons
    assert abs(np.corrcoef(rates[:-1].ravel(), rates[1:].ravel())[0, 1]) < 0.05
    assert abs(np.corrcoef(rates[..., 0].ravel(), rates[..., 1].ravel())[0, 1]) < 0.05


def test_ascend_climbs_about_108_m_per_minute(uniform_sim):
    sim = uniform_sim
    state = placed(sim, 0.0, 0.0, 18.0)
    end = sim.step(state, np.full((1, 3), ASCEND))
    np.testing.assert_allclose((end.alt_km - 18.0) * 1000.0, 108.0, atol=1e-9)  # 1.8 m/s * 60 s


def test_altitude_is_clipped_to_the_band(uniform_sim):
    sim = uniform_sim
    state = placed(sim, 0.0, 0.0, [24.95, 15.05, 25.0])
    s1 = sim.step(state, np.array([[ASCEND, DESCEND, ASCEND]]))
    np.testing.assert_array_equal(s1.alt_km[0], [25.0, 15.0, 25.0])
    s2 = sim.step(s1, np.array([[ASCEND, DESCEND, DESCEND]]))
    assert s2.alt_km[0, 0] == 25.0 and s2.alt_km[0, 1] == 15.0
    assert s2.alt_km[0, 2] == pytest.approx(25.0 - 0.168, abs=1e-12)  # leaves the ceiling at once


def test_random_flights_stay_in_the_band(uniform_sim):
    sim = uniform_sim
    rng = np.random.default_rng(1)
    traj, _ = fly(sim, sim.reset(9, range(50)), lambda k: rng.integers(0, 3, (50, 3)), 30)
    assert traj[..., 2].min() >= 15.0 and traj[..., 2].max() <= 25.0
    assert (traj[..., 2] == 25.0).any() or (traj[..., 2] == 15.0).any()  # the band was reached


def test_altitude_band_from_the_profile(tmp_path):
    sim = make_sim(tmp_path, **{"episode.altitude_km": [17.0, 21.0]})
    st = sim.reset(0, range(200))
    assert st.alt_km.min() >= 17.0 and st.alt_km.max() <= 21.0
    _, end = fly(sim, st, lambda k: np.full((200, 3), ASCEND), 30)
    assert end.alt_km.max() == 21.0


# ---- seeds: same episode, same numbers, whatever the batch ------------------------------------
@pytest.fixture(scope="module")
def varied_sim(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("varied")
    path = write_era5_like(
        tmp / "varied.nc",
        u_mps=lambda t, h, la, lo: 12.0 * np.tanh((18.5 - h) / 1.5) + 2.0 * np.sin(la * 3) + 0.5 * t,
        v_mps=lambda t, h, la, lo: 3.0 * np.sin(h + lo) - 1.0 * np.cos(t),
    )
    return make_sim(tmp, forecast=path)


def _episode_actions(i, steps=30, agents=3):
    return np.random.default_rng(1000 + int(i)).integers(0, 3, (steps, agents))


def _batch_trajectory(sim, seed, episodes):
    acts = np.stack([_episode_actions(i) for i in episodes], axis=1)  # [steps, E, A]
    traj, _ = fly(sim, sim.reset(seed, episodes), lambda k: acts[k], 30)
    return traj


def test_episode_is_bit_identical_whatever_the_batch(varied_sim):
    alone = _batch_trajectory(varied_sim, 11, [5])[:, 0]
    in_range = _batch_trajectory(varied_sim, 11, list(range(10)))[:, 5]
    mixed = _batch_trajectory(varied_sim, 11, [17, 5, 3])[:, 1]
    big = _batch_trajectory(varied_sim, 11, list(range(300)))[:, 5]  # big batches take other code paths
    np.testing.assert_array_equal(alone, in_range)
    np.testing.assert_array_equal(alone, mixed)
    np.testing.assert_array_equal(alone, big)
    # and the start draws too
    a, b = varied_sim.reset(11, [5]), varied_sim.reset(11, range(10))
    assert a.start_time_s[0] == b.start_time_s[5]
    np.testing.assert_array_equal(a.noise[0], b.noise[5])


def test_different_seeds_and_episodes_differ(varied_sim):
    a = varied_sim.reset(11, [5])
    assert not np.array_equal(a.x_km, varied_sim.reset(12, [5]).x_km)
    assert not np.array_equal(a.x_km, varied_sim.reset(11, [6]).x_km)


def test_episode_generator_is_a_function_of_seed_and_index_only():
    assert episode_rng(3, 7).random() == episode_rng(3, 7).random()
    assert episode_rng(3, 7).random() != episode_rng(7, 3).random()


def test_trajectories_are_identical_across_processes(varied_sim, tmp_path):
    here = hashlib.sha256(_batch_trajectory(varied_sim, 11, [5, 2]).tobytes()).hexdigest()
    script = textwrap.dedent(
        f"""
        import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})
        import hashlib
        from test_sim import _batch_trajectory, make_sim
        from pathlib import Path
        sim = make_sim(Path(sys.argv[1]), forecast={varied_sim.profile.winds.truth!r})
        print(hashlib.sha256(_batch_trajectory(sim, 11, [5, 2]).tobytes()).hexdigest())
        """
    )
    for hash_seed in ("0", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        out = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, env=env, timeout=120)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == here


# ---- start draws --------------------------------------------------------------------------------
def test_start_positions_are_uniform_over_the_discs_area(uniform_sim):
    st = uniform_sim.reset(0, range(3000))
    R = uniform_sim.radius_km
    r = np.hypot(st.x_km, st.y_km).ravel()
    assert r.max() <= R
    # uniform over the area: P(r <= s) = (s / R)^2, so (r / R)^2 ~ U(0, 1); angle ~ U(0, 2 pi)
    assert stats.kstest((r / R) ** 2, "uniform").pvalue > 1e-3
    theta = np.arctan2(st.y_km, st.x_km).ravel() % (2 * np.pi)
    assert stats.kstest(theta / (2 * np.pi), "uniform").pvalue > 1e-3
    assert np.mean(r <= R / 2) == pytest.approx(0.25, abs=0.02)  # a quarter of the area inside R / 2


def test_start_altitudes_are_uniform_in_the_band(uniform_sim):
    st = uniform_sim.reset(0, range(3000))
    assert st.alt_km.min() >= 15.0 and st.alt_km.max() <= 25.0
    assert stats.kstest((st.alt_km.ravel() - 15.0) / 10.0, "uniform").pvalue > 1e-3


def test_start_times_lie_in_both_fields_common_span_with_room_for_the_episode(tmp_path):
    fc = write_era5_like(tmp_path / "fc.nc", times=hourly(7, "2023-07-01T00:00"))  # 00-06 h
    tr = write_era5_like(tmp_path / "tr.nc", times=hourly(9, "2023-07-01T02:00"))  # 02-10 h
    sim = make_sim(tmp_path, forecast=fc, truth=tr, **{"episode.steps": 60})  # 1 h episodes
    st = sim.reset(0, range(400))
    t0 = (np.datetime64("2023-07-01T00:00") - np.datetime64("1970-01-01T00:00")) / np.timedelta64(1, "s")
    hours = (st.start_time_s - t0) / 3600.0
    assert set(np.unique(hours)) == {2.0, 3.0, 4.0, 5.0}  # whole hours from 02 h to 06 h - 1 h
    end = st.start_time_s + 60 * DT_S
    assert end.max() <= min(sim.winds.forecast.time_s[-1], sim.winds.truth.time_s[-1])


def test_fields_without_a_common_episode_span_are_refused(tmp_path):
    fc = write_era5_like(tmp_path / "fc.nc", times=hourly(4, "2023-07-01T00:00"))
    tr = write_era5_like(tmp_path / "tr.nc", times=hourly(4, "2023-07-01T02:00"))
    p = load_profile("six_agents.yaml", tiny_overrides(fc, tr, **{"episode.steps": 120}))
    with pytest.raises(WindDataError) as info:
        Simulator(p, load_winds(p, Store(tmp_path / "home")))
    assert str(fc) in str(info.value) and str(tr) in str(info.value) and "common time span" in str(info.value)


# ---- the step contract ------------------------------------------------------------------------
def test_step_refuses_bad_actions(uniform_sim):
    st = uniform_sim.reset(0, range(2))
    with pytest.raises(ValueError, match="shape"):
        uniform_sim.step(st, np.ones((2, 4), dtype=int))
    with pytest.raises(ValueError, match="0 \\(descend\\)"):
        uniform_sim.step(st, np.full((2, 3), 3))


def test_step_returns_a_new_state_and_counts_time(uniform_sim):
    st = uniform_sim.reset(0, range(2))
    x_before = st.x_km.copy()
    nxt = uniform_sim.step(st, np.ones((2, 3), dtype=int))
    np.testing.assert_array_equal(st.x_km, x_before)  # the old state is untouched
    np.testing.assert_array_equal(nxt.step, [1, 1])
    np.testing.assert_array_equal(nxt.time_s, st.start_time_s + DT_S)
    assert not uniform_sim.done(nxt).any()
    _, end = fly(uniform_sim, nxt, lambda k: np.ones((2, 3), dtype=int), 29)
    assert uniform_sim.done(end).all()  # 30 steps: the episode's time limit


def test_wind_is_never_wrapped_past_the_edge(tmp_path):
    # 100 m/s east for 30 min carries every balloon 180 km east, past the file's east edge
    # (106.6 W + 2 deg = 183 km): it keeps the edge wind and keeps going east, flagged outside
    sim = make_sim(tmp_path, forecast=write_era5_like(tmp_path / "gale.nc", u_mps=100.0))
    st = placed(sim, [150.0, 0.0, -150.0], 0.0, 20.0)
    traj, end = fly(sim, st, lambda k: np.full((1, 3), MAINTAIN), 30)
    assert np.all(np.diff(traj[:, 0, :, 0], axis=0) > 5.9)  # ~6 km per minute, always eastward
    assert end.outside_data[0, 0] and not end.outside_data[0, 2]
    np.testing.assert_allclose(end.x_km[0] - st.x_km[0], 180.0, rtol=1e-6)


def test_centre_longitude_in_0_360_flies_the_same(varied_sim, tmp_path):
    east = make_sim(tmp_path, forecast=varied_sim.profile.winds.truth, **{"region.center_lon": CENTER_LON + 360.0})
    assert east.lon0 == pytest.approx(253.4)
    np.testing.assert_array_equal(_batch_trajectory(east, 11, [0, 1]), _batch_trajectory(varied_sim, 11, [0, 1]))
