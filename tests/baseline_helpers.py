"""Builders for the baseline, metrics, rollout and run-folder tests: hand-made trajectories,
uniform hand-made wind fields, tiny profiles, and observations of simulator states."""

from __future__ import annotations

import dataclasses

import numpy as np

from rlhab.observe import Observer
from rlhab.profile import load_profile
from rlhab.rollout import Trajectories
from rlhab.views import ForecastView
from rlhab.winds import WindField, WindPair, observation_levels_km

TINY = {"episode.steps": 30, "agents": 3}


def tiny_profile(**overrides):
    return load_profile("six_agents.yaml", {**TINY, **overrides})


def observer_of(sim):
    """A simulator's `Observer` as rollout builds it, called on simulator states (through the view)."""
    view = ForecastView.of(sim)
    observer = Observer(view, sim.profile)
    return lambda state: observer(view.at(state))


def make_traj(x_km, y_km, radius_km: float = 150.0, reward=None, seed: int = 0, start_time_s=None, alt_km=None) -> Trajectories:
    """Trajectories from positions [E, T + 1, A] (or [T + 1, A] for one episode); inside from the positions."""
    x = np.asarray(x_km, np.float32)
    y = np.asarray(y_km, np.float32)
    if x.ndim == 2:
        x, y = x[None], y[None]
    E, T1, A = x.shape
    return Trajectories(
        seed=seed,
        episode=np.arange(E, dtype=np.int64),
        start_time_s=np.zeros(E) if start_time_s is None else np.asarray(start_time_s, np.float64),
        x_km=x,
        y_km=y,
        lat=np.zeros(x.shape),
        lon=np.zeros(x.shape),
        altitude_km=np.full(x.shape, 20.0, np.float32) if alt_km is None else np.asarray(alt_km, np.float32),
        inside=np.hypot(x, y) <= radius_km,
        outside_data=np.zeros(x.shape, bool),
        action=np.concatenate([np.ones((E, T1 - 1, A), np.int8), np.full((E, 1, A), -1, np.int8)], axis=1),
        reward=np.zeros((E, T1), np.float32) if reward is None else np.asarray(reward, np.float32).reshape(E, T1),
    )


def uniform_field(profile, heading_deg, speed_mps=10.0, source="hand-made") -> WindField:
    """A forecast on the observation levels, the same everywhere and always: level k blows toward
    math angle heading_deg[k] (0 = east, 90 = north) at speed_mps."""
    levels = observation_levels_km(profile)
    heading = np.deg2rad(np.asarray(heading_deg, np.float64))
    assert heading.shape == levels.shape
    speed = np.broadcast_to(np.asarray(speed_mps, np.float64), levels.shape)
    col = (speed * np.exp(1j * heading)).astype(np.complex64)
    nt, ny, nx = 3, 41, 41
    uv = np.broadcast_to(col, (nt, ny, nx, len(levels))).copy()
    r = profile.region
    return WindField(
        source=source,
        time_s=np.arange(nt) * 86400.0 * 3,
        lat0=r.center_lat - 10.0,
        dlat=0.5,
        nlat=ny,
        lon0=r.center_lon - 10.0,
        dlon=0.5,
        nlon=nx,
        alt_km=levels,
        uv=uv,
    )


def hand_winds(profile, heading_deg, speed_mps=10.0) -> WindPair:
    """Forecast from `uniform_field`; a truth that is calm (it only has to exist for the simulator)."""
    forecast = uniform_field(profile, heading_deg, speed_mps)
    return WindPair(forecast=forecast, truth=dataclasses.replace(forecast, uv=np.zeros_like(forecast.uv), source="calm"))
