"""One folder-ownership check for every job that writes a folder (issue 24, defect 1): a folder
that holds another command's run, report or sweep is refused with exit 2 and one line, before
anything in it changes; the same command resumes (or redoes) its own folder."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tiny import tiny_set_args
from rlhab.cli.main import app
from rlhab.errors import StoreError
from rlhab.runs import OWNER_FILE, claim_folder

T = ["-n", "2", "--set", "episode.steps=60", "--set", "agents=3"]


def digests(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def invoke(*args) -> object:
    return CliRunner().invoke(app, [str(a) for a in args])


def refused(result, *words: str) -> bool:
    lines = result.output.strip().splitlines()
    return result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: --out ") and all(w in lines[0] for w in words)


# ---- the check itself ----------------------------------------------------------------------------------
def test_a_claim_holds_for_the_same_command_and_refuses_any_other(tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    claim_folder(folder, "baseline", {"seed": 0, "episodes": 2}, "out")
    assert json.loads((folder / OWNER_FILE).read_text()) == {"kind": "baseline", "command": {"episodes": 2, "seed": 0}}
    claim_folder(folder, "baseline", {"episodes": 2, "seed": 0}, "out")  # the same command, keys in any order: resumes
    with pytest.raises(StoreError, match=r"holds an unfinished baseline run of another command \(it differs in seed\)"):
        claim_folder(folder, "baseline", {"seed": 7, "episodes": 2}, "out")
    (folder / "run.json").write_text("{}")
    for kind in ("evaluate", "train", "report", "sweep"):
        with pytest.raises(StoreError, match="holds a finished baseline run of another command"):
            claim_folder(folder, kind, {"seed": 0, "episodes": 2}, "out")
    with pytest.raises(StoreError, match="holds a finished baseline run"):
        claim_folder(folder, "train", None, "resume")  # train --resume of a baseline folder


def test_a_folder_of_run_files_without_a_claim_is_refused_but_a_lone_partial_resumes(tmp_path):
    for name in ("run.json", "sweep.json", "report.json", "episodes.csv", "trajectories.nc", "metrics.csv", "checkpoints"):
        folder = tmp_path / name.replace(".", "-")
        folder.mkdir()
        (folder / name).write_text('{"kind": "train"}' if name == "run.json" else "x")
        with pytest.raises(StoreError, match=f"already holds .*{name}"):
            claim_folder(folder, "baseline", {"seed": 0}, "out")
        assert not (folder / OWNER_FILE).exists()
    old = tmp_path / "interrupted"
    (old / ".partial").mkdir(parents=True)  # a run interrupted before claims existed: its batches carry their own key
    claim_folder(old, "baseline", {"seed": 0}, "out")
    legacy_train = tmp_path / "legacy-train"
    legacy_train.mkdir()
    (legacy_train / "run.json").write_text('{"kind": "train"}')
    claim_folder(legacy_train, "train", None, "resume")  # train --resume of a training from before claims
    (tmp_path / "bad" / OWNER_FILE).parent.mkdir()
    (tmp_path / "bad" / OWNER_FILE).write_text("[1]")
    with pytest.raises(StoreError, match="corrupt"):
        claim_folder(tmp_path / "bad", "baseline", {"seed": 0}, "out")


# ---- every job, through the CLI --------------------------------------------------------------------------
def test_baseline_out_a_finished_run_of_another_seed_is_refused_and_the_run_kept(shared_winds, tmp_path):
    run = tmp_path / "R"
    assert invoke("baseline", *T, "--out", run).exit_code == 0
    before = digests(run)
    other = invoke("baseline", *T, "--seed", "7", "--out", run)
    assert refused(other, "holds a finished baseline run of another command", "seed"), other.output
    assert digests(run) == before
    more = invoke("baseline", *T[2:], "-n", "3", "--out", run)
    assert refused(more, "episodes") and digests(run) == before
    again = invoke("baseline", *T, "--out", run)  # the same command: redone, the same episodes
    assert again.exit_code == 0, again.output
    assert {k: v for k, v in digests(run).items() if k != "run.json"} == {k: v for k, v in before.items() if k != "run.json"}


def test_evaluate_into_its_training_folder_and_report_into_a_run_folder_are_refused(shared_winds, tmp_path):
    train, base = tmp_path / "TR", tmp_path / "B"
    assert invoke("train", *tiny_set_args(), "--threads", "1", "--out", train).exit_code == 0
    assert invoke("baseline", *T, "--out", base).exit_code == 0
    before_train, before_base = digests(train), digests(base)
    ev = invoke("evaluate", "--run", train, "-n", "2", "--out", train)
    assert refused(ev, "holds a finished train run"), ev.output
    rep = invoke("report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", base)
    assert refused(rep, "holds a finished baseline run"), rep.output
    sweep = invoke("sweep", *T, "--seeds", "0", "--jobs", "baseline", "--address", "none", "--out", base)
    assert refused(sweep, "baseline run"), sweep.output
    tr = invoke("train", *tiny_set_args(), "--threads", "1", "--out", base)
    assert refused(tr, "baseline run"), tr.output
    assert digests(train) == before_train and digests(base) == before_base
    resumed = invoke("train", "--resume", train, "--steps", str(2 * 240), "--threads", "1")
    assert resumed.exit_code == 0, resumed.output  # the training is still a training

    ev_dir = tmp_path / "E"
    assert invoke("evaluate", "--run", train, "-n", "2", "--out", ev_dir).exit_code == 0
    other_ck = invoke("evaluate", "--run", train, "--checkpoint", "last", "-n", "2", "--out", ev_dir)
    assert refused(other_ck, "holds a finished evaluate run of another command", "checkpoint_sha256"), other_ck.output
    rep_dir = tmp_path / "REP"
    assert invoke("report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", rep_dir).exit_code == 0
    same = invoke("report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", rep_dir)
    assert same.exit_code == 0, same.output  # the same report again: replaced by itself
    other = invoke("report", "--compare", "baseline", "--runs", base, "--bootstrap", "200", "--out", rep_dir)
    assert refused(other, "holds a finished report of another command", "resamples"), other.output
    into_report = invoke("baseline", *T, "--out", rep_dir)
    assert refused(into_report, "report"), into_report.output


# ---- defect 10a/10b: a home or --out the system cannot use says so in words ---------------------------------------
def test_a_too_long_or_dangling_home_and_a_too_long_out_name_the_variable_and_the_problem(tmp_path, monkeypatch):
    long = "/tmp/" + "/".join(["d" * 250] * 17)  # 4,271 bytes, each name allowed
    monkeypatch.setenv("RLHAB_HOME", long)
    result = invoke("baseline", *T)
    assert result.exit_code == 2 and result.output.strip().startswith("error: RLHAB_HOME /tmp/ddd") and "the path is 4,271 bytes long; at most 4,096" in result.output
    assert len(result.output) < 300
    link = tmp_path / "home"
    link.symlink_to(tmp_path / "gone")
    monkeypatch.setenv("RLHAB_HOME", str(link))
    result = invoke("baseline", *T)
    assert result.exit_code == 2 and f"RLHAB_HOME {link}: is a dangling symbolic link (it points to {tmp_path / 'gone'}" in result.output
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "h"))
    for cmd in (["baseline", *T], ["report", "--compare", "baseline"], ["sweep", "--seeds", "0", "--address", "none"]):
        result = invoke(*cmd, "--out", long)
        assert result.exit_code == 2 and result.output.strip().startswith("error: --out /tmp/ddd") and "4,271 bytes long" in result.output, cmd
        result = invoke(*cmd, "--out", tmp_path / ("n" * 300))
        assert result.exit_code == 2 and "a folder or file name in the path is 300 bytes long; at most 255" in result.output, cmd
    assert not (tmp_path / "h").exists()
