"""Each metric on hand-made trajectories whose answer is worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlhab.metrics import METRIC_COLUMNS, coverage_heatmap, episode_metrics, metric_grid, summarize_rows

from baseline_helpers import make_traj, tiny_profile

R, SENSOR = 150.0, 50.0


def _profile(agents):
    return tiny_profile(agents=agents)


def _still(points, steps):
    """Balloons parked at `points` [A, 2] for steps + 1 states."""
    p = np.asarray(points, np.float64)
    return np.broadcast_to(p[:, 0], (steps + 1, len(p))), np.broadcast_to(p[:, 1], (steps + 1, len(p)))


def test_time_within_region_counts_steps_after_each_move_only():
    # agent 0 inside at steps 1-4; agent 1 inside at steps 1-2, out at 3-4; both out at step 0
    x = np.array([[200, 200], [0, 10], [0, 10], [0, 400], [0, 400]], float)
    row = episode_metrics(make_traj(x, np.zeros_like(x)), _profile(2))[0]
    assert row["twr_balloon_0"] == 1.0
    assert row["twr_balloon_1"] == 0.5
    assert row["group_twr"] == 0.75


def test_separation_ratio_is_the_rewards_capped_form_and_d_form_is_over_2R():
    d_target = R / math.sqrt(2)  # 106.07 km for two balloons
    s = d_target / 2
    x, y = _still([[-s / 2, 0.0], [s / 2, 0.0]], 10)
    row = episode_metrics(make_traj(x, y), _profile(2))[0]
    assert row["separation_ratio"] == pytest.approx(0.5, rel=1e-6)
    assert row["separation_ratio_d"] == pytest.approx(s / 300.0, rel=1e-6)
    # 200 km apart: capped at 1 in the reward's form, 2/3 of D uncapped
    x, y = _still([[-100.0, 0.0], [100.0, 0.0]], 10)
    row = episode_metrics(make_traj(x, y), _profile(2))[0]
    assert row["separation_ratio"] == 1.0
    assert row["separation_ratio_d"] == pytest.approx(200.0 / 300.0, rel=1e-6)


def test_separation_uses_only_balloons_inside_and_zero_below_two():
    # three balloons, the third outside: only the inside pair (60 km apart) counts
    x, y = _still([[-30.0, 0.0], [30.0, 0.0], [500.0, 0.0]], 4)
    row = episode_metrics(make_traj(x, y), _profile(3))[0]
    assert row["separation_ratio"] == pytest.approx(60.0 / (R / math.sqrt(3)), rel=1e-6)
    assert row["separation_ratio_d"] == pytest.approx(60.0 / 300.0, rel=1e-6)
    # half the steps with a single balloon inside score 0 at those steps
    x = np.array([[-30, 30]] * 3 + [[-30, 900]] * 2, float)
    row = episode_metrics(make_traj(x, np.zeros_like(x)), _profile(2))[0]
    assert row["separation_ratio_d"] == pytest.approx(0.5 * 60.0 / 300.0, rel=1e-6)


def _brute_cells_within(cx, cy, r, grid_km=5.0):
    gx, gy, in_circle = metric_grid(R, grid_km)
    X, Y = np.meshgrid(gx, gy)
    return (np.hypot(X - cx, Y - cy) <= r) & in_circle, in_circle


def test_heatmap_of_a_parked_balloon_is_its_sensor_disc_capped_at_the_episode_length():
    T = 40
    x, y = _still([[0.0, 0.0], [0.0, 0.0]], T)
    heat, gx, gy, in_circle = coverage_heatmap(x[1:], y[1:], R, SENSOR, 5.0, cap=T)
    assert gx.shape == (60,) and gy.shape == (60,) and heat.shape == (60, 60)
    assert gx[0] == -147.5 and gx[-1] == 147.5
    disc, _ = _brute_cells_within(0.0, 0.0, SENSOR)
    # two balloons x 40 steps = 80 balloon-steps per cell, capped at the episode's 40
    np.testing.assert_array_equal(heat, np.where(disc, T, 0))
    uncapped, *_ = coverage_heatmap(x[1:], y[1:], R, SENSOR, 5.0)
    assert uncapped.max() == 2 * T
    assert in_circle.sum() == 2828  # 5 km cells with centres within 150 km: ~ pi (150 / 5)^2 = 2827.4


def test_area_covered_by_a_parked_balloon_is_about_a_ninth_of_the_circle():
    x, y = _still([[0.0, 0.0]], 10)
    row = episode_metrics(make_traj(x, y), _profile(1))[0]
    disc, in_circle = _brute_cells_within(0.0, 0.0, SENSOR)
    assert row["area_covered_pct"] == pytest.approx(100.0 * disc.sum() / in_circle.sum(), rel=1e-12)
    assert row["area_covered_pct"] == pytest.approx(100.0 / 9.0, abs=0.3)  # (50 / 150)^2
    assert row["agent_area_covered_pct"] == row["area_covered_pct"]
    assert row["coverage_over_time"] == pytest.approx(row["area_covered_pct"] / 100.0, rel=1e-12)


def test_area_swept_along_a_diameter_is_the_band_within_50_km():
    # a balloon sweeping x = -150..150 along y = 0 covers exactly the band |y| <= 50 of the circle:
    # 2 (50 sqrt(R^2 - 50^2) + R^2 asin(50 / R)) / (pi R^2) = 41.64 %
    band = 2 * (50 * math.sqrt(R * R - 2500) + R * R * math.asin(50 / R)) / (math.pi * R * R)
    x = np.linspace(-150.0, 150.0, 301)[:, None]
    traj = make_traj(x, np.zeros_like(x))
    row = episode_metrics(traj, _profile(1), grid_km=1.0)[0]
    assert band == pytest.approx(0.4164, abs=1e-4)
    assert row["area_covered_pct"] == pytest.approx(100 * band, abs=0.3)


def test_coverage_over_time_and_per_agent_area():
    # balloon 0 parked at the centre for half the steps then 1000 km away; balloon 1 always away
    T = 10
    x = np.array([[0.0, 1000.0]] * 6 + [[1000.0, 1000.0]] * 5)
    row = episode_metrics(make_traj(x, np.zeros_like(x)), _profile(2))[0]
    disc, in_circle = _brute_cells_within(0.0, 0.0, SENSOR)
    share = disc.sum() / in_circle.sum()
    assert x.shape[0] == T + 1
    assert row["coverage_over_time"] == pytest.approx(0.5 * share, rel=1e-12)  # steps 1-5 of 10
    assert row["area_covered_pct"] == pytest.approx(100 * share, rel=1e-12)
    assert row["agent_area_covered_pct"] == pytest.approx(50 * share, rel=1e-12)
    assert row["group_twr"] == pytest.approx(0.25)


def test_coverage_of_overlapping_balloons_is_their_union():
    # two sensor discs 60 km apart overlap: the union per step is counted once per cell
    x, y = _still([[-30.0, 0.0], [30.0, 0.0]], 3)
    row = episode_metrics(make_traj(x, y), _profile(2))[0]
    a, in_circle = _brute_cells_within(-30.0, 0.0, SENSOR)
    b, _ = _brute_cells_within(30.0, 0.0, SENSOR)
    assert row["coverage_over_time"] == pytest.approx((a | b).sum() / in_circle.sum(), rel=1e-12)
    assert row["agent_area_covered_pct"] == pytest.approx(100 * a.sum() / in_circle.sum(), rel=1e-12)


def test_episode_reward_sums_steps_one_to_T_and_rows_carry_identity():
    x, y = _still([[0.0, 0.0]], 3)
    reward = np.array([99.0, 1.5, 2.5, 3.0])
    traj = make_traj(x, y, reward=reward, seed=7, start_time_s=[1688169600.0])
    row = episode_metrics(traj, _profile(1))[0]
    assert row["episode_reward"] == 7.0
    assert row["episode"] == 0 and row["seed"] == 7
    assert row["start_time"] == "2023-07-01T00:00:00+00:00"
    assert list(row)[:3] == ["episode", "seed", "start_time"]
    assert set(METRIC_COLUMNS) <= set(row)


def test_summary_mean_std_median():
    rows = [{"group_twr": v} for v in (1.0, 2.0, 3.0, 10.0)]
    s = summarize_rows(rows, ["group_twr"])["group_twr"]
    assert s["mean"] == 4.0
    assert s["median"] == 2.5
    assert s["std"] == pytest.approx(math.sqrt(50.0 / 3.0))  # sample std
    assert (s["min"], s["max"]) == (1.0, 10.0)
