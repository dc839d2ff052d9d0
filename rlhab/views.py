"""What a controller (and the observation code) may see: the forecast-only view of a simulation.

A `ForecastView` holds the mission's constants (frame centre, the coverage region -- circle or
polygon and its no-fly zones, `rlhab.regions`: geometry that does not depend on the forecast --
flight band, step, mean vertical rate of each action), the FORECAST wind field and, once placed at a state, where the
balloons are and when. It holds no reference to the simulator, the truth wind or the episodes'
pre-drawn vertical-rate noise, so a controller given a view cannot read them: forecast-only is
a property of what it is handed, not a promise in a comment.

Every lookup is batched (any array shape in, the same shape out) and takes positions in the
region frame (km east/north of the centre), so a planner can roll out many candidate plans
of many balloons and episodes in one array pass.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rlhab.geometry.frame import ground_velocity_kmps, xy_to_latlon
from rlhab.regions import Region
from rlhab.sim import SimState, Simulator
from rlhab.winds import ColumnCache, WindField


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, slots=True)
class ForecastView:
    """The forecast and the frame; with `at`, the balloons at one step ([E] / [E, A] arrays)."""

    lat0: float  # region centre, degrees north
    lon0: float  # region centre, degrees east
    radius_km: float  # the coverage circle's radius (a polygon's size, sqrt(area / pi))
    sensor_radius_km: float
    alt_min_km: float  # the flight band
    alt_max_km: float
    dt_s: float  # seconds per step
    steps: int  # steps per episode
    n_agents: int
    rate_mean_mps: np.ndarray  # [3] mean vertical rate of each action (descend, maintain, ascend)
    forecast: WindField
    region: Region  # the coverage region's geometry: inside, no_fly_inside, boundary_distance_km, ...
    # where the balloons are now (None until placed with `at` / `placed`)
    episode: np.ndarray | None = None  # [E] episode index within the seed
    step: np.ndarray | None = None  # [E] steps taken
    time_s: np.ndarray | None = None  # [E] seconds since 1970-01-01 UTC
    x_km: np.ndarray | None = None  # [E, A]
    y_km: np.ndarray | None = None  # [E, A]
    alt_km: np.ndarray | None = None  # [E, A]

    @classmethod
    def of(cls, sim: Simulator) -> "ForecastView":
        """The view of a simulator's forecast and constants (placed nowhere yet)."""
        return cls(
            lat0=float(sim.lat0),
            lon0=float(sim.lon0),
            radius_km=float(sim.radius_km),
            sensor_radius_km=float(sim.profile.region.sensor_radius_km),
            alt_min_km=float(sim.alt_min_km),
            alt_max_km=float(sim.alt_max_km),
            dt_s=float(sim.dt_s),
            steps=int(sim.steps),
            n_agents=int(sim.n_agents),
            rate_mean_mps=_frozen(sim.rate_mean_mps),
            forecast=sim.winds.forecast,
            region=sim.region,
        )

    def at(self, state: SimState) -> "ForecastView":
        """This view placed at a simulator state: positions, altitudes, step and time (never the noise)."""
        return self.placed(state.time_s, state.x_km, state.y_km, state.alt_km, step=state.step, episode=state.episode)

    def placed(self, time_s, x_km, y_km, alt_km, step=None, episode=None) -> "ForecastView":
        """This view placed at balloons [E, A] at times [E]."""
        return replace(self, time_s=time_s, x_km=x_km, y_km=y_km, alt_km=alt_km, step=step, episode=episode)

    # ---- the frame ----------------------------------------------------------------------------
    @property
    def levels_km(self) -> np.ndarray:
        """[L] the forecast's altitude levels (the observation levels)."""
        return self.forecast.alt_km

    def latlon(self, x_km, y_km) -> tuple[np.ndarray, np.ndarray]:
        """Frame km -> (latitude, longitude)."""
        return xy_to_latlon(x_km, y_km, self.lat0, self.lon0)

    def ground_velocity_kmps(self, u_mps, v_mps, lat) -> tuple[np.ndarray, np.ndarray]:
        """Wind (u, v) in m/s at latitude `lat` -> frame velocity (dx/dt, dy/dt) in km/s."""
        return ground_velocity_kmps(u_mps, v_mps, lat, self.lat0)

    # ---- the forecast ---------------------------------------------------------------------------
    def forecast_uv(self, t_s, x_km, y_km, alt_km) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_mps, v_mps, outside) of the forecast at points (t_s broadcasts, e.g. [E, 1])."""
        lat, lon = self.latlon(x_km, y_km)
        return self.forecast.at(t_s, alt_km, lat, lon)

    def forecast_velocity_kmps(self, t_s, x_km, y_km, alt_km) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dx/dt, dy/dt) in km/s the forecast wind would carry balloons at, and `outside`: the
        simulator's motion equations, on the forecast instead of the truth."""
        lat, lon = self.latlon(x_km, y_km)
        u, v, outside = self.forecast.at(t_s, alt_km, lat, lon)
        vx, vy = self.ground_velocity_kmps(u, v, lat)
        return vx, vy, outside

    def forecast_column(self, t_s, x_km, y_km, cache: ColumnCache | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(uv [..., L] complex64 m/s on `levels_km`, outside [...]): the forecast column at points."""
        lat, lon = self.latlon(x_km, y_km)
        return self.forecast.column(t_s, lat, lon, cache)
