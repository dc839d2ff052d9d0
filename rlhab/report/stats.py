"""Summary statistics and the paired bootstrap behind the comparison tables.

Controllers are compared on identical episodes (same seed and index, so the same start
positions, start time and vertical-rate draws), so the honest comparison is the per-episode
difference QMIX - baseline, not two independent means. Its 95 % interval is a percentile
bootstrap over episodes, from a generator seeded by the caller: the same data and seed give the
same interval on every machine.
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
