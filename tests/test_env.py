"""The PettingZoo coverage environment: API tests, spaces, determinism, infos, truncation, render."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

import rlhab
from rlhab.geometry.frame import xy_to_latlon
from rlhab.rewards import team_terms
from rlhab.sim import Simulator
from wind_builders import CENTER_LAT, CENTER_LON, tiny_overrides, write_era5_like

INFO_KEYS = {"x_km", "y_km", "lat", "lon", "altitude_km", "distance_km", "inside", "outside_data"}


@pytest.fixture(scope="module")
def winds_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("envwinds")
    return write_era5_like(
        tmp / "env.nc",
        u_mps=lambda t, h, la, lo: 12.0 * np.tanh((18.5 - h) / 1.5) + np.sin(2 * la) + 0.3 * t,
        v_mps=lambda t, h, la, lo: 4.0 * np.sin(h + lo),
    )


@pytest.fixture()
def make_env(winds_file, tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))

    def make(render_mode=None, **overrides):
        return rlhab.parallel_env(profile="six_agents.yaml", render_mode=render_mode, overrides=tiny_overrides(winds_file, **overrides))

    return make


def random_actions(env, rng):
    return {ag: int(rng.integers(0, 3)) for ag in env.agents}


# ---- PettingZoo's own API tests -------------------------------------------------------------------
def test_parallel_api_test_passes(make_env):
    parallel_api_test(make_env(), num_cycles=40)


def test_aec_api_test_passes_through_parallel_to_aec(make_env):
    api_test(parallel_to_aec(make_env()), num_cycles=40)


def test_default_six_agent_env_on_the_embedded_winds(winds6, embedded_home):
    env = rlhab.parallel_env("six_agents.yaml", winds=winds6)
    parallel_api_test(env, num_cycles=20)
    assert env.possible_agents == [f"balloon_{i}" for i in range(6)]
    assert env.observation_space("balloon_0").shape == (6 + 3 * 37 + 5 * 5,)  # 142
    assert env.state_space.shape == (6 * (6 + 3 * 37) + 4,)  # 706
    obs, infos = env.reset(seed=0)
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert env.winds.truth.synthetic and env.profile.episode.steps == 2880


# ---- spaces -------------------------------------------------------------------------------------
@pytest.mark.parametrize("agents", [1, 4, 11])
def test_agents_and_spaces(make_env, agents):
    env = make_env(agents=agents)
    assert env.possible_agents == [f"balloon_{i}" for i in range(agents)]
    L = 6
    for ag in env.possible_agents:
        assert env.action_space(ag) == spaces.Discrete(3)
        assert env.observation_space(ag).shape == (6 + 3 * L + 5 * (agents - 1),)
        assert env.observation_space(ag).dtype == np.float32
        assert env.observation_space(ag) is env.observation_space(ag)
        assert env.action_space(ag) is env.action_space(ag)
    assert env.state_space.shape == (agents * (6 + 3 * L) + 4,)
    obs, _ = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents) == set(env.agents)
    assert env.state().shape == env.state_space.shape and env.state_space.contains(env.state())


def test_observations_and_state_stay_in_their_spaces(make_env):
    env = make_env(agents=4, **{"episode.steps": 60})
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=1)
    while env.agents:
        for ag, o in obs.items():
            assert env.observation_space(ag).contains(o), ag
        assert env.state_space.contains(env.state())
        obs, *_ = env.step(random_actions(env, rng))


# ---- the episode contract ---------------------------------------------------------------------
def test_team_reward_to_every_agent_and_truncation_at_episode_steps(make_env):
    env = make_env()
    rng = np.random.default_rng(1)
    env.reset(seed=2)
    for k in range(1, 31):
        obs, rewards, terms, truncs, infos = env.step(random_actions(env, rng))
        x = np.array([infos[a]["x_km"] for a in env.possible_agents])
        y = np.array([infos[a]["y_km"] for a in env.possible_agents])
        team = team_terms(x, y, np.zeros(3), 150.0)
        expected = float(10.0 * team.coverage + 3.0 * team.dispersion)
        assert len(set(rewards.values())) == 1 and rewards["balloon_0"] == pytest.approx(expected)
        assert len(rewards) == 3 and not any(terms.values())
        assert all(truncs.values()) == (k == 30) and any(truncs.values()) == (k == 30)
        assert all(i["step"] == k for i in infos.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: 1 for a in env.possible_agents})


def test_infos_describe_each_balloon(make_env):
    env = make_env()
    _, infos = env.reset(seed=4)
    _, _, _, _, infos = env.step({a: 2 for a in env.agents})
    for ag, info in infos.items():
        assert INFO_KEYS <= set(info)
        lat, lon = xy_to_latlon(info["x_km"], info["y_km"], CENTER_LAT, CENTER_LON)
        assert (info["lat"], info["lon"]) == (pytest.approx(lat), pytest.approx(lon))
        assert info["distance_km"] == pytest.approx(np.hypot(info["x_km"], info["y_km"]))
        assert info["inside"] == (info["distance_km"] <= 150.0)
        assert 15.0 <= info["altitude_km"] <= 25.0
        assert info["outside_data"] is False


def test_env_flies_the_batched_core(make_env):
    env = make_env()
    sim = Simulator(env.profile, env.winds)
    rng = np.random.default_rng(5)
    env.reset(seed=9)
    env.reset()  # the second reset without a seed is episode 1 of seed 9
    st = sim.reset(9, [1])
    for _ in range(30):
        acts = random_actions(env, rng)
        _, _, _, _, infos = env.step(acts)
        st = sim.step(st, np.array([[acts[a] for a in env.possible_agents]]))
        np.testing.assert_array_equal([infos[a]["x_km"] for a in env.possible_agents], st.x_km[0])
        np.testing.assert_array_equal([infos[a]["altitude_km"] for a in env.possible_agents], st.alt_km[0])


def test_multi_step_determinism(make_env):
    def run(seed):
        env = make_env(**{"episode.steps": 200})
        rng = np.random.default_rng(123)
        obs, infos = env.reset(seed=seed)
        trace = [(obs, None, infos, env.state())]
        while env.agents:
            obs, rewards, _, _, infos = env.step(random_actions(env, rng))
            trace.append((obs, rewards, infos, env.state()))
        assert len(trace) == 201
        return trace

    a, b, other = run(7), run(7), run(8)
    for (oa, ra, ia, sa), (ob, rb, ib, sb) in zip(a, b):
        assert oa.keys() == ob.keys()
        for ag in oa:
            np.testing.assert_array_equal(oa[ag], ob[ag])
        assert ra == rb and ia == ib
        np.testing.assert_array_equal(sa, sb)
    assert a[-1][2] != other[-1][2]


def test_reset_with_a_seed_restarts_its_episodes(make_env):
    env = make_env()
    first = env.reset(seed=11)[1]
    second = env.reset()[1]
    assert first != second
    assert env.reset(seed=11)[1] == first and env.reset()[1] == second


def test_outside_data_is_flagged_after_drifting_out_of_a_small_file(tmp_path, monkeypatch):
    # 100 m/s east over a 4 x 4 deg file: every balloon crosses its east edge (~182 km) within an hour
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))
    gale = write_era5_like(tmp_path / "gale.nc", u_mps=100.0)
    env = rlhab.parallel_env(overrides=tiny_overrides(gale, **{"episode.steps": 120}))
    _, infos = env.reset(seed=0)
    assert not any(i["outside_data"] for i in infos.values())
    lons = [[i["lon"] for i in infos.values()]]
    while env.agents:
        _, _, _, _, infos = env.step({a: 1 for a in env.agents})
        lons.append([i["lon"] for i in infos.values()])
    assert all(i["outside_data"] for i in infos.values())
    assert all(i["lon"] > CENTER_LON + 2.0 for i in infos.values())  # past the edge, not wrapped
    assert np.all(np.diff(np.array(lons), axis=0) > 0)  # always eastward


# ---- render -------------------------------------------------------------------------------------
def test_rgb_array_render_draws_a_picture(make_env):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: 2 for a in env.agents})
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.shape[0] >= 200 and img.shape[1] >= 200
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 20  # circle, trails, markers, altitude strip, text: not blank
    assert (img.reshape(-1, 3) != 255).any(axis=1).mean() > 0.02


def test_no_render_mode_renders_nothing(make_env):
    env = make_env()
    env.reset(seed=0)
    assert env.render() is None


def test_unknown_render_mode_is_refused(make_env):
    with pytest.raises(ValueError, match="rgb_array"):
        make_env(render_mode="human")
