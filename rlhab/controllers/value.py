"""The hybrid's half in the planner: a learned team value at each candidate plan's end (`baseline.lookahead.value`).

The controllers sit below `rlhab.marl`, so the network comes in from outside: the job that flies
the baseline builds a `TeamValue` from a training run (`rlhab.jobs.value`) and hands it to
`LookaheadController(profile, value=...)`. Here, with no torch:

    the team      for balloon i's candidate c: balloon i where c ends, every teammate where the plan
                  it flies now (candidate 0) ends, as the `team` objective scores them
    what it sees  every balloon's observation and the global state of that team at the plans' end,
                  built by the observer the policy was trained with (`rlhab.observe.Observer`, then
                  its layout's relayer) from the FORECAST-only view at that time
    the value     Q_tot(s_end, argmax_a Q_i(o_i, a)), in the score's units (`per_step_value`)

Every candidate of every balloon of every episode is one team: the network reads them all in
batches of VALUE_MEMORY_BYTES, never one candidate at a time. No random numbers are drawn.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rlhab.choices import LAYOUTS
from rlhab.observe import Observer
from rlhab.views import ForecastView

VALUE_MEMORY_BYTES = 64 * 2**20  # the observations of the teams valued at once


class TeamValue(Protocol):
    """A learned team value: Q_tot of teams [B] from their observations [B, A, D] and states [B, S]."""

    layout: str  # the observation layout the network reads (a name of `rlhab.choices.LAYOUTS`)
    gamma: float  # its discount per decision
    reward_scale: float  # its rewards' scale in the TD target
    decision_steps: int  # simulator steps per decision
    fingerprint: str  # what it was loaded from (a checkpoint's sha256): resumed batches are keyed by it

    def __call__(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class ValueRun:
    """What `baseline.lookahead.value` names: nothing (none), or a checked run's value
    (`rlhab.jobs.value.load_value_run`); here, beside `TeamValue`, so a flight without one needs no torch."""

    value: TeamValue | None = None
    meta: dict = field(default_factory=dict)  # run.json's record of it: the run's path and best.pt's sha256

    def controller_kwargs(self) -> dict:
        """`make_controller`'s keyword arguments: the value, where there is one."""
        return {} if self.value is None else {"value": self.value}


def per_step_value(q_tot: np.ndarray, gamma: float, reward_scale: float, decision_steps: int) -> np.ndarray:
    """Q_tot in the planner's units: the team reward per step it stands for.

    Q_tot is a discounted sum over decisions of reward_scale times a decision's reward, which is the
    sum of its `decision_steps` steps' rewards. A constant per-step reward r gives
    Q_tot = reward_scale * decision_steps * r / (1 - gamma), so
    r = Q_tot * (1 - gamma) / (reward_scale * decision_steps): Q_tot * (1 - gamma) / reward_scale is
    the per-decision average reward, and one decision holds `decision_steps` steps."""
    return np.asarray(q_tot, dtype=np.float64) * (1.0 - gamma) / (reward_scale * decision_steps)


class PlanEndValue:
    """weight x the per-step team value of every candidate's team at the plans' end (see the module)."""

    def __init__(self, value: TeamValue, profile, weight: float):
        self.value, self.profile, self.weight = value, profile, float(weight)
        self._observe = None  # built from the first view: (view now) -> what the network reads

    def __call__(self, view: ForecastView, x: np.ndarray, y: np.ndarray, alt: np.ndarray, end_s: np.ndarray) -> np.ndarray:
        """[E, A, C] for candidates ending at x, y, alt [E, A, C] (candidate 0: the plan flown) at times end_s [E]."""
        E, A, C = x.shape
        if self._observe is None:
            observer = Observer(view, self.profile)
            relayer = LAYOUTS.builder(self.value.layout, "relayer")(view, self.profile)
            self._observe = lambda now: relayer(now, observer(now, cached=False))
        tx, ty, talt = (_teams(a) for a in (x, y, alt))  # [E * A * C, A]
        t = np.repeat(np.asarray(end_s, dtype=np.float64), A * C)
        q = np.empty(E * A * C)
        rows = max(1, VALUE_MEMORY_BYTES // team_bytes(self.profile, A))
        for b0 in range(0, E * A * C, rows):
            sl = slice(b0, b0 + rows)
            seen = self._observe(view.placed(t[sl], tx[sl], ty[sl], talt[sl]))
            q[sl] = self.value(seen.obs, seen.state)
        v = self.value
        return self.weight * per_step_value(q, v.gamma, v.reward_scale, v.decision_steps).reshape(E, A, C)


def _teams(a: np.ndarray) -> np.ndarray:
    """[E * A * C, A] the team of each candidate (e, i, c) of `a` [E, A, C]: balloon i on c, the others on 0."""
    E, A, C = a.shape
    mine = np.eye(A, dtype=bool)[None, :, None, :]  # [1, A (i), 1, A (j)]: balloon j of team (e, i, c) is i
    return np.where(mine, a[..., None], a[:, None, None, :, 0]).reshape(E * A * C, A)


def team_bytes(profile, agents: int) -> int:
    """Bytes of one team's observation at once: per balloon its observation and state (float32, with
    the observer's temporaries, ~4x) and its forecast column (complex, with its lookups, ~8x)."""
    return agents * (16 * profile.obs_size() + 64 * profile.observation.levels + 16 * agents)
