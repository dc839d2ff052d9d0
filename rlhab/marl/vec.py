"""Batched multi-agent environments for the trainer: many episodes stepped as one.

Both adaptors offer the same small interface (`VecEnv`):

    obs                     [E, N, D] float32, what the agents see now
    step(actions [E, N])    -> VecStep: replay rows of the step, the next obs (episodes that
                               ended are already restarted), and the finished episodes' stats
    decode(rows)            -> (obs, state, next_obs, next_state) float32 arrays from replay rows
    state_dict / load_state_dict   the in-flight episodes, for exact resumption

`CoverageVecEnv` runs rlhab's own task on the batched core (`Simulator`, `Observer`, `rlhab.rewards`): its replay
rows are positions, altitudes and the time, and observations are recomputed from them. It never
terminates; the time limit truncates, and the stored next state is the last state of the episode
(not the restart), so the TD target bootstraps through it. `ParallelVecEnv` wraps copies of any
PettingZoo ParallelEnv with Discrete actions, Box observations and `state()`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Protocol

import numpy as np
import torch

from rlhab.actions import policy_actions
from rlhab.errors import RlhabError
from rlhab.observe import Observer
from rlhab.rewards import reward_function
from rlhab.sim import SimState, Simulator
from rlhab.views import ForecastView

# training episodes, the trainer's held-out evaluation episodes and the demonstrations
# (`qmix.demonstrations`) come from seeds apart from each other and from the ones
# `rlhab baseline/evaluate --seed S` fly, so no evaluation episode is ever trained on
TRAIN_SEED_OFFSET = 1 << 40
EVAL_SEED_OFFSET = 2 << 40
DEMO_SEED_OFFSET = 3 << 40


@dataclass
class VecStep:
    rows: dict[str, np.ndarray]  # replay fields of this step, [E, ...] (reward, terminated included)
    obs: np.ndarray  # [E, N, D] observations to act on next
    env_steps: int  # environment steps this took (one step of one episode each)
    finished: list[dict] = field(default_factory=list)  # stats of the episodes that ended


class VecEnv(Protocol):
    n_envs: int
    n_agents: int
    n_actions: int
    obs_size: int
    state_size: int
    agent_names: list[str]
    replay_fields: dict
    obs: np.ndarray

    def step(self, actions: np.ndarray) -> VecStep: ...
    def decode(self, rows: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
    def state_dict(self) -> dict: ...
    def load_state_dict(self, sd: dict) -> None: ...


# ---------------------------------------------------------------------------------------------
class EpisodeStats:
    """Per-episode running sums of the paper's training curves, over steps 1..T.

    reward: team reward summed; group TWR: mean over steps and balloons of 'inside';
    separation ratio: the reward's R_disp averaged over steps (as `rlhab.metrics` defines it).
    """

    def __init__(self, n_envs: int):
        self.reward = np.zeros(n_envs)
        self.inside = np.zeros(n_envs)
        self.separation = np.zeros(n_envs)
        self.steps = np.zeros(n_envs, dtype=np.int64)

    def add(self, reward: np.ndarray, inside: np.ndarray, dispersion: np.ndarray) -> None:
        self.reward += reward
        self.inside += inside.mean(axis=-1)
        self.separation += dispersion
        self.steps += 1

    def pop(self, mask: np.ndarray) -> list[dict]:
        out = [
            {
                "episode_reward": float(self.reward[e]),
                "group_twr": float(self.inside[e] / max(self.steps[e], 1)),
                "separation_ratio": float(self.separation[e] / max(self.steps[e], 1)),
            }
            for e in np.flatnonzero(mask)
        ]
        for arr in (self.reward, self.inside, self.separation, self.steps):
            arr[mask] = 0
        return out

    def state_dict(self) -> dict:
        return {k: torch.from_numpy(getattr(self, k).copy()) for k in ("reward", "inside", "separation", "steps")}

    def load_state_dict(self, sd: dict) -> None:
        for k, t in sd.items():
            getattr(self, k)[:] = t.numpy()


def _merge(old: SimState, fresh: SimState, mask: np.ndarray) -> SimState:
    """Episodes where mask holds come from `fresh` (same batch size), the rest from `old`."""
    m1, m2 = mask[:, None], mask[:, None, None]
    return replace(
        old,
        episode=np.where(mask, fresh.episode, old.episode),
        start_time_s=np.where(mask, fresh.start_time_s, old.start_time_s),
        step=np.where(mask, fresh.step, old.step),
        x_km=np.where(m1, fresh.x_km, old.x_km),
        y_km=np.where(m1, fresh.y_km, old.y_km),
        alt_km=np.where(m1, fresh.alt_km, old.alt_km),
        noise=np.where(m2, fresh.noise, old.noise),
        outside_data=np.where(m1, fresh.outside_data, old.outside_data),
    )


def coverage_replay_fields(n_agents: int) -> dict:
    """What replay keeps of a coverage step: positions and altitudes before and after, and the time."""
    A, f32 = (n_agents,), np.dtype(np.float32)
    return {
        "x_km": (A, f32), "y_km": (A, f32), "alt_km": (A, f32),
        "next_x_km": (A, f32), "next_y_km": (A, f32), "next_alt_km": (A, f32),
        "time_s": ((), np.dtype(np.float64)),
    }  # fmt: skip


class CoverageVecEnv:
    """`n_envs` episodes of rlhab's coverage task at once; finished episodes restart in place.

    Episodes are numbered 0, 1, 2, ... of `seed` in the order they start (the first batch takes
    0 .. E-1), so a run is reproducible from (seed, n_envs). One decision holds the actions for
    `decision_steps` simulator steps; its reward is the sum over those steps (the curves still
    count every step).
    """

    def __init__(self, sim: Simulator, n_envs: int, seed: int, decision_steps: int = 1):
        if decision_steps < 1 or sim.steps % decision_steps:
            raise RlhabError(
                f"qmix.decision_interval_steps = {decision_steps} is not allowed: must divide episode.steps ({sim.steps})"
            )
        self.sim, self.view = sim, ForecastView.of(sim)
        self.observer, self.reward = Observer(self.view, sim.profile), reward_function(sim.profile.reward)
        self.seed, self.n_envs, self.decision_steps = int(seed), int(n_envs), int(decision_steps)
        self.actions = policy_actions(sim.profile)  # qmix.action: what an action index means
        self.n_agents, self.n_actions = sim.n_agents, self.actions.n
        self.obs_size, self.state_size = sim.profile.obs_size(), sim.profile.state_size()
        self.agent_names = [f"balloon_{i}" for i in range(self.n_agents)]
        self.replay_fields = coverage_replay_fields(self.n_agents)
        self.stats = EpisodeStats(self.n_envs)
        self.next_episode = self.n_envs
        self._set(sim.reset(self.seed, np.arange(self.n_envs)))

    def _set(self, state: SimState) -> None:
        self.state = state
        self.observed = self.observer(self.view.at(state))
        self.obs = self.observed.obs

    def step(self, actions: np.ndarray) -> VecStep:
        s0 = s1 = self.state
        reward = np.zeros(self.n_envs)
        held = self.actions.decide(actions, s0.alt_km)  # the moves, or (qmix.action level) target altitudes
        for _ in range(self.decision_steps):  # every episode is at the same step: they end together
            s1 = self.sim.step(s1, self.actions.moves(held, s1.alt_km))
            o1 = self.observer(self.view.at(s1))
            r1 = self.reward(o1.team)
            self.stats.add(r1, o1.team.inside, o1.team.dispersion)
            reward += r1
        E = self.n_envs
        rows = {
            "x_km": s0.x_km, "y_km": s0.y_km, "alt_km": s0.alt_km,
            "next_x_km": s1.x_km, "next_y_km": s1.y_km, "next_alt_km": s1.alt_km,
            "time_s": s0.time_s, "action": actions, "reward": reward, "terminated": np.zeros(E, dtype=bool),
        }  # fmt: skip
        done = self.sim.done(s1)  # truncation by the time limit
        finished: list[dict] = []
        if done.any():
            finished = self.stats.pop(done)
            n = int(done.sum())
            fresh_idx = np.array(s1.episode)
            fresh_idx[done] = np.arange(self.next_episode, self.next_episode + n)
            self.next_episode += n
            self._set(_merge(s1, self.sim.reset(self.seed, fresh_idx), done))
        else:
            self.state, self.observed, self.obs = s1, o1, o1.obs
        return VecStep(rows=rows, obs=self.obs, env_steps=E * self.decision_steps, finished=finished)

    def decode(self, rows: dict[str, np.ndarray]):
        """Observations and global states before and after each sampled step, in one observer call."""
        B = len(rows["time_s"])
        cat = lambda a, b: np.concatenate([a, b]).astype(np.float64)  # noqa: E731
        t = np.concatenate([rows["time_s"], rows["time_s"] + self.decision_steps * self.sim.dt_s])
        both = self.view.placed(t, cat(rows["x_km"], rows["next_x_km"]), cat(rows["y_km"], rows["next_y_km"]), cat(rows["alt_km"], rows["next_alt_km"]))
        o = self.observer(both, cached=False)  # random rows: nothing to reuse
        return o.obs[:B], o.state[:B], o.obs[B:], o.state[B:]

    def state_dict(self) -> dict:
        s = self.state
        return {
            "seed": self.seed,
            "next_episode": self.next_episode,
            "episode": torch.from_numpy(s.episode.copy()),
            "step": torch.from_numpy(s.step.copy()),
            "x_km": torch.from_numpy(s.x_km.copy()),
            "y_km": torch.from_numpy(s.y_km.copy()),
            "alt_km": torch.from_numpy(s.alt_km.copy()),
            "outside_data": torch.from_numpy(s.outside_data.copy()),
            "stats": self.stats.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        """Rebuild the in-flight episodes: their random draws come back from (seed, episode)."""
        if int(sd["seed"]) != self.seed or len(sd["episode"]) != self.n_envs:
            raise RlhabError("checkpoint: its episodes do not match this run's seed or qmix.num_envs")
        fresh = self.sim.reset(self.seed, sd["episode"].numpy())
        self._set(
            replace(
                fresh,
                step=sd["step"].numpy().copy(),
                x_km=sd["x_km"].numpy().copy(),
                y_km=sd["y_km"].numpy().copy(),
                alt_km=sd["alt_km"].numpy().copy(),
                outside_data=sd["outside_data"].numpy().copy(),
            )
        )
        self.next_episode = int(sd["next_episode"])
        self.stats.load_state_dict(sd["stats"])


# ---------------------------------------------------------------------------------------------
class ParallelVecEnv:
    """Copies of a PettingZoo ParallelEnv stepped in turn, for `train_qmix` on any such env.

    Requirements: every agent present from reset to the end of the episode, Discrete actions of
    one size, Box observations of one shape, and `state()`. The team reward is the mean of the
    agents' rewards; an episode terminates when any agent terminates and is truncated otherwise.
    Episode k of copy j is reset with a seed derived from (seed, j, k). A checkpoint cannot hold
    a foreign env's inner state, so on resumption the copies start fresh episodes.
    """

    def __init__(self, env_fn: Callable[[], object], n_envs: int, seed: int):
        self.envs = [env_fn() for _ in range(int(n_envs))]
        self.n_envs, self.seed = len(self.envs), int(seed)
        env = self.envs[0]
        self.agent_names = list(env.possible_agents)
        self.n_agents = len(self.agent_names)
        from gymnasium import spaces

        acts = [env.action_space(a) for a in self.agent_names]
        obss = [env.observation_space(a) for a in self.agent_names]
        if not all(isinstance(s, spaces.Discrete) for s in acts) or len({int(s.n) for s in acts}) != 1:
            raise RlhabError("train_qmix: every agent needs a Discrete action space of the same size")
        if not all(isinstance(s, spaces.Box) for s in obss) or len({s.shape for s in obss}) != 1:
            raise RlhabError("train_qmix: every agent needs a Box observation space of the same shape")
        self.n_actions = int(acts[0].n)
        self.obs_size = int(np.prod(obss[0].shape))
        self.episode_count = np.zeros(self.n_envs, dtype=np.int64)
        self.returns = np.zeros(self.n_envs)
        first = [self._reset(j) for j in range(self.n_envs)]
        self.state_size = len(first[0][1])
        f32 = np.dtype(np.float32)
        A, D, S = self.n_agents, self.obs_size, self.state_size
        self.replay_fields = {"obs": ((A, D), f32), "state": ((S,), f32), "next_obs": ((A, D), f32), "next_state": ((S,), f32)}
        self.obs = np.stack([o for o, _ in first])
        self._state = np.stack([s for _, s in first])

    def _reset(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        sub = np.random.SeedSequence([self.seed, j, int(self.episode_count[j])]).generate_state(1)[0]
        self.episode_count[j] += 1
        obs, _ = self.envs[j].reset(seed=int(sub))
        return self._stack(obs), np.asarray(self.envs[j].state(), dtype=np.float32).reshape(-1)

    def _stack(self, obs: dict) -> np.ndarray:
        return np.stack([np.asarray(obs[a], dtype=np.float32).reshape(-1) for a in self.agent_names])

    def step(self, actions: np.ndarray) -> VecStep:
        E = self.n_envs
        next_obs, next_state = np.empty_like(self.obs), np.empty_like(self._state)
        reward, terminated = np.zeros(E, dtype=np.float32), np.zeros(E, dtype=bool)
        obs_after, state_after, finished = self.obs.copy(), self._state.copy(), []
        for j, env in enumerate(self.envs):
            o, r, term, trunc, _ = env.step({a: int(actions[j, i]) for i, a in enumerate(self.agent_names)})
            if set(o) != set(self.agent_names):
                raise RlhabError("train_qmix: every agent must stay in the episode until it ends")
            next_obs[j], next_state[j] = self._stack(o), np.asarray(env.state(), dtype=np.float32).reshape(-1)
            reward[j] = float(np.mean([r[a] for a in self.agent_names]))
            terminated[j] = any(bool(term[a]) for a in self.agent_names)
            self.returns[j] += reward[j]
            if terminated[j] or any(bool(trunc[a]) for a in self.agent_names):
                finished.append({"episode_reward": float(self.returns[j])})
                self.returns[j] = 0.0
                obs_after[j], state_after[j] = self._reset(j)
            else:
                obs_after[j], state_after[j] = next_obs[j], next_state[j]
        rows = {"obs": self.obs, "state": self._state, "next_obs": next_obs, "next_state": next_state,
                "action": actions, "reward": reward, "terminated": terminated}  # fmt: skip
        self.obs, self._state = obs_after, state_after
        return VecStep(rows=rows, obs=self.obs, env_steps=E, finished=finished)

    def decode(self, rows: dict[str, np.ndarray]):
        return rows["obs"], rows["state"], rows["next_obs"], rows["next_state"]

    def state_dict(self) -> dict:
        return {"episode_count": torch.from_numpy(self.episode_count.copy())}

    def load_state_dict(self, sd: dict) -> None:
        self.episode_count[:] = sd["episode_count"].numpy()
        first = [self._reset(j) for j in range(self.n_envs)]
        self.obs = np.stack([o for o, _ in first])
        self._state = np.stack([s for _, s in first])
        self.returns[:] = 0.0
