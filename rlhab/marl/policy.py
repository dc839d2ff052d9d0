"""The trained policy acting decentralised: each agent greedy on its own observation.

A checkpoint is a plain dict of tensors, numbers and strings written by `torch.save` and read
back with `torch.load(..., weights_only=True)`, so loading one never runs code from the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rlhab.errors import RlhabError
from rlhab.marl.set_networks import build_agent
from rlhab.marl.qmix import policy_spec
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
    path = Path(path)
    if not path.is_file():
        raise RlhabError(f"checkpoint {path}: no such file")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or foreign file: say which, not a traceback
        raise RlhabError(f"checkpoint {path}: cannot be read ({type(err).__name__})") from None
    if not isinstance(sd, dict) or sd.get("format") != CHECKPOINT_FORMAT:
        raise RlhabError(f"checkpoint {path}: not an rlhab QMIX checkpoint")
    return sd


def load_policy(path: Path, device: str = "cpu") -> QMIXPolicy:
    return QMIXPolicy.from_checkpoint(load_checkpoint(path), device)

