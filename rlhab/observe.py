"""Local observations and the global state, batched, from the FORECAST wind only.

Local observation of balloon i (size 6 + 3 L + 5 (N - 1), every value in [0, 1] except the
goal distance in [0, 2]), in this order:

    own (6)        altitude (band -> [0, 1]); x, y (+-R -> [0, 1], clipped); inside flag;
                   distance to the centre / R (clipped to [0, 2]); compass bearing to the centre / 2 pi
    wind (3 L)     per level, from the forecast column at the balloon's position and time:
                   the level's altitude relative to the balloon (0.5 + (h_k - h) / (2 band), so 0.5
                   is "here"); the angle between the wind's heading and the direction to the
                   centre / pi (0: the wind blows straight home); speed / wind_speed_scale (clipped)
    teammates (5)  per other balloon in index order: x, y (as above); distance to balloon i / 2R
                   (clipped to [0, 1]); altitude; its distance to the centre / R (clipped to [0, 2])

On a polygon region (`rlhab.regions`) R is the region's size sqrt(area / pi), "the centre" is its
interior target (the pole of inaccessibility, which x, y are taken relative to), and the distance
feature is 1 - signed distance to the region's edge / size (0 deep inside, 1 on the edge), the
circle's distance / R by another name; the layout and its size are the same.

The paper's table also lists the shared goal (2 values), but its stated size 6 + 3 L + 5 (N - 1)
leaves no room for it, and in the region frame the goal is always the origin: it carries no
information, so the local observation drops it. The global state keeps it:

    state = per balloon [altitude, x, y, distance, inside, bearing, wind column (3 L)]
            + goal (0.5, 0.5) + coverage ratio N_in / N + dispersion score R_disp
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlhab.profile import Profile
from rlhab.rewards import TeamTerms, team_terms
from rlhab.views import ForecastView
from rlhab.winds import ColumnCache


@dataclass(frozen=True)
class Observed:
    """What the agents observe, and the team terms of the reward (computed on the way)."""

    obs: np.ndarray  # [E, A, obs_size] float32
    state: np.ndarray  # [E, state_size] float32
    outside_data: np.ndarray  # [E, A] the forecast column was looked up past the data's edge
    team: TeamTerms  # who is inside, how spread out: what `rlhab.rewards` scores


def obs_high(profile) -> np.ndarray:
    """Upper bounds of the local observation (lower bounds are all 0)."""
    L, N = profile.observation.levels, profile.agents
    own = np.array([1, 1, 1, 1, 2, 1], dtype=np.float32)
    mates = np.tile(np.array([1, 1, 1, 1, 2], dtype=np.float32), N - 1)
    return np.concatenate([own, np.ones(3 * L, dtype=np.float32), mates])


def state_high(profile) -> np.ndarray:
    L, N = profile.observation.levels, profile.agents
    per = np.concatenate([np.array([1, 1, 1, 2, 1, 1], dtype=np.float32), np.ones(3 * L, dtype=np.float32)])
    return np.concatenate([np.tile(per, N), np.ones(4, dtype=np.float32)])


class Observer:
    """Builds observations from a forecast-only view; holds only constants derived from the profile."""

    def __init__(self, view: ForecastView, profile: Profile):
        self.region = view.region
        self.R = view.region.size_km
        self.lo, self.hi = view.alt_min_km, view.alt_max_km
        self.levels_km = view.levels_km.astype(np.float32)  # [L]
        self.L = len(self.levels_km)
        if self.L != profile.observation.levels:
            raise ValueError("forecast must be resampled onto the observation levels")
        self.speed_scale = profile.observation.wind_speed_scale_mps
        self.N = view.n_agents
        self.column_cache = ColumnCache()
        # teammate j of balloon i, in index order without i: [N, N - 1]
        self.others = np.array([[j for j in range(self.N) if j != i] for i in range(self.N)], dtype=np.int64).reshape(self.N, self.N - 1)

    def __call__(self, now: ForecastView, cached: bool = True) -> Observed:
        """Observations of the balloons where `now` (a view placed with `at`) has them.

        `cached` reuses the forecast columns of the last call for balloons still in their cell and
        data interval (stepping a batch); points unrelated to the last call's (replay rows) pass
        False, which spares the comparison and keeps the cache for the stepping batch."""
        h = now.alt_km
        (E, N), L, R = h.shape, self.L, self.R
        team = team_terms(now.x_km, now.y_km, h, self.region, sensor_radius_km=now.sensor_radius_km)
        x, y = self.region.relative_km(now.x_km, now.y_km)  # from the target (a circle's: as they are)
        d_goal, pair, inside = team.distance_km, team.pair_km, team.inside
        band = self.hi - self.lo
        # features are written straight into their slices of the output (no stacking copies)
        obs = np.empty((E, N, 6 + 3 * L + 5 * (N - 1)), dtype=np.float32)
        own, wind = obs[..., :6], obs[..., 6 : 6 + 3 * L].reshape(E, N, L, 3)

        alt_n, x_n, y_n, inside_f, dist_n, bearing_n = (own[..., k] for k in range(6))
        np.divide(h - self.lo, band, out=alt_n, casting="same_kind")
        np.clip((x / R + 1.0) / 2.0, 0.0, 1.0, out=x_n, casting="same_kind")
        np.clip((y / R + 1.0) / 2.0, 0.0, 1.0, out=y_n, casting="same_kind")
        inside_f[...] = inside
        np.clip(self.region.home_ratio(d_goal, now.x_km, now.y_km), 0.0, 2.0, out=dist_n, casting="same_kind")
        np.divide(np.arctan2(-x, -y) % (2 * np.pi), 2 * np.pi, out=bearing_n, casting="same_kind")

        # wind column: forecast at the balloon's position and time, on the observation levels
        uv, out_fc = now.forecast_column(now.time_s[:, None], now.x_km, now.y_km, self.column_cache if cached else None)  # [E, N, L]
        home = (-x - 1j * y).astype(np.complex64)  # direction to the centre, as u + i v
        home = home / np.maximum(np.abs(home), 1e-9).astype(np.float32)
        np.clip(0.5 + (self.levels_km[None, None, :] - h[..., None].astype(np.float32)) / (2 * band), 0.0, 1.0, out=wind[..., 0])
        np.divide(np.abs(np.angle(uv * np.conj(home)[..., None])), np.pi, out=wind[..., 1], casting="same_kind")
        np.clip(np.abs(uv) / self.speed_scale, 0.0, 1.0, out=wind[..., 2])

        if N > 1:
            o = self.others
            mates = obs[..., 6 + 3 * L :].reshape(E, N, N - 1, 5)
            mates[..., 0] = x_n[:, o]
            mates[..., 1] = y_n[:, o]
            pair_o = np.take_along_axis(pair, np.broadcast_to(o, (E, N, N - 1)), axis=-1)
            np.clip(pair_o / (2 * R), 0.0, 1.0, out=mates[..., 2], casting="same_kind")
            mates[..., 3] = alt_n[:, o]
            mates[..., 4] = dist_n[:, o]

        gstate = np.empty((E, N * (6 + 3 * L) + 4), dtype=np.float32)
        per_agent = gstate[:, : N * (6 + 3 * L)].reshape(E, N, 6 + 3 * L)
        per_agent[..., :3] = own[..., :3]  # altitude, x, y
        per_agent[..., 3] = dist_n  # the state's order: distance before the inside flag
        per_agent[..., 4] = inside_f
        per_agent[..., 5] = bearing_n
        per_agent[..., 6:] = obs[..., 6 : 6 + 3 * L]
        gstate[:, -4:-2] = 0.5  # the goal, the frame's origin
        gstate[:, -2] = team.coverage
        gstate[:, -1] = team.dispersion
        return Observed(obs=obs, state=gstate, outside_data=out_fc, team=team)
