"""`observation.kind: waypoint`: each balloon's own Lloyd waypoint, signed wind angles to it, winds
(u, v), teammates relative to it; the same in the env, the vec envs, replay decoding and the set layout."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

import rlhab
from rlhab.baseline import VoronoiController
from rlhab.cli.main import app
from rlhab.controllers.greedy import heading_miss_rad
from rlhab.marl.set_vec import SetCoverageVecEnv
from rlhab.marl.vec import CoverageVecEnv
from rlhab.observe import LazyObserved, Observer, obs_high, signed_heading_rad, state_high
from rlhab.observe_set import SetObserver, set_obs_size, set_state_size
from rlhab.profile import load_profile
from rlhab.sim import Simulator
from rlhab.views import ForecastView

from baseline_helpers import hand_winds, tiny_profile

WAYPOINT = {"observation.kind": "waypoint"}
L = 37


def _placed(sim, x_km, y_km, alt_km):
    """The view of episodes 0.. of seed 0 with the balloons put at given places."""
    x = np.asarray(x_km, np.float64)
    state = sim.reset(0, range(x.shape[0]))
    state = replace(state, x_km=x, y_km=np.asarray(y_km, np.float64), alt_km=np.asarray(alt_km, np.float64))
    return ForecastView.of(sim).at(state)


def test_the_signed_angle_is_counter_clockwise_from_the_way_to_the_target():
    east = np.array([1.0 + 0j])
    winds = np.array([[1.0, 1j, -1j, 1 + 1j]])  # blowing east, north, south, north-east
    np.testing.assert_allclose(np.rad2deg(signed_heading_rad(winds, east)), [[0.0, 90.0, -90.0, 45.0]], atol=1e-12)


def test_a_balloon_due_west_of_its_waypoint_reads_hand_checkable_numbers():
    profile = tiny_profile(agents=1, **WAYPOINT)
    heading = np.zeros(L)  # every level blows east at 10 m/s ...
    heading[5], heading[6] = 90.0, -90.0  # ... but one blows north and one south
    sim = Simulator(profile, hand_winds(profile, heading, speed_mps=10.0))
    now = _placed(sim, [[-100.0]], [[0.0]], [[20.0]])  # alone, its waypoint is the disc's centroid: the centre
    obs = Observer(ForecastView.of(sim), profile)(now).obs[0, 0]
    assert obs.shape == (profile.obs_size(),) == (9 + 4 * L,)
    assert obs[6] * 2 * 150.0 == pytest.approx(100.0, abs=1e-4)  # 100 km to the waypoint, / 2R
    assert obs[7:9].tolist() == pytest.approx([1.0, 0.5], abs=1e-6)  # bearing 90 deg: sin 1, cos 0
    wind = obs[9:].reshape(L, 4)
    angle_deg = (wind[:, 1] - 0.5) * 360.0
    assert angle_deg[0] == pytest.approx(0.0, abs=1e-4)  # an east wind blows straight at it
    assert angle_deg[5] == pytest.approx(90.0, abs=1e-4)  # a north wind: 90 deg to its left
    assert angle_deg[6] == pytest.approx(-90.0, abs=1e-4)  # a south wind: 90 deg to its right
    # (u, v) in the region frame: 0.5 + m/s / (2 * 30 m/s); on the centre's latitude the frame is the ground
    assert wind[0, 2:].tolist() == pytest.approx([0.5 + 10 / 60, 0.5], abs=1e-6)
    assert wind[5, 2:].tolist() == pytest.approx([0.5, 0.5 + 10 / 60], abs=1e-6)
    assert wind[6, 2:].tolist() == pytest.approx([0.5, 0.5 - 10 / 60], abs=1e-6)
    assert wind[18, 0] == pytest.approx(0.5, abs=1e-6)  # 20 km is level 18: "here"


def test_teammates_are_given_relative_to_the_balloon():
    profile = tiny_profile(agents=2, **WAYPOINT)
    sim = Simulator(profile, hand_winds(profile, np.zeros(L)))
    now = _placed(sim, [[-100.0, 50.0]], [[0.0, 30.0]], [[20.0, 22.5]])
    obs = Observer(ForecastView.of(sim), profile)(now).obs[0]
    mate = obs[0, 9 + 4 * L :]  # balloon 1 as balloon 0 sees it
    assert mate.tolist() == pytest.approx(
        [0.5 + 150 / 600, 0.5 + 30 / 600, np.hypot(150, 30) / 300, 0.75, 0.5 + 2.5 / 20, np.hypot(50, 30) / 150], abs=1e-6
    )
    assert obs[1, 9 + 4 * L :][:2].tolist() == pytest.approx([0.5 - 150 / 600, 0.5 - 30 / 600], abs=1e-6)


def test_the_waypoint_is_the_greedy_baselines(winds6):
    profile = load_profile("six_agents.yaml", WAYPOINT)
    sim = Simulator(profile, winds6)
    view = ForecastView.of(sim)
    now = view.at(sim.reset(2, range(8)))
    obs = Observer(view, profile)(now).obs
    d_km = obs[..., 6].astype(np.float64) * 2 * 150.0
    wx = now.x_km + d_km * (2 * obs[..., 7] - 1)
    wy = now.y_km + d_km * (2 * obs[..., 8] - 1)
    greedy = VoronoiController(profile).assign_waypoints(now.x_km, now.y_km)
    np.testing.assert_allclose(wx, greedy[..., 0], atol=2e-3)  # float32 observation of km-scale numbers
    np.testing.assert_allclose(wy, greedy[..., 1], atol=2e-3)
    assert (obs >= 0).all() and (obs <= obs_high(profile)).all()
    # the signed angles are greedy's heading misses with a side: the level it would aim for is readable
    miss = heading_miss_rad(now, greedy[..., 0], greedy[..., 1])
    seen = np.abs(obs[..., 9 : 9 + 4 * L].reshape(*obs.shape[:2], L, 4)[..., 1] - 0.5) * 2 * np.pi
    np.testing.assert_allclose(seen, miss, atol=1e-5)
    assert (np.argmin(seen, axis=-1) == np.argmin(miss, axis=-1)).mean() > 0.95


def test_the_observation_is_built_only_when_read_and_the_paper_kind_is_eager(winds6):
    sim = Simulator(load_profile("six_agents.yaml", WAYPOINT), winds6)
    view = ForecastView.of(sim)
    lazy = Observer(view, sim.profile)(view.at(sim.reset(0, range(3))))
    assert isinstance(lazy, LazyObserved) and lazy._built is None
    assert lazy.obs is lazy.obs and lazy.state.shape == (3, sim.profile.state_size()) == (3, 6 * (9 + 4 * L) + 4)
    paper = Simulator(load_profile("six_agents.yaml"), winds6)
    assert not isinstance(Observer(ForecastView.of(paper), paper.profile)(ForecastView.of(paper).at(paper.reset(0, [0]))), LazyObserved)


def test_replay_rows_decode_to_what_the_agents_saw_and_decoding_is_a_pure_function_of_the_rows(winds6):
    sim = Simulator(tiny_profile(**{"episode.steps": 20, **WAYPOINT}), winds6)
    env = CoverageVecEnv(sim, n_envs=4, seed=1, decision_steps=5)
    seen_obs, seen_state = env.obs.copy(), env.observed.state.copy()
    out = env.step(np.random.default_rng(0).integers(0, 3, (4, 3)))
    stored = {k: np.asarray(v, dtype=np.float32) if k.endswith("_km") else v for k, v in out.rows.items()}  # as replay keeps them
    obs, state, next_obs, next_state = env.decode(stored)
    assert obs.shape == (4, 3, sim.profile.obs_size()) and state.shape == (4, sim.profile.state_size())
    np.testing.assert_allclose(obs, seen_obs, atol=1e-5)  # positions stored in float32
    np.testing.assert_allclose(state, seen_state, atol=1e-5)
    np.testing.assert_allclose(next_obs, env.obs, atol=1e-5)
    np.testing.assert_allclose(next_state, env.observed.state, atol=1e-5)
    # exactly the observer's on the stored positions, whatever else is in the batch
    view = ForecastView.of(sim)
    again = Observer(view, sim.profile)(view.placed(stored["time_s"], *(stored[k].astype(np.float64) for k in ("x_km", "y_km", "alt_km"))))
    assert np.array_equal(obs, again.obs) and np.array_equal(state, again.state)
    part = env.decode({k: v[1:3] for k, v in stored.items()})
    assert all(np.array_equal(a[1:3], b) for a, b in zip((obs, state, next_obs, next_state), part))


def test_the_set_layout_carries_the_waypoint_features_and_decodes_them(winds6):
    profile = tiny_profile(**{"episode.steps": 10, "qmix.agent_net": "set", **WAYPOINT})
    sim = Simulator(profile, winds6)
    env = SetCoverageVecEnv(sim, 4, seed=3, decision_steps=5, sizes=(2, 3))
    K = 9 + 4 * L
    assert env.obs_size == set_obs_size(L, 3, "waypoint") == K + 7 * 2 and env.state_size == set_state_size(L, 3, "waypoint")
    obs0 = env.obs.copy()
    out = env.step(np.random.default_rng(1).integers(0, 3, (4, 3)))
    obs, _, nxt, _ = env.decode(out.rows)
    np.testing.assert_allclose(obs, obs0, atol=1e-5)
    np.testing.assert_allclose(nxt, out.obs, atol=1e-5)
    # the own part is the flat waypoint layout's, for every team size
    view = ForecastView.of(sim)
    now = view.at(sim.reset(3, [0, 1]))
    flat = Observer(view, profile)(now)
    np.testing.assert_array_equal(SetObserver(view, profile, 5)(now).obs[:, :3, :K], flat.obs[..., :K])


@pytest.mark.parametrize("layout", ["flat", "set"])
def test_the_pettingzoo_env_declares_the_waypoint_spaces(winds6, embedded_home, layout):
    env = rlhab.parallel_env("six_agents.yaml", winds=winds6, overrides=WAYPOINT, layout=layout)
    obs, _ = env.reset(seed=0)
    size = (9 + 4 * L + (6 if layout == "flat" else 7) * 5,)
    assert env.observation_space("balloon_0").shape == size and all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert env.state_space.shape == (6 * (9 + 4 * L + (layout == "set")) + 4,)  # the set's blocks lead with a flag
    assert env.state_space.contains(env.state())
    for _ in range(3):
        obs, *_ = env.step({a: 2 for a in env.agents})
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    if layout == "flat":
        np.testing.assert_array_equal(state_high(env.profile), env.state_space.high)


def test_the_kind_is_validated_and_the_paper_default_leaves_profile_yaml_as_it_was(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path))
    r = CliRunner().invoke(app, ["profile", "show", "six_agents.yaml", "--set", "observation.kind=centre"])
    assert r.exit_code == 2 and r.output.count("\n") <= 1, r.output
    assert "observation.kind" in r.output and "'paper'" in r.output and "'waypoint'" in r.output
    assert "kind" not in load_profile("six_agents.yaml").to_dict()["observation"]  # profile.yaml as 0.1.0 wrote it
    waypoint = load_profile("six_agents.yaml", WAYPOINT)
    assert "kind: waypoint" in waypoint.to_yaml() and load_profile(waypoint).observation.kind == "waypoint"


@pytest.mark.slow
@pytest.mark.parametrize("agent_net", ["mlp", "set"])
def test_a_waypoint_policy_trains_and_is_evaluated_on_its_own_layout(agent_net, tmp_path, winds6, embedded_store_root):
    from rlhab.jobs import run_evaluate, run_train
    from rlhab.store import Store

    from tiny import SHORT, tiny_profile

    profile = tiny_profile(**{**SHORT, "qmix.agent_net": agent_net, **WAYPOINT})
    run = run_train(profile=profile, seed=1, out_dir=tmp_path / "train", winds=winds6, threads=1).run_dir
    assert "kind: waypoint" in (run / "profile.yaml").read_text()
    result = run_evaluate(train_dir=run, episodes=2, seed=3, out_dir=tmp_path / "eval", store=Store(embedded_store_root))
    assert len(result.rows) == 2 and all(0.0 <= r["group_twr"] <= 1.0 for r in result.rows)
