"""Local observations and the global state, batched, from the FORECAST wind only.

Two layouts, `observation.kind` of the profile: `paper` (the default, the paper's) and
`waypoint` (each balloon is shown its own target). L wind levels, N balloons, R the region's
size (a circle's radius), "band" the flight band's height. Every value lies in [0, hi] with hi
given by `obs_high` / `state_high`.

paper: observation of balloon i, size 6 + 3 L + 5 (N - 1)

| field | shape | encoding |
|---|---|---|
| altitude | 1 | (h - min) / band |
| x, y | 2 | (+-R -> [0, 1], clipped), from the region's centre |
| inside | 1 | 1 inside the region |
| distance to the centre | 1 | / R, clipped to [0, 2] |
| bearing to the centre | 1 | compass bearing / 2 pi |
| wind, per level | L x 3 | relative altitude 0.5 + (h_k - h) / (2 band) (0.5: "here"); the UNSIGNED angle between the wind's heading and the direction to the centre / pi (0: straight home); speed / wind_speed_scale (clipped) |
| teammates, in index order | (N - 1) x 5 | x, y (as above); distance to balloon i / 2R (clipped); altitude; its distance to the centre / R |

waypoint: observation of balloon i, size 9 + 4 L + 6 (N - 1). The waypoint w_i is the greedy
baseline's (`rlhab.controllers.greedy`): the centroid of balloon i's cell after
`baseline.lloyd_iterations` Lloyd steps of the team's current positions in the region
(`waypoints_km`), from positions the balloon already observes and the region's geometry alone.
It is recomputed at every observation from the positions of that step (a replay row holds
nothing more); greedy holds its waypoints for `baseline.reassign_interval_steps`, so the two
agree at the decisions of a policy whose decision interval is that interval (the bundled 10).

| field | shape | encoding |
|---|---|---|
| own, as paper | 6 | altitude, x, y, inside, distance and bearing to the centre |
| distance to the waypoint | 1 | km / 2R, clipped to [0, 1] |
| bearing to the waypoint | 2 | 0.5 + 0.5 sin(b), 0.5 + 0.5 cos(b): b its compass bearing (east, north of the unit vector to it; both 0.5 at it) |
| wind, per level | L x 4 | relative altitude (as paper); SIGNED angle a from the bearing to the waypoint to the wind's ground heading, 0.5 + a / 2 pi, a in (-pi, pi] counter-clockwise positive (0.5: straight at it; 0.75: 90 deg to its left, e.g. a wind blowing toward the north for a waypoint due east; 0.25: 90 deg to its right); the wind's ground velocity (u, v) in the region frame, 0.5 + u / (2 wind_speed_scale) and the same for v, clipped |
| teammates, in index order | (N - 1) x 6 | relative to balloon i: east and north offset 0.5 + d / 4R (clipped); distance / 2R (clipped); its altitude; its altitude relative to i, 0.5 + dh / (2 band); its distance to the centre / R |

On a polygon region (`rlhab.regions`) R is the region's size sqrt(area / pi), "the centre" is its
interior target (the pole of inaccessibility, which x, y are taken relative to), and the distance
feature is 1 - signed distance to the region's edge / size (0 deep inside, 1 on the edge), the
circle's distance / R by another name; the layout and its size are the same. The waypoint lies in
the region less its no-fly zones, as greedy's.

The paper's table also lists the shared goal (2 values), but its stated size 6 + 3 L + 5 (N - 1)
leaves no room for it, and in the region frame the goal is always the origin: it carries no
information, so the local observation drops it. The global state keeps it:

    state = per balloon [altitude, x, y, distance, inside, bearing, the rest of its own features
            and its wind column as observed (paper: 3 L; waypoint: 3 + 4 L)]
            + goal (0.5, 0.5) + coverage ratio N_in / N + dispersion score R_disp
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from rlhab.geometry.voronoi import lloyd_relaxation
from rlhab.profile import Profile
from rlhab.profile.sections import MATE_SIZE, own_size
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


class LazyObserved:
    """An `Observed` whose obs and state are built on first use (the waypoint layout).

    The waypoint's Lloyd relaxation is most of that layout's cost, and a rollout or a training
    step reads the observation only at its decisions while the reward needs the team terms at
    every step; the result is the same whenever it is read."""

    __slots__ = ("team", "outside_data", "_build", "_built")

    def __init__(self, team: TeamTerms, outside_data: np.ndarray, build: Callable[[], tuple[np.ndarray, np.ndarray]]):
        self.team, self.outside_data, self._build, self._built = team, outside_data, build, None

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._built is None:
            self._built, self._build = self._build(), None
        return self._built

    @property
    def obs(self) -> np.ndarray:
        return self._arrays()[0]

    @property
    def state(self) -> np.ndarray:
        return self._arrays()[1]


def waypoints_km(x_km: np.ndarray, y_km: np.ndarray, domain, lloyd_iterations: int) -> np.ndarray:
    """[..., A, 2] each balloon's waypoint for positions [..., A]: the centroid of its cell after
    `lloyd_iterations` Lloyd steps (generator i stays generator i, so the waypoint is one more
    step); `domain` is a region's `lloyd_domain`. What the greedy baseline flies toward."""
    return lloyd_relaxation(np.stack([x_km, y_km], axis=-1), domain, lloyd_iterations + 1)


def ground_wind_kmps(view: ForecastView, uv: np.ndarray, x_km: np.ndarray, y_km: np.ndarray) -> np.ndarray:
    """[..., L] complex dx/dt + i dy/dt in km/s: the frame velocity forecast winds uv [..., L] give balloons at (x, y)."""
    lat, _ = view.latlon(x_km, y_km)
    vx, vy = view.ground_velocity_kmps(uv.real, uv.imag, lat[..., None])
    return vx + 1j * vy


def signed_heading_rad(velocity: np.ndarray, to_target: np.ndarray) -> np.ndarray:
    """[..., L] angle in (-pi, pi] from the way to the target (complex [...]) to each velocity
    (complex [..., L]), counter-clockwise positive: +pi/2 is 90 degrees to the target's left."""
    return np.angle(velocity * np.conj(to_target)[..., None])


def obs_high(profile) -> np.ndarray:
    """Upper bounds of the local observation (lower bounds are all 0)."""
    L, N, kind = profile.observation.levels, profile.agents, profile.observation.kind
    own = np.array([1, 1, 1, 1, 2, 1] + [1, 1, 1] * (kind == "waypoint"), dtype=np.float32)
    mate = [1, 1, 1, 1, 1, 2] if kind == "waypoint" else [1, 1, 1, 1, 2]
    mates = np.tile(np.array(mate, dtype=np.float32), N - 1)
    return np.concatenate([own, np.ones(own_size(L, kind) - len(own), dtype=np.float32), mates])


def state_high(profile) -> np.ndarray:
    L, N, kind = profile.observation.levels, profile.agents, profile.observation.kind
    per = np.concatenate([np.array([1, 1, 1, 2, 1, 1], dtype=np.float32), np.ones(own_size(L, kind) - 6, dtype=np.float32)])
    return np.concatenate([np.tile(per, N), np.ones(4, dtype=np.float32)])


def relative_mates(out: np.ndarray, x_km, y_km, alt_km, others: np.ndarray, alt_n: np.ndarray, dist_n: np.ndarray, R: float, band: float) -> None:
    """Write each balloon's teammates [E, N, N - 1] relative to it into `out` [E, N, N - 1, 6]:
    east and north offset, distance, altitude, relative altitude, distance to the centre."""
    x, y, h = (np.asarray(a, dtype=np.float64) for a in (x_km, y_km, alt_km))
    dx, dy = x[:, others] - x[:, :, None], y[:, others] - y[:, :, None]  # [E, n, n - 1]
    out[..., 0] = np.clip(0.5 + dx / (4 * R), 0.0, 1.0)
    out[..., 1] = np.clip(0.5 + dy / (4 * R), 0.0, 1.0)
    out[..., 2] = np.clip(np.hypot(dx, dy) / (2 * R), 0.0, 1.0)
    out[..., 3] = alt_n[:, others]
    out[..., 4] = np.clip(0.5 + (h[:, others] - h[:, :, None]) / (2 * band), 0.0, 1.0)
    out[..., 5] = dist_n[:, others]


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
        self.kind = profile.observation.kind
        self.K = own_size(self.L, self.kind)  # own features and wind column
        self.lloyd_iterations = profile.baseline.lloyd_iterations  # the waypoint's: greedy's own setting
        self.N = view.n_agents
        self.column_cache = ColumnCache()
        # teammate j of balloon i, in index order without i: [N, N - 1]
        self.others = np.array([[j for j in range(self.N) if j != i] for i in range(self.N)], dtype=np.int64).reshape(self.N, self.N - 1)

    def __call__(self, now: ForecastView, cached: bool = True) -> Observed | LazyObserved:
        """Observations of the balloons where `now` (a view placed with `at`) has them.

        `cached` reuses the forecast columns of the last call for balloons still in their cell and
        data interval (stepping a batch); points unrelated to the last call's (replay rows) pass
        False, which spares the comparison and keeps the cache for the stepping batch. The
        waypoint layout comes as a `LazyObserved`: its obs and state are built when first read."""
        h = now.alt_km
        team = team_terms(now.x_km, now.y_km, h, self.region, sensor_radius_km=now.sensor_radius_km)
        x, y = self.region.relative_km(now.x_km, now.y_km)  # from the target (a circle's: as they are)
        # wind column: forecast at the balloon's position and time, on the observation levels
        uv, out_fc = now.forecast_column(now.time_s[:, None], now.x_km, now.y_km, self.column_cache if cached else None)  # [E, N, L]
        if self.kind == "waypoint":
            return LazyObserved(team, out_fc, lambda: self._waypoint(now, team, x, y, uv))
        E, N = h.shape
        obs = np.empty((E, N, self.K + MATE_SIZE["paper"] * (N - 1)), dtype=np.float32)
        own, wind = obs[..., :6], obs[..., 6 : self.K].reshape(E, N, self.L, 3)
        self._own(own, now, team, x, y)
        home = (-x - 1j * y).astype(np.complex64)  # direction to the centre, as u + i v
        home = home / np.maximum(np.abs(home), 1e-9).astype(np.float32)
        self._relative_altitude(wind[..., 0], h)
        np.divide(np.abs(np.angle(uv * np.conj(home)[..., None])), np.pi, out=wind[..., 1], casting="same_kind")
        np.clip(np.abs(uv) / self.speed_scale, 0.0, 1.0, out=wind[..., 2])

        if N > 1:
            o = self.others
            mates = obs[..., self.K :].reshape(E, N, N - 1, 5)
            mates[..., 0] = own[..., 1][:, o]
            mates[..., 1] = own[..., 2][:, o]
            pair_o = np.take_along_axis(team.pair_km, np.broadcast_to(o, (E, N, N - 1)), axis=-1)
            np.clip(pair_o / (2 * self.R), 0.0, 1.0, out=mates[..., 2], casting="same_kind")
            mates[..., 3] = own[..., 0][:, o]
            mates[..., 4] = own[..., 4][:, o]
        return Observed(obs=obs, state=self._state(obs, team), outside_data=out_fc, team=team)

    def _own(self, own: np.ndarray, now: ForecastView, team: TeamTerms, x, y) -> None:
        """The six own features both layouts begin with, into `own` [E, N, 6]."""
        R = self.R
        alt_n, x_n, y_n, inside_f, dist_n, bearing_n = (own[..., k] for k in range(6))
        np.divide(now.alt_km - self.lo, self.hi - self.lo, out=alt_n, casting="same_kind")
        np.clip((x / R + 1.0) / 2.0, 0.0, 1.0, out=x_n, casting="same_kind")
        np.clip((y / R + 1.0) / 2.0, 0.0, 1.0, out=y_n, casting="same_kind")
        inside_f[...] = team.inside
        np.clip(self.region.home_ratio(team.distance_km, now.x_km, now.y_km), 0.0, 2.0, out=dist_n, casting="same_kind")
        np.divide(np.arctan2(-x, -y) % (2 * np.pi), 2 * np.pi, out=bearing_n, casting="same_kind")

    def _relative_altitude(self, out: np.ndarray, h) -> None:
        band = self.hi - self.lo
        np.clip(0.5 + (self.levels_km[None, None, :] - h[..., None].astype(np.float32)) / (2 * band), 0.0, 1.0, out=out)

    def _state(self, obs: np.ndarray, team: TeamTerms) -> np.ndarray:
        """The global state: each balloon's own features (the state's order) and wind column, then the team's four values."""
        E, N, K = obs.shape[0], obs.shape[1], self.K
        gstate = np.empty((E, N * K + 4), dtype=np.float32)
        per_agent = gstate[:, : N * K].reshape(E, N, K)
        per_agent[..., :3] = obs[..., :3]  # altitude, x, y
        per_agent[..., 3] = obs[..., 4]  # the state's order: distance before the inside flag
        per_agent[..., 4] = obs[..., 3]
        per_agent[..., 5:] = obs[..., 5:K]  # bearing, the rest of the own features, wind column
        gstate[:, -4:-2] = 0.5  # the goal, the frame's origin
        gstate[:, -2] = team.coverage
        gstate[:, -1] = team.dispersion
        return gstate

    def _waypoint(self, now: ForecastView, team: TeamTerms, x, y, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obs, state) of the waypoint layout (see the module's docstring)."""
        E, N = now.alt_km.shape
        L, K, R = self.L, self.K, self.R
        obs = np.empty((E, N, K + MATE_SIZE["waypoint"] * (N - 1)), dtype=np.float32)
        own, wind = obs[..., :9], obs[..., 9:K].reshape(E, N, L, 4)
        self._own(own[..., :6], now, team, x, y)
        wp = waypoints_km(now.x_km, now.y_km, self.region.lloyd_domain, self.lloyd_iterations)
        to_wp = (wp[..., 0] - now.x_km) + 1j * (wp[..., 1] - now.y_km)  # [E, N] frame km
        dist_km = np.abs(to_wp)
        unit = np.where(dist_km > 0, to_wp / np.where(dist_km > 0, dist_km, 1.0), 0.0)
        np.clip(dist_km / (2 * R), 0.0, 1.0, out=own[..., 6], casting="same_kind")
        own[..., 7] = 0.5 + 0.5 * unit.real  # sin of the compass bearing: east
        own[..., 8] = 0.5 + 0.5 * unit.imag  # cos: north
        ground = ground_wind_kmps(now, uv, now.x_km, now.y_km)  # [E, N, L]
        self._relative_altitude(wind[..., 0], now.alt_km)
        wind[..., 1] = 0.5 + signed_heading_rad(ground, to_wp) / (2 * np.pi)
        scale = 2e-3 * self.speed_scale  # km/s -> 0.5 + m/s / (2 scale)
        np.clip(0.5 + ground.real / scale, 0.0, 1.0, out=wind[..., 2], casting="same_kind")
        np.clip(0.5 + ground.imag / scale, 0.0, 1.0, out=wind[..., 3], casting="same_kind")
        if N > 1:
            mates = obs[..., K:].reshape(E, N, N - 1, MATE_SIZE["waypoint"])
            relative_mates(mates, now.x_km, now.y_km, now.alt_km, self.others, own[..., 0], own[..., 4], R, self.hi - self.lo)
        return obs, self._state(obs, team)
