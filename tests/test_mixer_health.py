"""Mixer health (issue 22, lever 1): the live-unit share of the hypernetworks, measured without
touching the training, and the settings that change the hypernetworks (activation, state norm)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import rlhab.marl.qmix as qmix_module
from rlhab.cli.main import app
from rlhab.marl import QMIXConfig
from rlhab.marl.diagnostics import LIVE_COLUMN, hyper_live_frac, live_fraction
from rlhab.marl.networks import QMixer, RunningNorm, VDNMixer
from rlhab.marl.policy import load_checkpoint
from rlhab.jobs import run_train
from rlhab.marl.set_networks import SetQMixer
from rlhab.observe_set import SetObserver, own_size
from rlhab.profile import load_profile
from rlhab.sim import Simulator
from rlhab.views import ForecastView
from tiny import pins_profile

L = 37  # the bundled profiles' observation levels


def _rows(run_dir) -> list[dict]:
    with open(run_dir / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


# ---- the measure, by hand ---------------------------------------------------------------------------------
def test_a_unit_is_live_if_positive_on_one_state_at_least():
    a = torch.tensor([[1.0, -1.0, 0.0], [-2.0, -3.0, 0.0]])  # unit 0 live, 1 negative, 2 zero: 1 of 3
    b = torch.tensor([[0.5], [-0.5]])  # 1 of 1
    assert live_fraction([a]) == pytest.approx(1 / 3)
    assert live_fraction([a, b]) == pytest.approx(2 / 4)


def test_the_qmix_mixers_dead_units_are_counted_from_its_weights():
    """On states in [0, 1]: a unit with weights <= 0 and a negative bias never fires (dead), one with
    a positive bias always does. Of 4 + 4 + 4 hidden units, 5 are made dead: 7 of 12 live."""
    mixer = QMixer(n_agents=2, state_size=3, embed_dim=4, hypernet_dim=4)
    with torch.no_grad():
        mixer.state_in.weight.zero_()
        mixer.state_in.bias.fill_(0.1)
        mixer.state_in.bias[[0, 1, 5, 8, 9]] = -0.1  # W1's 0 and 1, w2's 1, V's 0 and 1 (b1's 12..15 are no units)
        mixer.state_in.bias[12:] = -5.0  # b1 is linear, never counted
    state = np.random.default_rng(0).random((50, 3)).astype(np.float32)
    assert hyper_live_frac(mixer, state) == pytest.approx(7 / 12)
    assert hyper_live_frac(VDNMixer(), state) is None


def test_the_set_mixer_counts_phi_on_the_balloons_present_only(winds6):
    profile = load_profile("six_agents.yaml", {"agents": 2})
    sim = Simulator(profile, winds6)
    view = ForecastView.of(sim)
    state = SetObserver(view, profile, 4)(view.at(sim.reset(0, [0, 1, 2]))).state  # 2 of 4 slots present
    mixer = SetQMixer(own_size(L), embed_dim=8, hypernet_dim=8)
    phi, team, v = mixer.hidden_preacts(torch.as_tensor(state))
    assert phi.shape == (3 * 2, 8) and team.shape == (3, 8) and v.shape == (3, 8)
    with torch.no_grad():
        mixer.team[0].bias.fill_(-1e3)  # the team encoder dead, so V's layer sees g = 0: its bias decides
        mixer.v[0].bias.copy_(torch.tensor([1.0, -1.0] * 4))
    share = hyper_live_frac(mixer, state)
    expected = (int((phi > 0).any(dim=0).sum()) + 0 + 4) / 24
    assert share == pytest.approx(expected)


# ---- measuring changes nothing -------------------------------------------------------------------------
@pytest.mark.parametrize("agent_net", ["mlp", "set"])
def test_training_with_and_without_the_measurement_is_bit_identical(winds6, tmp_path, monkeypatch, agent_net):
    more = {"qmix.agent_net": agent_net, **({"qmix.train_agents": [2, 3]} if agent_net == "set" else {})}
    measured = run_train(profile=pins_profile(**more), out_dir=tmp_path / "measured", winds=winds6).run_dir
    monkeypatch.setattr(qmix_module, "mixer_diagnostics", lambda tr: {})
    plain = run_train(profile=pins_profile(**more), out_dir=tmp_path / "plain", winds=winds6).run_dir
    for name in ("best", "last"):
        a, b = (load_checkpoint(run / "checkpoints" / f"{name}.pt") for run in (measured, plain))
        for part in ("agent", "mixer", "target_agent", "target_mixer"):
            assert all(torch.equal(a["learner"][part][k], b["learner"][part][k]) for k in a["learner"][part]), (name, part)
        assert a["rng"] == b["rng"] and a["learner"]["updates"] == b["learner"]["updates"] > 0
    rows_m, rows_p = _rows(measured), _rows(plain)
    drop = lambda rows: [{k: v for k, v in r.items() if k not in ("wall_s", LIVE_COLUMN)} for r in rows]  # noqa: E731
    assert drop(rows_m) == drop(rows_p)
    shares = [float(r[LIVE_COLUMN]) for r in rows_m]
    assert len(shares) == 8 and all(0.0 < s <= 1.0 for s in shares)  # one a row, from the first row on
    assert all(r[LIVE_COLUMN] == "" for r in rows_p)


def test_a_mixer_without_hypernetworks_leaves_the_cell_empty(winds6, tmp_path):
    run = run_train(profile=pins_profile(**{"qmix.mixer": "vdn", "qmix.total_steps": 480}), out_dir=tmp_path / "vdn", winds=winds6).run_dir
    assert [r[LIVE_COLUMN] for r in _rows(run)] == ["", ""]


# ---- the settings --------------------------------------------------------------------------------------
def test_the_defaults_build_the_networks_they_built_before():
    cfg = QMIXConfig()
    assert (cfg.hyper_activation, cfg.state_norm) == ("relu", "none")
    mixer = QMixer(6, 706)
    assert list(mixer.state_dict()) == ["state_in.weight", "state_in.bias", "w1_out.weight", "w1_out.bias",
                                        "w2_out.weight", "w2_out.bias", "v_out.weight", "v_out.bias"]  # fmt: skip
    set_mixer = SetQMixer(own_size(L))
    assert not any(k.startswith("norm.") for k in set_mixer.state_dict())


@pytest.mark.parametrize("activation", ["leaky_relu", "elu"])
@pytest.mark.parametrize("norm", ["none", "layernorm", "running"])
def test_each_setting_trains_and_the_set_mixer_stays_blind_to_padding(winds6, activation, norm):
    profile = load_profile("six_agents.yaml", {"agents": 3})
    sim = Simulator(profile, winds6)
    view = ForecastView.of(sim)
    state = torch.as_tensor(SetObserver(view, profile, 5)(view.at(sim.reset(0, [0, 1]))).state)
    torch.manual_seed(1)
    mixer = SetQMixer(own_size(L), embed_dim=8, activation=activation, norm=norm)
    assert isinstance(mixer.norm, torch.nn.LayerNorm) == (norm == "layernorm")
    mixer.observe_states(state)  # running: the statistics of the 2 x 3 balloons present
    q = torch.randn(2, 5, requires_grad=True)
    mixer(q, state).sum().backward()
    assert (q.grad[:, :3] >= 0).all() and (q.grad[:, 3:] == 0).all()
    padded = state.clone().view(2, -1)
    block = 1 + own_size(L)
    for slot in (3, 4):  # what an absent balloon's block holds must not matter (mask 0)
        padded[:, slot * block + 1 : (slot + 1) * block] = 7.0
    assert torch.allclose(mixer(q.detach(), padded), mixer(q.detach(), state))
    if norm == "running":
        assert int(mixer.norm.count) == 6
    flat = QMixer(3, 10, embed_dim=4, activation=activation, norm=norm)
    assert torch.isfinite(flat(torch.randn(5, 3), torch.rand(5, 10))).all()


@pytest.mark.parametrize(
    "key, value, allowed",
    [
        ("qmix.hyper_activation", "tanh", "unknown hyper_activation (allowed: relu, leaky_relu, elu)"),
        ("qmix.state_norm", "batchnorm", "unknown state_norm (allowed: none, layernorm, running)"),
    ],
)
def test_a_bad_setting_is_one_line_naming_the_key_and_what_is_allowed(embedded_home, tmp_path, key, value, allowed):
    result = CliRunner().invoke(app, ["train", "--set", f"{key}={value}", "--steps", "10", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("error:") and key in last and allowed in last and "Traceback" not in result.output
    assert not (tmp_path / "r").exists()


def test_a_hypernetwork_setting_without_hypernetworks_is_refused(embedded_home, tmp_path):
    result = CliRunner().invoke(app, ["train", "--set", "qmix.mixer=vdn", "--set", "qmix.state_norm=layernorm", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    assert "qmix.state_norm" in result.output and "needs qmix.mixer qmix" in result.output


def test_the_running_norm_merges_batches_into_the_mean_and_variance_of_all_rows():
    rng = np.random.default_rng(3)
    parts = [rng.normal(2.0, 3.0, (n, 4)) for n in (5, 1, 12)]
    norm = RunningNorm(4)
    x = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    assert torch.equal(norm(x), x)  # the identity before any state
    for p in parts:
        norm.update(torch.as_tensor(p))
    rows = np.concatenate(parts)
    assert int(norm.count) == 18
    assert np.allclose(norm.mean.numpy(), rows.mean(axis=0)) and np.allclose((norm.m2 / norm.count).numpy(), rows.var(axis=0))
    z = norm(torch.as_tensor(rows, dtype=torch.float32)).numpy()
    assert np.allclose(z.mean(axis=0), 0.0, atol=1e-5) and np.allclose(z.std(axis=0), 1.0, atol=1e-3)
    assert norm(torch.full((1, 4), 1e6)).max() == 5.0  # clipped


def test_a_running_norm_learns_every_batch_and_reaches_the_target_with_its_copies(winds6, tmp_path):
    """425 updates of 16 states; the target mixer is copied every 5 updates, the last at 425."""
    run = run_train(profile=pins_profile(**{"qmix.state_norm": "running"}), out_dir=tmp_path / "run", winds=winds6).run_dir
    sd = load_checkpoint(run / "checkpoints" / "last.pt")["learner"]
    assert sd["updates"] == 425 and int(sd["mixer"]["norm.count"]) == 425 * 16
    assert torch.equal(sd["target_mixer"]["norm.mean"], sd["mixer"]["norm.mean"])
    assert all(r[LIVE_COLUMN] != "" for r in _rows(run))
