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
from rlhab.runs import (
    METRICS_COLUMNS, SCHEMA, MetricsLog, Run, TrainRun, create_train_folder, existing_checkpoint, find_runs, find_train_runs,
    load_any, load_run, load_train_run, open_train_folder, partial_dir, read_meta, read_train_metrics, run_header,
    trajectories_from_dataset, write_run, write_train_meta,
)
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
    train = store.new_run_dir("train", "six_agents")
    write_train_meta(train, {**run_header("train", "qmix", profile.name, profile.agents, 0, 0, {}), "config": {}})
    (store.new_run_dir("train", "garbage") / "run.json").write_text("{")
    assert [r.dir for r in find_train_runs(store)] == [train] and [r.dir for r in find_runs(store)] == [older, newer]
    with pytest.raises(StoreError):
        find_runs(store, "../etc")


def test_load_run_names_what_is_missing(flown, tmp_path):
    with pytest.raises(StoreError, match="no run.json"):
        load_run(tmp_path)
    (tmp_path / "run.json").write_text('{"kind": "baseline"}')
    with pytest.raises(StoreError, match="missing episodes.json"):
        load_run(tmp_path)
    (tmp_path / "episodes.json").write_text("[not json")
    with pytest.raises(StoreError, match=f"{tmp_path / 'episodes.json'}: corrupt or not written by rlhab"):
        load_run(tmp_path)
    (tmp_path / "episodes.json").write_text("[]")
    with pytest.raises(StoreError, match="no profile.yaml"):
        load_run(tmp_path)


def test_every_kind_writes_schema_1_and_old_folders_without_it_still_read(flown, tmp_path):
    profile, traj, rows = flown
    run_dir = write_run(tmp_path / "run", "baseline", "baseline", profile, traj, rows)
    meta = json.loads((run_dir / "run.json").read_text())
    assert SCHEMA == 1 and meta["schema"] == 1
    del meta["schema"]  # as rlhab 0.1.0 wrote it
    (run_dir / "run.json").write_text(json.dumps(meta))
    assert load_run(run_dir).kind == "baseline"


@pytest.mark.parametrize(
    "text, why",
    [
        ("not json {", "JSONDecodeError"),
        ("[1, 2]", "not a JSON object"),
        ('{"kind": "baseline", "schema": "one"}', "schema 'one'"),
        ('{"kind": "sweep"}', "kind 'sweep'"),
        (b"\xff\xfe", "UnicodeDecodeError"),
    ],
)
def test_garbage_run_json_is_one_error_naming_the_file(tmp_path, text, why):
    path = tmp_path / "run.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(StoreError, match=rf"^{path}: corrupt or not written by rlhab \(.*{why}"):
        read_meta(tmp_path)


def test_a_newer_schema_is_refused_with_the_versions(tmp_path):
    (tmp_path / "run.json").write_text('{"kind": "train", "schema": 2}')
    with pytest.raises(StoreError, match="schema 2 is newer than this rlhab .* reads \\(1\\); upgrade rlhab"):
        read_meta(tmp_path)


def test_load_any_tells_training_from_episode_runs(flown, tmp_path):
    profile, traj, rows = flown
    base = write_run(tmp_path / "base", "baseline", "baseline", profile, traj, rows)
    train = tmp_path / "train"
    create_train_folder(train, profile)
    write_train_meta(train, {**run_header("train", "qmix", profile.name, profile.agents, 0, 0, {}), "config": {}})
    assert isinstance(load_any(base), Run) and isinstance(load_any(train), TrainRun)
    with pytest.raises(StoreError, match="a train run, not one with episodes"):
        load_run(train)
    with pytest.raises(StoreError, match="says kind 'baseline', not a training run"):
        load_train_run(base)
    with pytest.raises(StoreError, match="already holds a run"):
        create_train_folder(train, profile)
    assert open_train_folder(train)[1] == profile
    with pytest.raises(StoreError, match="not a training run folder"):
        open_train_folder(tmp_path / "nothing")
    with pytest.raises(StoreError, match="no best checkpoint \\(has: none\\)"):
        existing_checkpoint(train, "best")


def test_a_training_run_json_without_config_cannot_be_resumed(flown, tmp_path):
    profile = flown[0]
    create_train_folder(tmp_path, profile)
    write_train_meta(tmp_path, run_header("train", "qmix", profile.name, profile.agents, 0, 0, {}))
    with pytest.raises(StoreError, match="run.json: corrupt or not written by rlhab \\(a training run's has a config\\)"):
        open_train_folder(tmp_path)


def test_metrics_log_merges_a_step_keeps_rows_to_the_resume_step_and_reads_back(tmp_path):
    log = MetricsLog(tmp_path, None)
    log.add(10, {"episodes": 1, "charts/epsilon": 0.5, "losses/td_loss": None})
    log.add(10, {"eval/group_twr": 0.25})  # the evaluation lands on the same row
    log.add(20, {"episodes": 2, "charts/epsilon": 0.25})
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert lines[0].split(",") == METRICS_COLUMNS
    assert lines[1] == "10,1,,,,,0.5,,,,0.25,,," and lines[2] == "20,2,,,,,0.25,,,,,,,"
    cols = read_train_metrics(tmp_path / "metrics.csv")
    assert cols["env_steps"].tolist() == [10.0, 20.0] and np.isnan(cols["eval/group_twr"][1])
    MetricsLog(tmp_path, 15)  # a resumed session drops the rows past its checkpoint
    assert (tmp_path / "metrics.csv").read_text().splitlines() == lines[:2]


def test_write_run_refuses_a_file_as_folder(flown, tmp_path):
    profile, traj, rows = flown
    (tmp_path / "f").write_text("x")
    with pytest.raises(StoreError, match="not a folder"):
        write_run(tmp_path / "f", "baseline", "baseline", profile, traj, rows)
