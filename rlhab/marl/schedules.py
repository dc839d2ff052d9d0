"""The learner's schedules, functions of the environment step count alone (a resumed run
continues them exactly): epsilon for exploration, and the learning rate."""

from __future__ import annotations

from rlhab.profile import QMIXSection


def linear_epsilon(cfg: QMIXSection, env_steps: int) -> float:
    frac = min(env_steps / cfg.epsilon_decay_steps, 1.0)
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


def linear_lr(cfg: QMIXSection, env_steps: int) -> float:
    """The learning rate at `env_steps`: lr, or with `lr_end` linear from lr to lr_end over
    `lr_decay_steps`. A function of the step count alone, so a resumed run continues the schedule."""
    if cfg.lr_end is None:
        return cfg.lr
    frac = min(env_steps / cfg.lr_decay_steps, 1.0)
    return cfg.lr + frac * (cfg.lr_end - cfg.lr)
