"""rlhab coverage environment: a PettingZoo ParallelEnv over the batched core (one episode).

| | |
|---|---|
| agents | ``balloon_0 ... balloon_{N-1}`` (N = profile ``agents``), all present to the end |
| actions | ``Discrete(3)``: 0 descend N(-2.8, 0.30^2) m/s, 1 maintain N(0, 1.25^2), 2 ascend N(1.8, 0.14^2) |
| observation | ``Box(0, hi, (6 + 3 L + 5 (N - 1),), float32)``: own state, forecast wind column at L levels, teammates (`rlhab.observe`) |
| state | ``Box(0, hi, (N (6 + 3 L) + 4,), float32)``: every balloon + goal + coverage ratio + dispersion |
| reward | the team reward (``reward.kind``, `rlhab.rewards`; the paper's ``10 N_in / N + 3 R_disp``) to every agent |
| termination | never; truncation after ``episode.steps`` steps (a time limit: bootstrap it) |
| infos | ``x_km y_km lat lon altitude_km distance_km inside outside_data time_s step`` |
| render | ``rgb_array``: the circle, balloons, trails and an altitude strip |

Arguments: ``profile`` (bundled name, path or Profile), ``render_mode``, ``overrides`` (dotted
keys), ``winds`` (a loaded `WindPair`, to share one between many envs), ``store``, ``layout``.

``layout="set"`` (what ``qmix.agent_net: set`` reads, `rlhab.observe_set`): observation
``Box(0, hi, (6 + 3 L + 7 (N - 1),))``, the own features and wind column as above, then one slot
of 7 per teammate (present flag, east/north offset from the balloon, distance, altitude, relative
altitude, its distance to the centre); state ``Box(0, hi, (N (7 + 3 L) + 4,))``, each balloon's
block led by a present flag. Training pads both to the largest team of ``qmix.train_agents``
(flag 0, all zeros), so one network reads every team size; a set network pools the slots, so
neither the order of the teammates nor their number changes its parameters.

``observation.kind: waypoint`` (`rlhab.observe`, its docstring has the table): observation
``Box(0, hi, (9 + 4 L + 6 (N - 1),))``: the own features above, the distance and bearing to the
balloon's own Lloyd waypoint (greedy's), per level the relative altitude, the SIGNED angle from
the bearing to the waypoint to the wind's heading and the wind's (u, v) in the region frame, then
the teammates relative to the balloon; state ``Box(0, hi, (N (9 + 4 L) + 4,))``. With
``layout="set"`` the own part is that 9 + 4 L and the slots are the same 7.

``reset(seed=S)`` starts episode 0 of seed S; each further ``reset()`` without a seed starts the
next episode of that seed, so a run of resets walks the same episodes ``rlhab baseline --seed S``
uses. Version history: v0, the paper's observation/state/reward.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from rlhab.layouts import LAYOUTS
from rlhab.observe import Observer
from rlhab.profile import Profile, load_profile
from rlhab.render import render_frame
from rlhab.rewards import reward_function
from rlhab.sim import Simulator
from rlhab.views import ForecastView
from rlhab.winds import WindPair, load_winds


class CoverageEnv(ParallelEnv):
    metadata = {"name": "rlhab_coverage_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(
        self,
        profile: str | Profile = "six_agents.yaml",
        render_mode: str | None = None,
        overrides: dict | None = None,
        winds: WindPair | None = None,
        store=None,
        layout: str = "flat",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported (allowed: rgb_array or None)")
        self.profile = load_profile(profile, overrides)
        self.render_mode = render_mode
        self.winds = winds if winds is not None else load_winds(self.profile, store)
        self.sim = Simulator(self.profile, self.winds)
        self.view = ForecastView.of(self.sim)
        self.observer = Observer(self.view, self.profile)
        self.relayer = LAYOUTS.builder(layout, "relayer")(self.view, self.profile)  # unknown: one line, a ValueError
        self.reward = reward_function(self.profile.reward)
        self.possible_agents = [f"balloon_{i}" for i in range(self.profile.agents)]
        self.agents: list[str] = []
        N = self.profile.agents
        obs_hi, state_hi = LAYOUTS.builder(layout, "bounds")(self.profile, N)
        self._obs_space = spaces.Box(0.0, obs_hi, dtype=np.float32)
        self._act_space = spaces.Discrete(3)
        self.state_space = spaces.Box(0.0, state_hi, dtype=np.float32)
        self._seed = self.profile.seed
        self._next_episode = 0
        self._state = None
        self._observed = None
        self._trail: list[np.ndarray] = []

    @functools.cache
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.cache
    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    # ---- RL contract ------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed, self._next_episode = int(seed), 0
        episode = self._next_episode
        self._next_episode += 1
        self._state = self.sim.reset(self._seed, [episode])
        self._observed = self.observer(self.view.at(self._state))
        self.agents = list(self.possible_agents)
        self._trail = [np.stack([self._state.x_km[0], self._state.y_km[0], self._state.alt_km[0]], axis=-1)]
        return self._per_agent_obs(), self._infos()

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = np.array([[int(actions[ag]) for ag in self.possible_agents]], dtype=np.int64)
        self._state = self.sim.step(self._state, a)
        self._observed = self.observer(self.view.at(self._state))
        self._trail.append(np.stack([self._state.x_km[0], self._state.y_km[0], self._state.alt_km[0]], axis=-1))
        r = float(self.reward(self._observed.team)[0])
        truncated = bool(self.sim.done(self._state)[0])
        obs, infos = self._per_agent_obs(), self._infos()
        rewards = {ag: r for ag in self.agents}
        terminations = {ag: False for ag in self.agents}
        truncations = {ag: truncated for ag in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        if self._observed is None:
            raise RuntimeError("state() called before reset()")
        return self._layout().state[0].copy()

    def close(self):
        pass

    # ---- helpers ----------------------------------------------------------------------------
    def _layout(self):
        """What the agents see in this env's layout (the flat one, or the set one of the same step)."""
        return self.relayer(self.view.at(self._state), self._observed)

    def _per_agent_obs(self) -> dict:
        o = self._layout().obs[0]
        return {ag: o[i].copy() for i, ag in enumerate(self.possible_agents)}

    def _infos(self) -> dict:
        st, team = self._state, self._observed.team
        lat, lon = self.sim.latlon(st)
        out = st.outside_data[0] | self._observed.outside_data[0]
        t = float(st.time_s[0])
        return {
            ag: {
                "x_km": float(st.x_km[0, i]),
                "y_km": float(st.y_km[0, i]),
                "lat": float(lat[0, i]),
                "lon": float(lon[0, i]),
                "altitude_km": float(st.alt_km[0, i]),
                "distance_km": float(team.distance_km[0, i]),
                "inside": bool(team.inside[0, i]),
                "outside_data": bool(out[i]),
                "time_s": t,
                "step": int(st.step[0]),
            }
            for i, ag in enumerate(self.possible_agents)
        }

    def render(self):
        if self.render_mode is None:
            return None
        if self._state is None:
            raise RuntimeError("render() called before reset()")
        return render_frame(np.stack(self._trail), self.profile, step=int(self._state.step[0]))
