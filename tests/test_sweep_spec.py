"""A sweep's spec and state under a careless or hostile user (issue 24, defects 3, 4, 8, 9c, 11):
trials rebuilt from the arguments, a sweep.json that disagrees refused, a removed run folder rerun,
a bounded trial count, an event log whose append costs the same at any size, grid values and Ray
addresses checked before any work. Only 127.0.0.1 is ever contacted."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from loopback_helpers import UnansweredPort, closed_port
from rlhab.cli.main import app
from rlhab.errors import RlhabError
from rlhab.store import Store
from rlhab.sweep.address import Address, check_reachable, parse_address
from rlhab.sweep.execute import _ray_dir, ray_available
from rlhab.sweep.spec import MAX_TRIALS, make_spec, spec_from_arguments
from rlhab.sweep.state import EVENTS_FILE, SWEEP_FILE, load_sweep, open_sweep

TINY = ["--set", "episode.steps=10", "--set", "agents=2", "-n", "1"]


def sweep(*args, out: Path) -> object:
    return CliRunner().invoke(app, ["sweep", *TINY, "--jobs", "baseline", "--address", "none", *map(str, args), "--out", str(out)])


def one_line_exit_2(result, *words: str) -> bool:
    lines = result.output.strip().splitlines()
    return result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and all(w in lines[0] for w in words)


@pytest.fixture()
def shared(shared_winds, embedded_home, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    return embedded_home


# ---- defect 4: a bounded trial count, checked before anything is built ---------------------------------------
def test_the_trial_count_is_capped_before_any_trial_or_profile_is_built(tmp_path):
    t0 = time.perf_counter()
    with pytest.raises(RlhabError, match=r"1 profiles x 64 agents values x 10000 seeds x 1 jobs make 640,000 trials; at most 10,000"):
        make_spec("six_agents.yaml", "0-9999", "baseline", grid={"agents": list(range(1, 65))})
    assert time.perf_counter() - t0 < 1.0  # nothing was expanded or loaded
    assert len(make_spec("six_agents.yaml", "0-4999", "baseline,train", episodes=1).trials()) == MAX_TRIALS  # the bound itself holds
    result = sweep("--seeds", "0-9999", "--grid", "agents=" + ",".join(map(str, range(1, 65))), out=tmp_path / "s")
    assert one_line_exit_2(result, "--grid", "640,000 trials") and not (tmp_path / "s").exists()


# ---- defect 11: every grid value through the profile loader, up front -------------------------------------------
def test_an_unknown_grid_key_or_a_bad_value_is_refused_before_any_work(tmp_path):
    result = sweep("--seeds", "0", "--grid", "bogus.key=1,2", out=tmp_path / "s")
    assert one_line_exit_2(result, "--grid bogus.key=1", "unknown key bogus"), result.output
    bad_value = sweep("--seeds", "0", "--grid", "episode.dt_s=60,-5", out=tmp_path / "s")
    assert one_line_exit_2(bad_value, "--grid episode.dt_s=-5", "dt_s"), bad_value.output
    assert not (tmp_path / "s").exists()


# ---- defect 3: trials come from the arguments; the folders decide what is done -------------------------------------
def test_a_removed_run_folder_is_rerun_and_an_edited_sweep_json_or_log_is_refused(shared, tmp_path):
    out = tmp_path / "s"
    assert sweep("--seeds", "0-1", out=out).exit_code == 0
    state = load_sweep(out)
    assert [t.status for t in state.trials] == ["done", "done"]
    gone = state.path(state.trials[1])
    for p in sorted(gone.rglob("*"), reverse=True):
        p.rmdir() if p.is_dir() else p.unlink()
    gone.rmdir()
    assert [t.status for t in load_sweep(out).trials] == ["done", "pending"]  # whatever the log says
    again = sweep("--seeds", "0-1", out=out)
    assert again.exit_code == 0 and "2 trials, 1 to run" in again.output and (gone / "run.json").is_file()

    spec_text = (out / SWEEP_FILE).read_text()
    edits = {
        "a trial count": lambda d: d.update(trials=0),
        "a seed": lambda d: d["arguments"].update(seeds=[0, 5]),
        "an old trial list": lambda d: (d.pop("format"), d.update(trials=[{"run": "../../escaped-run", "seed": 5}])),
        "an extra key": lambda d: d.update(extra=1),
    }
    for what, edit in edits.items():
        data = json.loads(spec_text)
        edit(data)
        (out / SWEEP_FILE).write_text(json.dumps(data))
        result = sweep("--seeds", "0-1", out=out)
        assert one_line_exit_2(result), (what, result.output)
    (out / SWEEP_FILE).write_text(spec_text)
    log = (out / EVENTS_FILE).read_text()
    (out / EVENTS_FILE).write_text(log + json.dumps({"run": "../../escaped-run", "status": "done", "attempts": 1}) + "\n")
    assert one_line_exit_2(sweep("--seeds", "0-1", out=out), "events.jsonl line")
    (out / EVENTS_FILE).write_text(log + '{"run": "baseline/six_agents-seed0", "sta')  # torn by a kill mid-append: skipped, then compacted
    assert sweep("--seeds", "0-1", out=out).exit_code == 0
    assert all(json.loads(line) for line in (out / EVENTS_FILE).read_text().splitlines())
    assert not (tmp_path / "escaped-run").exists() and sorted(p.name for p in out.iterdir()) == [
        ".attempts", ".owner.json", "baseline", "events.jsonl", "sweep.json"]  # fmt: skip


def test_an_event_costs_one_line_whatever_the_number_of_trials(tmp_path):
    sizes = {}
    for n in (10, MAX_TRIALS):
        spec = spec_from_arguments({"profiles": ["six_agents.yaml"], "seeds": list(range(n)), "jobs": ["baseline"], "sets": {},
                                    "grid": {}, "episodes": 1, "steps": None})  # fmt: skip
        state = open_sweep(tmp_path / str(n), spec)
        spec_file = (tmp_path / str(n) / SWEEP_FILE).read_bytes()
        trial = state.trials[-1]
        before = (state.dir / EVENTS_FILE).stat().st_size if (state.dir / EVENTS_FILE).exists() else 0
        state.update(trial, status="running", attempts=1)
        state.update(trial, status="failed", attempts=1, error="x")
        sizes[n] = (state.dir / EVENTS_FILE).stat().st_size - before
        assert (tmp_path / str(n) / SWEEP_FILE).read_bytes() == spec_file  # never rewritten
        assert state.count("failed") == 1 and state.count("pending") == n - 1
        assert load_sweep(state.dir).trials[-1].status == "failed"
    assert b"status" not in spec_file and b"run" not in spec_file  # sweep.json holds the spec, not the trials
    assert sizes[10] + 6 >= sizes[MAX_TRIALS] >= sizes[10]  # the same two lines (the label is 3 digits longer)


# ---- defect 8: the address's form, then a short connection, before the folder ------------------------------------------
@pytest.mark.parametrize("address", ["foo", "auto", "ray://127.0.0.1:1", "http://127.0.0.1:8265", "127.0.0.1:0", "127.0.0.1:65536",
                                     "127.0.0.1:x", ":6379", "a b:1"])  # fmt: skip
def test_an_address_of_the_wrong_form_is_one_line_before_the_folder_exists(address, tmp_path):
    with pytest.raises(RlhabError, match="address"):
        parse_address(address, {})
    result = CliRunner().invoke(app, ["sweep", *TINY, "--seeds", "0", "--jobs", "baseline", "--address", address, "--out", str(tmp_path / "s")])
    assert one_line_exit_2(result, "--address", "allowed: host:port"), result.output
    assert not (tmp_path / "s").exists()


def test_ray_address_from_the_environment_is_checked_and_named(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", "foo")
    result = CliRunner().invoke(app, ["sweep", *TINY, "--seeds", "0", "--jobs", "baseline", "--out", str(tmp_path / "s")])
    assert one_line_exit_2(result, "RAY_ADDRESS 'foo': expected host:port"), result.output
    assert parse_address(None, {"RAY_ADDRESS": "none"}) == Address("none") and parse_address(None, {}) == Address("local")
    assert parse_address("127.0.0.1:6379", {}) == Address("cluster", "127.0.0.1", 6379)
    assert not (tmp_path / "s").exists()


def test_a_closed_port_and_a_head_that_never_answers_are_refused_within_the_timeout(tmp_path):
    closed = closed_port()
    t0 = time.perf_counter()
    result = CliRunner().invoke(app, ["sweep", *TINY, "--seeds", "0", "--jobs", "baseline", "--address", f"127.0.0.1:{closed}",
                                      "--out", str(tmp_path / "s")])  # fmt: skip
    assert one_line_exit_2(result, f"--address 127.0.0.1:{closed}: cannot reach a Ray head there (Connection refused)"), result.output
    assert time.perf_counter() - t0 < 10 and not (tmp_path / "s").exists()
    with UnansweredPort() as port:
        time.sleep(0.2)
        t0 = time.perf_counter()
        with pytest.raises(RlhabError, match=r"no answer within 0.5 s"):
            check_reachable(Address("cluster", "127.0.0.1", port), timeout_s=0.5)
        assert time.perf_counter() - t0 < 3


# ---- defect 9c: Ray's folders never take a non-ASCII path ------------------------------------------------------------
def test_ray_folders_of_a_non_ascii_store_move_to_the_temp_folder(tmp_path):
    store = Store(tmp_path / "höme-ünï")
    for name, limit in (("ray", 40), ("ray-spill", None)):
        folder = _ray_dir(store, name, limit)
        assert str(folder).isascii() and folder.is_dir() and folder.name == f"rlhab-{name}-{os.getuid()}"
    ascii_store = Store(tmp_path / "h")
    assert _ray_dir(ascii_store, "ray-spill") == (tmp_path / "h" / "ray-spill").resolve()
    with pytest.raises(RlhabError, match="non-ASCII"):
        old = tempfile.tempdir
        tempfile.tempdir = str(tmp_path / "tëmp")
        try:
            _ray_dir(store, "ray", 40)
        finally:
            tempfile.tempdir = old


@pytest.mark.slow
@pytest.mark.skipif(not ray_available(), reason="Ray is not installed (pip install 'rlhab[ray]')")
def test_a_ray_sweep_runs_with_a_short_non_ascii_store_path(embedded_store_root, tmp_path):
    home = Path(tempfile.mkdtemp(prefix="rlhab-ü-"))  # under 40 characters: Ray's temp folder would sit in the store
    try:
        shutil.copytree(embedded_store_root / "datasets", home / "datasets")
        env = {**os.environ, "RLHAB_HOME": str(home), "OMP_NUM_THREADS": "1"}
        env.pop("RAY_ADDRESS", None)
        proc = subprocess.run([str(Path(sys.executable).with_name("rlhab")), "sweep", *TINY, "--jobs", "baseline", "--seeds", "0",
                               "--workers", "1", "--out", str(home / "s")], env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
        assert [t.status for t in load_sweep(home / "s").trials] == ["done"]
    finally:
        shutil.rmtree(home, ignore_errors=True)


# ---- a grid a job does not read does not repeat it (issue 22: references beside each training) -------------
def test_a_reference_grid_flies_both_controllers_beside_one_training_per_seed():
    spec = make_spec("six_agents.yaml", "1-2", "baseline,train,evaluate",
                     grid={"baseline.controller": ["greedy", "lookahead"], "observation.kind": ["paper", "waypoint"]})
    runs = [t.run for t in spec.trials()]
    # baseline: 2 controllers x 2 seeds; train and evaluate: 2 observation kinds x 2 seeds
    assert len(runs) == len(set(runs)) == 4 + 4 + 4
    assert "train/six_agents-observation.kind=waypoint-seed1" in runs
    assert not any(r.startswith(("train/", "evaluate/")) and "baseline.controller" in r for r in runs)
    assert "baseline/six_agents-baseline.controller=lookahead-seed2" in runs
    evaluate = [t for t in spec.trials() if t.job == "evaluate"]
    assert {t.train_run for t in evaluate} == {r for r in runs if r.startswith("train/")}
    # a qmix grid never repeats the baseline
    spec = make_spec("six_agents.yaml", "0", "baseline,train", grid={"qmix.lr": [1e-3, 5e-4]})
    assert [t.run for t in spec.trials()] == ["baseline/six_agents-seed0", "train/six_agents-qmix.lr=0.001-seed0",
                                               "train/six_agents-qmix.lr=0.0005-seed0"]


def test_algorithm_is_a_train_argument_in_the_folder_names_and_checked_before_any_work(tmp_path):
    """`--grid algorithm=...` is no profile key: train trials get it as the job's argument (and
    their evaluate trials the same folder names); the baseline trains nothing, so runs once."""
    pytest.importorskip("benchmarl")  # mappo is checked as an algorithm whose extra is installed
    spec = make_spec("six_agents.yaml", "0", "baseline,train,evaluate", grid={"algorithm": ["qmix", "mappo"]})
    runs = [t.run for t in spec.trials()]
    assert runs == ["baseline/six_agents-seed0", "train/six_agents-algorithm=qmix-seed0", "evaluate/six_agents-algorithm=qmix-seed0",
                    "train/six_agents-algorithm=mappo-seed0", "evaluate/six_agents-algorithm=mappo-seed0"]  # fmt: skip
    train = next(t for t in spec.trials() if t.run == "train/six_agents-algorithm=mappo-seed0")
    assert spec.job_arguments(train) == {"algorithm": "mappo"} and "algorithm" not in spec.overrides(train)
    result = sweep("--seeds", "0", "--grid", "algorithm=qmix,warp", out=tmp_path / "s")
    assert one_line_exit_2(result, "--grid algorithm='warp'", "unknown (allowed: qmix, mappo, ippo"), result.output
    assert not (tmp_path / "s").exists()
