"""The team reward, the one place it is computed: pure functions of state arrays [E, A].

`team_terms` measures the team (who is inside the region, how spread out the ones inside are,
who is in a no-fly zone; the region is a `rlhab.regions.Region`, a bare radius meaning the circle);
a reward turns those terms into one number per episode and step. The environment, the
trainer's batched env, rollouts and the metrics all go through here, so a change here is a
change everywhere. Rewards are selected by name with ``reward.kind`` in the profile; a new
reward is one new function registered in `REWARDS` (the `rlhab.choices.Registry` the profile checks).

The paper's reward (eqs. 5-8):

    R_team = w_c * N_in / N + w_d * R_disp
    R_disp = min(mean pairwise distance of balloons inside / d_target, 1)   if N_in >= 2, else 0
    d_target = R / sqrt(N)

For a polygon d_target = sqrt(area / (pi N)) (the circle's formula with R^2 = area / pi). With
``reward.no_fly_weight`` w_f > 0 the reward also subtracts w_f * N_zone / N, N_zone the balloons
inside a no-fly zone (the term is skipped at its default 0, so rewards stay bit-identical).

The coverage reward (``reward.kind: coverage``) swaps the capped dispersion term for the share of
the circle that the union of the sensor footprints covers at that step:

    R_team = w_c * N_in / N + w_d * A(circle  intersected with  union_i disc(p_i, r)) / A(circle)

so spreading pays until the footprints stop overlapping and a balloon working at the boundary is
paid for the part of its footprint still inside (the paper's reward never asks for either).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from rlhab.choices import Registry
from rlhab.regions import Region, as_region


def _pairwise_km(x_km: np.ndarray, y_km: np.ndarray) -> np.ndarray:
    """[..., A, A] distances. Only pairs i < j are measured and mirrored: hypot(-a, -b) equals
    hypot(a, b) exactly and the diagonal is exactly 0, so this is the full matrix, bit for bit,
    for 2.5x fewer hypot calls (the reward's costliest line)."""
    n = x_km.shape[-1]
    i, j = np.triu_indices(n, 1)
    d = np.hypot(x_km[..., i] - x_km[..., j], y_km[..., i] - y_km[..., j])
    out = np.zeros((*np.shape(x_km)[:-1], n * n), dtype=d.dtype)
    out[..., i * n + j] = d
    out[..., j * n + i] = d
    return out.reshape(*np.shape(x_km)[:-1], n, n)


def distances_km(x_km: np.ndarray, y_km: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the centre [..., A], pairwise distances [..., A, A])."""
    return np.hypot(x_km, y_km), _pairwise_km(x_km, y_km)


def mean_pairwise_inside_km(pair_km: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean distance over pairs i < j both inside [...], number inside [...]); 0 where < 2 inside."""
    n_in = inside.sum(axis=-1)
    both = inside[..., :, None] & inside[..., None, :]
    total = np.where(both, pair_km, 0.0).sum(axis=(-1, -2)) / 2.0  # each pair counted twice
    n_pairs = n_in * (n_in - 1) / 2.0
    mean = np.divide(total, n_pairs, out=np.zeros_like(total, dtype=np.float64), where=n_pairs > 0)
    return mean, n_in


@dataclass(frozen=True)
class TeamTerms:
    """The team's state as the reward sees it; arrays [..., A] per balloon, [...] per team."""

    x_km: np.ndarray  # [..., A]
    y_km: np.ndarray  # [..., A]
    alt_km: np.ndarray  # [..., A]
    radius_km: float  # the region's size (the circle's R)
    distance_km: np.ndarray  # [..., A] to the region's target (the circle's centre)
    pair_km: np.ndarray  # [..., A, A] between balloons
    inside: np.ndarray  # [..., A] bool, distance <= R
    n_inside: np.ndarray  # [...] N_in
    coverage: np.ndarray  # [...] N_in / N
    mean_separation_km: np.ndarray  # [...] mean distance over pairs inside (0 when < 2 inside)
    dispersion: np.ndarray  # [...] R_disp
    no_fly: np.ndarray  # [..., A] bool, inside a no-fly zone
    no_fly_share: np.ndarray  # [...] N_zone / N
    sensor_radius_km: float | None = None  # the footprint radius r, for rewards that measure coverage


def team_terms(x_km: np.ndarray, y_km: np.ndarray, alt_km: np.ndarray, region: Region | float, inside: np.ndarray | None = None,
               sensor_radius_km: float | None = None) -> TeamTerms:  # fmt: skip
    """Measure a team at positions [..., A]. `inside` defaults to the region's; pass it to
    score recorded steps with the inside flags they were recorded with."""
    region = as_region(region)
    n = x_km.shape[-1]
    d_goal, measured = region.measure(x_km, y_km)
    if inside is None:
        inside = measured
    pair = _pairwise_km(x_km, y_km)
    mean_sep, n_in = mean_pairwise_inside_km(pair, inside)
    d_target = region.dispersion_target_km(n)
    no_fly = region.no_fly_inside(x_km, y_km)  # all False without zones
    no_fly_share = no_fly.sum(axis=-1) / n if region.has_no_fly else np.zeros(no_fly.shape[:-1])
    return TeamTerms(
        x_km=x_km,
        y_km=y_km,
        alt_km=alt_km,
        radius_km=region.size_km,
        distance_km=d_goal,
        pair_km=pair,
        inside=inside,
        n_inside=n_in,
        coverage=n_in / n,
        mean_separation_km=mean_sep,
        dispersion=np.where(n_in >= 2, np.minimum(mean_sep / d_target, 1.0), 0.0),
        no_fly=no_fly,
        no_fly_share=no_fly_share,
        sensor_radius_km=sensor_radius_km,
    )


def paper_reward(team: TeamTerms, settings) -> np.ndarray:
    """[...] w_c * N_in / N + w_d * R_disp (- w_f * N_zone / N), the weights from the profile's `reward` section."""
    reward = settings.coverage_weight * team.coverage + settings.dispersion_weight * team.dispersion
    weight = settings.no_fly_weight
    return reward - weight * team.no_fly_share if weight else reward


FOOTPRINT_STRIPS = 256  # strips across the circle: the covered share is exact along each strip


def footprint_share(x_km: np.ndarray, y_km: np.ndarray, radius_km: float, sensor_radius_km: float,
                    strips: int = FOOTPRINT_STRIPS) -> np.ndarray:  # fmt: skip
    """[...] share of the circle (radius R, at the origin) within `sensor_radius_km` of a balloon [..., A].

    The circle is cut into `strips` horizontal strips; along each strip's midline the union of the
    footprints' chords, clipped to the circle's chord, is measured exactly (sort by left end, sweep
    a running right end), and both areas use the same midpoint rule, so a fully covered circle
    scores exactly 1. Vectorised over every leading axis.
    """
    h = 2.0 * radius_km / strips
    yc = -radius_km + h * (np.arange(strips) + 0.5)  # [S] strip midlines
    chord = np.sqrt(radius_km**2 - yc**2)  # [S] half-width of the circle there
    dy = yc[:, None] - np.asarray(y_km, dtype=np.float64)[..., None, :]  # [..., S, A]
    half = np.sqrt(np.maximum(sensor_radius_km**2 - dy**2, 0.0))  # a footprint's half-chord (0: misses)
    x = np.asarray(x_km, dtype=np.float64)[..., None, :]
    lo = np.clip(x - half, -chord[:, None], chord[:, None])
    hi = np.clip(x + half, -chord[:, None], chord[:, None])
    hi = np.where(half > 0, hi, lo)  # a strip the footprint misses contributes nothing
    order = np.argsort(lo, axis=-1)
    lo, hi = np.take_along_axis(lo, order, axis=-1), np.take_along_axis(hi, order, axis=-1)
    reach = np.maximum.accumulate(hi, axis=-1)  # furthest right end of intervals 0..k
    before = np.concatenate([np.full_like(reach[..., :1], -np.inf), reach[..., :-1]], axis=-1)
    covered = np.maximum(hi - np.maximum(lo, before), 0.0).sum(axis=-1)  # [..., S]
    return covered.sum(axis=-1) / (2.0 * chord.sum())


def coverage_reward(team: TeamTerms, settings) -> np.ndarray:
    """[...] w_c * N_in / N + w_d * (share of the circle the union of footprints covers now)."""
    if team.sensor_radius_km is None:
        raise ValueError("reward.kind coverage needs the team's sensor radius (team_terms(..., sensor_radius_km=r))")
    share = footprint_share(team.x_km, team.y_km, team.radius_km, team.sensor_radius_km)
    return settings.coverage_weight * team.coverage + settings.dispersion_weight * share


@dataclass(frozen=True)
class RewardKind:
    pay: Callable[[TeamTerms, object], np.ndarray]  # (team terms, the profile's reward section) -> [...] one number per team
    circle_only: bool = False  # measured on the coverage circle: no polygon region, no no-fly zones


REWARDS: Registry[RewardKind] = Registry("reward", {"paper": RewardKind(paper_reward), "coverage": RewardKind(coverage_reward, circle_only=True)})


def reward_function(settings) -> Callable[[TeamTerms], np.ndarray]:
    """The reward `settings.kind` names (the profile validated it), bound to its settings."""
    pay = REWARDS.entry(settings.kind).pay
    return lambda team: pay(team, settings)
