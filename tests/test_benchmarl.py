"""rlhab as a BenchMARL task, and `rlhab train --algorithm mappo` into a run folder that
`rlhab evaluate` flies on the baseline's episodes and `rlhab report` compares."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl")
torch = pytest.importorskip("torch")

from benchmarl.experiment import Experiment  # noqa: E402
from benchmarl.experiment.callback import Callback  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

import rlhab.integrations.benchmarl as bm_task  # noqa: E402
from rlhab.cli.main import app  # noqa: E402
from rlhab.integrations.benchmarl import RlhabTask  # noqa: E402
from rlhab.integrations.benchmarl_run import build_configs, export_actor, parse_settings  # noqa: E402
from rlhab.marl.actor import ActorPolicy  # noqa: E402
from rlhab.marl.vec import EVAL_SEED_OFFSET, TRAIN_SEED_OFFSET  # noqa: E402
from rlhab.profile import load_profile  # noqa: E402
from rlhab.sim import Simulator  # noqa: E402

from tiny import tiny_set_args  # noqa: E402

SHORT = {"episode.steps": 40, "qmix.eval_interval_steps": 160, "qmix.eval_episodes": 2}  # 4 decisions of 10 steps
TINY_SETS = ["benchmarl.experiment.on_policy_n_envs_per_worker=2", "benchmarl.experiment.on_policy_minibatch_size=4",
             "benchmarl.experiment.on_policy_n_minibatch_iters=1", "benchmarl.model.num_cells=[16,16]"]  # fmt: skip


def test_the_bundled_profiles_are_tasks_with_unbatched_specs(shared_winds):
    assert [m.name for m in RlhabTask] == ["SIX_AGENTS", "FOUR_AGENTS", "ELEVEN_AGENTS", "NEW_MEXICO"]
    task = RlhabTask.SIX_AGENTS.get_task({"overrides": SHORT})
    env = task.get_env_fun(num_envs=3, continuous_actions=False, seed=0, device="cpu")()
    assert env.batch_size == (3,)
    assert task.observation_spec(env)["agents", "observation"].shape == (6, 142)
    assert task.state_spec(env)["state"].shape == (706,)
    assert task.action_spec(env)["agents", "action"].shape == (6,)
    assert task.group_map(env) == {"agents": [f"balloon_{i}" for i in range(6)]}
    assert task.max_steps(env) == 4  # 40 steps, decisions of the profile's 10
    assert task.config["reward_scale"] == 0.01 and env.reward_scale == 0.01
    assert RlhabTask.from_profile("four_agents.yaml").profile.agents == 4


class _Seen(Callback):
    """The start positions of the first collected batch's and every evaluation's episodes."""

    def __init__(self):
        super().__init__()
        self.train, self.evals = None, []

    def on_batch_collected(self, batch):
        if self.train is None:
            self.train = batch["agents", "info", "x_km"][:, 0].numpy()  # [E, N] at each sub-env's first step

    def on_evaluation_end(self, rollouts):
        self.evals.append(np.stack([r["agents", "info", "x_km"][0].numpy() for r in rollouts]))


def _tiny_experiment(seed: int, callbacks=()) -> tuple[Experiment, object]:
    profile = load_profile("six_agents.yaml", SHORT)
    settings = parse_settings("mappo", dict(s.split("=") for s in TINY_SETS))
    exp_cfg, alg, model = build_configs("mappo", profile, settings, 160, Path("unused"), "cpu", 4)
    exp_cfg.save_folder = None
    task = RlhabTask.from_profile(profile)
    exp = Experiment(task=task, algorithm_config=alg, model_config=model, critic_model_config=model, seed=seed, config=exp_cfg,
                     callbacks=list(callbacks))  # fmt: skip
    return exp, task


def test_training_evaluation_and_baseline_episodes_are_apart(shared_winds, tmp_path, monkeypatch):
    """BenchMARL hands both envs seed S: training flies episodes of TRAIN_SEED_OFFSET + S, every
    evaluation the same episodes of EVAL_SEED_OFFSET + S, and the baseline seed S itself."""
    monkeypatch.chdir(tmp_path)  # BenchMARL's own folder
    S, seen = 3, _Seen()
    exp, task = _tiny_experiment(S, [seen])
    assert task.env_seeds == [EVAL_SEED_OFFSET + S, TRAIN_SEED_OFFSET + S]
    exp.run()
    sim = Simulator(task.profile, shared_winds)
    pos = lambda seed, n: sim.reset(seed, range(n)).x_km  # noqa: E731
    np.testing.assert_array_equal(seen.train, pos(TRAIN_SEED_OFFSET + S, 2))  # the first step's positions: one step on
    assert len(seen.evals) == 2
    for ev in seen.evals:  # the held-out episodes 0, 1, the same at every evaluation
        np.testing.assert_array_equal(ev, pos(EVAL_SEED_OFFSET + S, 2))
    rows = {tuple(np.round(r, 9)) for x in (pos(S, 8), pos(EVAL_SEED_OFFSET + S, 8), pos(TRAIN_SEED_OFFSET + S, 8)) for r in x}
    assert len(rows) == 24  # no episode of one set is an episode of another


def test_the_exported_actor_acts_as_benchmarl_s_deterministic_policy(shared_winds, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exp, _ = _tiny_experiment(1)
    exp.run()
    actor = ActorPolicy(export_actor(exp, "mappo", 10, 160))
    td = exp.test_env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        want = exp.policy(td.clone())["agents", "action"].numpy()
    got = actor.act_batch(td["agents", "observation"].numpy())
    np.testing.assert_array_equal(got, want)
    assert got.shape == (2, 6)


def _train(tmp_path, *extra):
    out = tmp_path / "mappo"
    sets = [a for s in [f"episode.steps={SHORT['episode.steps']}", f"qmix.eval_interval_steps={SHORT['qmix.eval_interval_steps']}",
                        f"qmix.eval_episodes={SHORT['qmix.eval_episodes']}", *TINY_SETS] for a in ("--set", s)]  # fmt: skip
    return out, CliRunner().invoke(app, ["train", "--algorithm", "mappo", *sets, "--steps", "320", "--seed", "1", "--out", str(out), *extra])


def test_tiny_mappo_training_is_a_run_folder_that_evaluate_and_report_accept(shared_winds, tmp_path):
    out, r = _train(tmp_path)
    assert r.exit_code == 0, r.output
    meta = json.loads((out / "run.json").read_text())
    assert meta["kind"] == "train" and meta["controller"] == meta["algorithm"] == "mappo" and meta["status"] == "finished"
    assert meta["versions"]["benchmarl"] == "1.5.2" and meta["versions"]["torch"].startswith("2.13.0")
    assert meta["env_steps"] == 320 and meta["episodes"] == 8  # 2 envs x 4 batches x one 40-step episode
    assert meta["train_seed"] == TRAIN_SEED_OFFSET + 1 and meta["eval_seed"] == EVAL_SEED_OFFSET + 1
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["env_steps"]) for r in rows] == [80, 160, 240, 320]
    rewards = [float(r["charts/episode_reward"]) for r in rows]
    assert all(0 < x <= 40 * 13 for x in rewards)  # 40 steps of at most 10 + 3 each, unscaled
    assert rows[0]["eval/episode_reward"] and rows[-1]["eval/episode_reward"]
    assert (out / "checkpoints" / "best.pt").is_file() and (out / "checkpoints" / "last.pt").is_file()

    ev, base, rep = tmp_path / "ev", tmp_path / "base", tmp_path / "report"
    r = CliRunner().invoke(app, ["evaluate", "--run", str(out), "--episodes", "3", "--seed", "0", "--out", str(ev)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["baseline", "--set", "episode.steps=40", "--episodes", "3", "--seed", "0", "--out", str(base)])
    assert r.exit_code == 0, r.output
    ev_meta = json.loads((ev / "run.json").read_text())
    assert ev_meta["controller"] == "mappo" and ev_meta["checkpoint_env_steps"] in (80, 160, 320)
    with open(ev / "episodes.csv") as a, open(base / "episodes.csv") as b:
        key = lambda rows: [(r["episode"], r["seed"], r["start_time"]) for r in rows]  # noqa: E731
        assert key(csv.DictReader(a)) == key(csv.DictReader(b))  # the baseline's episodes
    r = CliRunner().invoke(app, ["report", "--compare", "baseline", "--runs", str(base), str(ev), "--out", str(rep), "--bootstrap", "200"])
    assert r.exit_code == 0, r.output
    assert "mappo" in (rep / "report.json").read_text()


def _refused(result) -> str:
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2 and len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


def test_bad_algorithm_and_settings_are_refused_before_any_work(shared_winds, tmp_path):
    line = _refused(CliRunner().invoke(app, ["train", "--algorithm", "warp", "--out", str(tmp_path / "a")]))
    assert "warp" in line and "qmix, mappo, ippo" in line
    out, r = _train(tmp_path, "--set", "benchmarl.algorithm.entropy_coeff=0.1")
    assert "entropy_coef" in _refused(r) and not out.exists()
    out, r = _train(tmp_path, "--set", "benchmarl.experiment.lr=fast")
    assert "must be a float" in _refused(r) and not out.exists()
    out, r = _train(tmp_path, "--set", "benchmarl.experiment.on_policy_collected_frames_per_batch=7")
    assert "whole episodes" in _refused(r) and not out.exists()
    line = _refused(CliRunner().invoke(app, ["train", "--set", "benchmarl.experiment.lr=0.1", "--out", str(tmp_path / "q")]))
    assert "--algorithm mappo" in line


def test_without_benchmarl_the_line_names_the_extra(tmp_path):
    code = ("import sys\nsys.modules['benchmarl'] = None\nfrom rlhab.cli.main import app\n"
            f"app(['train', '--algorithm', 'mappo', '--out', {str(tmp_path / 'x')!r}])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "rlhab[benchmarl]" in lines[0], out.stderr


def test_a_sweep_over_algorithms_trains_and_evaluates_each_and_the_report_takes_them(shared_winds, tmp_path, monkeypatch):
    """`--grid algorithm=qmix,mappo`: a job argument, not a profile key, in the trial folders' names;
    each evaluate flies its own training's policy, and `rlhab report --sweep` pools them."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "sweep"
    sets = tiny_set_args(**SHORT)
    r = CliRunner().invoke(app, ["sweep", *sets, "--seeds", "0", "--jobs", "baseline,train,evaluate", "--grid", "algorithm=qmix,mappo",
                                 "-n", "2", "--steps", "160", "--address", "none", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (out / "baseline").iterdir()) == ["six_agents-seed0"]  # the baseline trains nothing: once
    for algorithm in ("qmix", "mappo"):
        label = f"six_agents-algorithm={algorithm}-seed0"
        train = json.loads((out / "train" / label / "run.json").read_text())
        ev = json.loads((out / "evaluate" / label / "run.json").read_text())
        assert train["controller"] == algorithm and train["status"] == "finished"
        assert ev["controller"] == algorithm and ev["train_run"] == str((out / "train" / label).resolve()) and ev["episodes"] == 2
    rep = tmp_path / "report"
    r = CliRunner().invoke(app, ["report", "--compare", "baseline", "--sweep", str(out), "--out", str(rep), "--bootstrap", "200"])
    assert r.exit_code == 0, r.output
    report = (rep / "report.json").read_text()
    assert "mappo" in report and "qmix" in report


def test_a_sweep_of_a_benchmarl_algorithm_without_the_extra_is_one_line(tmp_path):
    code = ("import sys\nsys.modules['benchmarl'] = None\nfrom rlhab.cli.main import app\n"
            f"app(['sweep', '--seeds', '0', '--jobs', 'train', '--grid', 'algorithm=qmix,mappo', '--address', 'none', '--out', {str(tmp_path / 's')!r}])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "algorithm mappo" in lines[0] and "rlhab[benchmarl]" in lines[0], out.stderr
    assert not (tmp_path / "s").exists()


def test_a_resumed_training_continues_from_benchmarl_s_checkpoint(shared_winds, tmp_path, monkeypatch):
    """160 steps (two batches, a checkpoint at the evaluation after the second), then --resume to
    320: the metrics go on from 160, and the training envs go on to the next episodes."""
    built = []
    real = bm_task.make_env
    monkeypatch.setattr(bm_task, "make_env", lambda *a, **k: built.append((k["seed_offset"], k["first_round"])) or real(*a, **k))
    sets = [a for s in [f"episode.steps={SHORT['episode.steps']}", f"qmix.eval_interval_steps={SHORT['qmix.eval_interval_steps']}",
                        f"qmix.eval_episodes={SHORT['qmix.eval_episodes']}", *TINY_SETS] for a in ("--set", s)]  # fmt: skip
    short = tmp_path / "short"
    r = CliRunner().invoke(app, ["train", "--algorithm", "mappo", *sets, "--steps", "160", "--seed", "1", "--out", str(short)])
    assert r.exit_code == 0, r.output
    assert list(short.glob("benchmarl/*/checkpoints/checkpoint_16.pt"))  # 16 decisions = 160 steps
    built.clear()
    r = CliRunner().invoke(app, ["train", "--resume", str(short), "--steps", "320"])
    assert r.exit_code == 0, r.output
    meta = json.loads((short / "run.json").read_text())
    assert meta["status"] == "finished" and meta["env_steps"] == 320 and meta["resumed_from_env_steps"] == 160 and meta["episodes"] == 8
    with open(short / "metrics.csv", newline="") as fh:
        assert [int(row["env_steps"]) for row in csv.DictReader(fh)] == [80, 160, 240, 320]
    assert (TRAIN_SEED_OFFSET, 2) in built and (EVAL_SEED_OFFSET, 0) in built  # episodes 4, 5 of the training seed next
    line = _refused(CliRunner().invoke(app, ["train", "--resume", str(short), "--algorithm", "ippo"]))
    assert "--resume" in line and "mappo" in line
