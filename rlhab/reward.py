"""The team reward as a pure function of balloon positions (paper, eqs. 5-8).

    R_team = w_c * N_in / N + w_d * R_disp
    R_disp = min(mean pairwise distance of balloons inside / d_target, 1)   if N_in >= 2, else 0
    d_target = R / sqrt(N)
"""

from __future__ import annotations

import numpy as np


def distances_km(x_km: np.ndarray, y_km: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the centre [..., A], pairwise distances [..., A, A])."""
    d_goal = np.hypot(x_km, y_km)
    pair = np.hypot(x_km[..., :, None] - x_km[..., None, :], y_km[..., :, None] - y_km[..., None, :])
    return d_goal, pair


def mean_pairwise_inside_km(pair_km: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean distance over pairs i < j both inside [...], number inside [...]); 0 where < 2 inside."""
    n_in = inside.sum(axis=-1)
    both = inside[..., :, None] & inside[..., None, :]
    total = np.where(both, pair_km, 0.0).sum(axis=(-1, -2)) / 2.0  # each pair counted twice
    n_pairs = n_in * (n_in - 1) / 2.0
    mean = np.divide(total, n_pairs, out=np.zeros_like(total, dtype=np.float64), where=n_pairs > 0)
    return mean, n_in


def team_reward(
    x_km: np.ndarray,
    y_km: np.ndarray,
    radius_km: float,
    coverage_weight: float = 10.0,
    dispersion_weight: float = 3.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reward, coverage ratio N_in / N, dispersion R_disp), each shaped like x_km minus its last axis."""
    n = x_km.shape[-1]
    d_goal, pair = distances_km(x_km, y_km)
    inside = d_goal <= radius_km
    mean_sep, n_in = mean_pairwise_inside_km(pair, inside)
    coverage = n_in / n
    d_target = radius_km / np.sqrt(n)
    dispersion = np.where(n_in >= 2, np.minimum(mean_sep / d_target, 1.0), 0.0)
    return coverage_weight * coverage + dispersion_weight * dispersion, coverage, dispersion
