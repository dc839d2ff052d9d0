"""Run folders under a hostile or careless user and a failing disk (issue 10, classes 1, 2, 4 and 10):
resume never loses work, one writer per folder, every file-system fault is one line naming the
path, and a failed validation leaves nothing behind."""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

import rlhab.jobs.baseline as baseline_job
import rlhab.jobs.evaluate as evaluate_job
import rlhab.jobs.qmix_run as qmix_run
import rlhab.store as store_mod
from tiny import tiny_profile, tiny_set_args
from rlhab.cli.main import app
from rlhab.errors import RlhabError, StoreError
from rlhab.marl.policy import load_checkpoint
from rlhab.jobs import run_train
from rlhab.runs import LOCK_FILE, folder_lock

TINY_BASELINE = ["--set", "episode.steps=20", "--set", "agents=3", "-n", "2"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory, embedded_store_root, winds6):
    """A finished tiny training run (240 steps, checkpoints at 120 and 240)."""
    run = tmp_path_factory.mktemp("trained") / "run"
    run_train(profile=tiny_profile(), out_dir=run, winds=winds6, threads=1)
    return run


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(output: str) -> str:
    """The one error line (progress lines, such as a training's evaluations, may come before it)."""
    errors = [ln for ln in output.splitlines() if ln.strip()][-1:]
    assert errors and errors[0].startswith("error: ") and output.count("error:") == 1 and "Traceback" not in output, output
    return errors[0]


# ---- 1. resume never loses work -------------------------------------------------------------------------------
@pytest.mark.parametrize("damage", ["missing", "a folder", "garbage"])
def test_resume_without_a_usable_last_checkpoint_refuses_and_touches_nothing(trained, tmp_path, shared_winds, damage):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    last = run / "checkpoints" / "last.pt"
    last.unlink()
    if damage == "a folder":
        last.mkdir()
    elif damage == "garbage":
        last.write_bytes(b"not a checkpoint")
    before = _digests(run)
    r = CliRunner().invoke(app, ["train", "--resume", str(run), "--steps", "480", "--threads", "1"])
    assert r.exit_code == 2
    line = " ".join(_one_line(r.output).split())
    assert line.startswith(f"error: --resume {run}") and "last.pt" in line, line
    assert _digests(run) == before  # metrics.csv, best.pt, events and run.json as they were
    assert not (run / LOCK_FILE).exists()


def test_resume_before_the_first_checkpoint_starts_again_from_step_zero(tmp_path, shared_winds):
    run = tmp_path / "run"
    prof = tiny_profile()

    class Stop(Exception):
        pass

    def stop(d):
        raise Stop  # killed before any checkpoint: run.json says 0 steps, no last.pt

    with pytest.raises(Stop):
        run_train(profile=prof, out_dir=run, winds=shared_winds, threads=1, progress=stop)
    assert not (run / "checkpoints" / "last.pt").exists()
    result = run_train(resume=run, winds=shared_winds, threads=1)
    assert result.env_steps == prof.qmix.total_steps


def test_a_new_run_never_overwrites_an_old_runs_files(trained, tmp_path, shared_winds):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    (run / "run.json").unlink()  # run.json lost: the metrics, checkpoints and events are still the old run's
    before = _digests(run)
    r = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(run), "--threads", "1"])
    assert r.exit_code == 2 and "already holds a run (metrics.csv, checkpoints, tb)" in " ".join(r.output.split())
    assert _digests(run) == before


# ---- 2. one writer per folder ---------------------------------------------------------------------------------
HOLDER = textwrap.dedent("""
    import sys, time
    from rlhab.runs import folder_lock
    with folder_lock(sys.argv[1]):
        print("locked", flush=True)
        time.sleep(60)
""")


@pytest.fixture()
def held(tmp_path):
    """A folder whose lock another process holds; yields (folder, its PID)."""
    folder = tmp_path / "busy"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})  # fmt: skip
    assert proc.stdout.readline().strip() == "locked"
    yield folder, proc.pid
    proc.kill()
    proc.wait()


@pytest.mark.parametrize("argv", [
    ["baseline", *TINY_BASELINE, "--out", "{dir}"],
    ["train", *tiny_set_args(), "--out", "{dir}", "--threads", "1"],
    ["train", "--resume", "{dir}", "--threads", "1"],
    ["evaluate", "--run", "{trained}", "-n", "2", "--out", "{dir}"],
    ["report", "--compare", "baseline", "--runs", "{base}", "--out", "{dir}", "--bootstrap", "100"],
])  # fmt: skip
def test_a_second_writer_is_refused_naming_the_holders_pid(held, argv, trained, shared_winds, tmp_path):
    folder, pid = held
    base = tmp_path / "base"
    if argv[0] == "report":
        assert CliRunner().invoke(app, ["baseline", *TINY_BASELINE, "--out", str(base)]).exit_code == 0
    before = _digests(folder)
    args = [a.format(dir=folder, trained=trained, base=base) for a in argv]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    line = " ".join(_one_line(r.output).split())
    assert f"in use by another rlhab process (PID {pid})" in line and str(folder) in line, line
    assert _digests(folder) == before


def test_a_sweep_folder_has_one_driver(tmp_path, shared_winds, monkeypatch):
    out = tmp_path / "sweep"
    args = ["sweep", "--seeds", "0", "--jobs", "baseline", "-n", "1", "--set", "episode.steps=10", "--address", "none", "--out", str(out)]
    assert CliRunner().invoke(app, args).exit_code == 0
    with folder_lock(out):
        r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and f"PID {os.getpid()}" in r.output, r.output


def test_the_lock_is_gone_after_a_run_and_a_stale_one_does_not_block(tmp_path, shared_winds):
    out = tmp_path / "b"
    out.mkdir()
    (out / LOCK_FILE).write_text("999999\n")  # left by a run killed with -9: its flock died with it
    assert CliRunner().invoke(app, ["baseline", *TINY_BASELINE, "--out", str(out)]).exit_code == 0
    assert not (out / LOCK_FILE).exists() and (out / "run.json").is_file()


def test_the_lock_is_released_when_the_run_fails(tmp_path):
    folder = tmp_path / "f"
    with pytest.raises(ZeroDivisionError):
        with folder_lock(folder):
            1 / 0
    with folder_lock(folder):
        pass
    assert not (folder / LOCK_FILE).exists()


# ---- 4. the file system ---------------------------------------------------------------------------------------
@pytest.fixture()
def disk_full(monkeypatch):
    """Every atomic write under a folder fails with ENOSPC (as a full disk does) once `arm(folder, after=k)`
    has been called: the first k writes there succeed."""
    real = os.replace
    state = {"folder": None, "left": 0}

    def replace(src, dst, *a, **kw):
        if state["folder"] is not None and Path(dst).resolve().is_relative_to(state["folder"]):
            if state["left"] <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
            state["left"] -= 1
        return real(src, dst, *a, **kw)

    monkeypatch.setattr(store_mod.os, "replace", replace)

    def arm(folder: Path, after: int = 0) -> None:
        state.update(folder=Path(folder).resolve(), left=after)

    return arm


@pytest.mark.parametrize("argv", [
    ["baseline", *TINY_BASELINE, "--out", "{dir}"],
    ["train", *tiny_set_args(), "--out", "{dir}", "--threads", "1"],
    ["evaluate", "--run", "{trained}", "-n", "2", "--out", "{dir}"],
    ["report", "--compare", "baseline", "--runs", "{base}", "--out", "{dir}", "--bootstrap", "100"],
    ["sweep", "--seeds", "0", "--jobs", "baseline", "-n", "1", "--set", "episode.steps=10", "--address", "none", "--out", "{dir}"],
])  # fmt: skip
def test_a_full_disk_is_one_line_naming_the_file(disk_full, argv, trained, shared_winds, tmp_path):
    base = tmp_path / "base"
    if argv[0] == "report":
        assert CliRunner().invoke(app, ["baseline", *TINY_BASELINE, "--out", str(base)]).exit_code == 0
    out = tmp_path / "out"
    disk_full(out)
    r = CliRunner().invoke(app, [a.format(dir=out, trained=trained, base=base) for a in argv])
    assert r.exit_code == 2, r.output
    line = " ".join(_one_line(r.output).split())
    assert str(out) in line and "No space left on device" in line, line
    assert not [p for p in out.rglob("*.part")] and not (out / LOCK_FILE).exists()


def test_a_full_disk_in_the_middle_of_a_training_keeps_the_last_checkpoint(disk_full, tmp_path, shared_winds, monkeypatch):
    run = tmp_path / "run"
    real = qmix_run.save_checkpoint
    armed = []

    def save(path, sd):
        real(path, sd)
        if Path(path).name == "last.pt" and not armed:
            armed.append(path)
            disk_full(run)  # the disk fills after the first last.pt (at 120 of 240 steps)

    monkeypatch.setattr(qmix_run, "save_checkpoint", save)
    r = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(run), "--threads", "1"])
    assert r.exit_code == 2
    line = " ".join(_one_line(r.output).split())
    assert "No space left on device" in line and str(run) in line, line
    assert load_checkpoint(run / "checkpoints" / "last.pt")["counters"]["env_steps"] == 120  # whole
    disk_full(tmp_path / "elsewhere")  # space again: the run resumes to the end
    r = CliRunner().invoke(app, ["train", "--resume", str(run), "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(run / "checkpoints" / "last.pt")["counters"]["env_steps"] == 240


def test_a_checkpoint_write_that_torch_reports_as_runtime_error_is_one_line(tmp_path, shared_winds, monkeypatch):
    def failing(sd, f, *a, **kw):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")

    monkeypatch.setattr(torch, "save", failing)
    r = CliRunner().invoke(app, ["train", *tiny_set_args(), "--out", str(tmp_path / "run"), "--threads", "1"])
    assert r.exit_code == 2
    assert "checkpoints/" in _one_line(r.output) and "cannot be written" in r.output


@pytest.mark.parametrize("argv", [
    ["baseline", *TINY_BASELINE],
    ["train", *tiny_set_args(), "--threads", "1"],
    ["evaluate", "--run", "{trained}", "-n", "2"],
    ["report", "--compare", "baseline"],
    ["sweep", "--seeds", "0", "--jobs", "baseline", "--address", "none"],
    ["fetch-era5", "--month", "7", "--dry-run"],
    ["build-synthetic-winds", "--from", "embedded:sw-us-july", "--perturb"],
])  # fmt: skip
def test_rlhab_home_being_a_file_is_one_line(argv, trained, tmp_path, monkeypatch, job_winds):
    home = tmp_path / "home"
    home.write_text("not a folder")
    monkeypatch.setenv("RLHAB_HOME", str(home))
    r = CliRunner().invoke(app, [a.format(trained=trained) for a in argv])
    assert r.exit_code == 2, r.output
    assert f"RLHAB_HOME {home}: exists and is not a folder" in " ".join(_one_line(r.output).split())


@pytest.mark.parametrize("argv", [
    ["baseline", *TINY_BASELINE, "--out", "{out}"],
    ["train", *tiny_set_args(), "--out", "{out}", "--threads", "1"],
    ["evaluate", "--run", "{trained}", "-n", "2", "--out", "{out}"],
    ["report", "--compare", "baseline", "--out", "{out}"],
    ["sweep", "--seeds", "0", "--jobs", "baseline", "--address", "none", "--out", "{out}"],
])  # fmt: skip
@pytest.mark.parametrize("where", ["inside a file", "a file", "empty"])
def test_a_bad_out_is_refused_before_any_work(argv, where, trained, tmp_path, shared_winds, monkeypatch):
    monkeypatch.setattr(evaluate_job, "rollout", None)  # any work would be a TypeError, not exit 2
    monkeypatch.setattr(baseline_job, "rollout", None)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = {"inside a file": str(blocker / "sub"), "a file": str(blocker), "empty": ""}[where]
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    r = CliRunner().invoke(app, [a.format(out=out, trained=trained) for a in argv])
    assert r.exit_code == 2, r.output
    line = " ".join(_one_line(r.output).split())
    assert line.startswith("error: --out "), line
    assert ("empty path" in line) if where == "empty" else ("is not a folder" in line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_an_existing_folder_as_a_file_is_one_line(tmp_path):
    (tmp_path / "winds.nc").mkdir()
    with pytest.raises(StoreError, match=r"winds.nc: is a folder, not a file"):
        store_mod.atomic_write_text(tmp_path / "winds.nc", "x")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders; the ENOSPC fixture covers the write path")
def test_a_read_only_folder_is_one_line(tmp_path, shared_winds):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    try:
        r = CliRunner().invoke(app, ["baseline", *TINY_BASELINE, "--out", str(out)])
    finally:
        out.chmod(0o700)
    assert r.exit_code == 2 and str(out) in _one_line(r.output)


# ---- 10. a failed validation leaves nothing behind ------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["train", *tiny_set_args(), "--device", "bogus"],
    ["train", *tiny_set_args(), "--device", "bogus", "--out", "{out}"],
    ["evaluate", "--run", "{trained}", "--device", "bogus"],
    ["evaluate", "--run", "{trained}", "--device", "bogus", "--out", "{out}"],
    ["evaluate", "--run", "{trained}", "--grid-km", "0", "--out", "{out}"],
    ["baseline", *TINY_BASELINE, "--grid-km", "0", "--out", "{out}"],
])  # fmt: skip
def test_a_bad_argument_leaves_no_folder_and_does_no_work(argv, trained, tmp_path, shared_winds, embedded_home, monkeypatch):
    monkeypatch.setattr(evaluate_job, "rollout", None)  # any rollout would be a TypeError, not exit 2
    monkeypatch.setattr(baseline_job, "rollout", None)
    runs_before = sorted((embedded_home / "runs").rglob("*")) if (embedded_home / "runs").exists() else []
    out = tmp_path / "out"
    r = CliRunner().invoke(app, [a.format(out=out, trained=trained) for a in argv])
    assert r.exit_code == 2
    assert _one_line(r.output).split()[1] in ("--device", "--grid-km"), r.output
    assert not out.exists()
    runs_after = sorted((embedded_home / "runs").rglob("*")) if (embedded_home / "runs").exists() else []
    assert runs_after == runs_before


def test_library_calls_refuse_a_bad_device_before_the_folder(tmp_path, winds6):
    with pytest.raises(RlhabError) as err:
        run_train(profile=tiny_profile(), out_dir=tmp_path / "t", device="bogus", winds=winds6)
    assert err.value.param == "device" and not (tmp_path / "t").exists()


def test_only_the_file_systems_errors_become_a_write_error(tmp_path):
    class NetworkError(OSError):  # as requests' ConnectionError is: an OSError without an errno
        pass

    with pytest.raises(NetworkError):
        with store_mod.atomic_path(tmp_path / "part.nc"):
            raise NetworkError("connection refused")
    with pytest.raises(StoreError, match=r"part.nc: cannot be written \(No space left on device\)"):
        with store_mod.atomic_path(tmp_path / "part.nc"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert list(tmp_path.iterdir()) == []
