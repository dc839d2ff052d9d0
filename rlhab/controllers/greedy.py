"""The paper's baseline controller: Voronoi/Lloyd waypoints and greedy altitude choice on the forecast.

Every `reassign_interval_steps` steps the coverage region is partitioned among the balloons'
current positions (outside ones projected onto it), relaxed with `lloyd_iterations` Lloyd
steps, and balloon i is given the centroid of its cell as waypoint (generator i stays generator
i, so the waypoint is one more Lloyd step: ``lloyd_relaxation(p, R, k + 1)[i]``). The region is
the view's (`rlhab.regions`): the circle exactly, or a polygon; no-fly zones are cut out of what
is partitioned, so a waypoint never lies inside one.

Each step, for each balloon, the FORECAST column at its position and time gives the ground
heading the wind would carry it on at every observation level. The target level is the one
whose heading points most directly at the waypoint; it changes only when another level heads
at least `hysteresis_deg` better (so it does not dither between near-equal levels). The action
then climbs or sinks toward the target level and maintains within `altitude_tolerance_km`.
Like the paper's baseline it ignores reachability. It sees only the forecast-only view.
"""

from __future__ import annotations

import numpy as np

from rlhab.choices import recorded_name
from rlhab.observe import Observed, ground_wind_kmps, signed_heading_rad, waypoints_km
from rlhab.regions import build_region
from rlhab.sim import ASCEND, DESCEND, MAINTAIN
from rlhab.views import ForecastView
from rlhab.winds import ColumnCache


def heading_miss_rad(view: ForecastView, wx_km: np.ndarray, wy_km: np.ndarray, cache: ColumnCache | None = None) -> np.ndarray:
    """[E, A, L] angle in [0, pi] between the forecast ground heading at each observation level
    and the way from each balloon to its waypoint (wx, wy) [E, A]."""
    x, y = view.x_km, view.y_km
    uv, _ = view.forecast_column(view.time_s[:, None], x, y, cache)  # [E, A, L] complex, m/s
    return np.abs(signed_heading_rad(ground_wind_kmps(view, uv, x, y), (wx_km - x) + 1j * (wy_km - y)))


def action_toward(target_km: np.ndarray, alt_km: np.ndarray, tolerance_km: float) -> np.ndarray:
    """[E, A] int64: ascend or descend toward the target altitude, maintain within the tolerance."""
    dz = target_km - alt_km
    return np.where(dz > tolerance_km, ASCEND, np.where(dz < -tolerance_km, DESCEND, MAINTAIN)).astype(np.int64)


class VoronoiController:
    """The greedy baseline (registered as ``greedy``); `name` is what run folders record (`RECORDED_NAMES`)."""

    name = recorded_name("greedy")

    def __init__(self, profile):
        cfg = profile.baseline
        self.iterations = cfg.lloyd_iterations
        self.interval_steps = cfg.reassign_interval_steps
        self.hysteresis_rad = np.deg2rad(cfg.hysteresis_deg)
        self.tolerance_km = cfg.altitude_tolerance_km
        self.domain = build_region(profile.region).lloyd_domain  # a radius, or the polygon minus no-fly zones
        self._waypoints: np.ndarray | None = None  # [E, A, 2] km
        self._level: np.ndarray | None = None  # [E, A] index of the target observation level
        self._extras: dict[str, np.ndarray] = {}
        self._columns = ColumnCache()  # only saves gathers; results are identical without it

    def reset(self, view: ForecastView, observed: Observed | None) -> None:
        self._waypoints = None
        self._level = None
        self._extras = {}

    def assign_waypoints(self, x_km: np.ndarray, y_km: np.ndarray) -> np.ndarray:
        """[E, A, 2] Voronoi/Lloyd waypoints for positions [E, A] (the waypoint observation's too)."""
        return waypoints_km(x_km, y_km, self.domain, self.iterations)

    def act(self, view: ForecastView, observed: Observed | None) -> np.ndarray:
        x, y, alt = view.x_km, view.y_km, view.alt_km
        due = (view.step % self.interval_steps) == 0
        if self._waypoints is None:
            self._waypoints = np.zeros((*x.shape, 2))
            due = np.ones_like(due)
        if due.any():
            self._waypoints[due] = self.assign_waypoints(x[due], y[due])
        wx, wy = self._waypoints[..., 0], self._waypoints[..., 1]

        miss = heading_miss_rad(view, wx, wy, self._columns)
        best = np.argmin(miss, axis=-1)
        if self._level is None:
            self._level = best
        else:
            current = np.take_along_axis(miss, self._level[..., None], axis=-1)[..., 0]
            better = np.take_along_axis(miss, best[..., None], axis=-1)[..., 0] < current - self.hysteresis_rad
            self._level = np.where(better, best, self._level)
        target_km = view.levels_km[self._level]
        action = action_toward(target_km, alt, self.tolerance_km)
        self._extras = {
            "waypoint_x_km": wx.astype(np.float32),
            "waypoint_y_km": wy.astype(np.float32),
            "target_altitude_km": target_km.astype(np.float32),
        }
        return action

    def extras(self) -> dict[str, np.ndarray]:
        return self._extras
