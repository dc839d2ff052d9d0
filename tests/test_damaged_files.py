"""Damaged files rlhab wrote itself (issue 10, class 5): each is named ("corrupt or not written by
rlhab") with exit 2, or, for a rollout's leftover batches, skipped and flown again."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from baseline_helpers import tiny_profile as tiny_baseline_profile
from loopback_helpers import one_error_line
from tiny import tiny_profile
from rlhab.cli.main import app
from rlhab.errors import RlhabError, StoreError
from rlhab.marl.policy import load_checkpoint
from rlhab.marl.qmix import QMIXConfig, Trainer
from rlhab.jobs import run_train
from rlhab.marl.vec import TRAIN_SEED_OFFSET, CoverageVecEnv
from rlhab.rollout import rollout
from rlhab.runs import load_run
from rlhab.runs.meta import read_meta
from rlhab.runs.train import MetricsLog, read_train_metrics
from rlhab.sim import Simulator

runner = CliRunner()


class _Hold:
    """A controller that always maintains (its fingerprint is part of the checkpoint key)."""

    name = "hold"
    fingerprint = "hold-1"

    def reset(self, view, observed):
        pass

    def act(self, view, observed):
        return np.ones(view.x_km.shape, dtype=np.int64)

    def extras(self):
        return {}


@pytest.fixture(scope="module")
def trained(tmp_path_factory, winds6):
    out = tmp_path_factory.mktemp("trained") / "run"
    run_train(profile=tiny_profile(), out_dir=out, winds=winds6)
    return out


@pytest.fixture()
def run_copy(trained, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(trained, dst)
    return dst


def _rewrite(path, change):
    sd = torch.load(path, weights_only=True)
    change(sd)
    torch.save(sd, path)


# ---- checkpoints ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change, says",
    [
        (lambda sd: sd.pop("spec"), "lacks 'spec'"),
        (lambda sd: sd["learner"].pop("mixer"), "lacks 'mixer'"),
        (lambda sd: sd["counters"].pop("env_steps"), "counters.env_steps"),
        (lambda sd: sd["learner"]["agent"].update({k: torch.zeros(3, 3) for k in list(sd["learner"]["agent"])[:1]}), "size mismatch"),
        (lambda sd: sd["config"].update(hidden_sizes=[7]), "size mismatch"),
        (lambda sd: sd["replay"].update(size=10**6), "do not fit its capacity"),
    ],
    ids=["no-spec", "no-mixer", "no-counter", "other-weight-shape", "other-hidden-sizes", "replay-size"],
)
def test_a_damaged_checkpoint_is_named_by_load_resume_and_evaluate(run_copy, change, says, embedded_home):
    last = run_copy / "checkpoints" / "last.pt"
    _rewrite(last, change)
    with pytest.raises(RlhabError, match="corrupt or not written by rlhab") as info:
        load_checkpoint(last)
    assert str(last) in str(info.value) and says in str(info.value)
    line = one_error_line(runner.invoke(app, ["train", "--resume", str(run_copy), "--steps", "400"]))
    assert str(last) in line and "corrupt or not written by rlhab" in line
    shutil.copy(last, run_copy / "checkpoints" / "best.pt")
    line = one_error_line(runner.invoke(app, ["evaluate", "--run", str(run_copy), "--episodes", "1"]))
    assert "best.pt: corrupt or not written by rlhab" in line


def test_a_truncated_checkpoint_is_named(run_copy):
    last = run_copy / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:1000])
    with pytest.raises(RlhabError, match=r"last\.pt: corrupt or not written by rlhab \(cannot be read"):
        load_checkpoint(last)


def test_a_checkpoint_of_other_sizes_than_the_runs_profile_is_refused(trained, winds6):
    sd = load_checkpoint(trained / "checkpoints" / "last.pt")
    other = tiny_profile(agents=2)
    cfg = QMIXConfig.from_dict(sd["config"])
    trainer = Trainer(cfg, CoverageVecEnv(Simulator(other, winds6), cfg.num_envs, TRAIN_SEED_OFFSET + cfg.seed))
    with pytest.raises(RlhabError, match="made for 3 agents.*this run's profile.yaml gives 2"):
        trainer.load_state_dict(sd)


# ---- run.json, metrics.csv, trajectories.nc ------------------------------------------------------
@pytest.mark.parametrize("text", ['{"kind": "train", "seed": "seven"}', '{"kind": "baseline", "winds": 3}', "[1, 2]", "\x00\xff garbage"])
def test_a_garbled_run_json_is_named(run_copy, text):
    (run_copy / "run.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(StoreError, match="run.json: corrupt or not written by rlhab"):
        read_meta(run_copy)
    line = one_error_line(runner.invoke(app, ["train", "--resume", str(run_copy), "--steps", "400"]))
    assert "run.json: corrupt or not written by rlhab" in line


@pytest.mark.parametrize("text, says", [("env_steps,x\nabc,1\n", "env_steps 'abc' is not a whole number"), ("\x00\x01\x02", "corrupt")])
def test_a_garbage_metrics_csv_is_named_on_resume(run_copy, text, says):
    path = run_copy / "metrics.csv"
    path.write_text(text, encoding="latin-1")
    with pytest.raises(StoreError, match=says) as info:
        MetricsLog(run_copy, resume_step=200)
    assert str(path) in str(info.value)
    assert path.read_text(encoding="latin-1") == text  # refused before anything was rewritten


def test_unreadable_metrics_are_named_when_read(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(StoreError, match="metrics.csv: corrupt or not written by rlhab"):
        read_train_metrics(path)


@pytest.fixture(scope="module")
def baseline_run(tmp_path_factory, winds6):
    from rlhab.jobs import run_baseline

    out = tmp_path_factory.mktemp("baseline") / "run"
    run_baseline(profile=tiny_baseline_profile(), episodes=2, seed=0, out_dir=out, winds=winds6)
    return out


def test_a_truncated_trajectories_nc_is_named(baseline_run, tmp_path, embedded_home):
    run_dir = tmp_path / "run"
    shutil.copytree(baseline_run, run_dir)
    nc = run_dir / "trajectories.nc"
    nc.write_bytes(nc.read_bytes()[: nc.stat().st_size // 3])
    run = load_run(run_dir)
    for read in (run.trajectories, lambda: run.tracks([0], ("x_km",))):
        with pytest.raises(StoreError, match="trajectories.nc: corrupt or not written by rlhab"):
            read()
    result = runner.invoke(app, ["report", "--compare", "baseline", "--runs", str(run_dir), "--out", str(tmp_path / "rep"), "--bootstrap", "100"])
    assert result.exit_code == 0 and "Traceback" not in result.output  # the report leaves those figures out, naming why
    assert "not drawn: trajectories of 3 agents (six_agents.yaml): " in result.output
    assert "trajectories.nc: corrupt or not written by rlhab" in " ".join(result.output.split())


# ---- a rollout's leftover batches ------------------------------------------------------------------
def _same(a, b):
    for k, v in a.arrays().items():
        assert np.array_equal(v, b.arrays()[k], equal_nan=True), k


def test_a_truncated_partial_batch_is_flown_again(winds6, tmp_path):
    profile, ckpt = tiny_baseline_profile(), tmp_path / "partial"
    rollout(profile, winds6, _Hold(), 7, range(4), batch_size=2, checkpoint_dir=ckpt)
    first = sorted(ckpt.glob("batch-*.npz"))[0]
    first.write_bytes(first.read_bytes()[:300])
    again = rollout(profile, winds6, _Hold(), 7, range(4), batch_size=2, checkpoint_dir=ckpt)
    _same(again, rollout(profile, winds6, _Hold(), 7, range(4)))
    assert np.load(first)["x_km"].shape[0] == 2  # redone and saved whole


def test_a_batch_carries_its_own_key_so_losing_key_json_never_mixes_seeds(winds6, tmp_path):
    profile, ckpt = tiny_baseline_profile(), tmp_path / "partial"
    rollout(profile, winds6, _Hold(), 7, range(2), checkpoint_dir=ckpt)
    (ckpt / "key.json").unlink()
    seed8 = rollout(profile, winds6, _Hold(), 8, range(2), checkpoint_dir=ckpt)
    _same(seed8, rollout(profile, winds6, _Hold(), 8, range(2)))
    assert seed8.seed == 8 and json.loads(str(np.load(next(ckpt.glob("batch-*.npz")))["__key__"]))["seed"] == 8
