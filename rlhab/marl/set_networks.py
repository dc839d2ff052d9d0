"""Networks for any team size (`qmix.agent_net: set`), on the set layout of `rlhab.observe_set`.

    SetAgentNet   Q_i(own_i, wind_i, {teammate_j}) -> [n_actions]. The balloon's own features and
                  wind column go through one encoder; each teammate slot through one shared
                  encoder (a quarter of the width: it runs N - 1 times per balloon), pooled by
                  masked mean and masked max; a head maps the three to Q.
                  No one-hot id (it would fix N): balloons differ by what they observe.
                  The parameter count does not depend on N, and reordering teammates leaves
                  Q_i unchanged (pooling is symmetric).
    SetQMixer     QMIX for any N: each balloon's state block is embedded by one shared encoder
                  (phi_i); a team encoding g = f(masked mean and max of phi, global terms) is
                  size-free. W1's row for balloon i comes from (phi_i, g), b1, w2 and V(s) from g;
                  |W1|, |w2| >= 0 keep Q_tot monotonic in every Q_i:
                      Q_tot = |w2(g)|^T elu(sum_i mask_i Q_i |W1(phi_i, g)| + b1(g)) + V(g)
                  phi, the team encoder and V's hidden layer are its hypernetworks' hidden units
                  (`qmix.hyper_activation`); `qmix.state_norm: layernorm` normalises each
                  balloon's block before phi.
    SetVDNMixer   sum over the balloons present.  SetNoMixer  Q_i of the balloons present, 0 for
                  padding (its TD target there is r: a constant, so it adds no gradient).

`build_networks` is where a learner gets its agent network and mixer for `qmix.agent_net` (mlp:
`rlhab.marl.networks`, unchanged). This module registers every agent network's builders into
`rlhab.choices.AGENT_NETS` and the set layout's mixers into `rlhab.choices.MIXERS`.
"""

from __future__ import annotations

import torch
from torch import nn

from rlhab.choices import AGENT_NETS, HYPER_ACTIVATIONS, MIXERS
from rlhab.marl.networks import AgentNet, RunningNorm, build_mixer, hyper_activation, mlp, state_norm
from rlhab.observe_set import GLOBAL_SIZE, MATE_SIZE


def _masked_pool(e: torch.Tensor, mask: torch.Tensor, signed: bool = False) -> torch.Tensor:
    """e [..., M, H] (>= 0, ReLU output, unless `signed`), mask [..., M, 1] -> [..., 2H]: mean and
    max over present slots. Unsigned, an absent slot's 0 never exceeds the max; `signed` (values
    that may be negative) leaves absent slots out of the max, which needs one slot present."""
    e = e * mask
    mean = e.sum(dim=-2) / mask.sum(dim=-2).clamp(min=1.0)
    if signed:
        top = e.masked_fill(mask == 0, -torch.inf).amax(dim=-2)
    else:
        top = e.amax(dim=-2) if e.shape[-2] else torch.zeros_like(mean)
    return torch.cat([mean, top], dim=-1)


class SetAgentNet(nn.Module):
    """obs [..., N, own + 7 (M - 1)] -> Q [..., N, n_actions], for any N and M."""

    def __init__(self, own_size: int, n_actions: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        H, T = hidden_sizes[0], max(hidden_sizes[0] // 4, 8)  # teammates: a quarter of the width (N x the cost)
        self.own_size = own_size
        self.own_enc = nn.Sequential(nn.Linear(own_size, H), nn.ReLU())
        self.mate_enc = nn.Sequential(nn.Linear(MATE_SIZE - 1, T), nn.ReLU())
        self.head = mlp(H + 2 * T, tuple(hidden_sizes[1:]), n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        mates = obs[..., self.own_size :].unflatten(-1, (-1, MATE_SIZE))  # [..., N, M - 1, 7]
        pooled = _masked_pool(self.mate_enc(mates[..., 1:]), mates[..., :1])
        return self.head(torch.cat([self.own_enc(obs[..., : self.own_size]), pooled], dim=-1))

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """The network's input: the observation itself (no agent ids: one network for any balloon);
        the learner builds it once per batch for the online and the target network, as for AgentNet."""
        return obs

    def net(self, x: torch.Tensor) -> torch.Tensor:
        """Q of prepared inputs (`inputs`), the learner's entry point as AgentNet.net is."""
        return self.forward(x)


def _state_blocks(state: torch.Tensor, block: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """state [B, M * block + 4] -> (features [B, M, block - 1], mask [B, M, 1], global terms [B, 4])."""
    blocks = state[:, :-GLOBAL_SIZE].unflatten(-1, (-1, block))
    return blocks[..., 1:], blocks[..., :1], state[:, -GLOBAL_SIZE:]


class SetQMixer(nn.Module):
    """Monotonic mixing of any number of Q_i from per-balloon embeddings and a size-free team encoding."""

    def __init__(self, own_size: int, embed_dim: int = 64, hypernet_dim: int = 64, activation: str = "relu", norm: str = "none"):
        super().__init__()
        E, H = embed_dim, hypernet_dim
        self.block, self.signed = 1 + own_size, HYPER_ACTIVATIONS.entry(activation).negative
        self.norm = state_norm(norm, own_size)  # each balloon's block
        self.phi = nn.Sequential(nn.Linear(own_size, H), hyper_activation(activation))
        self.team = nn.Sequential(nn.Linear(2 * H + GLOBAL_SIZE, H), hyper_activation(activation))
        self.w1 = nn.Linear(2 * H, E)
        self.b1 = nn.Linear(H, E)
        self.w2 = nn.Linear(H, E)
        self.v = nn.Sequential(nn.Linear(H, E), hyper_activation(activation), nn.Linear(E, 1))

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """q [B, M], state [B, M (1 + own) + 4] -> Q_tot [B, 1]."""
        return self.mix(q, self.hyper(state))

    def hyper(self, state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The state's half (mask, |W1|, b1, |w2|, V), as `QMixer.hyper`."""
        mask, phi, g, _ = self._encode(state)
        w1 = torch.abs(self.w1(torch.cat([phi, g[:, None].expand_as(phi)], dim=-1)))  # [B, M, E]
        return mask, w1, self.b1(g), torch.abs(self.w2(g)), self.v(g)

    def _encode(self, state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(mask [B, M, 1], phi [B, M, H], team encoding g [B, H], (their pre-activations))."""
        feats, mask, glob = _state_blocks(state, self.block)
        phi_pre = self.phi[0](self.norm(feats))  # [B, M, H]
        phi = self.phi[1](phi_pre)
        team_pre = self.team[0](torch.cat([_masked_pool(phi, mask, self.signed), glob], dim=-1))
        return mask, phi, self.team[1](team_pre), (phi_pre, team_pre)

    def observe_states(self, state: torch.Tensor) -> None:
        """A training batch's states: a `RunningNorm` learns from the blocks of the balloons present."""
        if isinstance(self.norm, RunningNorm):
            feats, mask, _ = _state_blocks(state, self.block)
            self.norm.update(feats[mask[..., 0] > 0])

    def hidden_preacts(self, state: torch.Tensor) -> list[torch.Tensor]:
        """The hidden pre-activations [rows, units] of phi (one row per balloon present), of the team
        encoder and of V, for the live-unit diagnostic (`rlhab.marl.diagnostics`)."""
        mask, _, g, (phi_pre, team_pre) = self._encode(state)
        return [phi_pre[mask[..., 0] > 0], team_pre, self.v[0](g)]

    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        mask, w1, b1, w2, v = terms
        hidden = nn.functional.elu(torch.einsum("bm,bme->be", q * mask[..., 0], w1) + b1)
        return (hidden * w2).sum(dim=-1, keepdim=True) + v


class SetVDNMixer(nn.Module):
    def __init__(self, own_size: int):
        super().__init__()
        self.block = 1 + own_size

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.mix(q, self.hyper(state))

    def hyper(self, state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (_state_blocks(state, self.block)[1][..., 0],)  # the mask of balloons present

    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return (q * terms[0]).sum(dim=1, keepdim=True)


class SetNoMixer(SetVDNMixer):
    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return q * terms[0]


def set_own_size(obs_size: int, n_agents: int) -> int:
    """The own + wind part of a set observation of `n_agents` slots (its M)."""
    return obs_size - MATE_SIZE * (n_agents - 1)


# the mixers of the set layout's states, built for balloons of `own` values (`set_own_size`)
MIXERS.provide("set", {
    "qmix": lambda own, embed_dim, **hyper: SetQMixer(own, embed_dim, **hyper),
    "vdn": lambda own, embed_dim, **hyper: SetVDNMixer(own),
    "none": lambda own, embed_dim, **hyper: SetNoMixer(own),
})  # fmt: skip
# agent_net -> (obs_size, n_agents, n_actions, hidden_sizes) -> its agent network
AGENT_NETS.provide("agent", {
    "mlp": AgentNet,
    "set": lambda obs_size, n_agents, n_actions, hidden_sizes: SetAgentNet(set_own_size(obs_size, n_agents), n_actions, hidden_sizes),
})  # fmt: skip
# agent_net -> (cfg, n_agents, obs_size, state_size) -> the mixer `cfg.mixer` names, for the states of its layout
AGENT_NETS.provide("mixer", {
    "mlp": lambda cfg, n_agents, obs_size, state_size: build_mixer(cfg.mixer, n_agents, state_size, cfg.mixer_embed_dim, cfg.hyper_activation,
                                                                   cfg.state_norm),
    "set": lambda cfg, n_agents, obs_size, state_size: MIXERS.builder(cfg.mixer, "set")(
        set_own_size(obs_size, n_agents), cfg.mixer_embed_dim, activation=cfg.hyper_activation, norm=cfg.state_norm),
})  # fmt: skip


def build_agent(agent_net: str, obs_size: int, n_agents: int, n_actions: int, hidden_sizes: tuple[int, ...]) -> nn.Module:
    """The agent network `qmix.agent_net` names, for observations of `obs_size` and `n_agents` rows."""
    return AGENT_NETS.builder(agent_net, "agent")(obs_size, n_agents, n_actions, hidden_sizes)


def build_networks(cfg, n_agents: int, obs_size: int, state_size: int, n_actions: int) -> tuple[nn.Module, nn.Module]:
    """(agent network, mixer) of a learner; for mlp exactly `AgentNet` then `build_mixer`, as before."""
    agent = build_agent(cfg.agent_net, obs_size, n_agents, n_actions, tuple(cfg.hidden_sizes))
    return agent, AGENT_NETS.builder(cfg.agent_net, "mixer")(cfg, n_agents, obs_size, state_size)
