"""A trained policy as a rollout controller: each balloon greedy on its own local observation.

Decentralised execution: the policy sees one balloon's observation at a time (its agent network
and the balloon's one-hot id, no mixer, no global state). Any object with ``act_batch(obs [E, N,
D]) -> actions [E, N]`` will do, e.g. `rlhab.marl.policy.QMIXPolicy`; this module itself needs
no torch.
"""

from __future__ import annotations

import numpy as np

from rlhab.observe import Observed
from rlhab.views import ForecastView


class QMIXController:
    """Greedy, per balloon, on observed.obs (or on `observe(view, observed)`, e.g. the set layout of
    `rlhab.observe_set.SetObservation`); each decision held for the `decision_steps` simulator
    steps the policy was trained with. `actions` says what an action is (`rlhab.actions`; the
    default: the move itself): a target altitude is steered to at every step."""

    name = "qmix"

    def __init__(self, policy, fingerprint: str, decision_steps: int = 1, observe=None, actions=None):
        self.policy, self.decision_steps = policy, int(decision_steps)
        self.observe, self.actions = observe, actions
        self.fingerprint = fingerprint  # rollout's resume key: another checkpoint never reuses batches
        self.held: np.ndarray | None = None

    def reset(self, view: ForecastView, observed: Observed) -> None:
        self.held = None

    def act(self, view: ForecastView, observed: Observed) -> np.ndarray:
        new = view.step % self.decision_steps == 0
        if self.held is None or new.any():
            fresh = self.policy.act_batch(observed.obs if self.observe is None else self.observe(view, observed))
            if self.actions is not None:
                fresh = self.actions.decide(fresh, view.alt_km)
            self.held = fresh if self.held is None else np.where(new[:, None], fresh, self.held)
        return self.held if self.actions is None else self.actions.moves(self.held, view.alt_km)

    def extras(self) -> dict[str, np.ndarray]:
        return {}
