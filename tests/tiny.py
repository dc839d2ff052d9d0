"""The one place tests shrink a training: the real six-agent profile cut to seconds.

    TINY            3 balloons, 30-step episodes, a 16-unit network, 240 steps
    SHORT           the same at 20-step episodes, 160 steps, an evaluation and a checkpoint every 80
    tiny_overrides  TINY (then any changes) as profile overrides; tiny_profile loads them
    tiny_set_args   the same as `--set key=value` CLI arguments
    pins_profile    tests/test_pins.py's pinned tiny training (3 balloons, 240-step episodes)
"""

from __future__ import annotations

import json

import yaml

from rlhab.profile import load_profile

TINY = {
    "agents": 3,
    "episode.steps": 30,
    "qmix.decision_interval_steps": 5,
    "qmix.num_envs": 4,
    "qmix.total_steps": 240,
    "qmix.learning_starts": 40,
    "qmix.batch_size": 16,
    "qmix.buffer_size": 1000,
    "qmix.hidden_sizes": [16],
    "qmix.mixer_embed_dim": 8,
    "qmix.updates_per_env_step": 0.25,
    "qmix.epsilon_decay_steps": 200,
    "qmix.target_update_interval": 5,
    "qmix.eval_interval_steps": 120,
    "qmix.eval_episodes": 2,
    "qmix.checkpoint_interval_steps": 120,
    "qmix.log_interval_steps": 40,
}
SHORT = {"episode.steps": 20, "qmix.total_steps": 160, "qmix.eval_interval_steps": 80, "qmix.checkpoint_interval_steps": 80}


def tiny_overrides(**more) -> dict:
    return {**TINY, **more}


def tiny_profile(**more):
    return load_profile("six_agents.yaml", tiny_overrides(**more))


def tiny_set_args(**more) -> list[str]:
    """tiny_overrides as `--set key=value` CLI arguments."""
    return [a for k, v in tiny_overrides(**more).items() for a in ("--set", f"{k}={json.dumps(v)}")]


def pins_profile(**more):
    """tests/test_pins.py's tiny training (3 balloons, 240-step episodes, 5-step decisions, 1,920 steps), with changes."""
    from test_pins import TRAIN_SETS

    return load_profile("six_agents.yaml", {**{k: yaml.safe_load(v) for k, v in TRAIN_SETS.items()}, **more})
