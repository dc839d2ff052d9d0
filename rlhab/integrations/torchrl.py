"""A native batched TorchRL environment on rlhab's batched core: E episodes stepped as one array.

`make_env(profile, num_envs, seed)` returns an `EnvBase` with ``batch_size=[E]``:

| key | shape | what |
|---|---|---|
| ``("agents", "observation")`` | [E, N, D] float32 | each balloon's local observation (`rlhab.observe`; ``layout="set"``: `rlhab.observe_set`) |
| ``("agents", "action")`` | [E, N] int64 | categorical, 3: descend, maintain, ascend |
| ``("agents", "reward")`` | [E, N, 1] float32 | the team reward (`rlhab.rewards`), the same to every balloon, times ``reward_scale`` |
| ``("agents", "info", K)`` | [E, N] | the PettingZoo env's infos, exact: float64 positions and ``time_s``, bool ``inside`` / ``outside_data``, int64 ``step`` |
| ``state`` | [E, S] float32 | the global state (what a centralised critic or mixer reads) |
| ``done``, ``terminated``, ``truncated`` | [E, 1] bool | never terminated; truncated at ``episode.steps`` (a time limit) |

Episodes are numbered, never seeded alike: sub-env e's k-th episode is episode k E + e of
`seed` (`rlhab.sim`: everything an episode draws comes from (seed, episode)). So no two sub-envs
and no two resets fly the same episode, and at E = 1 the env flies the episodes
``rlhab.parallel_env(...).reset(seed=S)`` flies, step for step. ``set_seed(S)`` starts the
numbering again at episode 0 of S. A partial reset (``"_reset"`` [E, 1]) restarts only the
masked sub-envs.

Needs the ``benchmarl`` extra (torchrl, tensordict); `import rlhab` never imports this module.
"""

from __future__ import annotations

import numpy as np
import torch

try:
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ImportError as err:  # one line naming the extra, not a traceback into torchrl
    raise ImportError(f"rlhab.integrations.torchrl needs torchrl and tensordict: pip install 'rlhab[benchmarl]' ({err})") from None

from rlhab.errors import RlhabError
from rlhab.layouts import LAYOUTS
from rlhab.observe import Observer
from rlhab.profile import Profile, check_int, check_seed, load_profile
from rlhab.rewards import reward_function
from rlhab.sim import SimState, Simulator
from rlhab.views import ForecastView
from rlhab.winds import WindPair, load_winds

GROUP = "agents"
N_ACTIONS = 3
MAX_ENVS = 1 << 16
FLOAT_INFOS = ("x_km", "y_km", "lat", "lon", "altitude_km", "distance_km", "time_s")
BOOL_INFOS = ("inside", "outside_data")


def make_env(profile: str | Profile, num_envs: int, seed: int, overrides: dict | None = None, device: str = "cpu",
             layout: str = "flat", *, winds: WindPair | None = None, store=None, reward_scale: float = 1.0,
             seed_offset: int = 0, decision_steps: int = 1, first_round: int = 0) -> "RlhabTorchEnv":  # fmt: skip
    """The native batched env of a profile (bundled name, path or Profile); see the module's table.

    `winds`: a loaded pair to share between envs; `reward_scale` multiplies the reward;
    `seed_offset` is added to `seed` and to every later `set_seed` (training envs draw their
    episodes from seeds apart from the baseline's, whatever seed a framework sets); one step of
    the env holds the actions for `decision_steps` simulator steps and sums their rewards (it
    must divide ``episode.steps``; the infos count simulator steps); `first_round` k0 makes
    sub-env e's first episode episode k0 E + e (a resumed training goes on where it stopped)."""
    return RlhabTorchEnv(profile, num_envs, seed, overrides, device, layout, winds, store, reward_scale, seed_offset, decision_steps,
                         first_round)  # fmt: skip


class RlhabTorchEnv(EnvBase):
    """`num_envs` episodes of the coverage task as one TorchRL env (group "agents" of shape [E, N])."""

    def __init__(self, profile, num_envs: int, seed: int, overrides=None, device="cpu", layout="flat", winds=None, store=None,
                 reward_scale: float = 1.0, seed_offset: int = 0, decision_steps: int = 1, first_round: int = 0):  # fmt: skip
        E = check_int("num_envs", num_envs, 1, MAX_ENVS)
        LAYOUTS.entry(layout)  # an unknown one: one line (a ValueError) naming the allowed ones, before the winds are read
        super().__init__(device=device, batch_size=torch.Size([E]))
        self.profile = load_profile(profile, overrides)
        self.winds = winds if winds is not None else load_winds(self.profile, store)
        self.sim = Simulator(self.profile, self.winds)
        self.view = ForecastView.of(self.sim)
        self.observer = Observer(self.view, self.profile)
        self.relayer = LAYOUTS.builder(layout, "relayer")(self.view, self.profile)
        self.reward = reward_function(self.profile.reward)
        self.reward_scale, self.layout = float(reward_scale), layout
        self.decision_steps = check_int("decision_steps", decision_steps, 1, self.sim.steps)
        if self.sim.steps % self.decision_steps:
            raise RlhabError(f"decision_steps {decision_steps}: must divide episode.steps ({self.sim.steps})", param="decision_steps")
        self.n_envs, self.n_agents = E, self.profile.agents
        self.agent_names = [f"balloon_{i}" for i in range(self.n_agents)]
        self.seed_offset = check_seed(seed_offset, "seed_offset")
        self.episode_seed = check_seed(self.seed_offset + check_seed(seed))
        self.first_round = check_int("first_round", first_round, 0, 1 << 40)
        self.started = np.full(E, self.first_round, dtype=np.int64)  # episodes each sub-env has started
        self.state: SimState | None = None
        self._make_specs()

    # ---- specs ------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        E, N, p = self.n_envs, self.n_agents, self.profile
        obs_hi, state_hi = LAYOUTS.builder(self.layout, "bounds")(p, N)
        dev = self.device
        bound = lambda hi, shape: Bounded(0.0, torch.as_tensor(hi).expand(shape).clone(), shape=shape, dtype=torch.float32, device=dev)  # noqa: E731
        info = {k: Unbounded(shape=(E, N), dtype=torch.float64, device=dev) for k in FLOAT_INFOS}
        info |= {k: Categorical(2, shape=(E, N), dtype=torch.bool, device=dev) for k in BOOL_INFOS}
        info["step"] = Unbounded(shape=(E, N), dtype=torch.int64, device=dev)
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    observation=bound(obs_hi, (E, N, len(obs_hi))), info=Composite(info, shape=(E, N), device=dev), shape=(E, N), device=dev
                ),
                "state": bound(state_hi, (E, len(state_hi))),
            },
            shape=(E,),
            device=dev,
        )
        self.action_spec = Composite(
            {GROUP: Composite(action=Categorical(N_ACTIONS, shape=(E, N), dtype=torch.int64, device=dev), shape=(E, N), device=dev)},
            shape=(E,), device=dev,
        )  # fmt: skip
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded(shape=(E, N, 1), dtype=torch.float32, device=dev), shape=(E, N), device=dev)},
            shape=(E,), device=dev,
        )  # fmt: skip
        flag = lambda: Categorical(2, shape=(E, 1), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=(E,), device=dev)

    # ---- the RL contract --------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """Episode first_round E of seed_offset + `seed` is next for sub-env 0 (+ 1 for sub-env 1, ...), as at construction."""
        self.episode_seed = check_seed(self.seed_offset + check_seed(0 if seed is None else int(seed)))
        self.started[:] = self.first_round

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        E = self.n_envs
        mask = np.ones(E, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(E).cpu().numpy().astype(bool)
        if self.state is None:
            mask[:] = True
        idx = np.flatnonzero(mask)
        fresh = self.sim.reset(self.episode_seed, self.started[idx] * E + idx)
        self.started[idx] += 1
        self.state = fresh if len(idx) == E else _scatter(self.state, fresh, idx)
        observed = self.observer(self.view.at(self.state))
        return self._output(observed, None, np.zeros(E, dtype=bool))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get((GROUP, "action")).reshape(self.n_envs, self.n_agents).cpu().numpy()
        reward = np.zeros(self.n_envs)
        for _ in range(self.decision_steps):  # every sub-env ends its episode on a decision
            self.state = self.sim.step(self.state, actions)
            observed = self.observer(self.view.at(self.state))
            reward += self.reward(observed.team)
        return self._output(observed, reward, self.sim.done(self.state))

    # ---- helpers ----------------------------------------------------------------------------
    def _output(self, observed, reward: np.ndarray | None, truncated: np.ndarray) -> TensorDict:
        E, N, st, dev = self.n_envs, self.n_agents, self.state, self.device
        laid = self.relayer(self.view.at(st), observed)
        lat, lon = self.sim.latlon(st)
        t = np.broadcast_to(st.time_s[:, None], (E, N))
        floats = np.stack([st.x_km, st.y_km, lat, lon, st.alt_km, observed.team.distance_km, t])
        info = {k: v for k, v in zip(FLOAT_INFOS, torch.from_numpy(floats).to(dev).unbind(0))}
        info["inside"] = torch.from_numpy(np.asarray(observed.team.inside, dtype=bool)).to(dev)
        info["outside_data"] = torch.from_numpy(st.outside_data | observed.outside_data).to(dev)
        info["step"] = torch.from_numpy(np.broadcast_to(st.step[:, None], (E, N)).copy()).to(dev)
        group = {"observation": torch.from_numpy(np.ascontiguousarray(laid.obs)).to(dev), "info": TensorDict(info, batch_size=(E, N), device=dev)}
        if reward is not None:
            r = np.broadcast_to((reward * self.reward_scale).astype(np.float32)[:, None, None], (E, N, 1))
            group["reward"] = torch.from_numpy(r.copy()).to(dev)
        flag = torch.from_numpy(np.asarray(truncated, dtype=bool).reshape(E, 1).copy()).to(dev)
        return TensorDict(
            {GROUP: TensorDict(group, batch_size=(E, N), device=dev), "state": torch.from_numpy(np.ascontiguousarray(laid.state)).to(dev),
             "done": flag, "terminated": torch.zeros_like(flag), "truncated": flag.clone()},
            batch_size=(E,), device=dev,
        )  # fmt: skip


def _scatter(old: SimState, fresh: SimState, idx: np.ndarray) -> SimState:
    """The batch `old` with sub-envs `idx` replaced by the episodes of `fresh` (in that order)."""
    full = lambda a, b: _put(a.copy(), b, idx)  # noqa: E731
    return SimState(
        seed=fresh.seed, episode=full(old.episode, fresh.episode), start_time_s=full(old.start_time_s, fresh.start_time_s),
        step=full(old.step, fresh.step), x_km=full(old.x_km, fresh.x_km), y_km=full(old.y_km, fresh.y_km),
        alt_km=full(old.alt_km, fresh.alt_km), noise=full(old.noise, fresh.noise), outside_data=full(old.outside_data, fresh.outside_data),
        dt_s=fresh.dt_s,
    )  # fmt: skip


def _put(a: np.ndarray, b: np.ndarray, idx: np.ndarray) -> np.ndarray:
    a[idx] = b
    return a
