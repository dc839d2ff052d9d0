"""The native batched TorchRL env (`rlhab.integrations.torchrl`): specs, the PettingZoo env's
episodes step for step at E = 1, episodes numbered k E + e, partial resets, exact infos."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

import rlhab  # noqa: E402
from rlhab.integrations.torchrl import make_env  # noqa: E402
from rlhab.sim import Simulator  # noqa: E402

SHORT = {"episode.steps": 100}  # three episodes in 300 steps


def test_check_env_specs_flat_and_set(winds6):
    for layout in ("flat", "set"):
        env = make_env("six_agents.yaml", 3, seed=5, overrides=SHORT, layout=layout, winds=winds6)
        check_env_specs(env)
        td = env.reset()
        assert td.batch_size == (3,) and td["agents"].batch_size == (3, 6)
        assert env.full_action_spec["agents", "action"].space.n == 3


def test_one_env_flies_the_pettingzoo_env_step_for_step(winds6):
    """300 steps (three episodes of 100) of random actions: observation, state, reward, infos equal."""
    seed, rng = 11, np.random.default_rng(0)
    env = make_env("six_agents.yaml", 1, seed=seed, overrides=SHORT, winds=winds6)
    pz = rlhab.parallel_env("six_agents.yaml", overrides=SHORT, winds=winds6)
    obs, infos = pz.reset(seed=seed)
    td = env.reset()
    names = pz.possible_agents
    resets = 0
    for t in range(300):
        np.testing.assert_array_equal(td["agents", "observation"][0].numpy(), np.stack([obs[a] for a in names]))
        np.testing.assert_array_equal(td["state"][0].numpy(), pz.state())
        for key in ("x_km", "time_s", "lat", "altitude_km"):
            assert td["agents", "info", key].dtype == torch.float64
            np.testing.assert_array_equal(td["agents", "info", key][0].numpy(), [infos[a][key] for a in names])
        np.testing.assert_array_equal(td["agents", "info", "inside"][0].numpy(), [infos[a]["inside"] for a in names])
        a = rng.integers(0, 3, len(names))
        td["agents", "action"] = torch.as_tensor(a[None])
        td, nxt = env.step_and_maybe_reset(td)
        obs_next, rew, _, trunc, infos_next = pz.step({n: int(a[i]) for i, n in enumerate(names)})
        np.testing.assert_array_equal(td["next", "agents", "reward"][0, :, 0].numpy(), np.float32([rew[n] for n in names]))
        assert bool(td["next", "truncated"][0, 0]) == trunc[names[0]] == ((t + 1) % 100 == 0)
        assert not bool(td["next", "terminated"][0, 0])
        if trunc[names[0]]:
            obs, infos = pz.reset()
            resets += 1
        else:
            obs, infos = obs_next, infos_next
        td = nxt
    assert resets == 3


def test_sub_env_e_flies_episode_k_times_E_plus_e(winds6):
    """Four sub-envs, episodes of 5 steps, 4 episodes each: every start is its numbered episode,
    and the 16 starts are 16 different episodes."""
    E, short = 4, {"episode.steps": 5}
    env = make_env("six_agents.yaml", E, seed=7, overrides=short, winds=winds6)
    sim = Simulator(env.profile, winds6)
    td = env.reset()
    starts = []
    for k in range(4):
        want = sim.reset(7, np.arange(E) + k * E)
        np.testing.assert_array_equal(td["agents", "info", "x_km"].numpy(), want.x_km)
        np.testing.assert_array_equal(env.state.episode, np.arange(E) + k * E)
        starts += [tuple(np.round(row, 9)) for row in td["agents", "info", "x_km"].numpy()]
        for _ in range(5):
            td["agents", "action"] = torch.ones(E, 6, dtype=torch.int64)
            td, td_next = env.step_and_maybe_reset(td)
        assert td["next", "truncated"].all()
        td = td_next
    assert len(set(starts)) == 16


def test_partial_reset_restarts_only_the_masked_sub_envs(winds6):
    env = make_env("six_agents.yaml", 3, seed=2, overrides=SHORT, winds=winds6)
    td = env.reset()
    for _ in range(4):
        td["agents", "action"] = torch.full((3, 6), 2, dtype=torch.int64)
        td = step_mdp(env.step(td))
    before = td["agents", "observation"].clone()
    mask = torch.tensor([[False], [True], [False]])
    out = env.reset(td.clone().set("_reset", mask))  # as a collector resets: the live data with the mask
    assert env.state.step.tolist() == [4, 0, 4]
    assert env.state.episode.tolist() == [0, 4, 2]  # sub-env 1's second episode is episode 1 * 3 + 1
    torch.testing.assert_close(out["agents", "observation"][[0, 2]], before[[0, 2]], rtol=0, atol=0)
    assert not torch.equal(out["agents", "observation"][1], before[1])
    np.testing.assert_array_equal(Simulator(env.profile, winds6).reset(2, [4]).x_km, out["agents", "info", "x_km"][1:2].numpy())


def test_set_seed_offset_and_decisions(winds6):
    """set_seed(S) restarts at episode 0 of seed_offset + S; a decision of 10 steps sums 10 rewards."""
    env = make_env("six_agents.yaml", 2, seed=0, overrides=SHORT, winds=winds6, seed_offset=1000, decision_steps=10)
    env.set_seed(5)
    env.reset()
    assert env.state.seed == 1005 and env.state.episode.tolist() == [0, 1]
    one = make_env("six_agents.yaml", 2, seed=1005, overrides=SHORT, winds=winds6)
    one.reset()
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 6, dtype=torch.int64)
    r10 = env.step(td)["next", "agents", "reward"][:, 0, 0]
    total = torch.zeros(2)
    td1 = one.reset()
    for _ in range(10):
        td1["agents", "action"] = torch.zeros(2, 6, dtype=torch.int64)
        td1 = env_step = one.step(td1)
        total += env_step["next", "agents", "reward"][:, 0, 0]
        td1 = step_mdp(td1)
    torch.testing.assert_close(r10, total, rtol=1e-6, atol=1e-4)
    assert env.state.step.tolist() == [10, 10]
