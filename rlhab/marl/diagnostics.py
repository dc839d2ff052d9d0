"""Read-only diagnostics of a training: the share of live hypernetwork hidden units of its mixer.

QMIX computes its mixing weights from the global state through hypernetworks. A hidden unit of
theirs that is off on every state is dead: under ReLU its output is 0 and it passes no gradient,
so it never comes back, and with most units dead the mixing hardly depends on the state.

"Live", one definition for every `qmix.hyper_activation`: a unit is live if its pre-activation is
positive on at least one state of the batch (for relu: its activation is non-zero there). Under
leaky_relu or elu a unit that is not live still passes a small gradient (slope 0.01, or exp(x) of
its pre-activation), so it may revive; the share counts the units that respond in their linear
range somewhere, the same measure before and after a fix. The units are W1's, w2's and V's hidden
layers (the mlp mixer's 64 + 64 + 64); for the set mixer phi (on every balloon present), the team
encoder and V's hidden layer. VDN and independent Q-learning have none: no value.

Measured on `DIAG_STATES` states sampled from replay with a generator of its own, keyed on (seed,
`DIAG_STREAM`, env_steps): no draw from the training's generators, no gradient, nothing written,
so the training is bit-identical with and without it (tests/test_mixer_health.py) and a resumed
run measures what the uninterrupted one did.
"""

from __future__ import annotations

import numpy as np
import torch

DIAG_STATES = 2048  # replay states per measurement (the figures were on 2,048)
DIAG_STREAM = 3  # the trainer's generators use streams 1 (acting) and 2 (replay sampling)
LIVE_COLUMN = "diag/hyper_live_frac"


def live_fraction(preacts: list[torch.Tensor]) -> float:
    """The share of units (columns of each [rows, units] pre-activation) positive on at least one row."""
    live = sum(int((p > 0).any(dim=0).sum()) for p in preacts)
    return live / sum(p.shape[1] for p in preacts)


def hyper_live_frac(mixer: torch.nn.Module, state: np.ndarray) -> float | None:
    """The live share of `mixer`'s hypernetwork hidden units on states [B, S]; None without hypernetworks."""
    if not hasattr(mixer, "hidden_preacts"):
        return None
    device = next(mixer.parameters()).device
    with torch.no_grad():
        return live_fraction(mixer.hidden_preacts(torch.as_tensor(np.ascontiguousarray(state), device=device)))


def mixer_diagnostics(trainer) -> dict:
    """A metrics row's diagnostics of a `rlhab.marl.qmix.Trainer`: {LIVE_COLUMN: share or None}."""
    mixer, replay = trainer.learner.mixer, trainer.replay
    if not hasattr(mixer, "hidden_preacts") or replay.size == 0:
        return {LIVE_COLUMN: None}
    seq = np.random.SeedSequence([int(trainer.cfg.seed), DIAG_STREAM, int(trainer.env_steps)])
    rows = replay.sample(DIAG_STATES, np.random.Generator(np.random.PCG64(seq)))
    return {LIVE_COLUMN: hyper_live_frac(mixer, trainer.venv.decode(rows)[1])}
