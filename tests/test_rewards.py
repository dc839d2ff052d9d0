"""The team reward 10 N_in / N + 3 R_disp (paper, eqs. 5-8) by hand, and `reward.kind` as the one
switch every consumer (environment, trainer, rollouts) follows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlhab.errors import ProfileError
from rlhab.profile import Reward, load_profile
from rlhab.rewards import REWARDS, RewardKind, distances_km, mean_pairwise_inside_km, paper_reward, reward_function, team_terms

R_KM = 150.0


def team_reward(x, y, radius_km, coverage_weight=10.0, dispersion_weight=3.0):
    """(reward, coverage, dispersion) of the paper's reward at positions [..., A]."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    team = team_terms(x, y, np.full(x.shape, 20.0), radius_km)
    weights = Reward(coverage_weight=coverage_weight, dispersion_weight=dispersion_weight)
    return paper_reward(team, weights), team.coverage, team.dispersion


def ring(n, radius_km, phase=0.0):
    a = phase + 2 * np.pi * np.arange(n) / n
    return radius_km * np.cos(a), radius_km * np.sin(a)


def test_all_inside_and_evenly_spread_beyond_d_target_scores_13():
    # 3 balloons 120 deg apart at 100 km: pairwise 173.2 km >= d_target = 150 / sqrt(3) = 86.6 km
    x, y = ring(3, 100.0)
    r, cov, disp = team_reward(x, y, R_KM)
    assert (r, cov, disp) == (pytest.approx(13.0), pytest.approx(1.0), pytest.approx(1.0))


@pytest.mark.parametrize("n", [4, 6, 11])
def test_paper_teams_on_a_ring_score_13(n):
    x, y = ring(n, 140.0)
    assert team_reward(x, y, R_KM)[0] == pytest.approx(13.0)


def test_nobody_inside_scores_0():
    x, y = ring(6, 151.0)
    assert team_reward(x, y, R_KM) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("n", [2, 3, 6, 11])
def test_one_inside_scores_10_over_n_and_no_dispersion(n):
    x = np.full(n, 400.0)
    x[0] = 10.0
    r, cov, disp = team_reward(x, np.zeros(n), R_KM)
    assert r == pytest.approx(10.0 / n) and disp == 0.0


def test_two_inside_at_half_d_target():
    # N = 3: d_target = 86.60 km; two inside 43.30 km apart -> R_disp = 0.5; the third outside
    d = 0.5 * R_KM / math.sqrt(3)
    x = np.array([-d / 2, d / 2, 500.0])
    r, cov, disp = team_reward(x, np.zeros(3), R_KM)
    assert disp == pytest.approx(0.5)
    assert r == pytest.approx(10.0 * 2 / 3 + 3.0 * 0.5)  # 8.1667


def test_dispersion_is_the_mean_over_pairs_inside_only():
    # 4 balloons, d_target 75 km; three inside at (0, 0), (30, 0), (0, 40): pairs 30, 40, 50 -> 40 km
    x = np.array([0.0, 30.0, 0.0, 1000.0])
    y = np.array([0.0, 0.0, 40.0, 0.0])
    r, cov, disp = team_reward(x, y, R_KM)
    assert cov == 0.75 and disp == pytest.approx(40.0 / 75.0)
    assert r == pytest.approx(7.5 + 3.0 * 40.0 / 75.0)


def test_the_circle_edge_counts_as_inside():
    r, cov, _ = team_reward(np.array([150.0, 150.0 + 1e-9]), np.zeros(2), R_KM)
    assert cov == 0.5


def test_weights_and_batches():
    x, y = ring(3, 100.0)
    batch_x = np.stack([x, x + 1000.0])  # [E=2, A=3]
    batch_y = np.stack([y, y])
    r, cov, disp = team_reward(batch_x, batch_y, R_KM, coverage_weight=2.0, dispersion_weight=0.5)
    np.testing.assert_allclose(r, [2.5, 0.0])
    assert r.shape == cov.shape == disp.shape == (2,)


def test_distance_helpers():
    d, pair = distances_km(np.array([[3.0, 0.0]]), np.array([[4.0, 0.0]]))
    np.testing.assert_allclose(d, [[5.0, 0.0]])
    np.testing.assert_allclose(pair, [[[0.0, 5.0], [5.0, 0.0]]])
    mean, n_in = mean_pairwise_inside_km(pair, np.array([[True, False]]))
    assert mean[0] == 0.0 and n_in[0] == 1


def test_recorded_inside_flags_override_the_distance():
    team = team_terms(np.array([[0.0, 10.0, 400.0]]), np.zeros((1, 3)), np.zeros((1, 3)), R_KM, inside=np.array([[True, False, False]]))
    assert team.n_inside[0] == 1 and team.dispersion[0] == 0.0 and team.distance_km[0, 2] == 400.0


# ---- reward.kind: one switch ---------------------------------------------------------------------
def test_the_profile_names_the_reward_and_unknown_names_list_the_allowed_ones():
    assert load_profile("six_agents.yaml").reward.kind == "paper"
    assert reward_function(Reward())(team_terms(*ring(3, 100.0), np.zeros(3), R_KM)) == pytest.approx(13.0)
    with pytest.raises(ProfileError, match=r"reward.kind = 'fancy' is not allowed: unknown reward \(allowed: paper, coverage\)"):
        load_profile("six_agents.yaml", {"reward.kind": "fancy"})


def _one_per_balloon_inside(team, settings):
    return team.n_inside.astype(np.float64)


def test_a_registered_reward_is_what_the_env_the_trainer_and_rollouts_pay(monkeypatch, winds6):
    from rlhab.baseline import VoronoiController
    from rlhab.env import CoverageEnv
    from rlhab.marl.vec import CoverageVecEnv
    from rlhab.rollout import rollout
    from rlhab.sim import Simulator

    monkeypatch.setitem(REWARDS, "count", RewardKind(_one_per_balloon_inside))
    profile = load_profile("six_agents.yaml", {"agents": 3, "episode.steps": 4, "reward.kind": "count"})
    traj = rollout(profile, winds6, VoronoiController(profile), seed=0, episodes=[0, 1])
    np.testing.assert_array_equal(traj.reward[:, 1:], traj.inside[:, 1:].sum(-1))
    env = CoverageEnv(profile, winds=winds6)
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({a: 1 for a in env.agents})
    assert rewards["balloon_0"] == sum(i["inside"] for i in infos.values())
    venv = CoverageVecEnv(Simulator(profile, winds6), n_envs=2, seed=0)
    out = venv.step(np.ones((2, 3), dtype=np.int64))
    np.testing.assert_array_equal(out.rows["reward"], (np.hypot(venv.state.x_km, venv.state.y_km) <= R_KM).sum(-1))


@pytest.mark.parametrize("shape", [(1,), (5, 1), (3, 2), (7, 6), (2, 4, 11)])
def test_pairwise_distances_are_the_full_matrix_bit_for_bit(shape):
    # only pairs i < j are measured and mirrored: the matrix must equal the naive one exactly
    rng = np.random.default_rng(3)
    x, y = rng.normal(0, 120, shape), rng.normal(0, 120, shape)
    _, pair = distances_km(x, y)
    naive = np.hypot(x[..., :, None] - x[..., None, :], y[..., :, None] - y[..., None, :])
    assert pair.shape == shape + shape[-1:]
    assert np.array_equal(pair, naive)
    assert np.array_equal(pair, np.swapaxes(pair, -1, -2)) and not np.diagonal(pair, axis1=-2, axis2=-1).any()
    _, three = distances_km(np.array([0.0, 3.0, 0.0]), np.array([0.0, 0.0, 4.0]))
    assert three.tolist() == [[0.0, 3.0, 4.0], [3.0, 0.0, 5.0], [4.0, 5.0, 0.0]]
