"""`train_qmix`: QMIX on any PettingZoo ParallelEnv (the two-step game, a user's own env)."""

from __future__ import annotations

from typing import Callable

from rlhab.errors import RlhabError
from rlhab.layouts import generic_agent_nets, layout_of
from rlhab.marl.policy import QMIXPolicy
from rlhab.marl.qmix import QMIXConfig, train
from rlhab.marl.vec import ParallelVecEnv


def train_qmix(env_fn: Callable[[], object], cfg: QMIXConfig) -> QMIXPolicy:
    """Train on any PettingZoo ParallelEnv (Discrete actions, Box observations, `state()`).

    `env_fn()` makes a fresh env; cfg.num_envs copies are stepped side by side. Returns the
    greedy decentralised `QMIXPolicy`.
    """
    if cfg.decision_interval_steps != 1:
        raise RlhabError(
            f"decision_interval_steps {cfg.decision_interval_steps}: must be 1 on a PettingZoo env (actions are not held there)",
            param="decision_interval_steps",
        )
    if cfg.agent_net not in generic_agent_nets():
        raise RlhabError(f"agent_net {cfg.agent_net}: needs rlhab's {layout_of(cfg.agent_net)}-layout observations (rlhab train); "
                         f"use {' or '.join(generic_agent_nets())} on a PettingZoo env", param="agent_net")  # fmt: skip
    venv = ParallelVecEnv(env_fn, cfg.num_envs, cfg.seed)
    return QMIXPolicy.from_trainer(train(cfg, venv))
