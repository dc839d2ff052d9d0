"""Checkpoints: safe to load, identical outputs, and a resumed run is the run that never stopped."""

import csv
import os
import signal

import numpy as np
import pytest
import torch

from tiny import tiny_profile
from rlhab.errors import RlhabError
from rlhab.marl.policy import load_checkpoint, load_policy
from rlhab.marl.qmix import QMIXConfig, Trainer
from rlhab.jobs import run_train
from rlhab.marl.vec import TRAIN_SEED_OFFSET, CoverageVecEnv
from rlhab.runs import METRICS_COLUMNS
from rlhab.sim import Simulator


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def _same_learner(a, b):
    for part in ("agent", "mixer", "target_agent", "target_mixer"):
        sa, sb = a["learner"][part], b["learner"][part]
        assert all(torch.equal(sa[k], sb[k]) for k in sa), part
    assert a["counters"]["env_steps"] == b["counters"]["env_steps"]
    assert a["learner"]["updates"] == b["learner"]["updates"]


@pytest.fixture(scope="module")
def straight(tmp_path_factory, winds6):
    """The uninterrupted tiny run everything is compared with."""
    out = tmp_path_factory.mktemp("straight") / "run"
    run_train(profile=tiny_profile(), out_dir=out, winds=winds6)
    return out


def test_run_folder_holds_curves_and_both_checkpoints(straight):
    assert (straight / "checkpoints" / "best.pt").is_file() and (straight / "checkpoints" / "last.pt").is_file()
    with open(straight / "metrics.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert reader.fieldnames == METRICS_COLUMNS
    assert [int(r["env_steps"]) for r in rows] == [40, 80, 120, 160, 200, 240]
    assert rows[2]["eval/group_twr"] != "" and rows[0]["eval/group_twr"] == ""  # evaluated at 120 and 240
    assert any(p.name.startswith("events.out.tfevents") for p in (straight / "tb").iterdir())


def test_checkpoint_round_trips_to_identical_outputs(straight, winds6):
    sd = load_checkpoint(straight / "checkpoints" / "last.pt")
    profile = tiny_profile()
    sim = Simulator(profile, winds6)
    cfg = QMIXConfig.from_dict(sd["config"])
    tr = Trainer(cfg, CoverageVecEnv(sim, cfg.num_envs, TRAIN_SEED_OFFSET + cfg.seed))
    tr.load_state_dict(sd)
    again = tr.state_dict()
    _same_learner(sd, again)
    opt_a, opt_b = again["learner"]["optimizer"]["state"], sd["learner"]["optimizer"]["state"]
    assert all(torch.equal(opt_a[i]["exp_avg"], opt_b[i]["exp_avg"]) for i in opt_b)
    policy = load_policy(straight / "checkpoints" / "last.pt")
    obs = np.random.default_rng(0).random((7, profile.agents, profile.obs_size()), dtype=np.float32)
    with torch.no_grad():
        q_loaded = policy.agent(torch.from_numpy(obs))
        q_trained = tr.learner.agent(torch.from_numpy(obs))
    assert torch.equal(q_loaded, q_trained)
    assert np.array_equal(policy.act_batch(obs), tr.learner.greedy(obs))


def test_resume_continues_exactly(straight, tmp_path, winds6):
    out = tmp_path / "run"
    first = run_train(profile=tiny_profile(), steps=120, out_dir=out, winds=winds6)
    assert first.env_steps == 120 and first.meta["status"] == "finished"
    run_train(resume=out, steps=240, winds=winds6)
    _same_learner(load_checkpoint(straight / "checkpoints" / "last.pt"), load_checkpoint(out / "checkpoints" / "last.pt"))
    assert _rows(out) == _rows(straight)


def test_a_resumed_run_continues_its_learning_rate_schedule(tmp_path, winds6):
    scheduled = {"qmix.lr_end": 5e-5, "qmix.lr_decay_steps": 200}
    straight_out, out = tmp_path / "straight", tmp_path / "run"
    run_train(profile=tiny_profile(**scheduled), out_dir=straight_out, winds=winds6)
    run_train(profile=tiny_profile(**scheduled), steps=120, out_dir=out, winds=winds6)
    run_train(resume=out, steps=240, winds=winds6)
    a, b = load_checkpoint(straight_out / "checkpoints" / "last.pt"), load_checkpoint(out / "checkpoints" / "last.pt")
    _same_learner(a, b)
    assert a["learner"]["optimizer"]["param_groups"][0]["lr"] == b["learner"]["optimizer"]["param_groups"][0]["lr"] == pytest.approx(5e-5)
    assert _rows(out) == _rows(straight_out)


def test_resume_after_a_kill_drops_what_the_dead_session_logged_past_its_checkpoint(straight, tmp_path, winds6):
    out = tmp_path / "run"
    run_train(profile=tiny_profile(), steps=120, out_dir=out, winds=winds6)
    # as a kill -9 leaves it: rows logged after the checkpoint, a half-written checkpoint file
    with open(out / "metrics.csv", "a") as fh:
        fh.write("160,0,1.0,,,,0.5,99,99,,,\n")
    (out / "checkpoints" / ".last.pt.x1.part").write_bytes(b"\x80\x02half")
    run_train(resume=out, steps=240, winds=winds6)
    assert _rows(out) == _rows(straight)
    _same_learner(load_checkpoint(straight / "checkpoints" / "last.pt"), load_checkpoint(out / "checkpoints" / "last.pt"))


def test_ctrl_c_writes_a_checkpoint_and_the_run_resumes_exactly(straight, tmp_path, winds6):
    out = tmp_path / "run"

    def press_ctrl_c(d):
        if d["event"] == "step" and d["env_steps"] == 100:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        run_train(profile=tiny_profile(), out_dir=out, winds=winds6, progress=press_ctrl_c)
    sd = load_checkpoint(out / "checkpoints" / "last.pt")
    assert sd["counters"]["env_steps"] == 100
    assert "replay" in sd and int(sd["replay"]["size"]) == 100 // 5  # one transition per 5-step decision
    import json

    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    run_train(resume=out, winds=winds6)
    _same_learner(load_checkpoint(straight / "checkpoints" / "last.pt"), load_checkpoint(out / "checkpoints" / "last.pt"))


def test_a_foreign_or_broken_checkpoint_is_one_clear_error(tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(RlhabError, match="cannot be read"):
        load_checkpoint(bad)
    torch.save({"weights": torch.zeros(2)}, bad)
    with pytest.raises(RlhabError, match="not an rlhab QMIX checkpoint"):
        load_checkpoint(bad)
    with pytest.raises(RlhabError, match="no such file"):
        load_checkpoint(tmp_path / "missing.pt")


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    bad = tmp_path / "evil.pt"
    torch.save({"format": "rlhab-qmix", "x": Evil()}, bad)
    with pytest.raises(RlhabError, match="cannot be read"):
        load_checkpoint(bad)
