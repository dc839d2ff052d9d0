"""Benchmarks behind `rlhab bench` (never timed tests): throughput of the hot paths.

Each benchmark returns a flat dict of figures; `run_benchmarks` merges them into one JSON-able
object. Timings are wall-clock medians over repeats, on whatever machine runs them.
"""

from __future__ import annotations

import platform
import time
from typing import Callable

import numpy as np

from rlhab import __version__


def _setup(profile_name: str = "six_agents.yaml", overrides: dict | None = None):
    from rlhab.observe import Observer
    from rlhab.profile import load_profile
    from rlhab.sim import Simulator
    from rlhab.winds import load_winds

    profile = load_profile(profile_name, overrides)
    winds = load_winds(profile)
    sim = Simulator(profile, winds)
    return profile, winds, sim, Observer(sim)


def bench_sim(batch_sizes=(16, 64, 256, 1024), min_seconds: float = 1.0, repeats: int = 3) -> dict:
    """Simulator agent-steps/s with full observations (step + observe + reward), 6 agents."""
    profile, winds, sim, observer = _setup()
    out: dict = {"sim_agents": profile.agents, "sim_batches": {}}
    for E in batch_sizes:
        rng = np.random.default_rng(0)
        rates = []
        for _ in range(repeats):
            state = sim.reset(0, range(E))
            n, t0 = 0, time.perf_counter()
            while True:
                actions = rng.integers(0, 3, (E, profile.agents))
                state = sim.step(state, actions)
                observer(state)
                n += 1
                el = time.perf_counter() - t0
                if el >= min_seconds and n >= 5:
                    break
            rates.append(n * E * profile.agents / el)
        out["sim_batches"][str(E)] = float(np.median(rates))
    best = max(out["sim_batches"], key=lambda k: out["sim_batches"][k])
    out["sim_agent_steps_per_s"] = out["sim_batches"][best]
    out["sim_best_batch"] = int(best)
    return out


# name -> benchmark; other subsystems add theirs here (baseline, train)
BENCHMARKS: dict[str, Callable[..., dict]] = {"sim": bench_sim}


def run_benchmarks(names: list[str] | None = None, quick: bool = False) -> dict:
    import os

    result = {
        "rlhab_version": __version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    for name in names or list(BENCHMARKS):
        if name not in BENCHMARKS:
            from rlhab.errors import RlhabError

            raise RlhabError(f"--only {name}: unknown benchmark (allowed: {', '.join(BENCHMARKS)})")
        kwargs = {"min_seconds": 0.2, "repeats": 1} if quick else {}
        result.update(BENCHMARKS[name](**kwargs))
    return result
