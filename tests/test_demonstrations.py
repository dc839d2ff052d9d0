"""Learning from a controller (issue 22, lever 3): demonstrations flown into the replay, the
large-margin loss on them, pre-training, and the settings' checks (docs/demonstrations.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.controllers import make_controller
import rlhab.marl.demos as demos
from rlhab.marl.demos import CloneSet, _demo_env, dagger, fly_demonstrations, large_margin_loss, margin_weights, pretrain
from rlhab.marl.qmix import QMIXConfig, Trainer
from rlhab.marl.replay import DEMO, ReplayBuffer
from rlhab.jobs import run_train
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import DEMO_SEED_OFFSET, EVAL_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import QMIXSection, load_profile
from rlhab.profile.learner import DEMO_KEYS, QUIET_KEYS
from rlhab.sim import Simulator
from rlhab.views import ForecastView
from tiny import pins_profile

DEMO_SETS = {"qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4}
DECISIONS = 240 // 5  # the pins profile: 240-step episodes, 5-step decisions


def _trainer(profile, winds, **changes) -> Trainer:
    cfg = QMIXConfig.from_profile(profile, **changes)
    venv = coverage_vec_env(Simulator(profile, winds), cfg.num_envs, TRAIN_SEED_OFFSET + cfg.seed, cfg.decision_interval_steps,
                            cfg.agent_net, cfg.train_agents)  # fmt: skip
    return Trainer(cfg, venv, overlap="none")


# ---- the settings ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "sets, words",
    [
        ({"qmix.demonstrations": "planner"}, ["qmix.demonstrations", "unknown demonstrations (allowed: none, greedy, lookahead)"]),
        ({"qmix.demo_loss": "margin"}, ["qmix.demo_loss", "needs qmix.demonstrations greedy or lookahead"]),
        ({"qmix.bc_pretrain_updates": 10}, ["qmix.bc_pretrain_updates", "needs qmix.demonstrations"]),
        ({"qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 0}, ["qmix.demonstration_episodes", "greater than or equal to 1"]),
        ({"qmix.demonstrations": "greedy", "qmix.demo_loss": "margin", "qmix.demo_margin": 0}, ["qmix.demo_margin", "greater than 0"]),
        ({"qmix.demonstrations": "greedy", "qmix.demo_loss_weight": 2}, ["qmix.demo_loss_weight", "needs qmix.demo_loss margin"]),
        # 2,880-step episodes of 10-step decisions: 288 rows each; 1,000 rows hold 3 episodes with room to spare
        ({"qmix.buffer_size": 1000, "qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4},
         ["qmix.demonstration_episodes = 4", "1,152 transitions", "qmix.buffer_size (1,000)", "at most 3 episodes"]),
        ({"qmix.demonstrations": "greedy", "qmix.dagger_rounds": 2}, ["qmix.dagger_rounds", "needs qmix.bc_pretrain_updates above 0"]),
        ({"qmix.demonstrations": "greedy", "qmix.bc_pretrain_updates": 5, "qmix.dagger_rounds": 65}, ["qmix.dagger_rounds", "less than or equal to 64"]),
        # 4 episodes of 288 rows, and 2 rounds of 4 more each: 3,456 labelled rows in a 3,000-row set
        ({"qmix.buffer_size": 3000, "qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 4, "qmix.bc_pretrain_updates": 5,
          "qmix.dagger_rounds": 2}, ["qmix.dagger_rounds = 2", "3,456 decisions", "qmix.buffer_size (3,000)", "at most 1 rounds of 4 episodes"]),
        ({"qmix.demonstrations": "lookahead", "baseline.lookahead.replan_interval_steps": 25},
         ["qmix.demonstrations lookahead", "baseline.lookahead.replan_interval_steps = 25", "multiple of qmix.decision_interval_steps (10)"]),
    ],
)  # fmt: skip
def test_a_bad_setting_is_one_line_and_exit_2(embedded_home, tmp_path, sets, words):
    args = [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
    result = CliRunner().invoke(app, ["train", *args, "--steps", "10", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in result.output
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "r").exists()


def test_three_episodes_fit_the_1000_row_buffer_that_four_overflow():
    fits = load_profile("six_agents.yaml", {"qmix.buffer_size": 1000, "qmix.demonstrations": "greedy", "qmix.demonstration_episodes": 3})
    assert fits.qmix.demonstration_rows(fits.episode.steps) == 3 * 288


def test_without_demonstrations_the_profile_and_config_write_what_they_always_did():
    """profile.yaml and run.json's config of a run without demonstrations hold none of the new keys,
    so they are byte for byte what they were; with demonstrations, the keys that differ from their defaults."""
    plain = load_profile("six_agents.yaml")
    assert not set(QUIET_KEYS) & set(plain.to_dict()["qmix"]) and not set(QUIET_KEYS) & set(QMIXConfig().to_dict())
    assert list(plain.to_dict()["qmix"]) == [k for k in QMIXSection.model_fields if k not in QUIET_KEYS]
    shown = load_profile("six_agents.yaml", {"qmix.demonstrations": "lookahead", "qmix.demo_loss": "margin"}).to_dict()["qmix"]
    assert {k: shown[k] for k in DEMO_KEYS if k in shown} == {"demonstrations": "lookahead", "demo_loss": "margin"}
    again = load_profile("six_agents.yaml", {"qmix.demonstrations": "lookahead", "qmix.demo_loss": "margin"})
    assert load_profile(again, {}).qmix == again.qmix and QMIXConfig.from_profile(again).demo_margin == 0.8


def test_a_default_trainer_has_no_demo_column():
    assert "demo" not in ReplayBuffer(4, {}, 2).data and ReplayBuffer(4, {}, 2, demo_column=True).data["demo"].dtype == np.bool_


# ---- the replay: demonstrations kept -----------------------------------------------------------------------
def _rows(first: int, n: int, demo: bool | None = None) -> dict:
    rows = {"reward": np.arange(first, first + n, dtype=np.float32), "action": np.zeros((n, 2)), "terminated": np.zeros(n, bool)}
    return rows if demo is None else {**rows, DEMO: np.full(n, demo)}


def test_kept_rows_are_never_overwritten_and_the_ring_wraps_over_the_rest():
    """Capacity 10: 4 demonstration rows (rewards 0..3) kept, then 20 rows (100..119): the ring of 6
    holds the last 6 (114..119) after them, the oldest overwritten first."""
    buf = ReplayBuffer(10, {}, 2, demo_column=True)
    buf.add(_rows(0, 4, demo=True))
    assert buf.keep() == 4
    for k in range(4):
        buf.add(_rows(100 + 5 * k, 5))  # the trainer's rows carry no demo column: they are no demonstrations
    assert buf.size == 10 and buf.pos == 4 + 20 % 6
    assert buf.data["reward"].tolist() == [0, 1, 2, 3, 118, 119, 114, 115, 116, 117]
    assert buf.data[DEMO].tolist() == [True] * 4 + [False] * 6
    kept = buf.sample(50, np.random.default_rng(0), kept_only=True)
    assert set(kept["reward"].tolist()) <= {0, 1, 2, 3}
    restored = ReplayBuffer(10, {}, 2, demo_column=True)
    restored.load_state_dict(buf.state_dict())
    restored.add(_rows(200, 1))
    assert restored.kept == 4 and restored.data["reward"][6] == 200  # the ring goes on after the kept rows


def test_a_buffer_without_kept_rows_writes_the_checkpoint_it_always_did():
    buf = ReplayBuffer(3, {}, 2)
    buf.add(_rows(0, 5))
    assert buf.data["reward"].tolist() == [3, 4, 2] and buf.pos == 2
    assert set(buf.state_dict()) == {"capacity", "pos", "size", "fields"}


# ---- the flight ------------------------------------------------------------------------------------------------
def test_the_demonstrations_are_the_controllers_decisions_held_for_each_decision(winds6):
    """4 greedy episodes of 48 decisions: 192 rows, all marked and kept, and each row's positions and
    actions are those of greedy flown here by hand on episodes 0..3 of the demonstration seed,
    asked at each decision's first step and held 5 steps."""
    profile = pins_profile(**DEMO_SETS)
    tr = _trainer(profile, winds6, seed=7)
    done = fly_demonstrations(tr)
    assert done["transitions"] == tr.replay.kept == tr.replay.size == 4 * DECISIONS
    assert done["seed"] == DEMO_SEED_OFFSET + 7 and done["controller"] == "greedy" and 0.0 <= done["group_twr"] <= 1.0
    assert tr.replay.data[DEMO][:192].all() and tr.env_steps == 0

    sim = Simulator(profile, winds6)
    view, greedy = ForecastView.of(sim), make_controller("greedy", profile)
    state = sim.reset(DEMO_SEED_OFFSET + 7, range(4))
    greedy.reset(view.at(state), None)
    for d in range(DECISIONS):
        rows = slice(4 * d, 4 * (d + 1))
        assert np.array_equal(tr.replay.data["x_km"][rows], state.x_km.astype(np.float32))
        action = greedy.act(view.at(state), None)
        assert np.array_equal(tr.replay.data["action"][rows], action)
        for _ in range(5):
            state = sim.step(state, action)
    assert len(np.unique(tr.replay.data["action"][:192])) == 3  # greedy climbs, holds and sinks in these episodes


def test_demonstration_episodes_are_none_the_trainer_or_any_evaluation_flies(winds6):
    """Seeds 0 and 5: the demonstration seed is none of the training, held-out evaluation and
    baseline/evaluate seeds, and its episodes start elsewhere and at other times than theirs."""
    sim = Simulator(pins_profile(), winds6)
    for seed in (0, 5):
        streams = {"demo": DEMO_SEED_OFFSET + seed, "train": TRAIN_SEED_OFFSET + seed, "eval": EVAL_SEED_OFFSET + seed, "baseline": seed}
        assert len(set(streams.values())) == 4
        starts = {k: sim.reset(s, range(64)) for k, s in streams.items()}
        demo = starts.pop("demo")
        for other in starts.values():
            assert not np.isin(demo.x_km[:, 0], other.x_km[:, 0]).any()
    tr = _trainer(pins_profile(**DEMO_SETS), winds6, seed=5)
    fly_demonstrations(tr)
    trained_from = tr.venv.state.x_km  # the trainer's own first episodes, still at their start
    assert not np.isin(tr.replay.data["x_km"][:4, 0], trained_from[:, 0]).any()


def test_demonstrations_in_the_set_layout_learn_only_from_balloons_present(winds6):
    profile = pins_profile(**DEMO_SETS, **{"qmix.agent_net": "set", "qmix.train_agents": [2, 3]})
    tr = _trainer(profile, winds6)
    fly_demonstrations(tr)
    rows = tr.replay.sample(64, np.random.default_rng(0), kept_only=True)
    w = margin_weights(rows, 3)
    present = np.arange(3) < rows["team_size"][:, None]
    assert (w[~present] == 0).all() and np.allclose(w[present], 1.0 / present.sum())
    assert set(np.unique(rows["team_size"])) == {2, 3}


# ---- the loss ----------------------------------------------------------------------------------------------
def test_the_margin_loss_by_hand():
    """Q = (1, 2, 0), margin 0.8: demonstrated 0 -> max(1, 2.8, 0.8) - 1 = 1.8; demonstrated 1 ->
    max(1.8, 2, 0.8) - 2 = 0. Weights (1/4, 0, 1/4, 1/4): a row that is no demonstration counts 0."""
    q = torch.tensor([[[1.0, 2.0, 0.0], [1.0, 2.0, 0.0]], [[1.0, 2.0, 0.0], [0.0, 0.0, 5.0]]])
    action = torch.tensor([[[0], [1]], [[0], [2]]])
    w = torch.tensor([[0.25, 0.0], [0.25, 0.25]])
    assert float(large_margin_loss(q, action, w, 0.8)) == pytest.approx(0.25 * 1.8 + 0.25 * 1.8 + 0.25 * 0.0)
    rows = {"reward": np.zeros(2), DEMO: np.array([True, False])}
    assert margin_weights(rows, 2).tolist() == [[0.25, 0.25], [0.0, 0.0]]


def _agreement(tr: Trainer) -> float:
    rows = {k: a[: tr.replay.kept] for k, a in tr.replay.data.items()}
    return float((tr.learner.greedy(tr.venv.decode(rows)[0]) == rows["action"]).mean())


def test_pretraining_on_greedy_demonstrations_makes_the_policy_fly_like_greedy(winds6):
    """4 greedy episodes (192 rows of 3 balloons), 900 behaviour-cloning updates of 64 rows (lr 3e-3,
    128 x 128): the policy's greedy action is greedy's on more than 0.7 of the demonstrated
    decisions (measured: 0.837 on an AVX2 AMD EPYC, 0.792 on an AVX-512 one, whose float32
    kernels train otherwise (docs/reproducibility.md, tier 3); 0.280 before, chance being 1/3).
    The updates are no TD updates: the learner's count stays 0, and the target networks copy
    the result."""
    sets = {**DEMO_SETS, "qmix.batch_size": 64, "qmix.hidden_sizes": [128, 128], "qmix.lr": 3e-3, "qmix.bc_pretrain_updates": 900}
    tr = _trainer(pins_profile(**sets), winds6)
    fly_demonstrations(tr)
    before = _agreement(tr)
    done = pretrain(tr, tr.cfg.bc_pretrain_updates)
    assert before < 0.4 and _agreement(tr) > 0.7
    assert tr.learner.updates == 0 and done["pretrain_updates"] == 900 and done["pretrain_demo_margin"] < 0.8
    target, online = tr.learner.target_agent.state_dict(), tr.learner.agent.state_dict()
    assert all(torch.equal(target[k], online[k]) for k in online)


def test_the_cloning_set_decodes_once_and_clones_exactly_as_decoding_each_batch(winds6):
    """Decoding every demonstration row once (the cache) or each batch when drawn gives the same
    updates to the last bit: the same rows, the same observations."""
    sets = {**DEMO_SETS, "qmix.batch_size": 32, "qmix.bc_pretrain_updates": 30}
    weights = []
    for cache in (CloneSet.__init__.__defaults__[0], 0):
        tr = _trainer(pins_profile(**sets), winds6)
        fly_demonstrations(tr)
        clones = CloneSet(tr, cache_bytes=cache)
        assert (clones.obs is None) == (cache == 0)
        pretrain(tr, 30, clones)
        weights.append(tr.learner.agent.state_dict())
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_dagger_labels_the_policys_own_states_with_the_controllers_actions(winds6):
    """2 rounds after 4 greedy demonstrations: the policy flies episodes 4..7, then 8..11, of the
    demonstration seed; every decision is labelled with greedy's action from where the policy
    is, and the replay still holds the 192 demonstrations only (a label is not the action flown,
    so no TD target is made from it). The first labelled decision of round 1 is greedy's on the
    starts of episodes 4..7, computed here by hand."""
    profile = pins_profile(**DEMO_SETS, **{"qmix.bc_pretrain_updates": 40, "qmix.dagger_rounds": 2})
    tr = _trainer(profile, winds6, seed=3)
    env = _demo_env(tr, tr.venv.sim)
    fly_demonstrations(tr, env)
    clones = CloneSet(tr)
    pretrain(tr, 40, clones)
    rounds = dagger(tr, env, clones)
    assert [r["round"] for r in rounds] == [1, 2] and [r["rows"] for r in rounds] == [2 * 192, 3 * 192]
    assert all(0.0 <= r["agreement"] <= 1.0 and 0.0 <= r["policy_group_twr"] <= 1.0 and r["pretrain_updates"] == 40 for r in rounds)
    assert tr.replay.size == tr.replay.kept == 192 and env.state.episode.tolist() == list(range(12, 16))
    obs, rows = clones.batch(np.arange(192, 196))
    sim = Simulator(profile, winds6)
    start = sim.reset(DEMO_SEED_OFFSET + 3, range(4, 8))
    greedy = make_controller("greedy", profile)
    greedy.reset(ForecastView.of(sim).at(start), None)
    assert np.array_equal(rows["x_km"], start.x_km.astype(np.float32)) and rows[DEMO].all()
    assert np.array_equal(rows["action"], greedy.act(ForecastView.of(sim).at(start), None))
    assert np.array_equal(obs, tr.venv.decode(rows)[0])


def test_dagger_in_the_set_layout_labels_only_balloons_present(winds6):
    """A set policy over team sizes 2 and 3: each size's own controller labels its teams; a round's
    rows carry the team sizes the margin loss reads, and the padded balloon's label stays 0."""
    profile = pins_profile(**DEMO_SETS, **{"qmix.agent_net": "set", "qmix.train_agents": [2, 3], "qmix.bc_pretrain_updates": 5,
                                           "qmix.dagger_rounds": 1})  # fmt: skip
    tr = _trainer(profile, winds6)
    env = _demo_env(tr, tr.venv.base)
    fly_demonstrations(tr, env)
    clones = CloneSet(tr)
    (round1,) = dagger(tr, env, clones)
    _, rows = clones.batch(np.arange(192, 384))
    pairs = rows["team_size"] == 2
    assert pairs.any() and (rows["action"][pairs, 2] == 0).all() and 0.0 <= round1["agreement"] <= 1.0


def test_dagger_makes_the_clone_agree_with_greedy_where_it_flies(winds6):
    """Cloning greedy from 4 demonstrations, then 3 DAgger rounds: on the states the policy itself
    reaches, it takes greedy's action more often round by round (measured: 0.18, 0.41, 0.55; chance
    is 1/3: cloned on greedy's states alone, the policy strays to states it never saw labelled)."""
    sets = {**DEMO_SETS, "qmix.batch_size": 64, "qmix.lr": 3e-3, "qmix.bc_pretrain_updates": 300, "qmix.dagger_rounds": 3}
    tr = _trainer(pins_profile(**sets), winds6)
    env = _demo_env(tr, tr.venv.sim)
    fly_demonstrations(tr, env)
    clones = CloneSet(tr)
    pretrain(tr, 300, clones)
    agreement = [r["agreement"] for r in dagger(tr, env, clones)]
    assert agreement[0] < agreement[1] < agreement[2] and agreement[2] > agreement[0] + 0.2, agreement


# ---- a run -----------------------------------------------------------------------------------------------------
def test_a_run_with_demonstrations_records_them_and_resumes_without_flying_again(winds6, tmp_path, monkeypatch):
    profile = pins_profile(**DEMO_SETS, **{"qmix.demo_loss": "margin", "qmix.bc_pretrain_updates": 20, "qmix.total_steps": 960})
    run = run_train(profile=profile, out_dir=tmp_path / "run", winds=winds6).run_dir
    meta = json.loads((run / "run.json").read_text())
    assert meta["demonstrations"]["transitions"] == 192 and meta["demonstrations"]["pretrain_updates"] == 20
    assert meta["updates"] == (960 - 240 + 20) // 4  # from the step that reaches learning_starts on, 5 a step of 20; none for pre-training
    header = (run / "metrics.csv").read_text().splitlines()
    columns = header[0].split(",")
    first = dict(zip(columns, header[1].split(",")))
    assert first["env_steps"] == "0" and 0.0 <= float(first["eval/group_twr"]) <= 1.0  # the cloned policy, before any step
    assert all(r.split(",")[-1] != "" for r in header[2:])  # losses/demo_margin on every training row
    monkeypatch.setattr(demos, "fly_demonstrations", lambda tr: pytest.fail("flown again on resume"))
    again = run_train(resume=run, steps=1200, winds=winds6)
    assert again.meta["demonstrations"] == meta["demonstrations"] and again.env_steps == 1200


# ---- bench: the policy's flight ------------------------------------------------------------------------------
def test_bench_times_a_policy_flown_decentralised_beside_the_planner(embedded_home):
    from rlhab.bench import _random_policy, bench_baseline

    profile = load_profile("six_agents.yaml")
    a, b = _random_policy(profile), _random_policy(profile)
    assert a.decision_steps == 10 and a.policy.spec["obs_size"] == profile.obs_size() == 6 + 3 * 37 + 5 * 5
    assert all(torch.equal(x, y) for x, y in zip(a.policy.agent.state_dict().values(), b.policy.agent.state_dict().values()))
    out = bench_baseline(min_seconds=0.2, batch=2)
    assert out["policy_episodes_per_min"] > 0 and out["policy_waypoint_episodes_per_min"] > 0 and out["lookahead_episodes_per_min"] > 0
