"""The lookahead planner: receding-horizon search over altitude plans on the forecast.

Greedy (`rlhab.controllers.greedy`) picks the level whose wind points at the waypoint NOW; it
ignores where the balloon will be an hour later, how long the climb takes, and how the wind
changes on the way. Every `replan_interval_steps` this planner instead takes each balloon's
Voronoi/Lloyd waypoint (greedy's), builds the same candidate plans for every balloon, and
predicts where each plan would carry it over `horizon_h` hours:

    a plan       a target altitude per planning step: S targets (``segments``) held in turn
                 for horizon / S each, from ``altitudes`` evenly spaced over the band (every
                 one of the altitudes ** S sequences), plus the rest of the plan flown now
                 (so a plan is kept unless another scores better), the current altitude held,
                 and greedy's level held
    altitude     moves toward the target at the mean rate of ascend / descend (the flight
                 rule below, with the rate noise left out), then stays
    horizontal   the simulator's RK2 step (`rlhab.sim.Simulator.step`, eqs. 3-5) on the
                 FORECAST wind, every ``plan_step_s`` seconds (600 s steps: 6-hour tracks
                 miss the simulator's, forecast = truth, by 2.6 km median; 60 s steps: 2.5)

Every candidate of every balloon of every episode is one element of [E, A, C] arrays, so a plan
is one array pass per planning step; where those arrays would pass PLAN_MEMORY_BYTES
(`rlhab.profile.limits.plan_chunks`) the episodes, and then an episode's candidates, are taken in
chunks (each slice with candidate 0, which the team objective scores against): the same numbers. Scores (higher is better), averaged over the steps:

    waypoint   -(d_waypoint / R + OUTSIDE_WEIGHT * outside), outside = beyond the region (R: its size)
    team       the paper's team reward (coverage and dispersion weights of the profile) of
               the team with this balloon on the candidate and its teammates on the plan
               they fly now (candidate 0), minus OUTSIDE_WEIGHT * (km beyond the region) / R
    both       minus OUTSIDE_WEIGHT for every step predicted inside a no-fly zone

With a learned value (`baseline.lookahead.value`, the hybrid: `rlhab.controllers.value`) each
candidate's score also gains H x value_weight x V, V the learned team value of the team at the
plans' end in per-step reward (Q_tot (1 - gamma) / (reward_scale decision steps)): the score is a
sum over the H planning steps, H times their average, so this adds value_weight x V to the average.
Its run folders record the controller as ``lookahead+value``.

The best plan is then flown with greedy's rule (climb or sink toward the target in force,
maintain within ``baseline.altitude_tolerance_km``); ties keep the plan flown. It reads only
the forecast-only view and uses no random numbers, so runs are reproducible and do not depend
on the batch size.
"""

from __future__ import annotations

import itertools

import numpy as np

from rlhab.controllers.greedy import VoronoiController, action_toward, heading_miss_rad
from rlhab.controllers.value import PlanEndValue, TeamValue
from rlhab.regions import build_region
from rlhab.observe import Observed
from rlhab.profile.limits import plan_chunks
from rlhab.sim import ASCEND, DESCEND
from rlhab.views import ForecastView
from rlhab.winds import ColumnCache

OUTSIDE_WEIGHT = 1.0  # a step predicted outside the circle costs as much as being R from the waypoint


class LookaheadController:
    """The receding-horizon planner (registered as ``lookahead``); settings: ``baseline.lookahead``.

    `value`: the learned team value the job built from ``baseline.lookahead.value``
    (`rlhab.jobs.value`); None flies the plain planner."""

    name = "lookahead"

    def __init__(self, profile, value: TeamValue | None = None):
        cfg = profile.baseline.lookahead
        self.end_value = None if value is None else PlanEndValue(value, profile, cfg.value_weight)
        if value is not None:
            self.name = "lookahead+value"  # apart from the plain planner's runs and the policy's
            self.fingerprint = value.fingerprint  # rollout's resume key: another checkpoint never reuses batches
        self.greedy = VoronoiController(profile)  # its waypoints and its tolerance
        self.objective = cfg.objective
        self.interval_steps = cfg.replan_interval_steps
        self.plan_step_s = cfg.plan_step_s
        self.horizon_steps = cfg.plan_steps()
        self.segments = cfg.segments
        self.altitudes = cfg.altitudes
        self.region = build_region(profile.region)  # circle or polygon, with its no-fly zones
        self.coverage_weight = profile.reward.coverage_weight
        self.dispersion_weight = profile.reward.dispersion_weight
        self._columns = ColumnCache()
        self.reset(None, None)

    def reset(self, view: ForecastView | None, observed: Observed | None) -> None:
        self._plan: np.ndarray | None = None  # [E, A, H] target altitude of each planning step of the plan flown
        self._planned_s: np.ndarray | None = None  # [E] when it was made
        self._waypoints: np.ndarray | None = None  # [E, A, 2]
        self._extras: dict[str, np.ndarray] = {}

    def act(self, view: ForecastView, observed: Observed | None) -> np.ndarray:
        due = (view.step % self.interval_steps) == 0
        if self._plan is None:
            E, A = view.x_km.shape
            self._plan = np.zeros((E, A, self.horizon_steps))
            self._planned_s = np.zeros(E)
            self._waypoints = np.zeros((E, A, 2))
            due = np.ones_like(due)
            flown = None
        else:
            flown = self._flown(view.time_s)
        if due.any():
            sub = _subset(view, due)
            waypoints = self.greedy.assign_waypoints(sub.x_km, sub.y_km)
            self._plan[due] = self.plan(sub, waypoints, None if flown is None else flown[due])
            self._planned_s[due] = sub.time_s
            self._waypoints[due] = waypoints
        target = self._flown(view.time_s)[..., 0]
        self._extras = {
            "waypoint_x_km": self._waypoints[..., 0].astype(np.float32),
            "waypoint_y_km": self._waypoints[..., 1].astype(np.float32),
            "target_altitude_km": target.astype(np.float32),
        }
        return action_toward(target, view.alt_km, self.greedy.tolerance_km)

    def extras(self) -> dict[str, np.ndarray]:
        return self._extras

    def _flown(self, time_s: np.ndarray) -> np.ndarray:
        """[E, A, H] the rest of the plan flown, from `time_s` [E] on (its last target held)."""
        j = np.floor((time_s - self._planned_s) / self.plan_step_s).astype(np.int64)[:, None] + np.arange(self.horizon_steps)
        j = np.clip(j, 0, self.horizon_steps - 1)
        return np.take_along_axis(self._plan, np.broadcast_to(j[:, None, :], self._plan.shape), axis=-1)

    # ---- planning ----------------------------------------------------------------------------
    def candidates(self, view: ForecastView, waypoints: np.ndarray, flown: np.ndarray | None, which=None, greedy_km=None) -> np.ndarray:
        """[E, A, C, H] target altitude per planning step: the rest of the plan flown (greedy's
        level at the first plan), the current altitude, greedy's level, then every sequence of
        the evenly spaced altitudes, each held for H / S steps. `which`: only those candidates,
        a 1-D index [C'] ([E, A, C'] out) or one per balloon [E, A] ([E, A, H] out); `greedy_km`:
        greedy's level [E, A] when already known."""
        if greedy_km is None:
            miss = heading_miss_rad(view, waypoints[..., 0], waypoints[..., 1], self._columns)
            greedy_km = view.levels_km[np.argmin(miss, axis=-1)]
        E, A = view.x_km.shape
        H = self.horizon_steps
        hold = np.broadcast_to(np.stack([view.alt_km, greedy_km], axis=-1)[..., None], (E, A, 2, H))
        flown = hold[:, :, 1] if flown is None else flown
        grid = np.linspace(view.alt_min_km, view.alt_max_km, self.altitudes)
        seqs = np.array(list(itertools.product(grid, repeat=self.segments)))  # [K^S, S]
        seqs = seqs[:, np.minimum(np.arange(H) * self.segments // H, self.segments - 1)]  # [K^S, H]
        if which is None:
            return np.concatenate([flown[:, :, None], hold, np.broadcast_to(seqs, (E, A, *seqs.shape))], axis=2)
        which = np.asarray(which)
        fixed = np.concatenate([flown[:, :, None], hold], axis=2)  # [E, A, 3, H]
        if which.ndim == 2:  # one candidate per balloon
            rows = seqs[np.maximum(which - 3, 0)]  # [E, A, H]
            return np.where((which < 3)[..., None], np.take_along_axis(fixed, np.minimum(which, 2)[..., None, None], axis=2)[:, :, 0], rows)
        lo = which[which < 3]
        return np.concatenate([fixed[:, :, lo], np.broadcast_to(seqs[which[which >= 3] - 3], (E, A, int((which >= 3).sum()), H))], axis=2)

    def plan(self, view: ForecastView, waypoints: np.ndarray, flown: np.ndarray | None) -> np.ndarray:
        """[E, A, H] the best candidate plan of each balloon (`waypoints` [E, A, 2], `flown` [E, A, H]),
        in chunks of episodes and plans that keep the arrays within PLAN_MEMORY_BYTES."""
        E, A = view.x_km.shape
        C = self.altitudes**self.segments + 3
        rows, cols = plan_chunks(E, A, C, self.horizon_steps, self.objective == "team")
        if rows >= E and cols >= C:  # all at once (today's defaults): the arrays as they always were
            plans = self.candidates(view, waypoints, flown)
            best = np.argmax(self._scores(view, plans, waypoints), axis=-1)  # first of equals: the plan flown now
            return np.take_along_axis(plans, best[..., None, None], axis=2)[:, :, 0]
        out = np.empty((E, A, self.horizon_steps))
        for e0 in range(0, E, rows):
            sel = np.zeros(E, dtype=bool)
            sel[e0:e0 + rows] = True
            sub, wp, fl = _subset(view, sel), waypoints[sel], None if flown is None else flown[sel]
            score = np.empty((int(sel.sum()), A, C))
            greedy_km = sub.levels_km[np.argmin(heading_miss_rad(sub, wp[..., 0], wp[..., 1], self._columns), axis=-1)]
            for c0 in range(0, C, cols - 1):  # plan 0 (the plan flown) in every slice: the team scores against it
                which = np.concatenate([[0], np.arange(max(c0, 1), min(c0 + cols - 1, C))])
                score[:, :, which] = self._scores(sub, self.candidates(sub, wp, fl, which, greedy_km), wp)
            out[sel] = self.candidates(sub, wp, fl, np.argmax(score, axis=-1), greedy_km)
        return out

    def _scores(self, view: ForecastView, plans: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
        """[E, A, C] the score of plans [E, A, C, H], summed over the planning steps (plus H times
        the learned value at their end, with a value)."""
        score = np.zeros(plans.shape[:3])
        for x, y, alt in tracks(view, plans, self.plan_step_s):
            score += self._score(x, y, waypoints)
        if self.end_value is not None:
            end_s = view.time_s + self.horizon_steps * self.plan_step_s
            score += self.horizon_steps * self.end_value(view, x, y, alt, end_s)
        return score

    def _score(self, x: np.ndarray, y: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
        """[E, A, C] one planning step's score of candidate positions (x, y) [E, A, C]."""
        region, R = self.region, self.region.size_km
        inside = region.inside(x, y)
        # a step predicted in a no-fly zone costs as much as one outside the region
        no_fly = OUTSIDE_WEIGHT * region.no_fly_inside(x, y) if region.has_no_fly else 0.0
        if self.objective == "waypoint":
            d = np.hypot(x - waypoints[..., 0, None], y - waypoints[..., 1, None])
            return -(d / R + OUTSIDE_WEIGHT * ~inside) - no_fly
        outside_km = np.maximum(-region.boundary_distance_km(x, y), 0.0)
        return self._team_reward(x, y, inside) - OUTSIDE_WEIGHT * outside_km / R - no_fly

    def _team_reward(self, x: np.ndarray, y: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """[E, A, C] w_c N_in / N + w_d R_disp (`rlhab.rewards.paper_reward`) with balloon i on
        candidate c and every teammate on candidate 0 (the plan it flies now)."""
        E, A, C = x.shape
        qx, qy, q_in = x[..., 0], y[..., 0], inside[..., 0]  # [E, A] the team as planned now
        q_pair = np.hypot(qx[:, :, None] - qx[:, None, :], qy[:, :, None] - qy[:, None, :])  # [E, A, A]
        both = q_in[:, :, None] & q_in[:, None, :]
        q_sum = np.where(both, q_pair, 0.0).sum(axis=(1, 2)) / 2.0  # [E] over pairs i < j
        others_sum = q_sum[:, None] - np.where(both, q_pair, 0.0).sum(axis=2)  # [E, A] pairs without i
        others_in = q_in.sum(axis=1)[:, None] - q_in  # [E, A]
        mates = q_in[:, None, :] & ~np.eye(A, dtype=bool)[None]  # [E, A(i), A(j)] teammates j of i inside
        d = np.hypot(x[..., None] - qx[:, None, None, :], y[..., None] - qy[:, None, None, :])  # [E, A, C, A]
        cand_sum = np.where(mates[:, :, None, :], d, 0.0).sum(axis=-1)  # [E, A, C]
        n_in = others_in[..., None] + inside
        total = others_sum[..., None] + inside * cand_sum
        pairs = n_in * (n_in - 1) / 2.0
        mean = np.divide(total, pairs, out=np.zeros_like(total), where=pairs > 0)
        dispersion = np.where(n_in >= 2, np.minimum(mean / self.region.dispersion_target_km(A), 1.0), 0.0)
        return self.coverage_weight * n_in / A + self.dispersion_weight * dispersion


def predict(view: ForecastView, plans: np.ndarray, dt_s: float):
    """Positions (x_km, y_km) [E, A, C] after each planning step of `dt_s` seconds, for balloons
    [E, A] of `view` flying plans [E, A, C, H] (a target altitude per step)."""
    for x, y, _ in tracks(view, plans, dt_s):
        yield x, y


def tracks(view: ForecastView, plans: np.ndarray, dt_s: float):
    """(x_km, y_km, alt_km) [E, A, C] after each planning step: `predict` with the altitudes."""
    E, A, C, H = plans.shape
    up_km = view.rate_mean_mps[ASCEND] * dt_s / 1000.0
    down_km = view.rate_mean_mps[DESCEND] * dt_s / 1000.0
    x = np.broadcast_to(view.x_km[..., None], (E, A, C)).copy()
    y = np.broadcast_to(view.y_km[..., None], (E, A, C)).copy()
    alt = np.broadcast_to(view.alt_km[..., None], (E, A, C)).copy()
    t = view.time_s[:, None, None]
    for k in range(H):
        dz = plans[..., k] - alt
        alt_mid = alt + np.clip(dz, down_km / 2, up_km / 2)
        k1x, k1y, _ = view.forecast_velocity_kmps(t, x, y, alt)
        k2x, k2y, _ = view.forecast_velocity_kmps(t + dt_s / 2, x + k1x * dt_s / 2, y + k1y * dt_s / 2, alt_mid)
        x, y = x + k2x * dt_s, y + k2y * dt_s
        alt = alt + np.clip(dz, down_km, up_km)
        t = t + dt_s
        yield x, y, alt


def _subset(view: ForecastView, rows: np.ndarray) -> ForecastView:
    """The view of the episodes `rows` (a boolean mask over [E])."""
    return view.placed(view.time_s[rows], view.x_km[rows], view.y_km[rows], view.alt_km[rows], view.step[rows], view.episode[rows])
