"""The trained policy acting decentralised: each agent greedy on its own observation.

A checkpoint is a plain dict of tensors, numbers and strings written by `torch.save` and read
back with `torch.load(..., weights_only=True)`, so loading one never runs code from the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rlhab.errors import RlhabError
from rlhab.marl.qmix import QLearner, QMIXConfig, policy_spec
from rlhab.marl.set_networks import build_agent
from rlhab.store import atomic_path

CHECKPOINT_FORMAT = "rlhab-qmix"


class QMIXPolicy:
    """Greedy actions from the shared agent network; needs neither the mixer nor the state."""

    def __init__(self, agent, spec: dict, config: dict):
        self.agent = agent.eval()
        self.spec, self.config = dict(spec), dict(config)
        self.agent_names = list(spec["agent_names"])
        self.device = next(agent.parameters()).device

    @classmethod
    def from_trainer(cls, trainer) -> "QMIXPolicy":
        spec = policy_spec(trainer.venv)
        agent = build_agent(trainer.cfg.agent_net, spec["obs_size"], spec["n_agents"], spec["n_actions"], trainer.cfg.hidden_sizes)
        agent.load_state_dict(trainer.learner.agent.state_dict())
        return cls(agent.to(trainer.learner.device), spec, trainer.cfg.to_dict())

    @classmethod
    def from_checkpoint(cls, sd: dict, device: str = "cpu") -> "QMIXPolicy":
        spec, config = sd["spec"], sd["config"]
        agent = build_agent(config.get("agent_net", "mlp"), spec["obs_size"], spec["n_agents"], spec["n_actions"], tuple(config["hidden_sizes"]))
        agent.load_state_dict(sd["learner"]["agent"])
        return cls(agent.to(device), spec, config)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """obs [E, N, D] -> greedy actions [E, N] int64."""
        with torch.no_grad():
            q = self.agent(torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device))
        return q.argmax(dim=-1).cpu().numpy()

    def act(self, observations: dict) -> dict:
        """One observation per agent name in, one action per agent name out."""
        missing = [a for a in self.agent_names if a not in observations]
        if missing:
            raise RlhabError(f"policy.act: no observation for {', '.join(missing)}")
        obs = np.stack([np.asarray(observations[a], dtype=np.float32).reshape(-1) for a in self.agent_names])
        actions = self.act_batch(obs[None])[0]
        return {a: int(actions[i]) for i, a in enumerate(self.agent_names)}


def save_checkpoint(path: Path, sd: dict) -> None:
    """Atomically: a kill at any moment leaves the previous checkpoint whole."""
    with atomic_path(Path(path)) as tmp:
        torch.save(sd, tmp)


def load_checkpoint(path: Path) -> dict:
    """A checkpoint read back (weights_only) and checked whole, or one RlhabError naming the file.

    Checked: the keys a policy and a resumed run read, and that its networks and optimiser load
    into networks of the sizes its own spec and config give (a `QLearner` built on the CPU),
    so a damaged file or one with other network sizes is named here, not met as a KeyError or
    a size mismatch later.
    """
    path = Path(path)
    if not path.is_file():
        raise RlhabError(f"checkpoint {path}: no such file")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or foreign file (torch raises many types): say which, not a traceback
        raise RlhabError(f"{path}: corrupt or not written by rlhab (cannot be read: {type(err).__name__})") from None
    if not isinstance(sd, dict) or sd.get("format") != CHECKPOINT_FORMAT:
        raise RlhabError(f"{path}: corrupt or not written by rlhab (not an rlhab QMIX checkpoint)")
    try:
        _check_checkpoint(sd)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError, RlhabError) as err:
        why = f"lacks {err.args[0]!r}" if isinstance(err, KeyError) else " ".join(str(err).split())[:160] or type(err).__name__
        raise RlhabError(f"{path}: corrupt or not written by rlhab ({why})") from None
    return sd


_COUNTERS = ("env_steps", "episodes", "update_credit", "best_score", "wall_s", "recent_episodes", "recent_losses")


def _check_checkpoint(sd: dict) -> None:
    """Raise KeyError/TypeError/ValueError/RuntimeError unless `sd` is whole (see `load_checkpoint`)."""
    spec, config = sd["spec"], sd["config"]
    sizes = [spec[k] for k in ("n_agents", "obs_size", "state_size", "n_actions")]
    if not all(isinstance(n, int) and n >= 1 for n in sizes) or len(spec["agent_names"]) != spec["n_agents"]:
        raise ValueError(f"spec {spec!r} is not a network's sizes")
    cfg = QMIXConfig.from_dict({**config, "device": "cpu"})
    QLearner(cfg, *sizes).load_state_dict(sd["learner"])  # every network and the optimiser, strictly
    for section, keys in (("counters", _COUNTERS), ("rng", ("act", "sample"))):
        lacking = [k for k in keys if k not in sd[section]]
        if lacking:
            raise KeyError(f"{section}.{lacking[0]}")
    if not isinstance(sd["env"], dict):
        raise TypeError("env is not a mapping")
    if "replay" in sd:
        replay = sd["replay"]
        capacity, pos, size = int(replay["capacity"]), int(replay["pos"]), int(replay["size"])
        if not (0 <= size <= capacity and 0 <= pos < max(capacity, 1)):
            raise ValueError(f"replay size {size}, position {pos} do not fit its capacity {capacity}")
        if any(len(t) != size for t in replay["fields"].values()):
            raise ValueError(f"replay fields do not all hold {size} transitions")


def load_policy(path: Path, device: str = "cpu") -> QMIXPolicy:
    return QMIXPolicy.from_checkpoint(load_checkpoint(path), device)

