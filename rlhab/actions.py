"""What a learned policy's action means (`qmix.action`): a move, or a target altitude.

    move   a = 0 descend, 1 maintain, 2 ascend, held for qmix.decision_interval_steps simulator steps
           (the paper's action);
    level  a = j < L: steer toward the j-th of L = qmix.action_levels altitudes evenly spanning the
           band (`np.linspace(min, max, L)`, the lookahead planner's grid at L = baseline.lookahead.altitudes);
           a = L: hold the altitude the decision starts at. At every simulator step of the decision the
           balloon ascends or descends toward that target and maintains within
           baseline.altitude_tolerance_km (`rlhab.controllers.greedy.action_toward`), as greedy and the
           planner steer to theirs.

Why `level`: the planner re-decides its move every simulator step toward a target it keeps, while
a policy's move is held for the whole decision (10 min in the bundled profiles), so it overshoots
the altitude the planner stops at, and it must re-derive the target at every decision. With a
target as its action, a policy that picks the planner's target flies the planner's flight.

Both spaces give the simulator moves: `decide(actions, alt_km)` turns a decision's actions into
what is held over it (the moves themselves, or target altitudes in km), `moves(held, alt_km)` the
move at each simulator step. `label(target_km, alt_km)` is the action nearest a controller's
target altitude (demonstrations and DAgger label decisions with it).
"""

from __future__ import annotations

import numpy as np

from rlhab.choices import ACTIONS
from rlhab.controllers.greedy import action_toward

MOVES = 3  # descend, maintain, ascend: what the simulator steps


class MoveActions:
    """`qmix.action: move`: the action is the move, held for the decision."""

    kind, n = "move", MOVES

    def decide(self, actions: np.ndarray, alt_km: np.ndarray) -> np.ndarray:
        return np.asarray(actions, dtype=np.int64)

    def moves(self, held: np.ndarray, alt_km: np.ndarray) -> np.ndarray:
        return held

    def label(self, target_km: np.ndarray, alt_km: np.ndarray, move: np.ndarray) -> np.ndarray:
        """A controller's decision as this space's action: its move."""
        return np.asarray(move, dtype=np.int64)


class LevelActions:
    """`qmix.action: level`: L target altitudes evenly over the band, and a last action that holds."""

    kind = "level"

    def __init__(self, levels_km: np.ndarray, tolerance_km: float):
        self.levels_km, self.tolerance_km = np.asarray(levels_km, dtype=np.float64), float(tolerance_km)
        self.n = len(self.levels_km) + 1  # the last: hold the decision's starting altitude

    def decide(self, actions: np.ndarray, alt_km: np.ndarray) -> np.ndarray:
        """[E, A] target altitude (km) of each balloon for the decision."""
        a = np.asarray(actions, dtype=np.int64)
        if np.any((a < 0) | (a >= self.n)):
            raise ValueError(f"level actions must be 0 .. {self.n - 1}")
        return np.where(a < self.n - 1, self.levels_km[np.minimum(a, self.n - 2)], alt_km)

    def moves(self, held: np.ndarray, alt_km: np.ndarray) -> np.ndarray:
        return action_toward(held, alt_km, self.tolerance_km)

    def label(self, target_km: np.ndarray, alt_km: np.ndarray, move: np.ndarray) -> np.ndarray:
        """The action whose target is nearest `target_km` (a level, or holding `alt_km`; a level on a tie)."""
        choices = np.concatenate([np.broadcast_to(self.levels_km, (*np.shape(alt_km), self.n - 1)), np.asarray(alt_km)[..., None]], axis=-1)
        return np.argmin(np.abs(choices - np.asarray(target_km, dtype=np.float64)[..., None]), axis=-1).astype(np.int64)


ACTIONS.provide("space", {
    "move": lambda profile, levels: MoveActions(),
    "level": lambda profile, levels: LevelActions(np.linspace(*profile.episode.altitude_km, levels), profile.baseline.altitude_tolerance_km),
})  # fmt: skip


def policy_actions(profile, action: str | None = None, levels: int | None = None):
    """The action space of a policy flying `profile`: `action` and `levels` as given (a trained
    run's config), else the profile's qmix.action and qmix.action_levels."""
    action = profile.qmix.action if action is None else action
    levels = profile.qmix.action_levels if levels is None else int(levels)
    return ACTIONS.builder(action, "space")(profile, levels)
