"""Every metric of the paper, from trajectories alone (baseline, evaluate, training logs, report).

Metrics use steps 1..T, the states after each step, like the reward. Per episode:

| column | meaning | range |
|---|---|---|
| group_twr | mean over balloons of the fraction of steps inside the circle (time within region) | 0-1 |
| twr_balloon_<i> | that fraction for balloon i | 0-1 |
| separation_ratio | mean over steps of min(mean pairwise distance of balloons inside / (R / sqrt N), 1), 0 when < 2 inside: the reward's R_disp | 0-1 |
| separation_ratio_d | the same distance / D = 2R, uncapped: the report's form, comparable across team sizes | 0-~1 |
| area_covered_pct | share of the circle within `sensor_radius_km` of some balloon at some step | % |
| agent_area_covered_pct | mean over balloons of the share each covered at some step | % |
| coverage_over_time | mean over steps of the share of the circle within sensor range of any balloon | 0-1 |
| episode_reward | sum of the team reward over steps 1..T | |

Areas are counted on a square grid of cell centres (`grid_km` apart, centred on the region)
restricted to those inside the circle; a cell is covered by a balloon when its centre lies within
the sensor radius. The coverage heatmap counts balloon-steps per cell, capped at the episode
length so team sizes compare (paper, Fig. "coverage trajectories").
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np

from rlhab.errors import RlhabError, shown
from rlhab.rewards import team_terms

METRIC_COLUMNS = [
    "group_twr",
    "separation_ratio",
    "separation_ratio_d",
    "area_covered_pct",
    "agent_area_covered_pct",
    "coverage_over_time",
    "episode_reward",
]
DEFAULT_GRID_KM = 5.0
_STEP_CHUNK = 256  # steps counted at once for coverage over time (bounds memory)


MAX_GRID_CELLS = 1000  # grid cells across the circle's diameter: bounds the coverage grids' memory


def check_grid_km(grid_km: float, radius_km: float) -> float:
    """A grid spacing for a circle of `radius_km`: at most the radius, and at least fine enough
    for MAX_GRID_CELLS cells across; else RlhabError about `grid_km`, before any work."""
    lo = 2.0 * radius_km / MAX_GRID_CELLS
    if isinstance(grid_km, bool) or not isinstance(grid_km, (int, float)) or not lo <= grid_km <= radius_km:
        raise RlhabError(
            f"grid_km {shown(grid_km)}: must be at least {lo:g} and at most {radius_km:g} km "
            f"(the coverage radius; at most {MAX_GRID_CELLS} cells across the circle)",
            param="grid_km",
        )
    return float(grid_km)


def metric_grid(radius_km: float, grid_km: float = DEFAULT_GRID_KM) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell centres x [nx], y [ny], in_circle [ny, nx]): ceil(2R / grid) cells a side, centred."""
    if not grid_km > 0:
        raise ValueError("grid_km must be > 0")
    n = max(1, math.ceil(2.0 * radius_km / grid_km - 1e-9))
    centres = (np.arange(n) - (n - 1) / 2.0) * grid_km
    in_circle = np.hypot(centres[None, :], centres[:, None]) <= radius_km
    return centres, centres.copy(), in_circle


def _disc_counts(x_km: np.ndarray, y_km: np.ndarray, group: np.ndarray, n_groups: int, r_km: float, centres: np.ndarray) -> np.ndarray:
    """[n_groups, n, n] number of points of each group within r_km of each cell centre.

    Exact per point: for every grid row within r of the point, the covered columns form one
    interval |x_c - x| <= sqrt(r^2 - dy^2); intervals are added to a difference array and summed.
    """
    n = len(centres)
    g = float(centres[1] - centres[0]) if n > 1 else 1.0
    c0 = float(centres[0])
    x = np.asarray(x_km, np.float64).reshape(-1)
    y = np.asarray(y_km, np.float64).reshape(-1)
    grp = np.asarray(group, np.int64).reshape(-1)
    nr = int(math.floor(2.0 * r_km / g)) + 2
    rows = np.ceil((y - r_km - c0) / g).astype(np.int64)[:, None] + np.arange(nr)  # [P, nr]
    dy = c0 + rows * g - y[:, None]
    w2 = r_km * r_km - dy * dy
    w = np.sqrt(np.maximum(w2, 0.0))
    lo = np.clip(np.ceil((x[:, None] - w - c0) / g), 0, n).astype(np.int64)
    hi = np.clip(np.floor((x[:, None] + w - c0) / g), -1, n - 1).astype(np.int64)
    ok = (w2 >= 0) & (rows >= 0) & (rows < n) & (lo <= hi)
    base = (grp[:, None] * n + rows) * (n + 1)
    size = n_groups * n * (n + 1)
    diff = np.bincount((base + lo)[ok], minlength=size) - np.bincount((base + hi + 1)[ok], minlength=size)
    return np.cumsum(diff.reshape(n_groups, n, n + 1), axis=-1)[..., :n]


def coverage_heatmap(x_km, y_km, radius_km: float, sensor_radius_km: float, grid_km: float = DEFAULT_GRID_KM, cap: float | None = None):
    """(heat [ny, nx], grid_x_km [nx], grid_y_km [ny], in_circle [ny, nx]) for one episode.

    `x_km`, `y_km`: positions of every balloon at every counted step (e.g. [T, A]). heat[j, i]
    is the number of (step, balloon) pairs whose sensor disc holds cell centre (x_i, y_j),
    capped at `cap` (the episode length) when given.
    """
    gx, gy, in_circle = metric_grid(radius_km, grid_km)
    x = np.asarray(x_km).reshape(-1)
    heat = _disc_counts(x, y_km, np.zeros(x.size, np.int64), 1, sensor_radius_km, gx)[0]
    if cap is not None:
        heat = np.minimum(heat, cap)
    return heat, gx, gy, in_circle


def _separation(x: np.ndarray, y: np.ndarray, alt: np.ndarray, inside: np.ndarray, radius_km: float) -> tuple[float, float]:
    """(separation_ratio, separation_ratio_d) for one episode's steps [T, A], as the reward measures them."""
    team = team_terms(x.astype(np.float64), y.astype(np.float64), alt, radius_km, inside=inside)
    ratio_d = np.where(team.n_inside >= 2, team.mean_separation_km / (2.0 * radius_km), 0.0)
    return float(team.dispersion.mean()), float(ratio_d.mean())


def _covered_cells_per_step(x: np.ndarray, y: np.ndarray, r_km: float, centres: np.ndarray, in_circle: np.ndarray) -> np.ndarray:
    """[T] number of in-circle cells within r_km of any balloon at each step (x, y: [T, A]).

    Per grid row, each balloon covers one interval of columns and the circle holds one interval;
    the union of the clipped intervals is measured by sorting them and sweeping a running maximum.
    """
    n = len(centres)
    g = float(centres[1] - centres[0]) if n > 1 else 1.0
    c0 = float(centres[0])
    cols = np.arange(n)
    clo = np.where(in_circle, cols, n).min(axis=1)  # [rows] first in-circle column (n if none)
    chi = np.where(in_circle, cols, -1).max(axis=1)
    dy = centres[None, :, None] - y[:, None, :]  # [T, rows, A]
    w2 = r_km * r_km - dy * dy
    w = np.sqrt(np.maximum(w2, 0.0))
    xs = x[:, None, :]
    lo = np.maximum(np.ceil((xs - w - c0) / g), clo[:, None])
    hi = np.minimum(np.floor((xs + w - c0) / g), chi[:, None])
    empty = (w2 < 0) | (lo > hi)
    lo = np.where(empty, n + 1.0, lo)
    hi = np.where(empty, float(n), hi)
    order = np.argsort(lo, axis=-1)
    lo = np.take_along_axis(lo, order, axis=-1)
    hi = np.take_along_axis(hi, order, axis=-1)
    reach = np.maximum.accumulate(hi, axis=-1)  # furthest column covered by intervals 0..k
    before = np.concatenate([np.full_like(reach[..., :1], -1.0), reach[..., :-1]], axis=-1)
    fresh = np.maximum(hi - np.maximum(lo, before + 1.0) + 1.0, 0.0)
    return fresh.sum(axis=(1, 2))


def _coverage(x: np.ndarray, y: np.ndarray, radius_km: float, sensor_km: float, grid_km: float) -> tuple[float, float, float]:
    """(area_covered_pct, agent_area_covered_pct, coverage_over_time) for one episode's steps [T, A]."""
    T, A = x.shape
    gx, _, in_circle = metric_grid(radius_km, grid_km)
    n_cells = int(in_circle.sum())
    per_agent = _disc_counts(x, y, np.broadcast_to(np.arange(A), (T, A)), A, sensor_km, gx) > 0  # [A, n, n]
    agent_share = (per_agent & in_circle).sum(axis=(1, 2)) / n_cells
    area_share = (per_agent.any(axis=0) & in_circle).sum() / n_cells
    covered = sum(
        float(_covered_cells_per_step(x[t0 : t0 + _STEP_CHUNK], y[t0 : t0 + _STEP_CHUNK], sensor_km, gx, in_circle).sum())
        for t0 in range(0, T, _STEP_CHUNK)
    )
    return 100.0 * float(area_share), 100.0 * float(agent_share.mean()), covered / (n_cells * T)


def iso_time(t_s: float) -> str:
    """Seconds since 1970-01-01 UTC as an ISO 8601 string."""
    return _dt.datetime.fromtimestamp(float(t_s), tz=_dt.timezone.utc).isoformat()


def episode_metrics(traj, profile, grid_km: float = DEFAULT_GRID_KM) -> list[dict]:
    """One dict per episode: episode, seed, start_time, METRIC_COLUMNS, twr_balloon_<i>."""
    R = profile.region.coverage_radius_km
    sensor = profile.region.sensor_radius_km
    rows = []
    for e in range(traj.n_episodes):
        x, y = traj.x_km[e, 1:], traj.y_km[e, 1:]
        inside = traj.inside[e, 1:]
        twr = inside.mean(axis=0)
        sep, sep_d = _separation(x, y, traj.altitude_km[e, 1:], inside, R)
        area, agent_area, over_time = _coverage(x, y, R, sensor, grid_km)
        row = {
            "episode": int(traj.episode[e]),
            "seed": int(traj.seed),
            "start_time": iso_time(traj.start_time_s[e]),
            "group_twr": float(twr.mean()),
            "separation_ratio": sep,
            "separation_ratio_d": sep_d,
            "area_covered_pct": area,
            "agent_area_covered_pct": agent_area,
            "coverage_over_time": over_time,
            "episode_reward": float(traj.reward[e, 1:].astype(np.float64).sum()),
        }
        row.update({f"twr_balloon_{i}": float(v) for i, v in enumerate(twr)})
        rows.append(row)
    return rows


def summarize_rows(rows: list[dict], columns: list[str] | None = None) -> dict[str, dict[str, float]]:
    """column -> {mean, std (sample), median, min, max} over the rows (one per episode) of `episode_metrics`."""
    out = {}
    for col in columns or METRIC_COLUMNS:
        v = np.array([r[col] for r in rows], dtype=np.float64)
        out[col] = {
            "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "median": float(np.median(v)),
            "min": float(v.min()),
            "max": float(v.max()),
        }
    return out
