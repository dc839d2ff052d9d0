"""`rlhab train`: the run folder, resumption (after kill -9 and Ctrl-C), one-line errors."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from tiny import TINY, tiny_profile, tiny_set_args
from rlhab.cli.main import app
from rlhab.marl.policy import load_checkpoint
from rlhab.jobs import run_train
from rlhab.runs import METRICS_COLUMNS

RLHAB = str(Path(sys.executable).parent / "rlhab")  # the installed console script


def _metrics(run_dir: Path) -> list[dict]:
    with open(run_dir / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_train_writes_the_run_folder_and_resumes_to_more_steps(shared_winds, tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(out), "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert "replay 88 bytes per transition" in " ".join(result.output.split())  # 3 agents: 3*6*4 + 8 + 3 + 4 + 1
    meta = json.loads((out / "run.json").read_text())
    assert meta["schema"] == 1 and meta["kind"] == "train" and meta["controller"] == "qmix" and meta["agents"] == 3 and meta["seed"] == 3
    assert meta["status"] == "finished" and meta["env_steps"] == 240
    assert meta["updates_per_env_step"] == TINY["qmix.updates_per_env_step"]
    # a decision is 4 episodes x 5 steps; updates start once replay holds a batch of 16 transitions
    # (4 decisions, 80 steps): decisions 4..12 credit 9 x 20 x 0.25 = 45 updates
    assert meta["updates"] == 45
    # the process's peak memory: at least what the replay and torch itself hold, printed as well
    import resource

    assert 50 < meta["peak_rss_mb"] <= resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 + 0.1  # a peak only grows
    assert "peak memory" in result.output
    assert set(os.listdir(out / "checkpoints")) == {"best.pt", "last.pt"}
    with open(out / "metrics.csv", newline="") as fh:
        assert next(csv.reader(fh)) == METRICS_COLUMNS
    assert "qmix:" in (out / "profile.yaml").read_text()

    again = CliRunner().invoke(app, ["train", "--resume", str(out), "--steps", "320"])
    assert again.exit_code == 0, again.output
    assert json.loads((out / "run.json").read_text())["env_steps"] == 320
    assert [int(r["env_steps"]) for r in _metrics(out)][-3:] == [240, 280, 320]


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_on_a_cpu_machine_is_one_line(shared_winds, tmp_path):
    result = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(tmp_path / "r"), "--device", "cuda"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines()[-1].startswith("error: --device cuda: CUDA is not available")


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--steps", "0"], "--steps 0: must be at least 1"),
        (["--threads", "0"], "--threads 0: must be at least 1"),
        (["--seed", "-1"], "--seed -1"),
        (["--device", "tpu"], "--device tpu"),
        (["--set", "qmix.mixer=sum"], "qmix.mixer"),
        (["--set", "qmix.decision_interval_steps=7"], "qmix.decision_interval_steps"),
        (["--resume", "/nonexistent/run"], "resume /nonexistent/run"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(shared_winds, tmp_path, args, culprit):
    result = CliRunner().invoke(app, ["train", *(tiny_set_args() if "--resume" not in args else []), "--out", str(tmp_path / "r"), *args]
                                if "--resume" not in args else ["train", *args])  # fmt: skip
    assert result.exit_code == 2, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("error:") and culprit in last
    assert "Traceback" not in result.output


def test_resume_refuses_a_new_profile_and_an_occupied_out(shared_winds, tmp_path):
    out = tmp_path / "run"
    run_train(profile=tiny_profile(**{"qmix.total_steps": 40}), out_dir=out)
    for given in ("four_agents.yaml", "six_agents.yaml"):  # the default, given, is given
        r1 = CliRunner().invoke(app, ["train", "--resume", str(out), "--profile", given])
        assert r1.exit_code == 2 and "leave out --profile" in r1.output
    r2 = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(out)])
    assert r2.exit_code == 2 and f"{out}: holds a finished train run of another command" in " ".join(r2.output.split())


def _spawn(home: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [RLHAB, "train", *tiny_set_args(**{"qmix.total_steps": 4000, "qmix.checkpoint_interval_steps": 40}),
           "--out", str(out), "--threads", "1", *extra]  # fmt: skip
    env = {**os.environ, "RLHAB_HOME": str(home)}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.is_file():
        assert proc.poll() is None, proc.communicate()[0]
        assert time.monotonic() - t0 < timeout_s
        time.sleep(0.05)


def _straight(tmp_path: Path, winds6) -> dict:
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # as the subprocess runs: the same arithmetic
    try:
        out = tmp_path / "straight"
        run_train(profile=tiny_profile(**{"qmix.total_steps": 4000, "qmix.checkpoint_interval_steps": 40}), out_dir=out, winds=winds6)
        return load_checkpoint(out / "checkpoints" / "last.pt")
    finally:
        torch.set_num_threads(n)


def _children(pid: int) -> set[int]:
    """Processes whose parent is `pid` (from /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
def test_a_run_killed_with_sigkill_resumes_to_the_same_networks(embedded_home, winds6, tmp_path):
    out = tmp_path / "run"
    proc = _spawn(embedded_home, out)
    _wait_for(out / "checkpoints" / "last.pt", proc)
    t0 = time.monotonic()
    while not (helpers := _children(proc.pid)):  # the replay-decoding helper, forked at the first update
        assert proc.poll() is None and time.monotonic() - t0 < 60
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()  # the helper reads the dead trainer's pipe as end-of-file and exits: no orphan
    while any(_running(h) for h in helpers):
        assert time.monotonic() - t0 < 10, f"decoding helper {helpers} outlived its killed trainer"
        time.sleep(0.05)
    killed_at = load_checkpoint(out / "checkpoints" / "last.pt")["counters"]["env_steps"]
    assert 0 < killed_at < 4000
    proc = subprocess.run([RLHAB, "train", "--resume", str(out), "--threads", "1"],
                          env={**os.environ, "RLHAB_HOME": str(embedded_home)}, capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    a, b = _straight(tmp_path, winds6), load_checkpoint(out / "checkpoints" / "last.pt")
    assert all(torch.equal(a["learner"]["agent"][k], b["learner"]["agent"][k]) for k in a["learner"]["agent"])
    assert all(torch.equal(a["learner"]["mixer"][k], b["learner"]["mixer"][k]) for k in a["learner"]["mixer"])


@pytest.mark.slow
def test_ctrl_c_saves_a_checkpoint_and_exits_130(embedded_home, tmp_path):
    out = tmp_path / "run"
    proc = _spawn(embedded_home, out)
    _wait_for(out / "checkpoints" / "last.pt", proc)
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, output
    assert "checkpoint saved" in output and "Traceback" not in output
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted"
    assert load_checkpoint(out / "checkpoints" / "last.pt")["counters"]["env_steps"] == meta["env_steps"]


def test_bench_train_reports_rate_updates_and_replay_bytes(embedded_home):
    result = CliRunner().invoke(app, ["bench", "--quick", "--json", "--only", "train"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert figures["train_env_steps_per_s"] > 0 and figures["train_updates_per_s"] > 0
    assert figures["train_env_steps_per_s_paper_net"] > 0
    assert figures["train_env_steps_per_update"] == 40  # the bundled profile's explicit ratio
    assert figures["train_bytes_per_transition"] == 163
    assert figures["train_bytes_per_transition_11_agents"] == 288
    # the full update (sampling, decoding, TD step) against a naive bare one, timed in the same run
    assert figures["train_bare_updates_per_s"] > 0 and figures["train_full_updates_per_s"] > 0
    assert figures["train_decision_interval_steps"] == 10  # the profile's own settings
    assert figures["torch_threads"] == 1
    # on one thread the decoding helper also computes the target networks' half of each TD target
    assert figures["train_target_ahead"] == (figures["train_decode_overlap"] == "process")
    assert figures["train_warmup_updates"] == 0  # --quick times from the first updates
