"""Summary statistics and the paired bootstrap behind the comparison tables.

Controllers are compared on identical episodes (same seed and index, so the same start
positions, start time and vertical-rate draws), so the honest comparison is the per-episode
difference QMIX - baseline, not two independent means. Its 95 % interval is a percentile
bootstrap over episodes, from a generator seeded by the caller: the same data and seed give the
same interval on every machine.

Over several training seeds (each seed's runs paired among themselves), a value is the mean over
seeds of each seed's episode mean, and its interval a two-stage (stratified) bootstrap: draw the
seeds with replacement, then each drawn seed's episodes with replacement. The seed stage carries
training-seed luck, the episode stage the finite evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOOTSTRAP_CHUNK = 1024  # resamples drawn per block: bounds memory, fixed so results never depend on it


@dataclass(frozen=True)
class Summary:
    """Location and spread of one metric over episodes (NaNs dropped)."""

    n: int
    mean: float
    median: float
    q25: float
    q75: float

    @property
    def iqr(self) -> float:
        return self.q75 - self.q25


@dataclass(frozen=True)
class PairedDifference:
    """Mean of b - a over paired episodes with a bootstrap confidence interval."""

    n_pairs: int
    mean_diff: float
    median_diff: float
    ci_low: float
    ci_high: float
    level: float


def summarize(values) -> Summary:
    """Mean, median and quartiles (linear interpolation) of the finite values."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        nan = float("nan")
        return Summary(0, nan, nan, nan, nan)
    q25, median, q75 = np.percentile(v, [25.0, 50.0, 75.0])
    return Summary(int(v.size), float(v.mean()), float(median), float(q25), float(q75))


def bootstrap_mean_ci(values, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of `values` (finite ones only)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return float("nan"), float("nan")
    if n == 1 or np.all(v == v[0]):
        return float(v[0]), float(v[0])
    if not (0.0 < level < 1.0) or resamples < 1:
        raise ValueError("level must lie in (0, 1) and resamples must be positive")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), n])))
    means = np.empty(resamples)
    for start in range(0, resamples, BOOTSTRAP_CHUNK):
        stop = min(start + BOOTSTRAP_CHUNK, resamples)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = v[idx].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def paired_difference(a, b, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> PairedDifference:
    """b - a episode by episode (a and b aligned on the same episodes); pairs with a NaN are dropped."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples must align, got shapes {a.shape} and {b.shape}")
    d = b - a
    d = d[np.isfinite(d)]
    lo, hi = bootstrap_mean_ci(d, resamples=resamples, level=level, seed=seed)
    if d.size == 0:
        return PairedDifference(0, float("nan"), float("nan"), lo, hi, level)
    return PairedDifference(int(d.size), float(d.mean()), float(np.median(d)), lo, hi, level)


def _finite_groups(groups) -> list[np.ndarray]:
    """Each seed's finite values; seeds left with none are dropped."""
    out = []
    for g in groups:
        v = np.asarray(g, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size:
            out.append(v)
    return out


def mean_over_seeds(groups) -> float:
    """The mean over seeds of each seed's mean (seeds weigh the same whatever their episode counts)."""
    gs = _finite_groups(groups)
    return float(np.mean([g.mean() for g in gs])) if gs else float("nan")


def seeds_bootstrap_ci(groups, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile interval of `mean_over_seeds`: seeds drawn with replacement, then each drawn
    seed's episodes with replacement (a seed drawn twice gets two independent episode draws)."""
    gs = _finite_groups(groups)
    if not gs:
        return float("nan"), float("nan")
    every = np.concatenate(gs)
    if every.size == 1 or np.all(every == every[0]):
        return float(every[0]), float(every[0])
    if not (0.0 < level < 1.0) or resamples < 1:
        raise ValueError("level must lie in (0, 1) and resamples must be positive")
    S = len(gs)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), S, *(g.size for g in gs)])))
    stats = np.empty(resamples)
    for start in range(0, resamples, BOOTSTRAP_CHUNK):
        stop = min(start + BOOTSTRAP_CHUNK, resamples)
        picks = rng.integers(0, S, size=(stop - start, S))
        total = np.zeros(stop - start)
        for j in range(S):  # the j-th seed drawn: each original seed's episodes for the resamples that drew it
            for s, g in enumerate(gs):
                rows = np.flatnonzero(picks[:, j] == s)
                if rows.size:
                    total[rows] += g[rng.integers(0, g.size, size=(rows.size, g.size))].mean(axis=1)
        stats[start:stop] = total / S
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def improvement_indicators(a, b) -> np.ndarray:
    """Per paired episode: 1 where b > a, 0.5 on a tie, 0 where b < a (pairs with a NaN dropped)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples must align, got shapes {a.shape} and {b.shape}")
    d = (b - a)[np.isfinite(b - a)]
    return np.where(d > 0, 1.0, np.where(d == 0, 0.5, 0.0))


@dataclass(frozen=True)
class PooledDifference:
    """b - a over paired episodes of one or more seeds, and P(b > a) on a paired episode."""

    n_seeds: int
    n_pairs: int
    mean_diff: float  # mean over seeds of each seed's mean difference
    median_diff: float  # over every pair of every seed
    ci_low: float
    ci_high: float
    p_improvement: float  # mean over seeds of each seed's share of pairs with b > a (ties half)
    p_ci_low: float
    p_ci_high: float
    level: float


def pooled_difference(a_groups, b_groups, resamples: int = 10_000, level: float = 0.95, seed: int = 0) -> PooledDifference:
    """Per seed, b - a episode by episode (a seed's a and b aligned); pooled over seeds with the
    two-stage bootstrap for the mean difference and for the probability of improvement."""
    if len(a_groups) != len(b_groups):
        raise ValueError(f"paired samples must have the same seeds, got {len(a_groups)} and {len(b_groups)}")
    diffs, wins = [], []
    for a, b in zip(a_groups, b_groups):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        wins.append(improvement_indicators(a, b))
        d = b - a
        diffs.append(d[np.isfinite(d)])
    diffs = [d for d in diffs if d.size]
    wins = [w for w in wins if w.size]
    every = np.concatenate(diffs) if diffs else np.empty(0)
    lo, hi = seeds_bootstrap_ci(diffs, resamples, level, seed)
    p_lo, p_hi = seeds_bootstrap_ci(wins, resamples, level, seed)  # the same draws: one joint bootstrap
    median = float(np.median(every)) if every.size else float("nan")
    return PooledDifference(len(diffs), int(every.size), mean_over_seeds(diffs), median, lo, hi, mean_over_seeds(wins), p_lo, p_hi, level)
