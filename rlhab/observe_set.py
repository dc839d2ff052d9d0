"""The set layout of observations and state: any team size, padded to a maximum with a mask.

`qmix.agent_net: set` reads this layout; the flat layout of `rlhab.observe` stays the paper's.
With M the maximum team size of the batch (padding) and n <= M the episode's team:

    observation of balloon i (size K + 7 (M - 1), K = 6 + 3 L; `observation.kind: waypoint`:
                   K = 9 + 4 L, its own waypoint's distance and bearing and the signed wind angles):
        own and wind (K)   exactly the flat layout's first K values (`rlhab.observe`)
        M - 1 teammate slots of 7: present (1, or 0 for padding), then, relative to balloon i,
                   east and north offset (0.5 + d / 4R, clipped to [0, 1]); distance / 2R (clipped
                   to [0, 1]); its altitude (band -> [0, 1]); its altitude relative to balloon i
                   (0.5 + dh / (2 band)); its distance to the centre / R (clipped to [0, 2]).
                   The n - 1 teammates fill the first slots in index order, padding the rest.
    global state (size M (1 + K) + 4):
        M balloon blocks of 1 + K: present, then the flat state's block (altitude, x, y,
                   distance, inside, bearing, the rest of the own features, wind column);
                   padding blocks are all 0
        goal (0.5, 0.5), coverage ratio N_in / n, dispersion score R_disp (of the n balloons)

Rows i >= n of the observation are all 0. Nothing in a slot's place encodes which teammate it is,
so a network that pools the slots (`rlhab.marl.set_networks`) is blind to their order and to M.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlhab.observe import LazyObserved, Observed, Observer, relative_mates
from rlhab.profile import Profile
from rlhab.profile.sections import own_size
from rlhab.rewards import TeamTerms
from rlhab.views import ForecastView

MATE_SIZE = 7  # values per teammate slot, the present flag first
GLOBAL_SIZE = 4  # goal (2), coverage ratio, dispersion score


__all__ = ["MATE_SIZE", "GLOBAL_SIZE", "own_size", "set_obs_size", "set_state_size", "SetObserved", "SetObserver",
           "SetObservation", "set_obs_high", "set_state_high"]  # fmt: skip


def set_obs_size(levels: int, max_agents: int, kind: str = "paper") -> int:
    return own_size(levels, kind) + MATE_SIZE * (max_agents - 1)


def set_state_size(levels: int, max_agents: int, kind: str = "paper") -> int:
    return max_agents * (1 + own_size(levels, kind)) + GLOBAL_SIZE


@dataclass(frozen=True)
class SetObserved:
    obs: np.ndarray  # [E, M, 6 + 3 L + 7 (M - 1)] float32
    state: np.ndarray  # [E, M (7 + 3 L) + 4] float32
    team: TeamTerms  # of the n balloons (what the reward scores)
    outside_data: np.ndarray  # [E, n]


class SetObserver:
    """Set-layout observations of a team of `view.n_agents` balloons, padded to `max_agents`."""

    def __init__(self, view: ForecastView, profile: Profile, max_agents: int | None = None):
        self.flat = Observer(view, profile)
        self.n = view.n_agents
        self.M = self.n if max_agents is None else int(max_agents)
        if self.M < self.n:
            raise ValueError(f"max_agents {self.M} is below the team size {self.n}")
        self.R, self.band = view.radius_km, view.alt_max_km - view.alt_min_km
        self.own = own_size(profile.observation.levels, profile.observation.kind)

    def __call__(self, now: ForecastView) -> SetObserved:
        return self.layout(now, self.flat(now))

    def layout(self, now: ForecastView, flat: Observed | LazyObserved) -> SetObserved:
        """The set layout of what `self.flat` observed at `now` (reuses its own features and state)."""
        n, M, K, R = self.n, self.M, self.own, self.R
        E = flat.obs.shape[0]
        obs = np.zeros((E, M, K + MATE_SIZE * (M - 1)), dtype=np.float32)
        obs[:, :n, :K] = flat.obs[..., :K]
        if n > 1:
            mates = obs[:, :n, K : K + MATE_SIZE * (n - 1)].reshape(E, n, n - 1, MATE_SIZE)
            mates[..., 0] = 1.0
            relative_mates(mates[..., 1:], now.x_km, now.y_km, now.alt_km, self.flat.others, flat.obs[..., 0], flat.obs[..., 4], R, self.band)
        state = np.zeros((E, M * (1 + K) + GLOBAL_SIZE), dtype=np.float32)
        blocks = state[:, : M * (1 + K)].reshape(E, M, 1 + K)
        blocks[:, :n, 0] = 1.0
        blocks[:, :n, 1:] = flat.state[:, : n * K].reshape(E, n, K)
        state[:, -GLOBAL_SIZE:] = flat.state[:, -GLOBAL_SIZE:]
        return SetObserved(obs=obs, state=state, team=flat.team, outside_data=flat.outside_data)


class SetObservation:
    """For a rollout controller: the set-layout observations [E, n, D] of what the rollout observed.

    Built lazily from the first view it is handed (the rollout's simulator is not known before)."""

    def __init__(self, profile: Profile):
        self.profile = profile
        self.observer: SetObserver | None = None

    def __call__(self, view: ForecastView, observed: Observed) -> np.ndarray:
        if self.observer is None:
            self.observer = SetObserver(view, self.profile)
        return self.observer.layout(view, observed).obs


def set_obs_high(profile: Profile, max_agents: int) -> np.ndarray:
    """Upper bounds of a set observation (lower bounds are all 0)."""
    K = own_size(profile.observation.levels, profile.observation.kind)
    own = np.concatenate([np.array([1, 1, 1, 1, 2, 1], dtype=np.float32), np.ones(K - 6, dtype=np.float32)])
    return np.concatenate([own, np.tile(np.array([1, 1, 1, 1, 1, 1, 2], dtype=np.float32), max_agents - 1)])


def set_state_high(profile: Profile, max_agents: int) -> np.ndarray:
    K = own_size(profile.observation.levels, profile.observation.kind)
    per = np.concatenate([np.array([1, 1, 1, 1, 2, 1, 1], dtype=np.float32), np.ones(K - 6, dtype=np.float32)])
    return np.concatenate([np.tile(per, max_agents), np.ones(GLOBAL_SIZE, dtype=np.float32)])
