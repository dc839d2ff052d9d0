"""`rlhab bench --only torchrl`: env-steps/s of the native batched TorchRL env against TorchRL's
`PettingZooWrapper` over `rlhab.parallel_env`, timed in the same run (needs the benchmarl extra).

Both are stepped by `EnvBase.rollout` with random actions from the action spec and resets on the
time limit, so the figures compare what a TorchRL collector pays per environment step of one
episode: the native env 64 episodes at once, the wrapper its one.
"""

from __future__ import annotations

import time

import numpy as np
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from rlhab.env import CoverageEnv
from rlhab.integrations.torchrl import make_env
from rlhab.profile import DEFAULT_PROFILE, load_profile
from rlhab.winds import load_winds

NATIVE_ENVS = 64


def bench_torchrl(min_seconds: float = 2.0, repeats: int = 3) -> dict:
    """env-steps/s (one step of one episode each) of both envs on the default profile."""
    profile = load_profile(DEFAULT_PROFILE)
    winds = load_winds(profile)
    native = make_env(profile, NATIVE_ENVS, seed=0, winds=winds)
    pz = CoverageEnv(profile, winds=winds)  # what rlhab.parallel_env returns
    wrapper = PettingZooWrapper(pz, group_map={"agents": list(pz.possible_agents)}, return_state=True, seed=0)
    out = {"torchrl_num_envs": NATIVE_ENVS, "torchrl_wrapper_num_envs": 1}
    out["torchrl_env_steps_per_s"] = _rate(native, NATIVE_ENVS, min_seconds, repeats)
    out["torchrl_wrapper_env_steps_per_s"] = _rate(wrapper, 1, min_seconds, repeats)
    out["torchrl_native_over_wrapper"] = out["torchrl_env_steps_per_s"] / out["torchrl_wrapper_env_steps_per_s"]
    return out


def _rate(env, n_envs: int, min_seconds: float, repeats: int) -> float:
    """Median env-steps/s of rollouts of growing length until one lasts min_seconds."""
    env.set_seed(0)
    env.rollout(2, break_when_any_done=False)  # first-call costs (spec checks, caches) out of the timing
    rates = []
    for _ in range(repeats):
        steps = 8
        while True:
            t0 = time.perf_counter()
            env.rollout(steps, break_when_any_done=False)
            el = time.perf_counter() - t0
            if el >= min_seconds:
                break
            steps = int(steps * max(2.0, 1.2 * min_seconds / max(el, 1e-6)))
        rates.append(steps * n_envs / el)
    return float(np.median(rates))
