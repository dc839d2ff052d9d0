"""Networks of value-decomposition MARL: one shared agent network and the mixers.

    AgentNet   Q_i(o_i, id_i) -> [n_actions]; parameters shared by all agents, the agent's
               one-hot id appended to its observation so agents can still specialise.
    QMixer     Q_tot = f(Q_1..Q_N; s), monotonic in every Q_i (QMIX, Rashid et al. 2018):
               weights from hypernetworks of the global state s, made non-negative by abs();
               ELU hidden layer; a state-dependent bias V(s) through a 2-layer hypernet.
               The hypernetworks' hidden activation (`qmix.hyper_activation`) and a LayerNorm of
               the state ahead of them (`qmix.state_norm`) are settings: with ReLU on a state of
               non-negative values most hidden units die in training (`rlhab.marl.diagnostics`).
    VDNMixer   Q_tot = sum_i Q_i (Sunehag et al. 2018): additive, cannot express synergy.
    NoMixer    the Q_i themselves (independent Q-learning, each agent its own TD target).

Every mixer maps q [B, N] and state [B, S] to [B, K]: K = 1 for qmix and vdn, K = N for none,
so one TD loss serves all three. The names are `rlhab.choices`' registries (the profile checks
them there); this module registers the flat layout's builders into them.
"""

from __future__ import annotations

import torch
from torch import nn

from rlhab.choices import HYPER_ACTIVATIONS, MIXERS, STATE_NORMS


def mlp(in_size: int, hidden_sizes: tuple[int, ...], out_size: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden_sizes:
        layers += [nn.Linear(in_size, h), nn.ReLU()]
        in_size = h
    layers.append(nn.Linear(in_size, out_size))
    return nn.Sequential(*layers)


class AgentNet(nn.Module):
    """Per-agent Q-values from the agent's own observation and its one-hot id (decentralised)."""

    def __init__(self, obs_size: int, n_agents: int, n_actions: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        self.n_agents = n_agents
        self.net = mlp(obs_size + n_agents, tuple(hidden_sizes), n_actions)
        self.register_buffer("agent_ids", torch.eye(n_agents), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [..., N, D] -> Q [..., N, n_actions]."""
        return self.net(self.inputs(obs))

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """The network's input [..., N, D + N]: each observation with its agent's one-hot id. Built
        once per batch, it serves the online and the target network alike (`self.net(inputs)`)."""
        ids = self.agent_ids.expand(*obs.shape[:-2], self.n_agents, self.n_agents)
        return torch.cat([obs, ids.to(obs.dtype)], dim=-1)


# the hypernetworks' hidden activation (`qmix.hyper_activation`); relu is the paper's
HYPER_ACTIVATIONS.provide("module", {"relu": nn.ReLU, "leaky_relu": nn.LeakyReLU, "elu": nn.ELU})


class RunningNorm(nn.Module):
    """Each state value standardised by the mean and variance over every state the learner has
    trained on so far (merged batch by batch, Chan et al.), clipped to +-`clip`; the identity until
    the first batch. The states differ little around a large common part, so a unit's pre-activation
    keeps one sign on all of them; standardised per value, it changes sign between states.
    The statistics are buffers: saved in checkpoints, copied to the target mixer with its weights."""

    def __init__(self, size: int, clip: float = 5.0, eps: float = 1e-4):
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(size, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the rows of x [..., size] into the statistics."""
        x = x.detach().reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        mean = x.mean(dim=0)
        total = self.count + n
        delta = mean - self.mean
        self.m2 += ((x - mean) ** 2).sum(dim=0) + delta**2 * self.count * n / total
        self.mean += delta * n / total
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.count.item() == 0:
            return x
        std = torch.sqrt(self.m2 / self.count + self.eps)
        return ((x - self.mean.to(x.dtype)) / std.to(x.dtype)).clamp(-self.clip, self.clip)


# what the state goes through before the hypernetworks (`qmix.state_norm`), built for states of `size` values:
# the identity (no parameters: a default mixer's state_dict is unchanged), a LayerNorm (each state centred
# on its own mean), or a `RunningNorm` (each value on its mean over states)
STATE_NORMS.provide("module", {"none": lambda size: nn.Identity(), "layernorm": nn.LayerNorm, "running": RunningNorm})


def state_norm(kind: str, size: int) -> nn.Module:
    """The `qmix.state_norm` named `kind`, for states of `size` values."""
    return STATE_NORMS.builder(kind, "module")(size)


def hyper_activation(name: str) -> nn.Module:
    return HYPER_ACTIVATIONS.builder(name, "module")()


class QMixer(nn.Module):
    """Monotonic mixing: Q_tot = w2(s)^T elu(W1(s)^T q + b1(s)) + V(s), with W1, w2 >= 0.

    The four hypernetworks all start with a layer on the state; those layers are computed as one
    matmul (`state_in`) and split, which is the same architecture at a third of the cost.
    """

    def __init__(self, n_agents: int, state_size: int, embed_dim: int = 64, hypernet_dim: int = 64,
                 activation: str = "relu", norm: str = "none"):  # fmt: skip
        super().__init__()
        self.n_agents, self.embed_dim, self.hypernet_dim = n_agents, embed_dim, hypernet_dim
        self.act, self.norm = hyper_activation(activation), state_norm(norm, state_size)
        # [hyper_w1 hidden | hyper_w2 hidden | V hidden | b1]
        self.state_in = nn.Linear(state_size, 2 * hypernet_dim + 2 * embed_dim)
        self.w1_out = nn.Linear(hypernet_dim, n_agents * embed_dim)
        self.w2_out = nn.Linear(hypernet_dim, embed_dim)
        self.v_out = nn.Linear(embed_dim, 1)

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """q [B, N], state [B, S] -> Q_tot [B, 1]."""
        return self.mix(q, self.hyper(state))

    def hyper(self, state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The state's half of the mixing, (|W1| [B, N, E], b1 [B, 1, E], |w2| [B, E, 1], V [B, 1, 1]):
        the target mixer's can be computed ahead of its batch's update (`rlhab.marl.targets`)."""
        B, H, E = state.shape[0], self.hypernet_dim, self.embed_dim
        h = self.state_in(self.norm(state))
        h_w1, h_w2, h_v = self.act(h[:, : 2 * H + E]).split([H, H, E], dim=1)  # one activation for the three
        b1 = h[:, 2 * H + E :].view(B, 1, E)
        w1 = torch.abs(self.w1_out(h_w1)).view(B, self.n_agents, E)
        w2 = torch.abs(self.w2_out(h_w2)).view(B, E, 1)
        return w1, b1, w2, self.v_out(h_v).view(B, 1, 1)

    def observe_states(self, state: torch.Tensor) -> None:
        """A training batch's states, for a `RunningNorm`'s statistics (the learner calls it each update)."""
        if isinstance(self.norm, RunningNorm):
            self.norm.update(state)

    def hidden_preacts(self, state: torch.Tensor) -> list[torch.Tensor]:
        """The hypernetworks' hidden pre-activations [B, units] (W1's, w2's, V's), for the live-unit
        diagnostic (`rlhab.marl.diagnostics`)."""
        H, E = self.hypernet_dim, self.embed_dim
        return list(self.state_in(self.norm(state))[:, : 2 * H + E].split([H, H, E], dim=1))

    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Q_tot [B, 1] from q [B, N] and `hyper`'s terms."""
        w1, b1, w2, v = terms
        B = q.shape[0]
        hidden = nn.functional.elu(torch.bmm(q.view(B, 1, self.n_agents), w1) + b1)  # [B, 1, E]
        return (torch.bmm(hidden, w2) + v).view(B, 1)


class VDNMixer(nn.Module):
    """Every mixer splits as forward(q, s) = mix(q, hyper(s)) (see `QMixer.hyper`); here s plays no part."""

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.mix(q, self.hyper(state))

    def hyper(self, state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return ()

    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return q.sum(dim=1, keepdim=True)


class NoMixer(VDNMixer):
    def mix(self, q: torch.Tensor, terms: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return q


# the mixers of the flat layout's states (the set layout's: `rlhab.marl.set_networks`)
MIXERS.provide("flat", {
    "qmix": lambda n_agents, state_size, embed_dim, **hyper: QMixer(n_agents, state_size, embed_dim, **hyper),
    "vdn": lambda n_agents, state_size, embed_dim, **hyper: VDNMixer(),
    "none": lambda n_agents, state_size, embed_dim, **hyper: NoMixer(),
})  # fmt: skip


def build_mixer(name: str, n_agents: int, state_size: int, embed_dim: int, activation: str = "relu", norm: str = "none") -> nn.Module:
    """The mixer `name`; `activation` and `norm` shape its hypernetworks (qmix only: vdn and none have none)."""
    return MIXERS.builder(name, "flat")(n_agents, state_size, embed_dim, activation=activation, norm=norm)
