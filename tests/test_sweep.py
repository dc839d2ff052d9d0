"""`rlhab sweep`: trials, sweep.json, resumption, one-line failures, and the Ray executors.

Ray runs start and stop their own instance on 127.0.0.1 (the explicit cluster is stopped by
killing the process group of the `ray start --block` this test started); nothing reaches off the
machine.
"""

from __future__ import annotations

import ipaddress
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tiny import TINY, tiny_set_args
from rlhab.cli.main import app
from rlhab.errors import RlhabError
from rlhab.sweep import load_sweep, parse_grid_item, parse_jobs, parse_seeds
from rlhab.sweep.execute import ray_available
from rlhab.sweep.spec import make_spec
from test_pins import checkpoint_digest, metrics_without_wall_time

RLHAB = str(Path(sys.executable).with_name("rlhab"))
SETS = tiny_set_args()
needs_ray = pytest.mark.skipif(not ray_available(), reason="Ray is not installed (pip install 'rlhab[ray]')")


def _sweep(*args: str, home: Path, timeout: int = 600, extra_env: dict | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "RLHAB_HOME": str(home), "OMP_NUM_THREADS": "1", **(extra_env or {})}
    env.pop("RAY_ADDRESS", None)
    return subprocess.run([RLHAB, "sweep", *SETS, *args], env=env, capture_output=True, text=True, timeout=timeout)


def _single(tmp: Path, seed: int, episodes: int, steps: str | None = None) -> dict[str, Path]:
    """The three single commands for one seed, as `rlhab sweep` should reproduce them."""
    runs = {j: tmp / f"{j}{seed}" for j in ("baseline", "train", "evaluate")}
    more = ["--steps", steps] if steps else []
    for args in (["baseline", *SETS, "-n", str(episodes), "--seed", str(seed), "--out", str(runs["baseline"])],
                 ["train", *SETS, *more, "--seed", str(seed), "--threads", "1", "--out", str(runs["train"])],
                 ["evaluate", "--run", str(runs["train"]), "-n", str(episodes), "--seed", str(seed), "--out", str(runs["evaluate"])]):  # fmt: skip
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
    return runs


def _same_files(a: Path, b: Path, job: str) -> None:
    if job == "train":
        assert metrics_without_wall_time(a / "metrics.csv") == metrics_without_wall_time(b / "metrics.csv")
        for name in ("best", "last"):
            assert checkpoint_digest(a / "checkpoints" / f"{name}.pt") == checkpoint_digest(b / "checkpoints" / f"{name}.pt")
    else:
        for name in ("episodes.csv", "episodes.json", "profile.yaml", "trajectories.nc"):
            assert (a / name).read_bytes() == (b / name).read_bytes(), name


# ---- arguments ------------------------------------------------------------------------------
def test_seeds_jobs_and_grid_values_parse_as_documented():
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert parse_seeds("0,2,5") == (0, 2, 5) and parse_seeds("0-1,7") == (0, 1, 7)
    assert parse_jobs("evaluate,train") == ("train", "evaluate")
    assert parse_grid_item("agents=4,6,11") == ("agents", [4, 6, 11])
    assert parse_grid_item("qmix.hidden_sizes=[16],[32,32]") == ("qmix.hidden_sizes", [[16], [32, 32]])
    for bad in ("4-2", "a", "", "1,1", "-1"):
        with pytest.raises(RlhabError, match="seeds"):
            parse_seeds(bad)
    with pytest.raises(RlhabError, match="needs train"):
        parse_jobs("baseline,evaluate")
    with pytest.raises(RlhabError, match="grid"):
        parse_grid_item("agents")


def test_trials_expand_profile_grid_seed_and_job_into_fixed_run_folders():
    spec = make_spec("six_agents.yaml", "0-1", "train,evaluate", {"episode.steps": 30}, {"agents": [3, 4]}, 2)
    runs = [t.run for t in spec.trials()]
    assert len(runs) == 2 * 2 * 2
    assert runs[:4] == ["train/six_agents-agents=3-seed0", "evaluate/six_agents-agents=3-seed0",
                        "train/six_agents-agents=3-seed1", "evaluate/six_agents-agents=3-seed1"]  # fmt: skip
    assert spec.overrides(spec.trials()[-1]) == {"episode.steps": 30, "agents": 4}
    with pytest.raises(RlhabError, match="share the run folder"):
        make_spec("six_agents.yaml", "0", "baseline", grid={"region.name": ["a b", "a_b"]})
    with pytest.raises(RlhabError, match="episode.steps"):  # a bad --set fails every trial: refused up front
        make_spec("six_agents.yaml", "0", "baseline", sets={"episode.steps": 0})


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    for args in (["--seeds", "3-1"], ["--seeds", "0", "--jobs", "fly"], ["--seeds", "0", "--workers", "0"],
                 ["--seeds", "0", "--grid", "agents"], ["--seeds", "0", "--episodes", "0"]):  # fmt: skip
        result = CliRunner().invoke(app, ["sweep", *args, "--address", "none", "--out", str(tmp_path / "s")])
        assert result.exit_code == 2, (args, result.output)
        assert len(result.output.strip().splitlines()) == 1 and "error" in result.output


# ---- in-process -----------------------------------------------------------------------------
def test_in_process_sweep_without_ray_refuses_a_bad_grid_value_up_front_and_another_command(embedded_home, tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", *SETS, "--seeds", "1", "--jobs", "baseline", "-n", "2", "--grid", "region.sensor_radius_km=40,-1",
            "--out", str(out)]  # fmt: skip
    code = (f"import sys; sys.modules['ray'] = None; sys.argv = ['rlhab', *{args!r}]; "
            "from rlhab.cli.main import main; main()")  # fmt: skip
    env = {**os.environ, "RLHAB_HOME": str(embedded_home), "OMP_NUM_THREADS": "1"}
    env.pop("RAY_ADDRESS", None)
    bad = subprocess.run([sys.executable, "-c", code.replace("'--out'", "'--address', 'none', '--out'")], env=env, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 2 and "--grid region.sensor_radius_km=-1" in bad.stderr and not out.exists()
    code = code.replace("40,-1", "40")
    no_ray = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert no_ray.returncode == 2 and "pip install 'rlhab[ray]'" in no_ray.stderr  # the default address needs Ray
    assert not out.exists()
    code = code.replace("'--out'", "'--address', 'none', '--out'")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    state = load_sweep(out)
    (good,) = state.trials
    assert (good.status, good.overrides, good.run, good.attempts) == ("done", {"region.sensor_radius_km": 40}, "baseline/six_agents-region.sensor_radius_km=40-seed1", 1)
    assert state.done() == [good] and (state.path(good) / "run.json").is_file()
    assert json.loads((out / "sweep.json").read_text())["arguments"]["grid"] == {"region.sensor_radius_km": [40]}

    other = CliRunner().invoke(app, ["sweep", "--seeds", "0-1", "--address", "none", "--out", str(out)])
    assert other.exit_code == 2 and "holds a sweep of another command" in other.output


@needs_ray
@pytest.mark.slow  # starts Ray: over 20 s
def test_a_local_instance_listens_on_loopback_only_even_where_ray_was_imported_first(tmp_path):
    """Every listening socket of the private instance (GCS, raylet, agents, workers) is on the
    loopback interface and the node's address is 127.0.0.1, also in a process that imported ray
    before rlhab started it (Ray reads its one-machine setting at import: `rlhab sweep` once did
    exactly that and its servers listened on every interface)."""
    code = f"""
import json, os, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
import ray
from ray._private import ray_constants
from loopback_helpers import listening_addresses
from rlhab.store import Store
from rlhab.sweep.execute import _start_ray
from pathlib import Path
_start_ray(None, 1, Store(Path({str(tmp_path / "home")!r})))
assert ray.get(ray.remote(lambda: 7).remote()) == 7  # a worker is up, and listening too
out = dict(node=ray.nodes()[0]["NodeManagerAddress"], listening=listening_addresses(os.getpid()),
           setting_restored=ray_constants.ENABLE_RAY_CLUSTER)
ray.shutdown()
print(json.dumps(out))
"""
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["node"] == "127.0.0.1"
    assert len(out["listening"]) >= 3, out  # at least the GCS, the raylet and the worker
    assert all(ipaddress.ip_address(a.rsplit(":", 1)[0]).is_loopback for a in out["listening"]), out["listening"]
    assert out["setting_restored"] is True  # joining a real cluster later still finds the outward address


@needs_ray
@pytest.mark.slow  # starts Ray: over 20 s
def test_a_ray_sweep_writes_the_single_commands_run_folders_and_a_rerun_does_no_work(embedded_home, tmp_path):
    out = tmp_path / "s"
    t0 = time.perf_counter()
    first = _sweep("--seeds", "0-1", "-n", "2", "--workers", "2", "--out", str(out), home=embedded_home)
    wall_s = time.perf_counter() - t0
    assert first.returncode == 0, first.stderr + first.stdout
    state = load_sweep(out)
    assert [t.status for t in state.trials] == ["done"] * 6 and all(t.attempts == 1 for t in state.trials)
    print(f"ray sweep of 6 trials: {wall_s:.1f} s wall, {sum(t.wall_s for t in state.trials):.1f} s of trial time")
    single = _single(tmp_path / "single", 1, 2)  # seed 1: not the profile's default seed 0
    for t in (t for t in state.trials if t.seed == 1):
        _same_files(state.path(t), single[t.job], t.job)
    sessions = sorted((embedded_home / "ray").glob("session_2*"))
    again = _sweep("--seeds", "0-1", "-n", "2", "--workers", "2", "--out", str(out), home=embedded_home)
    assert again.returncode == 0 and "nothing to run" in again.stdout
    assert sorted((embedded_home / "ray").glob("session_2*")) == sessions  # Ray was not even started
    assert load_sweep(out).trials == state.trials


@needs_ray
@pytest.mark.slow
def test_a_training_whose_worker_is_killed_retries_and_evaluates_as_if_uninterrupted(embedded_home, tmp_path):
    out, steps = tmp_path / "s", str(8 * TINY["qmix.total_steps"])
    env = {**os.environ, "RLHAB_HOME": str(embedded_home), "OMP_NUM_THREADS": "1"}
    env.pop("RAY_ADDRESS", None)
    cmd = [RLHAB, "sweep", *SETS, "--seeds", "2", "--jobs", "train,evaluate", "-n", "2", "--steps", steps, "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    train_dir, attempts = out / "train" / "six_agents-seed2", out / ".attempts" / "train-six_agents-seed2"
    deadline = time.time() + 300
    while not (train_dir / "checkpoints" / "last.pt").is_file() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert json.loads((train_dir / "run.json").read_text())["status"] != "finished"
    os.kill(int(attempts.read_text().split()[-1]), signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr + stdout
    train, evaluate = load_sweep(out).trials
    assert train.attempts == 2 and train.status == evaluate.status == "done"
    single = _single(tmp_path / "single", 2, 2, steps)
    _same_files(train_dir, single["train"], "train")
    _same_files(out / evaluate.run, single["evaluate"], "evaluate")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def ray_head(tmp_path_factory, embedded_home):
    """A `ray start --head` on 127.0.0.1, stopped by killing its own process group afterwards."""
    port, temp = _free_port(), tmp_path_factory.mktemp("rh")
    env = {**os.environ, "RLHAB_HOME": str(embedded_home), "RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    ray = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
                             "--include-dashboard=false", "--temp-dir", str(temp)],  # fmt: skip
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)


@needs_ray
@pytest.mark.slow
def test_a_sweep_joins_an_explicit_ray_cluster_through_address(ray_head, embedded_home, tmp_path):
    out = tmp_path / "s"
    for _ in range(60):  # the head takes a few seconds to listen
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", int(ray_head.rsplit(":", 1)[1]))) == 0:
                break
        time.sleep(0.5)
    proc = _sweep("--seeds", "0-1", "--jobs", "baseline", "-n", "2", "--address", ray_head, "--out", str(out),
                  home=embedded_home, extra_env={"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"})  # fmt: skip
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert [t.status for t in load_sweep(out).trials] == ["done", "done"]
