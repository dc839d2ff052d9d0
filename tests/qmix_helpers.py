"""Builders for the QMIX tests: the QMIX paper's two-step game as a PettingZoo ParallelEnv."""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

# the second-stage payoffs (Rashid et al. 2018, Fig. 3): state 2A pays 7 whatever is played;
# state 2B pays [[0, 1], [1, 8]]: the best joint value 8 needs both agents on action 1
PAYOFF_2A = np.full((2, 2), 7.0)
PAYOFF_2B = np.array([[0.0, 1.0], [1.0, 8.0]])


class TwoStepGame(ParallelEnv):
    """Two agents, two steps. Step 1: agent 0's action picks state 2A (0) or 2B (1), reward 0.
    Step 2: the payoff of the joint action in that state; then the episode terminates.
    Observation and state: one-hot of (1, 2A, 2B). Optimal return 8; additive values reach 7."""

    metadata = {"name": "two_step_v0"}

    def __init__(self):
        self.possible_agents = ["a0", "a1"]
        self.agents: list[str] = []
        self._s = 0
        self._obs_space = spaces.Box(0.0, 1.0, (3,), dtype=np.float32)
        self._act_space = spaces.Discrete(2)
        self.state_space = self._obs_space

    @functools.cache
    def observation_space(self, agent):
        return self._obs_space

    @functools.cache
    def action_space(self, agent):
        return self._act_space

    def _obs(self):
        o = np.zeros(3, dtype=np.float32)
        o[self._s] = 1.0
        return {a: o.copy() for a in self.possible_agents}

    def state(self):
        return self._obs()["a0"]

    def reset(self, seed=None, options=None):
        self._s = 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        a0, a1 = int(actions["a0"]), int(actions["a1"])
        if self._s == 0:
            self._s, r, done = 1 + a0, 0.0, False
        else:
            r = float((PAYOFF_2A if self._s == 1 else PAYOFF_2B)[a0, a1])
            done = True
        obs = self._obs()
        agents = list(self.agents)
        if done:
            self.agents = []
        return (obs, {a: r for a in agents}, {a: done for a in agents}, {a: False for a in agents}, {a: {} for a in agents})


def greedy_return(policy) -> float:
    """The return the greedy policy earns in one episode of the two-step game."""
    env = TwoStepGame()
    obs, _ = env.reset()
    total = 0.0
    while env.agents:
        obs, rew, *_ = env.step(policy.act(obs))
        total += rew["a0"]
    return total


class TimeLimitGame(TwoStepGame):
    """Two agents, reward 1 a step, truncated (never terminated) after 3 steps; obs = [t / 3, 0, 0]."""

    def _obs(self):
        o = np.array([self._s / 3.0, 0.0, 0.0], dtype=np.float32)
        return {a: o.copy() for a in self.possible_agents}

    def step(self, actions):
        self._s += 1
        agents, done = list(self.agents), self._s >= 3
        if done:
            self.agents = []
        return (self._obs(), {a: 1.0 for a in agents}, {a: False for a in agents}, {a: done for a in agents}, {a: {} for a in agents})
