"""The team reward 10 N_in / N + 3 R_disp (paper, eqs. 5-8) by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlhab.reward import distances_km, mean_pairwise_inside_km, team_reward

R_KM = 150.0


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
