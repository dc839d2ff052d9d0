"""The coverage task in the set layout, with a team size per episode (`qmix.train_agents`).

`SetCoverageVecEnv` offers `rlhab.marl.vec.VecEnv`'s interface over `n_envs` episodes whose team
sizes may differ: episode k of the run's seed flies n_k balloons, drawn uniformly from
[min, max] by the episode's own generator `PCG64(SeedSequence([seed, k, TEAM_SIZE_STREAM]))`, so
a run is reproducible from (seed, num_envs) like the fixed-size env, and episode k with n_k
balloons is episode k of `Simulator(profile with agents = n_k)`. Without a range every episode
flies the profile's team.

Arrays are padded to M = max balloons ([E, M]; observations and state in the layout of
`rlhab.observe_set`, whose masks mark the balloons present). Episodes of one size are simulated
together; all episodes start and end together (one length), and the sizes are drawn again for
the next episodes. Replay keeps positions padded to M plus each transition's team size, and
`decode` re-observes each size's rows with that size's observer.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from rlhab.actions import policy_actions
from rlhab.errors import RlhabError
from rlhab.layouts import LAYOUTS, layout_of
from rlhab.marl.vec import CoverageVecEnv, EpisodeStats, VecStep, coverage_replay_fields
from rlhab.observe_set import SetObserver, set_obs_size, set_state_size
from rlhab.profile import load_profile
from rlhab.rewards import reward_function
from rlhab.sim import SimState, Simulator
from rlhab.views import ForecastView

TEAM_SIZE_STREAM = 1  # the third word of an episode's team-size SeedSequence (the sim uses [seed, k])


def team_sizes(seed: int, episodes: np.ndarray, sizes: tuple[int, int]) -> np.ndarray:
    """[E] team size of each episode of `seed`: uniform over [min, max], from the episode's own generator."""
    lo, hi = sizes
    return np.array([np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(k), TEAM_SIZE_STREAM])))
                     .integers(lo, hi + 1) for k in episodes], dtype=np.int64)  # fmt: skip


class _Team:
    """One team size: its simulator, forecast view, set observer and reward."""

    def __init__(self, sim: Simulator, n: int, max_agents: int):
        profile = sim.profile if n == sim.n_agents else load_profile(sim.profile, {"agents": int(n)})
        self.sim = sim if n == sim.n_agents else Simulator(profile, sim.winds)
        self.view = ForecastView.of(self.sim)
        self.observer = SetObserver(self.view, profile, max_agents)
        self.reward = reward_function(profile.reward)


class SetCoverageVecEnv:
    """`n_envs` coverage episodes in the set layout; team sizes from `sizes` = (min, max) or the profile's."""

    layout = {"layout": "set"}

    def __init__(self, sim: Simulator, n_envs: int, seed: int, decision_steps: int = 1, sizes: tuple[int, int] | None = None):
        if decision_steps < 1 or sim.steps % decision_steps:
            raise RlhabError(
                f"qmix.decision_interval_steps = {decision_steps} is not allowed: must divide episode.steps ({sim.steps})"
            )
        self.base, self.seed, self.n_envs, self.decision_steps = sim, int(seed), int(n_envs), int(decision_steps)
        self.sizes = None if sizes is None else (int(sizes[0]), int(sizes[1]))
        self.n_agents = sim.n_agents if self.sizes is None else self.sizes[1]
        self.actions = policy_actions(sim.profile)  # qmix.action: what an action index means
        self.n_actions, L, kind = self.actions.n, sim.profile.observation.levels, sim.profile.observation.kind
        self.obs_size, self.state_size = set_obs_size(L, self.n_agents, kind), set_state_size(L, self.n_agents, kind)
        self.agent_names = [f"balloon_{i}" for i in range(self.n_agents)]
        self.replay_fields = {**coverage_replay_fields(self.n_agents), "team_size": ((), np.dtype(np.int8))}
        self.teams: dict[int, _Team] = {}
        self.stats = EpisodeStats(self.n_envs)
        self.next_episode = self.n_envs
        self._start(np.arange(self.n_envs))

    def _team(self, n: int) -> _Team:
        if n not in self.teams:
            self.teams[n] = _Team(self.base, n, self.n_agents)
        return self.teams[n]

    def _start(self, episodes: np.ndarray, restore: dict | None = None) -> None:
        """Fresh episodes (or, with `restore`, the in-flight ones a checkpoint holds), grouped by size."""
        self.episode = np.asarray(episodes, dtype=np.int64)
        self.size = np.full(self.n_envs, self.base.n_agents) if self.sizes is None else team_sizes(self.seed, self.episode, self.sizes)
        self.groups: dict[int, tuple[np.ndarray, SimState]] = {}
        for n in np.unique(self.size):
            idx = np.flatnonzero(self.size == n)
            state = self._team(int(n)).sim.reset(self.seed, self.episode[idx])
            if restore is not None:
                state = replace(state, step=restore["step"][idx].copy(), x_km=restore["x_km"][idx, :n].copy(),
                                y_km=restore["y_km"][idx, :n].copy(), alt_km=restore["alt_km"][idx, :n].copy(),
                                outside_data=restore["outside_data"][idx, :n].copy())  # fmt: skip
            self.groups[int(n)] = (idx, state)
        self.obs = np.zeros((self.n_envs, self.n_agents, self.obs_size), dtype=np.float32)
        for n, (idx, state) in self.groups.items():
            team = self._team(n)
            self.obs[idx] = team.observer(team.view.at(state)).obs

    def _padded(self, name: str) -> np.ndarray:
        out = np.zeros((self.n_envs, self.n_agents), dtype=np.bool_ if name == "outside_data" else np.float64)
        for n, (idx, state) in self.groups.items():
            out[idx, :n] = getattr(state, name)
        return out

    def step(self, actions: np.ndarray) -> VecStep:
        E, M = self.n_envs, self.n_agents
        rows = {k: np.zeros((E, M), dtype=np.float32) for k in ("x_km", "y_km", "alt_km", "next_x_km", "next_y_km", "next_alt_km")}
        rows.update(time_s=np.zeros(E), action=actions, reward=np.zeros(E), terminated=np.zeros(E, dtype=bool), team_size=self.size.astype(np.int8))
        states = {n: s0 for n, (idx, s0) in self.groups.items()}
        for n, (idx, s0) in self.groups.items():
            rows["x_km"][idx, :n], rows["y_km"][idx, :n], rows["alt_km"][idx, :n] = s0.x_km, s0.y_km, s0.alt_km
            rows["time_s"][idx] = s0.time_s
        observed = {}
        held = {n: self.actions.decide(actions[idx, :n], s0.alt_km) for n, (idx, s0) in self.groups.items()}
        for _ in range(self.decision_steps):  # every episode is at the same step: they end together
            reward, inside, dispersion = np.zeros(E), np.zeros(E), np.zeros(E)
            for n, (idx, _) in self.groups.items():
                team = self._team(n)
                states[n] = team.sim.step(states[n], self.actions.moves(held[n], states[n].alt_km))
                observed[n] = o1 = team.observer.flat(team.view.at(states[n]))  # the set layout: the last step's only
                reward[idx], inside[idx], dispersion[idx] = team.reward(o1.team), o1.team.inside.mean(axis=-1), o1.team.dispersion
            self.stats.add(reward, inside[:, None], dispersion)
            rows["reward"] += reward
        obs, done = np.zeros_like(self.obs), np.zeros(E, dtype=bool)
        for n, (idx, _) in self.groups.items():
            s1 = states[n]
            rows["next_x_km"][idx, :n], rows["next_y_km"][idx, :n], rows["next_alt_km"][idx, :n] = s1.x_km, s1.y_km, s1.alt_km
            team = self._team(n)
            obs[idx], done[idx] = team.observer.layout(team.view.at(s1), observed[n]).obs, team.sim.done(s1)
            self.groups[n] = (idx, s1)
        finished: list[dict] = []
        if done.all():
            finished = self.stats.pop(done)
            fresh = np.arange(self.next_episode, self.next_episode + E)
            self.next_episode += E
            self._start(fresh)
        else:
            self.obs = obs
        return VecStep(rows=rows, obs=self.obs, env_steps=E * self.decision_steps, finished=finished)

    def decode(self, rows: dict[str, np.ndarray]):
        """Observations and states before and after each sampled step, each size's rows by its observer."""
        B, M = len(rows["time_s"]), self.n_agents
        obs, nxt = np.zeros((2, B, M, self.obs_size), dtype=np.float32)
        state, next_state = np.zeros((2, B, self.state_size), dtype=np.float32)
        for n in np.unique(rows["team_size"]):
            n = int(n)
            idx = np.flatnonzero(rows["team_size"] == n)
            team, k = self._team(n), len(idx)
            cat = lambda a, b: np.concatenate([rows[a][idx, :n], rows[b][idx, :n]]).astype(np.float64)  # noqa: E731
            t = np.concatenate([rows["time_s"][idx], rows["time_s"][idx] + self.decision_steps * self.base.dt_s])
            o = team.observer(team.view.placed(t, cat("x_km", "next_x_km"), cat("y_km", "next_y_km"), cat("alt_km", "next_alt_km")))
            obs[idx], nxt[idx], state[idx], next_state[idx] = o.obs[:k], o.obs[k:], o.state[:k], o.state[k:]
        return obs, state, nxt, next_state

    def state_dict(self) -> dict:
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
        step = np.zeros(self.n_envs, dtype=np.int64)
        for idx, state in self.groups.values():
            step[idx] = state.step
        return {"seed": self.seed, "next_episode": self.next_episode, "episode": t(self.episode.copy()), "step": t(step),
                **{k: t(self._padded(k)) for k in ("x_km", "y_km", "alt_km", "outside_data")}, "stats": self.stats.state_dict()}  # fmt: skip

    def load_state_dict(self, sd: dict) -> None:
        """Rebuild the in-flight episodes: sizes and random draws come back from (seed, episode)."""
        if int(sd["seed"]) != self.seed or len(sd["episode"]) != self.n_envs:
            raise RlhabError("checkpoint: its episodes do not match this run's seed or qmix.num_envs")
        self._start(sd["episode"].numpy(), restore={k: sd[k].numpy() for k in ("step", "x_km", "y_km", "alt_km", "outside_data")})
        self.next_episode = int(sd["next_episode"])
        self.stats.load_state_dict(sd["stats"])


def coverage_vec_env(sim: Simulator, n_envs: int, seed: int, decision_steps: int = 1, agent_net: str = "mlp",
                     sizes: tuple[int, int] | None = None):  # fmt: skip
    """The batched coverage task in the layout `agent_net` reads: flat for mlp (`CoverageVecEnv`), set for set."""
    return LAYOUTS.builder(layout_of(agent_net), "vec_env")(sim, n_envs, seed, decision_steps, sizes)


# layout -> (sim, n_envs, seed, decision_steps, team sizes) -> the batched training env (the flat one flies one team size)
LAYOUTS.provide("vec_env", {
    "flat": lambda sim, n_envs, seed, decision_steps, sizes: CoverageVecEnv(sim, n_envs, seed, decision_steps),
    "set": SetCoverageVecEnv,
})  # fmt: skip
