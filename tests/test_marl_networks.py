"""Agent network and mixers: shapes, monotonicity, and that every parameter is trained."""

import pytest
import torch

from rlhab.errors import RlhabError
from rlhab.marl.networks import AgentNet, NoMixer, QMixer, VDNMixer, build_mixer
from rlhab.marl.qmix import QLearner, QMIXConfig


def test_agent_net_shares_parameters_and_tells_agents_apart_by_id():
    torch.manual_seed(0)
    net = AgentNet(obs_size=5, n_agents=3, n_actions=3, hidden_sizes=(8,))
    obs = torch.rand(1, 1, 5).expand(2, 3, 5)  # every agent sees the same observation
    q = net(obs)
    assert q.shape == (2, 3, 3)
    assert net.net[0].in_features == 5 + 3  # observation + one-hot id
    assert not torch.allclose(q[0, 0], q[0, 1])  # the id alone changes the values


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_qmix_is_monotonic_in_every_agent_value(seed):
    """dQ_tot / dQ_i >= 0 for any state, even after weights go negative (abs() in the hypernets)."""
    torch.manual_seed(seed)
    mixer = QMixer(n_agents=4, state_size=7, embed_dim=8)
    with torch.no_grad():
        for p in mixer.parameters():
            p.mul_(-3.0)
    q = torch.randn(64, 4, requires_grad=True) * 10
    q.retain_grad()
    s = torch.randn(64, 7)
    mixer(q, s).sum().backward()
    assert (q.grad >= 0).all()
    assert (q.grad > 0).any()


def test_qmix_bias_depends_on_the_state():
    torch.manual_seed(0)
    mixer = QMixer(n_agents=2, state_size=3, embed_dim=4)
    q = torch.zeros(2, 2)
    out = mixer(q, torch.tensor([[0.0, 0.0, 0.0], [1.0, -2.0, 3.0]]))
    assert out.shape == (2, 1) and out[0] != out[1]


def test_vdn_sums_and_none_keeps_agents():
    q = torch.tensor([[1.0, 2.0, 4.0]])
    assert VDNMixer()(q, torch.zeros(1, 2)).item() == 7.0
    assert torch.equal(NoMixer()(q, torch.zeros(1, 2)), q)


def test_unknown_mixer_names_the_allowed_ones():
    with pytest.raises(RlhabError, match="allowed: qmix, vdn, none"):
        build_mixer("qtran", 2, 3, 4)


@pytest.mark.parametrize("mixer", ["qmix", "vdn", "none"])
def test_every_mixer_and_agent_parameter_is_in_the_optimiser_and_moves(mixer):
    cfg = QMIXConfig(mixer=mixer, hidden_sizes=(8,), mixer_embed_dim=4, lr=1e-2)
    learner = QLearner(cfg, n_agents=2, obs_size=3, state_size=5, n_actions=3)
    in_opt = {id(p) for g in learner.optimizer.param_groups for p in g["params"]}
    trained = [*learner.agent.parameters(), *learner.mixer.parameters()]
    assert {id(p) for p in trained} == in_opt
    if mixer == "qmix":
        assert len(list(learner.mixer.parameters())) == 8
    before = [p.detach().clone() for p in trained]
    B = 32
    g = torch.Generator().manual_seed(0)
    batch = (torch.rand(B, 2, 3, generator=g), torch.rand(B, 5, generator=g), torch.randint(0, 3, (B, 2), generator=g),
             torch.rand(B, generator=g) * 5, torch.rand(B, 2, 3, generator=g), torch.rand(B, 5, generator=g), torch.zeros(B, dtype=torch.bool))
    learner.update(*batch)
    assert all(not torch.equal(b, p) for b, p in zip(before, trained))
    # the target networks are frozen copies, not trained
    assert all(not p.requires_grad for p in learner.target_mixer.parameters())
