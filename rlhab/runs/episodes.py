"""Episode run folders (baseline, evaluate): the episode tables and trajectories, written and read.

    <run>/trajectories.nc   dims (episode, step, agent): x_km y_km lat lon altitude_km action inside
                            outside_data, reward [episode, step], start_time_s [episode], and the
                            controller's extras (waypoint_x_km, waypoint_y_km, ...)
    <run>/episodes.csv      one row per episode: episode, seed, start_time, METRIC_COLUMNS, twr_balloon_<i>
    <run>/episodes.json     the same rows as a JSON list
    <run>/profile.yaml      the resolved profile
    <run>/run.json          the header of `runs.meta` plus grid_km, wall_s and the kind's fields;
                            written last: a folder without it is unfinished (its `.partial/`
                            rollout checkpoints let the work resume)

Every file is written to a temporary name and renamed. Apart from `created` (and timings a
caller adds to the metadata), the same episodes give byte-identical files.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlhab.version import __version__
from rlhab.errors import StoreError
from rlhab.metrics import METRIC_COLUMNS
from rlhab.profile import Profile
from rlhab.rollout import Trajectories
from rlhab.runs.csvtext import csv_text
from rlhab.runs.meta import META_FILE, PROFILE_FILE, RunMeta, read_meta, read_profile, read_text_file, run_header, write_meta
from rlhab.store import atomic_path, atomic_write_json, atomic_write_text

PARTIAL_DIR = ".partial"  # rollout checkpoints of an unfinished run
_PER_AGENT = ("x_km", "y_km", "lat", "lon", "altitude_km", "action", "inside", "outside_data")
_UNITS = {
    "x_km": "km east of the region centre",
    "y_km": "km north of the region centre",
    "lat": "degrees_north",
    "lon": "degrees_east",
    "altitude_km": "km",
    "action": "0 descend, 1 maintain, 2 ascend; -1 after the last step",
    "inside": "within the coverage circle",
    "outside_data": "a wind lookup left the data's area or time span",
    "reward": "team reward received on arriving at this step (0 at step 0)",
    "start_time_s": "seconds since 1970-01-01T00:00:00Z",
}


def partial_dir(run_dir: Path) -> Path:
    """Where a run's rollout keeps its finished batches until the run is written."""
    return Path(run_dir) / PARTIAL_DIR


def trajectories_dataset(traj: Trajectories, profile: Profile, attrs: dict | None = None):
    """The trajectories as an xarray Dataset with dims (episode, step, agent)."""
    import xarray as xr

    dims = ("episode", "step", "agent")
    data = {name: (dims, getattr(traj, name), {"description": _UNITS[name]}) for name in _PER_AGENT}
    data.update({name: (dims, value, {"description": "controller output at this step (NaN after the last)"}) for name, value in traj.extras.items()})
    data["reward"] = (("episode", "step"), traj.reward, {"description": _UNITS["reward"]})
    data["start_time_s"] = (("episode",), traj.start_time_s, {"description": _UNITS["start_time_s"]})
    r = profile.region
    return xr.Dataset(
        data,
        coords={
            "episode": ("episode", traj.episode),
            "step": ("step", np.arange(traj.n_steps + 1, dtype=np.int64)),
            "agent": ("agent", np.arange(traj.n_agents, dtype=np.int64)),
        },
        attrs={
            "seed": int(traj.seed),
            "profile": profile.name,
            "agents": int(profile.agents),
            "dt_s": float(profile.episode.dt_s),
            "center_lat": float(r.center_lat),
            "center_lon": float(r.center_lon),
            "coverage_radius_km": float(r.coverage_radius_km),
            "sensor_radius_km": float(r.sensor_radius_km),
            "rlhab_version": __version__,
            **(attrs or {}),
        },
    )


def trajectories_from_dataset(ds) -> Trajectories:
    """Back from a trajectories.nc Dataset to `Trajectories` (e.g. to recompute metrics)."""
    arrays = {name: ds[name].values for name in _PER_AGENT}
    arrays["inside"] = arrays["inside"].astype(bool)
    arrays["outside_data"] = arrays["outside_data"].astype(bool)
    arrays["action"] = arrays["action"].astype(np.int8)
    arrays["reward"] = ds["reward"].values
    arrays["start_time_s"] = ds["start_time_s"].values.astype(np.float64)
    arrays["episode"] = ds["episode"].values.astype(np.int64)
    known = set(_PER_AGENT) | {"reward", "start_time_s"}
    for name in ds.data_vars:
        if name not in known:
            arrays[f"extra:{name}"] = ds[name].values.astype(np.float32)
    return Trajectories.from_arrays(int(ds.attrs["seed"]), arrays)


EPISODES_CSV, EPISODES_JSON, TRAJECTORIES_NC = "episodes.csv", "episodes.json", "trajectories.nc"
EPISODE_KINDS = ("baseline", "evaluate")  # the kinds whose folders hold episodes


def write_run(run_dir: Path, kind: str, controller: str, profile: Profile, traj: Trajectories, rows: list[dict], meta: dict | None = None) -> Path:
    """Write a whole run folder (run.json last, then drop the checkpoints); returns the folder."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise StoreError(f"{run_dir}: exists and is not a folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / META_FILE).unlink(missing_ok=True)  # until rewritten, the folder is unfinished
    ds = trajectories_dataset(traj, profile, {"kind": kind, "controller": controller})
    encoding = {name: {"zlib": True, "complevel": 4, "shuffle": True} for name in ds.data_vars}
    with atomic_path(run_dir / TRAJECTORIES_NC, suffix=".nc") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    atomic_write_text(run_dir / EPISODES_CSV, csv_text(rows, ["episode", "seed", "start_time", *METRIC_COLUMNS]))
    atomic_write_json(run_dir / EPISODES_JSON, rows)
    atomic_write_text(run_dir / PROFILE_FILE, profile.to_yaml())
    winds = {"forecast": profile.winds.forecast, "truth": profile.winds.truth}
    header = run_header(kind, controller, profile.name, profile.agents, traj.seed, traj.n_episodes, winds)
    write_meta(run_dir, {**header, **(meta or {})})
    shutil.rmtree(partial_dir(run_dir), ignore_errors=True)
    return run_dir


@dataclass(frozen=True)
class Run(RunMeta):
    """A finished episode run folder: its metadata, profile and per-episode rows."""

    dir: Path
    meta: dict
    profile: Profile
    rows: list[dict]

    def trajectories(self):
        """The trajectories as an xarray Dataset, read into memory (the file is closed again)."""
        return self._read_trajectories(lambda ds: ds.load())

    def tracks(self, episodes: list[int], names: tuple[str, ...]) -> dict[int, dict[str, np.ndarray]]:
        """Some variables of some episodes from trajectories.nc (those it has), read without loading the rest."""
        path = self.dir / TRAJECTORIES_NC

        def pick(ds):
            have = set(ds["episode"].values.tolist())
            lost = [e for e in episodes if e not in have]
            if lost:
                raise StoreError(f"{path}: lacks episodes {lost[:10]}")
            return ds[[n for n in names if n in ds]].sel(episode=list(episodes)).load()

        sub = self._read_trajectories(pick)
        return {e: {n: sub[n].sel(episode=e).values for n in names if n in sub} for e in episodes}

    def _read_trajectories(self, read):
        """`read(ds)` of trajectories.nc, or StoreError naming the file when it is missing, truncated or foreign."""
        import xarray as xr

        path = self.dir / TRAJECTORIES_NC
        if not path.is_file():
            raise StoreError(f"{self.dir}: no trajectories.nc")
        try:
            with xr.open_dataset(path) as ds:
                if "episode" not in ds.coords or "step" not in ds.coords:
                    raise StoreError(f"{path}: corrupt or not written by rlhab (no episode/step axes)")
                return read(ds)
        except StoreError:
            raise
        except Exception as err:  # netCDF/HDF5 and xarray raise many types for a damaged file
            raise StoreError(f"{path}: corrupt or not written by rlhab (cannot be read: {type(err).__name__})") from None


def load_run(run_dir: Path) -> Run:
    """Read a finished episode run folder, or raise StoreError naming the file that is missing or corrupt."""
    run_dir = Path(run_dir)
    meta = read_meta(run_dir)
    if meta["kind"] not in EPISODE_KINDS:
        raise StoreError(f"{run_dir}: a {meta['kind']} run, not one with episodes ({', '.join(EPISODE_KINDS)})")
    path = run_dir / EPISODES_JSON
    rows = read_text_file(path, json.loads, f"{run_dir}: missing episodes.json")
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise StoreError(f"{path}: corrupt or not written by rlhab (not a list of rows)")
    return Run(dir=run_dir, meta=meta, profile=read_profile(run_dir), rows=rows)
