"""The batched simulation core: every episode and every balloon advanced in one array step.

State arrays are shaped [E, A] (episodes, agents). The core knows physics only: it is shared by
the PettingZoo environment (E = 1), the QMIX trainer (E = many), the baseline and evaluation.

Seeds: episode i of seed S draws everything it will ever need from its own generator,
PCG64(SeedSequence([S, i])), at reset: start positions, altitudes, start time and a table of
standard normals for every step's vertical rate. So an episode is the same whatever the batch
size, whatever else runs beside it, and whatever controller flies it (common random numbers:
controllers are compared on identical draws).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rlhab.errors import WindDataError
from rlhab.geometry.frame import ground_velocity_kmps, xy_to_latlon
from rlhab.profile import Profile
from rlhab.regions import build_region
from rlhab.winds import WindPair

DESCEND, MAINTAIN, ASCEND = 0, 1, 2
ACTION_NAMES = ("descend", "maintain", "ascend")
START_TIME_STEP_S = 3600.0  # episodes start on whole hours of the data


@dataclass(frozen=True)
class SimState:
    """Ground truth of a batch of episodes. Positions in the region frame (see `rlhab.geometry.frame`)."""

    seed: int
    episode: np.ndarray  # [E] int64 episode index within the seed
    start_time_s: np.ndarray  # [E] float64, seconds since 1970-01-01 UTC
    step: np.ndarray  # [E] int64 steps taken
    x_km: np.ndarray  # [E, A] east of the region centre
    y_km: np.ndarray  # [E, A] north of the region centre
    alt_km: np.ndarray  # [E, A]
    noise: np.ndarray  # [E, steps, A] float32 standard normals, one per step and balloon
    outside_data: np.ndarray  # [E, A] bool: the last step looked winds up past the data's edge
    dt_s: float  # seconds per step

    @property
    def n_episodes(self) -> int:
        return self.x_km.shape[0]

    @property
    def n_agents(self) -> int:
        return self.x_km.shape[1]

    @property
    def time_s(self) -> np.ndarray:
        """[E] absolute time now."""
        return self.start_time_s + self.dt_s * self.step


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of episode `episode` of seed `seed`; nothing else draws from it."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(episode)])))


class Simulator:
    """Physics of a profile over a pair of wind fields. Stateless: `reset` and `step` return states."""

    def __init__(self, profile: Profile, winds: WindPair):
        self.profile = profile
        self.winds = winds
        self.n_agents = profile.agents
        self.dt_s = profile.episode.dt_s
        self.steps = profile.episode.steps
        self.alt_min_km, self.alt_max_km = profile.episode.altitude_km
        self.lat0 = profile.region.center_lat
        self.lon0 = profile.region.center_lon
        self.region = build_region(profile.region)  # geometry only: circle or polygon, no-fly zones
        self.radius_km = self.region.size_km
        d = profile.dynamics
        # vertical-rate distributions indexed by action: mean and std in m/s
        self.rate_mean_mps = np.array([d.descend_mps[0], d.maintain_mps[0], d.ascend_mps[0]])
        self.rate_std_mps = np.array([d.descend_mps[1], d.maintain_mps[1], d.ascend_mps[1]])
        f, t = winds.forecast.time_s, winds.truth.time_s
        self.t_first_s = max(f[0], t[0])
        self.t_last_start_s = min(f[-1], t[-1]) - self.steps * self.dt_s
        if self.t_last_start_s < self.t_first_s:
            raise WindDataError(
                f"winds {winds.forecast.source} and {winds.truth.source}: their common time span is "
                f"shorter than one episode ({self.steps * self.dt_s / 3600:.1f} h)"
            )
        self.n_start_slots = int((self.t_last_start_s - self.t_first_s) // START_TIME_STEP_S) + 1

    # ---- reset ----------------------------------------------------------------------------
    def reset(self, seed: int, episodes) -> SimState:
        """Fresh episodes `episodes` (indices) of `seed`, in the order given."""
        idx = np.atleast_1d(np.asarray(episodes, dtype=np.int64))
        E, A = len(idx), self.n_agents
        x = np.empty((E, A))
        y = np.empty((E, A))
        alt = np.empty((E, A))
        start = np.empty(E)
        noise = np.empty((E, self.steps, A), dtype=np.float32)
        for e, i in enumerate(idx):
            rng = episode_rng(seed, int(i))
            x[e], y[e] = self.region.sample(rng, A)  # uniform over the region outside no-fly zones
            alt[e] = rng.uniform(self.alt_min_km, self.alt_max_km, A)
            start[e] = self.t_first_s + START_TIME_STEP_S * rng.integers(self.n_start_slots)
            noise[e] = rng.standard_normal((self.steps, A), dtype=np.float32)
        return SimState(
            seed=int(seed),
            episode=idx,
            start_time_s=start,
            step=np.zeros(E, dtype=np.int64),
            x_km=x,
            y_km=y,
            alt_km=alt,
            noise=noise,
            outside_data=np.zeros((E, A), dtype=bool),
            dt_s=self.dt_s,
        )

    # ---- physics --------------------------------------------------------------------------
    def truth_velocity_kmps(self, t_s, x_km, y_km, alt_km):
        """(dx/dt, dy/dt) in km/s from the TRUTH wind, and whether the lookup left the data."""
        lat, lon = xy_to_latlon(x_km, y_km, self.lat0, self.lon0)
        u, v, outside = self.winds.truth.at(t_s, alt_km, lat, lon)
        vx, vy = ground_velocity_kmps(u, v, lat, self.lat0)
        return vx, vy, outside

    def step(self, state: SimState, actions: np.ndarray) -> SimState:
        """Advance every episode by one step of dt_s under actions [E, A] in {0, 1, 2}.

        (1) w = mu[a] + sigma[a] * z                     vertical rate (m/s), z ~ N(0, 1) pre-drawn
        (2) h(t + dt/2) = clip(h + w dt / 2)            altitude at the midpoint (km)
            h(t + dt)   = clip(h + w dt)                altitude at the end; clipped to the band
        (3) k1 = V(t, p, h)                             truth ground velocity at the start
        (4) k2 = V(t + dt/2, p + k1 dt/2, h(t + dt/2))  ... at the midpoint
        (5) p(t + dt) = p + k2 dt                       midpoint (RK2) horizontal update
        """
        a = np.asarray(actions, dtype=np.int64)
        if a.shape != state.x_km.shape:
            raise ValueError(f"actions must have shape {state.x_km.shape}, got {a.shape}")
        if np.any((a < 0) | (a > 2)):
            raise ValueError("actions must be 0 (descend), 1 (maintain) or 2 (ascend)")
        dt = self.dt_s
        k = np.minimum(state.step, self.steps - 1)
        z = state.noise[np.arange(state.n_episodes), k]  # [E, A]
        # (1)
        w_mps = self.rate_mean_mps[a] + self.rate_std_mps[a] * z
        # (2)
        alt_mid = np.clip(state.alt_km + w_mps * dt / 2000.0, self.alt_min_km, self.alt_max_km)
        alt_new = np.clip(state.alt_km + w_mps * dt / 1000.0, self.alt_min_km, self.alt_max_km)
        t0 = state.time_s[:, None]
        # (3)
        k1x, k1y, out1 = self.truth_velocity_kmps(t0, state.x_km, state.y_km, state.alt_km)
        # (4)
        k2x, k2y, out2 = self.truth_velocity_kmps(
            t0 + dt / 2, state.x_km + k1x * dt / 2, state.y_km + k1y * dt / 2, alt_mid
        )
        # (5)
        return replace(
            state,
            x_km=state.x_km + k2x * dt,
            y_km=state.y_km + k2y * dt,
            alt_km=alt_new,
            step=state.step + 1,
            outside_data=out1 | out2,
        )

    # ---- views ----------------------------------------------------------------------------
    def latlon(self, state: SimState) -> tuple[np.ndarray, np.ndarray]:
        return xy_to_latlon(state.x_km, state.y_km, self.lat0, self.lon0)

    def done(self, state: SimState) -> np.ndarray:
        """[E] bool: the episode reached its time limit (truncation, never termination)."""
        return state.step >= self.steps
