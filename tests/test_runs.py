"""Run folders: the files, their round trips, discovery, and atomic, reproducible writes."""

from __future__ import annotations

import csv
import json
import time

import numpy as np
import pytest

from rlhab.baseline import VoronoiController
from rlhab.errors import StoreError
from rlhab.metrics import METRIC_COLUMNS, episode_metrics
from rlhab.rollout import rollout
from rlhab.runs import find_runs, load_run, partial_dir, trajectories_from_dataset, write_run
from rlhab.store import Store

from baseline_helpers import tiny_profile


@pytest.fixture(scope="module")
def flown(winds6):
    profile = tiny_profile()
    traj = rollout(profile, winds6, VoronoiController(profile), seed=5, episodes=[0, 1, 2])
    return profile, traj, episode_metrics(traj, profile)


def test_write_and_load_round_trip(flown, tmp_path):
    profile, traj, rows = flown
    run_dir = write_run(tmp_path / "run", "baseline", "baseline", profile, traj, rows, {"grid_km": 5.0})
    assert sorted(p.name for p in run_dir.iterdir()) == ["episodes.csv", "episodes.json", "profile.yaml", "run.json", "trajectories.nc"]
    run = load_run(run_dir)
    assert run.rows == rows
    assert run.profile == profile
    assert run.kind == "baseline" and run.controller == "baseline"
    meta = run.meta
    assert (meta["profile"], meta["agents"], meta["seed"], meta["episodes"], meta["grid_km"]) == ("six_agents.yaml", 3, 5, 3, 5.0)
    assert meta["winds"] == {"forecast": "embedded:sw-us-july", "truth": "embedded:sw-us-july-truth"}
    assert meta["rlhab_version"] and meta["created"]

    ds = run.trajectories()
    assert dict(ds.sizes) == {"episode": 3, "step": profile.episode.steps + 1, "agent": 3}
    for name in ("x_km", "y_km", "lat", "lon", "altitude_km", "action", "inside", "waypoint_x_km", "waypoint_y_km"):
        assert ds[name].dims == ("episode", "step", "agent"), name
    assert ds["reward"].dims == ("episode", "step") and ds["start_time_s"].dims == ("episode",)
    assert ds["inside"].dtype == bool and ds["action"].dtype == np.int8
    back = trajectories_from_dataset(ds)
    for k, v in traj.arrays().items():
        np.testing.assert_array_equal(back.arrays()[k], v, err_msg=k)
    assert back.seed == 5


def test_csv_holds_the_same_rows_exactly(flown, tmp_path):
    profile, traj, rows = flown
    run_dir = write_run(tmp_path / "run", "baseline", "baseline", profile, traj, rows)
    with open(run_dir / "episodes.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        header = reader.fieldnames
        table = list(reader)
    assert header == ["episode", "seed", "start_time", *METRIC_COLUMNS, "twr_balloon_0", "twr_balloon_1", "twr_balloon_2"]
    for got, want in zip(table, rows, strict=True):
        assert int(got["episode"]) == want["episode"] and got["start_time"] == want["start_time"]
        for col in METRIC_COLUMNS:
            assert float(got[col]) == want[col]  # repr round-trips floats exactly
    assert json.loads((run_dir / "episodes.json").read_text()) == rows


def test_rewriting_gives_identical_files_and_drops_checkpoints(flown, tmp_path):
    profile, traj, rows = flown
    run_dir = tmp_path / "run"
    write_run(run_dir, "baseline", "baseline", profile, traj, rows)
    first = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name != "run.json"}
    partial_dir(run_dir).mkdir()
    (partial_dir(run_dir) / "batch-00000000-00003.npz").write_bytes(b"stale")
    write_run(run_dir, "baseline", "baseline", profile, traj, rows)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name != "run.json"} == first
    assert not partial_dir(run_dir).exists()
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".")]


def test_find_runs_lists_finished_runs_newest_last(flown, tmp_path):
    profile, traj, rows = flown
    store = Store(tmp_path / "home")
    older = write_run(store.new_run_dir("baseline", "six_agents"), "baseline", "baseline", profile, traj, rows)
    time.sleep(1.1)  # run.json's created has one-second resolution
    newer = write_run(store.new_run_dir("evaluate", "six_agents"), "evaluate", "qmix", profile, traj, rows, {"train_run": "x"})
    store.new_run_dir("baseline", "unfinished")  # no run.json: not a run yet
    assert [r.dir for r in find_runs(store)] == [older, newer]
    assert [r.dir for r in find_runs(store, "baseline")] == [older]
    assert find_runs(store, "train") == []
    with pytest.raises(StoreError):
        find_runs(store, "../etc")


def test_load_run_names_what_is_missing(tmp_path):
    with pytest.raises(StoreError, match="no run.json"):
        load_run(tmp_path)
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(StoreError, match="episodes.json"):
        load_run(tmp_path)
    (tmp_path / "episodes.json").write_text("[not json")
    with pytest.raises(StoreError, match="corrupt"):
        load_run(tmp_path)


def test_write_run_refuses_a_file_as_folder(flown, tmp_path):
    profile, traj, rows = flown
    (tmp_path / "f").write_text("x")
    with pytest.raises(StoreError, match="not a folder"):
        write_run(tmp_path / "f", "baseline", "baseline", profile, traj, rows)
