"""Run folders: what `rlhab baseline` and `rlhab evaluate` write, and how the report finds them.

    <run>/trajectories.nc   dims (episode, step, agent): x_km y_km lat lon altitude_km action inside
                            outside_data, reward [episode, step], start_time_s [episode], and the
                            controller's extras (waypoint_x_km, waypoint_y_km, ...)
    <run>/episodes.csv      one row per episode: episode, seed, start_time, METRIC_COLUMNS, twr_balloon_<i>
    <run>/episodes.json     the same rows as a JSON list
    <run>/profile.yaml      the resolved profile
    <run>/run.json          kind, controller, profile, agents, seed, episodes, rlhab_version, winds,
                            created, plus kind-specific fields; written last: a folder without it
                            is unfinished (its `.partial/` checkpoints let the work resume)

Every file is written to a temporary name and renamed. Apart from `created` (and timings a
caller adds to the metadata), the same episodes give byte-identical files.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from rlhab import __version__
from rlhab.errors import RlhabError, StoreError
from rlhab.metrics import METRIC_COLUMNS
from rlhab.profile import Profile, profile_from_dict
from rlhab.rollout import Trajectories
from rlhab.store import Store, atomic_path, atomic_write_json, atomic_write_text, utc_now, validate_name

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


def csv_text(rows: list[dict], columns: list[str] | None = None) -> str:
    """CSV with floats written exactly (repr), columns in the given order then any others."""
    cols = list(columns or [])
    for row in rows:
        cols.extend(k for k in row if k not in cols)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    return buf.getvalue()


def write_run(run_dir: Path, kind: str, controller: str, profile: Profile, traj: Trajectories, rows: list[dict], meta: dict | None = None) -> Path:
    """Write a whole run folder (run.json last, then drop the checkpoints); returns the folder."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise StoreError(f"run folder {run_dir}: exists and is not a folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "run.json").unlink(missing_ok=True)  # until rewritten, the folder is unfinished
    ds = trajectories_dataset(traj, profile, {"kind": kind, "controller": controller})
    encoding = {name: {"zlib": True, "complevel": 4, "shuffle": True} for name in ds.data_vars}
    with atomic_path(run_dir / "trajectories.nc", suffix=".nc") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    atomic_write_text(run_dir / "episodes.csv", csv_text(rows, ["episode", "seed", "start_time", *METRIC_COLUMNS]))
    atomic_write_json(run_dir / "episodes.json", rows)
    atomic_write_text(run_dir / "profile.yaml", profile.to_yaml())
    info = {
        "kind": kind,
        "controller": controller,
        "profile": profile.name,
        "agents": int(profile.agents),
        "seed": int(traj.seed),
        "episodes": int(traj.n_episodes),
        "rlhab_version": __version__,
        "winds": {"forecast": profile.winds.forecast, "truth": profile.winds.truth},
        "created": utc_now(),
        **(meta or {}),
    }
    atomic_write_json(run_dir / "run.json", info)
    shutil.rmtree(partial_dir(run_dir), ignore_errors=True)
    return run_dir


class RunMeta:
    """What every run folder's run.json says about it (mixed into `Run` and training runs)."""

    meta: dict

    @property
    def kind(self) -> str:
        return self.meta.get("kind", "")

    @property
    def controller(self) -> str:
        return self.meta.get("controller", "")


@dataclass(frozen=True)
class Run(RunMeta):
    """A finished run folder: its metadata, profile and per-episode rows."""

    dir: Path
    meta: dict
    profile: Profile
    rows: list[dict]

    def trajectories(self):
        """The trajectories as an xarray Dataset, read into memory (the file is closed again)."""
        import xarray as xr

        path = self.dir / "trajectories.nc"
        if not path.is_file():
            raise StoreError(f"run {self.dir}: no trajectories.nc")
        with xr.open_dataset(path) as ds:
            return ds.load()


def load_run(run_dir: Path) -> Run:
    """Read a finished run folder, or raise StoreError naming what is missing."""
    run_dir = Path(run_dir)
    meta_path = run_dir / "run.json"
    if not meta_path.is_file():
        raise StoreError(f"run {run_dir}: no run.json (not a run folder, or the run did not finish)")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        rows = json.loads((run_dir / "episodes.json").read_text(encoding="utf-8"))
        profile_data = yaml.safe_load((run_dir / "profile.yaml").read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise StoreError(f"run {run_dir}: missing {Path(err.filename).name}") from None
    except (json.JSONDecodeError, yaml.YAMLError, UnicodeDecodeError) as err:
        raise StoreError(f"run {run_dir}: a file is corrupt ({type(err).__name__})") from None
    if not isinstance(meta, dict) or not isinstance(rows, list):
        raise StoreError(f"run {run_dir}: run.json or episodes.json has the wrong shape")
    profile = profile_from_dict(profile_data, str(run_dir / "profile.yaml"))
    return Run(dir=run_dir, meta=meta, profile=profile, rows=rows)


def find_runs(store: Store, kind: str | None = None) -> list[Run]:
    """Finished runs under the store's runs/ (of one kind, or all), oldest first, newest last."""
    if kind is not None:
        validate_name(kind, "run kind")
    runs = []
    for path in store.list_runs(kind):
        try:
            runs.append(load_run(path))
        except RlhabError:
            continue  # unfinished or damaged folders are not runs yet
    runs.sort(key=lambda r: (str(r.meta.get("created", "")), r.dir.name))
    return runs
