"""A learner for any team size: the set layout, the set network and mixers, training across team
sizes, evaluating at another size, and the coverage reward checked by hand."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test
from typer.testing import CliRunner

from tiny import SHORT, tiny_profile
from rlhab.cli.main import app
from rlhab.env import CoverageEnv
from rlhab.errors import RlhabError
from rlhab.marl import QMIXConfig, train_qmix
from rlhab.jobs import run_train
from rlhab.marl.set_networks import SetAgentNet, SetQMixer, SetVDNMixer, build_networks
from rlhab.marl.set_vec import SetCoverageVecEnv, team_sizes
from rlhab.observe_set import SetObserver, own_size, set_obs_size, set_state_size
from rlhab.errors import ProfileError
from rlhab.profile import Reward, load_profile
from rlhab.rewards import coverage_reward, footprint_share, team_terms
from rlhab.runs import load_run
from rlhab.sim import Simulator
from rlhab.views import ForecastView

L = 37  # the bundled profiles' observation levels
R_KM, r_KM = 150.0, 50.0

# TINY shrunk further: 2-4 balloons, 20-step episodes, 160 environment steps
def set_profile(**more):
    return tiny_profile(**{**SHORT, "qmix.agent_net": "set", "qmix.train_agents": [2, 4], **more})


def observer_at(winds, n: int, max_agents: int | None = None):
    profile = load_profile("six_agents.yaml", {"agents": n})
    sim = Simulator(profile, winds)
    view = ForecastView.of(sim)
    return sim, view, SetObserver(view, profile, max_agents)


# ---- the layout -----------------------------------------------------------------------------------
def test_the_set_layout_pads_to_the_maximum_and_marks_who_is_there(winds6):
    sim, view, observer = observer_at(winds6, 3, max_agents=5)
    o = observer(view.at(sim.reset(0, [0, 1])))
    K = own_size(L)
    assert o.obs.shape == (2, 5, set_obs_size(L, 5)) == (2, 5, K + 7 * 4)
    assert o.state.shape == (2, set_state_size(L, 5)) == (2, 5 * (1 + K) + 4)
    mates = o.obs[:, :, K:].reshape(2, 5, 4, 7)
    assert (mates[:, :3, :2, 0] == 1).all() and (mates[:, :3, 2:] == 0).all()  # 2 teammates, 2 padding slots
    assert (o.obs[:, 3:] == 0).all()  # rows of absent balloons
    blocks = o.state[:, :-4].reshape(2, 5, 1 + K)
    assert (blocks[:, :3, 0] == 1).all() and (blocks[:, 3:] == 0).all()
    assert o.obs.min() >= 0.0 and o.obs.max() <= 2.0


def test_a_teammates_slot_holds_its_position_relative_to_the_balloon(winds6):
    sim, view, observer = observer_at(winds6, 2)
    st = replace(sim.reset(0, [0]), x_km=np.array([[0.0, 60.0]]), y_km=np.array([[0.0, -30.0]]), alt_km=np.array([[18.0, 20.0]]))
    mate = observer(view.at(st)).obs[0, 0, own_size(L) :]
    assert mate == pytest.approx([1.0, 0.5 + 60 / 600, 0.5 - 30 / 600, math.hypot(60, 30) / 300, 0.5, 0.5 + 2 / 20, math.hypot(60, 30) / 150], abs=1e-6)


def test_the_environment_serves_the_set_layout_and_passes_pettingzoos_api_test(winds6):
    env = CoverageEnv("six_agents.yaml", overrides={"agents": 4, "episode.steps": 20}, winds=winds6, layout="set")
    parallel_api_test(env, num_cycles=25)
    obs, _ = env.reset(seed=0)
    assert env.observation_space("balloon_0").shape == (set_obs_size(L, 4),) and env.state_space.shape == (set_state_size(L, 4),)
    venv = SetCoverageVecEnv(env.sim, 1, seed=0)  # episode 0 of seed 0, as the trainer lays it out
    assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), venv.obs[0])
    assert env.state_space.contains(env.state()) and all(env.observation_space(a).contains(o) for a, o in obs.items())


# ---- the networks ---------------------------------------------------------------------------------
def test_q_of_a_balloon_does_not_change_when_its_teammates_are_reordered(winds6):
    sim, view, observer = observer_at(winds6, 6)
    st = sim.reset(0, [3])
    perm = np.array([0, 4, 2, 5, 1, 3])  # balloon 0 stays; its teammates change places
    moved = replace(st, x_km=st.x_km[:, perm], y_km=st.y_km[:, perm], alt_km=st.alt_km[:, perm])
    torch.manual_seed(0)
    net = SetAgentNet(own_size(L), 3, (32, 16))
    q = net(torch.as_tensor(observer(view.at(st)).obs))
    q_moved = net(torch.as_tensor(observer(view.at(moved)).obs))
    assert torch.allclose(q[0, 0], q_moved[0, 0], atol=1e-6)
    assert torch.allclose(q[0, perm], q_moved[0], atol=1e-6)  # every balloon keeps its own Q


@pytest.mark.parametrize("mixer", ["qmix", "vdn", "none"])
def test_one_set_network_and_mixer_run_at_2_and_16_balloons(winds6, mixer):
    cfg = QMIXConfig(agent_net="set", mixer=mixer, hidden_sizes=(32, 16), mixer_embed_dim=8)
    agent, mix = build_networks(cfg, 16, set_obs_size(L, 16), set_state_size(L, 16), 3)
    agent2, mix2 = build_networks(cfg, 2, set_obs_size(L, 2), set_state_size(L, 2), 3)
    assert [p.shape for p in agent.parameters()] == [p.shape for p in agent2.parameters()]  # no N in the parameters
    assert [p.shape for p in mix.parameters()] == [p.shape for p in mix2.parameters()]
    for n in (2, 16):
        sim, view, observer = observer_at(winds6, n)
        o = observer(view.at(sim.reset(0, [0, 1, 2])))
        q = agent(torch.as_tensor(o.obs))
        assert q.shape == (3, n, 3) and torch.isfinite(q).all()
        q_tot = mix(q.max(dim=-1).values, torch.as_tensor(o.state))
        assert q_tot.shape == ((3, n) if mixer == "none" else (3, 1)) and torch.isfinite(q_tot).all()


def test_the_set_mixer_is_monotonic_and_blind_to_padding(winds6):
    sim, view, observer = observer_at(winds6, 3, max_agents=5)
    state = torch.as_tensor(observer(view.at(sim.reset(0, [0, 1]))).state)
    torch.manual_seed(1)
    mixer = SetQMixer(own_size(L), embed_dim=8)
    q = torch.randn(2, 5, requires_grad=True)
    mixer(q, state).sum().backward()
    assert (q.grad[:, :3] >= 0).all() and (q.grad[:, 3:] == 0).all()
    q2 = q.detach().clone()
    q2[:, 3:] = 1e3  # whatever the padded rows' Q
    assert torch.allclose(mixer(q2, state), mixer(q.detach(), state))
    assert torch.allclose(SetVDNMixer(own_size(L))(q2, state), q.detach()[:, :3].sum(dim=1, keepdim=True))


# ---- training across team sizes ---------------------------------------------------------------------
def test_team_sizes_come_from_each_episodes_own_seed():
    a = team_sizes(5, np.arange(200), (3, 12))
    assert (a == team_sizes(5, np.arange(200), (3, 12))).all()
    assert (a[50:60] == team_sizes(5, np.arange(50, 60), (3, 12))).all()  # whatever the batch
    assert set(a) == set(range(3, 13))
    assert not (a == team_sizes(6, np.arange(200), (3, 12))).all()


def test_the_vec_env_flies_each_episode_at_its_size_and_resumes_exactly(winds6):
    profile = set_profile()
    sim = Simulator(profile, winds6)
    env = SetCoverageVecEnv(sim, 6, seed=9, decision_steps=5, sizes=(2, 4))
    sizes = team_sizes(9, np.arange(6), (2, 4))
    assert (env.obs[:, :, 0] > 0).sum(axis=1).tolist() == sizes.tolist()  # absent rows are zero
    rng = np.random.default_rng(0)
    obs0 = env.obs.copy()
    out = env.step(rng.integers(0, 3, (6, 4)))
    assert out.rows["team_size"].tolist() == sizes.tolist()
    obs, state, nxt, next_state = env.decode(out.rows)  # from positions replay keeps in float32
    assert np.allclose(obs, obs0, atol=1e-4) and np.allclose(nxt, out.obs, atol=1e-4)
    twin = SetCoverageVecEnv(sim, 6, seed=9, decision_steps=5, sizes=(2, 4))
    twin.load_state_dict(env.state_dict())
    assert np.array_equal(twin.obs, env.obs)
    actions = rng.integers(0, 3, (6, 4))
    a, b = env.step(actions), twin.step(actions)
    assert all(np.array_equal(a.rows[k], b.rows[k]) for k in a.rows)


def test_training_across_team_sizes_is_reproducible_for_a_seed(tmp_path, winds6):
    runs = [run_train(profile=set_profile(), seed=4, out_dir=tmp_path / f"run{k}", winds=winds6, threads=1).run_dir for k in (0, 1)]
    text = [(r / "metrics.csv").read_text().splitlines() for r in runs]
    strip = lambda lines: [",".join(c for j, c in enumerate(ln.split(",")) if j != 2) for ln in lines]  # noqa: E731  (wall_s)
    assert strip(text[0]) == strip(text[1]) and len(text[0]) > 2
    a, b = (torch.load(r / "checkpoints" / "last.pt", weights_only=True) for r in runs)
    for net in ("agent", "mixer"):
        assert all(torch.equal(a["learner"][net][k], b["learner"][net][k]) for k in a["learner"][net])
    assert a["config"]["agent_net"] == "set" and a["spec"]["layout"] == "set" and a["spec"]["n_agents"] == 4


def test_train_agents_needs_the_set_network_and_the_set_network_needs_rlhabs_env():
    with pytest.raises(ProfileError, match="train_agents .* needs qmix.agent_net set"):
        load_profile("six_agents.yaml", {"qmix.train_agents": [3, 12]})
    with pytest.raises(ProfileError, match=r"train_agents = \[5, 3\]"):
        load_profile("six_agents.yaml", {"qmix.agent_net": "set", "qmix.train_agents": [5, 3]})
    with pytest.raises(RlhabError, match="agent_net set"):
        train_qmix(lambda: None, QMIXConfig(agent_net="set"))


# ---- evaluate at another team size ------------------------------------------------------------------
@pytest.fixture(scope="module")
def set_run(tmp_path_factory, winds6):
    out = tmp_path_factory.mktemp("setrun") / "run"
    run_train(profile=set_profile(), out_dir=out, winds=winds6, threads=1)
    return out


@pytest.mark.parametrize("n", [2, 16])
def test_a_set_policy_flies_a_team_size_it_never_trained_on(shared_winds, set_run, tmp_path, n):
    out = tmp_path / "ev"
    r = CliRunner().invoke(app, ["evaluate", "--run", str(set_run), "--episodes", "2", "--seed", "0", "--set", f"agents={n}", "--out", str(out)])
    assert r.exit_code == 0, r.output
    run = load_run(out)
    assert run.meta["agent_net"] == "set" and run.meta["agents"] == n
    assert f"twr_balloon_{n - 1}" in (out / "episodes.csv").read_text().splitlines()[0]


def test_an_mlp_policy_at_another_team_size_is_refused_with_one_line(shared_winds, tmp_path, winds6):
    run_train(profile=tiny_profile(**{"episode.steps": 20, "qmix.total_steps": 80, "qmix.eval_interval_steps": 80}), out_dir=tmp_path / "mlp", winds=winds6)
    r = CliRunner().invoke(app, ["evaluate", "--run", str(tmp_path / "mlp"), "--episodes", "2", "--set", "agents=4"])
    assert r.exit_code == 2
    line = r.output.strip()
    assert "\n" not in line and "--set: agents 4" in line and "flies only the 3 balloons" in line
    r = CliRunner().invoke(app, ["evaluate", "--run", str(tmp_path / "mlp"), "--episodes", "2", "--set", "agnts=4"])
    assert r.exit_code == 2 and "unknown key agnts" in r.output and "\n" not in r.output.strip()


# ---- reward.kind: coverage, by hand -----------------------------------------------------------------
def lens_km2(R: float, r: float, d: float) -> float:
    """Area of the intersection of circles of radii R and r whose centres are d apart."""
    a = r * r * math.acos((d * d + r * r - R * R) / (2 * d * r)) + R * R * math.acos((d * d + R * R - r * r) / (2 * d * R))
    return a - 0.5 * math.sqrt((-d + r + R) * (d + r - R) * (d - r + R) * (d + r + R))


@pytest.mark.parametrize(
    "x, y, share",
    [
        ([0.0], [0.0], (r_KM / R_KM) ** 2),  # one footprint at the centre: (r / R)^2
        ([-80.0, 80.0], [0.0, 0.0], 2 * (r_KM / R_KM) ** 2),  # two apart, wholly inside: twice that
        ([30.0, 30.0], [-20.0, -20.0], (r_KM / R_KM) ** 2),  # two on the same spot count once
        ([150.0], [0.0], lens_km2(R_KM, r_KM, 150.0) / (math.pi * R_KM**2)),  # on the boundary: the lens inside
        ([400.0], [0.0], 0.0),  # far outside
    ],
)
def test_the_footprint_share_by_hand(x, y, share):
    assert footprint_share(np.array(x), np.array(y), R_KM, r_KM) == pytest.approx(share, rel=1e-3, abs=1e-9)


def test_a_footprint_as_large_as_the_circle_covers_it_exactly_and_batches_broadcast():
    assert footprint_share(np.zeros((2, 3, 1)), np.zeros((2, 3, 1)), R_KM, 2 * R_KM) == pytest.approx(np.ones((2, 3)), abs=1e-12)


def test_the_coverage_reward_is_the_in_region_share_plus_the_covered_share():
    team = team_terms(np.array([[-80.0, 80.0, 400.0]]), np.zeros((1, 3)), np.zeros((1, 3)), R_KM, sensor_radius_km=r_KM)
    expected = 10.0 * 2 / 3 + 3.0 * 2 * (r_KM / R_KM) ** 2
    assert coverage_reward(team, Reward(kind="coverage"))[0] == pytest.approx(expected, rel=1e-3)


def test_training_pays_the_coverage_reward_it_is_asked_for(winds6):
    profile = tiny_profile(**{"reward.kind": "coverage"})
    env = SetCoverageVecEnv(Simulator(profile, winds6), 2, seed=0, decision_steps=1)
    out = env.step(np.ones((2, 3), dtype=np.int64))
    (_, state), = env.groups.values()
    team = team_terms(state.x_km, state.y_km, state.alt_km, R_KM, sensor_radius_km=r_KM)
    by_hand = 10.0 * team.coverage + 3.0 * footprint_share(state.x_km, state.y_km, R_KM, r_KM)
    assert out.rows["reward"] == pytest.approx(by_hand)
    assert not np.allclose(by_hand, 10.0 * team.coverage + 3.0 * team.dispersion)  # not the paper's


def test_the_coverage_reward_is_refused_on_a_polygon_it_cannot_measure():
    with pytest.raises(ProfileError, match="reward.kind coverage measures the footprints' share of a circle"):
        load_profile("new_mexico.yaml", {"reward.kind": "coverage"})
