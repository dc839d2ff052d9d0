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
| no_fly_fraction | (profiles with `region.no_fly` only) mean over balloons of the fraction of steps inside a no-fly zone; `no_fly_fraction_balloon_<i>` per balloon | 0-1 |

Areas are counted on a square grid of cell centres (`grid_km` apart, centred on a circle, from
the south-west corner of a polygon's bounding box) restricted to those inside the region (its
no-fly zones included: seeing into a zone from outside is coverage); a cell is covered by a balloon when its centre lies within
the sensor radius. The coverage heatmap counts balloon-steps per cell, capped at the episode
length so team sizes compare (paper, Fig. "coverage trajectories").
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np

from rlhab.errors import RlhabError, shown
from rlhab.profile.limits import DEFAULT_GRID_KM
from rlhab.regions import Region, as_region, build_region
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
NO_FLY_COLUMNS = ["no_fly_fraction"]  # only in the rows of a profile with no-fly zones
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


def metric_grid(region: Region | float, grid_km: float = DEFAULT_GRID_KM) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell centres x [nx], y [ny], in_region [ny, nx]) of a region (a bare radius: the circle).

    A circle: ceil(2R / grid) cells a side, centred on it; a polygon: cells from its bounding
    box's south-west corner (`rlhab.regions`). A cell belongs to the region when its centre does.
    """
    if not grid_km > 0:
        raise ValueError("grid_km must be > 0")
    return as_region(region).grid(grid_km)


def _spacing(gx: np.ndarray, gy: np.ndarray) -> float:
    return float(gx[1] - gx[0]) if len(gx) > 1 else float(gy[1] - gy[0]) if len(gy) > 1 else 1.0


def _disc_counts(x_km: np.ndarray, y_km: np.ndarray, group: np.ndarray, n_groups: int, r_km: float, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """[n_groups, ny, nx] number of points of each group within r_km of each cell centre.

    Exact per point: for every grid row within r of the point, the covered columns form one
    interval |x_c - x| <= sqrt(r^2 - dy^2); intervals are added to a difference array and summed.
    """
    nx, ny = len(gx), len(gy)
    g = _spacing(gx, gy)
    x0, y0 = float(gx[0]), float(gy[0])
    x = np.asarray(x_km, np.float64).reshape(-1)
    y = np.asarray(y_km, np.float64).reshape(-1)
    grp = np.asarray(group, np.int64).reshape(-1)
    nr = int(math.floor(2.0 * r_km / g)) + 2
    rows = np.ceil((y - r_km - y0) / g).astype(np.int64)[:, None] + np.arange(nr)  # [P, nr]
    dy = y0 + rows * g - y[:, None]
    w2 = r_km * r_km - dy * dy
    w = np.sqrt(np.maximum(w2, 0.0))
    lo = np.clip(np.ceil((x[:, None] - w - x0) / g), 0, nx).astype(np.int64)
    hi = np.clip(np.floor((x[:, None] + w - x0) / g), -1, nx - 1).astype(np.int64)
    ok = (w2 >= 0) & (rows >= 0) & (rows < ny) & (lo <= hi)
    base = (grp[:, None] * ny + rows) * (nx + 1)
    size = n_groups * ny * (nx + 1)
    diff = np.bincount((base + lo)[ok], minlength=size) - np.bincount((base + hi + 1)[ok], minlength=size)
    return np.cumsum(diff.reshape(n_groups, ny, nx + 1), axis=-1)[..., :nx]


def coverage_heatmap(x_km, y_km, region: Region | float, sensor_radius_km: float, grid_km: float = DEFAULT_GRID_KM, cap: float | None = None):
    """(heat [ny, nx], grid_x_km [nx], grid_y_km [ny], in_region [ny, nx]) for one episode.

    `x_km`, `y_km`: positions of every balloon at every counted step (e.g. [T, A]). heat[j, i]
    is the number of (step, balloon) pairs whose sensor disc holds cell centre (x_i, y_j),
    capped at `cap` (the episode length) when given. `region`: a Region, or a circle's radius.
    """
    gx, gy, in_region = metric_grid(region, grid_km)
    x = np.asarray(x_km).reshape(-1)
    heat = _disc_counts(x, y_km, np.zeros(x.size, np.int64), 1, sensor_radius_km, gx, gy)[0]
    if cap is not None:
        heat = np.minimum(heat, cap)
    return heat, gx, gy, in_region


def _separation(x: np.ndarray, y: np.ndarray, alt: np.ndarray, inside: np.ndarray, region: Region) -> tuple[float, float]:
    """(separation_ratio, separation_ratio_d) for one episode's steps [T, A], as the reward measures them."""
    team = team_terms(x.astype(np.float64), y.astype(np.float64), alt, region, inside=inside)
    ratio_d = np.where(team.n_inside >= 2, team.mean_separation_km / (2.0 * region.size_km), 0.0)
    return float(team.dispersion.mean()), float(ratio_d.mean())


def _covered_cells_per_step(x: np.ndarray, y: np.ndarray, r_km: float, gx: np.ndarray, gy: np.ndarray, in_region: np.ndarray) -> np.ndarray:
    """[T] number of region cells within r_km of any balloon at each step (x, y: [T, A]).

    Per grid row, each balloon covers one interval of columns; the union of the intervals is
    found by sorting them and sweeping a running maximum, and the region's cells in each new
    piece are counted from the row's running sum of the region mask (any shape of region).
    """
    nx = len(gx)
    g = _spacing(gx, gy)
    x0 = float(gx[0])
    dy = gy[None, :, None] - y[:, None, :]  # [T, rows, A]
    w2 = r_km * r_km - dy * dy
    w = np.sqrt(np.maximum(w2, 0.0))
    xs = x[:, None, :]
    lo = np.maximum(np.ceil((xs - w - x0) / g), 0.0)
    hi = np.minimum(np.floor((xs + w - x0) / g), nx - 1.0)
    empty = (w2 < 0) | (lo > hi)
    lo = np.where(empty, nx + 1.0, lo)
    hi = np.where(empty, float(nx), hi)
    order = np.argsort(lo, axis=-1)
    lo = np.take_along_axis(lo, order, axis=-1)
    hi = np.take_along_axis(hi, order, axis=-1)
    reach = np.maximum.accumulate(hi, axis=-1)  # furthest column covered by intervals 0..k
    before = np.concatenate([np.full_like(reach[..., :1], -1.0), reach[..., :-1]], axis=-1)
    start = np.maximum(lo, before + 1.0)  # the new piece of each interval: columns start..hi
    fresh = hi >= start
    running = np.concatenate([np.zeros((len(gy), 1)), np.cumsum(in_region, axis=1)], axis=1).reshape(-1)  # [rows * (nx + 1)]
    row0 = (np.arange(len(gy)) * (nx + 1))[None, :, None]
    a = row0 + np.clip(start, 0, nx).astype(np.int64)
    b = row0 + np.clip(hi + 1.0, 0, nx).astype(np.int64)
    return np.where(fresh, running[b] - running[a], 0.0).sum(axis=(1, 2))


def _coverage(x: np.ndarray, y: np.ndarray, region: Region, sensor_km: float, grid_km: float) -> tuple[float, float, float]:
    """(area_covered_pct, agent_area_covered_pct, coverage_over_time) for one episode's steps [T, A]."""
    T, A = x.shape
    gx, gy, in_region = metric_grid(region, grid_km)
    n_cells = int(in_region.sum())
    per_agent = _disc_counts(x, y, np.broadcast_to(np.arange(A), (T, A)), A, sensor_km, gx, gy) > 0  # [A, ny, nx]
    agent_share = (per_agent & in_region).sum(axis=(1, 2)) / n_cells
    area_share = (per_agent.any(axis=0) & in_region).sum() / n_cells
    covered = sum(
        float(_covered_cells_per_step(x[t0 : t0 + _STEP_CHUNK], y[t0 : t0 + _STEP_CHUNK], sensor_km, gx, gy, in_region).sum())
        for t0 in range(0, T, _STEP_CHUNK)
    )
    return 100.0 * float(area_share), 100.0 * float(agent_share.mean()), covered / (n_cells * T)


def iso_time(t_s: float) -> str:
    """Seconds since 1970-01-01 UTC as an ISO 8601 string."""
    return _dt.datetime.fromtimestamp(float(t_s), tz=_dt.timezone.utc).isoformat()


def episode_metrics(traj, profile, grid_km: float = DEFAULT_GRID_KM) -> list[dict]:
    """One dict per episode: episode, seed, start_time, METRIC_COLUMNS, twr_balloon_<i>."""
    region = build_region(profile.region)
    sensor = profile.region.sensor_radius_km
    rows = []
    for e in range(traj.n_episodes):
        x, y = traj.x_km[e, 1:], traj.y_km[e, 1:]
        inside = traj.inside[e, 1:]
        twr = inside.mean(axis=0)
        sep, sep_d = _separation(x, y, traj.altitude_km[e, 1:], inside, region)
        area, agent_area, over_time = _coverage(x, y, region, sensor, grid_km)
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
        if region.has_no_fly:
            no_fly = region.no_fly_inside(x, y).mean(axis=0)  # recorded (float32) positions
            row["no_fly_fraction"] = float(no_fly.mean())
        row.update({f"twr_balloon_{i}": float(v) for i, v in enumerate(twr)})
        if region.has_no_fly:
            row.update({f"no_fly_fraction_balloon_{i}": float(v) for i, v in enumerate(no_fly)})
        rows.append(row)
    return rows


def summarize_rows(rows: list[dict], columns: list[str] | None = None) -> dict[str, dict[str, float]]:
    """column -> {mean, std (sample), median, min, max} over the rows (one per episode) of
    `episode_metrics`; by default METRIC_COLUMNS and, where the rows have them, NO_FLY_COLUMNS."""
    out = {}
    for col in columns or METRIC_COLUMNS + [c for c in NO_FLY_COLUMNS if rows and all(c in r for r in rows)]:
        v = np.array([r[col] for r in rows], dtype=np.float64)
        out[col] = {
            "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "median": float(np.median(v)),
            "min": float(v.min()),
            "max": float(v.max()),
        }
    return out
