"""TD targets: the double-Q target, and its target-network half computed ahead of the update.

With hard target copies (`qmix.tau: 0`) the target networks stay fixed for
`target_update_interval` updates. So the target half of batch k + 1's TD target does not depend
on update k:
  - Q'_i(o'_i, a) for every action a (the target agent network);
  - the target mixer's state terms, `hyper(s')` (its hypernetworks: the 706 -> 256 layer is the
    mixer's largest).
The replay-decoding helper process (`rlhab.marl.decode_process`) computes it with the batch's
decoding while update k runs (`AheadTargets`). What stays in the update is the online argmax over
o' (it needs update k's weights), one gather and the mixing of N values (`ahead_targets`).

The helper holds its own copy of the target networks, forked with the learner and refreshed after
every copy. Each result carries its version (the number of copies so far, updates //
target_update_interval); one made before the latest copy is dropped and computed in line. The
same operations on the same inputs on one thread: bit-identical to computing it in the update.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
import torch

from rlhab.marl.decode_process import Decode


def bootstrap(reward: torch.Tensor, terminated: torch.Tensor, gamma: float, q_tot_next: torch.Tensor) -> torch.Tensor:
    """y [B, K] = r + gamma (1 - terminated) Q_tot'(s', a*): truncated transitions (terminated = 0) bootstrap."""
    return reward[:, None] + gamma * (1.0 - terminated.float())[:, None] * q_tot_next


def double_q_targets(
    agent: Callable[[torch.Tensor], torch.Tensor],
    target_agent: Callable[[torch.Tensor], torch.Tensor],
    target_mixer: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    next_obs: torch.Tensor,
    next_state: torch.Tensor,
    reward: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """y [B, K] = r + gamma (1 - terminated) mix'(Q'_i(o'_i, argmax_a Q_i(o'_i, a)), s').

    next_obs [B, N, D], next_state [B, S], reward and terminated [B].
    """
    with torch.no_grad():
        q_next = _valued_at_online_argmax(agent, next_obs, target_agent(next_obs))
        return bootstrap(reward, terminated, gamma, target_mixer(q_next, next_state))


def ahead_targets(agent, target_mixer, x_next, q_all_next, hyper_next, reward, terminated, gamma) -> torch.Tensor:
    """`double_q_targets` from the target half computed ahead: Q' [B, N, A] for every action and
    the target mixer's `hyper(s')`; the same operations on the same values."""
    with torch.no_grad():
        q_next = _valued_at_online_argmax(agent, x_next, q_all_next)
        return bootstrap(reward, terminated, gamma, target_mixer.mix(q_next, hyper_next))


def _valued_at_online_argmax(agent, next_obs: torch.Tensor, q_target_all: torch.Tensor) -> torch.Tensor:
    """[B, N]: each agent's target Q' at the action its online network ranks first at t + 1."""
    a_star = agent(next_obs).argmax(dim=-1, keepdim=True)  # [B, N, 1]
    return q_target_all.gather(-1, a_star).squeeze(-1)


class Decoded(NamedTuple):
    """What `decode(rows)` returns: the batch's observations and states at t and at t + 1."""

    obs: np.ndarray
    state: np.ndarray
    next_obs: np.ndarray
    next_state: np.ndarray


class TargetHalf(NamedTuple):
    """The target half of a TD target computed ahead: the copy of the target networks it was made
    with (`AheadTargets.live_version`), Q' [B, N, A] for every action and the mixer's `hyper(s')`."""

    version: int
    q_all: np.ndarray
    hyper: tuple[np.ndarray, ...]


def flatten(decoded: Decoded, half: TargetHalf) -> tuple[np.ndarray, ...]:
    """One flat tuple of arrays, as the helper process hands results over (shared memory)."""
    return (*decoded, np.array([half.version], dtype=np.int64), half.q_all, *half.hyper)


def unflatten(flat: tuple[np.ndarray, ...]) -> tuple[Decoded, TargetHalf | None]:
    """`flatten` undone; a bare decoding (computed in line, no target half) gives None."""
    n = len(Decoded._fields)
    decoded = Decoded(*flat[:n])
    if len(flat) <= n:
        return decoded, None
    version, q_all, *hyper = flat[n:]
    return decoded, TargetHalf(int(version[0]), q_all, tuple(hyper))


class AheadTargets:
    """The helper's work: `decode(rows)` and the target half of the batch's TD target.

    Returns `flatten(Decoded, TargetHalf)`: the decoded arrays, then [version], Q' [B, N, A] and
    the `hyper(s')` terms.
    `load` (in the helper) takes a new copy of the target networks. `refresh` (in the trainer)
    gives one when the learner has made a copy the helper lacks.
    """

    def __init__(self, decode: Decode, learner):
        self.decode, self.learner = decode, learner
        self.version: int | None = None  # in the helper after a `load`; None: the learner's own
        self.sent: int | None = None  # in the trainer: the version the helper holds

    @staticmethod
    def eligible(learner) -> bool:
        """Hard target copies, CPU, one torch thread (a forked child must not start OpenMP threads)."""
        return learner.cfg.tau == 0 and learner.device.type == "cpu" and torch.get_num_threads() == 1

    def live_version(self) -> int:
        return self.learner.updates // self.learner.cfg.target_update_interval

    def __call__(self, rows: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        decoded = Decoded(*self.decode(rows))
        version = self.live_version() if self.version is None else self.version
        tgt_agent, tgt_mixer = self.learner.target_agent, self.learner.target_mixer
        with torch.no_grad():
            q_all = tgt_agent.net(tgt_agent.inputs(torch.as_tensor(decoded.next_obs)))
            hyper = tgt_mixer.hyper(torch.as_tensor(decoded.next_state))
        return flatten(decoded, TargetHalf(version, q_all.numpy(), tuple(h.numpy() for h in hyper)))

    def forked(self) -> None:
        """The helper was just forked: it holds the learner's current copy."""
        self.sent = self.live_version()

    def refresh(self):
        """(version, target agent weights, target mixer weights) as numpy, if the helper lacks them."""
        live = self.live_version()
        if self.sent == live:
            return None
        self.sent = live
        weights = lambda net: {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}  # noqa: E731
        return live, weights(self.learner.target_agent), weights(self.learner.target_mixer)

    def load(self, payload) -> None:
        version, agent_sd, mixer_sd = payload
        self.learner.target_agent.load_state_dict({k: torch.from_numpy(v) for k, v in agent_sd.items()})
        self.learner.target_mixer.load_state_dict({k: torch.from_numpy(v) for k, v in mixer_sd.items()})
        self.version = version

    def split(self, flat: tuple[np.ndarray, ...], to_tensor) -> tuple[Decoded, tuple | None]:
        """(the decoded arrays, (Q', hyper) as tensors or None where the result is stale or absent)."""
        decoded, half = unflatten(flat)
        if half is None or half.version != self.live_version():
            return decoded, None
        return decoded, (to_tensor(half.q_all), tuple(to_tensor(h) for h in half.hyper))
