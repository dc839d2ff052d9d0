"""The bounds and defaults every profile key, CLI number and library argument share: one seed range,
step counts, sizes, and the defaults of the commands' episodes, batch and coverage grid."""

from __future__ import annotations

import numbers
from typing import Annotated, Any

from pydantic import Field

from rlhab.errors import RlhabError, shown

DEFAULT_PROFILE = "six_agents.yaml"
DEFAULT_EPISODES = 100  # episodes 0..n-1 of a seed that a baseline, evaluate or sweep run flies
DEFAULT_BATCH = 128  # episodes simulated at once (results do not depend on it)
DEFAULT_GRID_KM = 5.0  # cell size of the coverage metrics' and heatmaps' grid
MAX_AGENTS = 64  # balloons in a team (a profile's agents, a set policy's team sizes)
MAX_REGION_KM = 2000.0  # a circle's radius, a sensor radius, a polygon's reach from the centre
MAX_ALTITUDE_KM = 60.0  # the top of any flight band, and the widest altitude tolerance
SEED_MAX = 2**63 - 1  # one seed range for profiles, the CLI and the library
Seed = Annotated[int, Field(ge=0, le=SEED_MAX, description="seeds episodes (and a run's networks and draws)")]
STEPS_MAX = 10**12  # any count of steps or updates: far past any run, small enough for int64
MAX_PROFILE_BYTES = 1_000_000
MAX_YAML_NODES = 100_000  # values in a YAML document, each alias counted as what it stands for
MAX_YAML_DEPTH = 64
MAX_LAYER_WIDTH = 8192
MAX_EPISODES = 1_000_000  # episodes of one baseline or evaluate run (0..n-1 of a seed)
MAX_BATCH = 4096  # episodes simulated at once
MAX_PLAN_STEPS = 2880  # planning steps of one lookahead plan (horizon_h / plan_step_s): 48 h at 60 s
PLAN_MEMORY_BYTES = 512 * 2**20  # the lookahead planner's arrays at once: episodes and plans are planned in chunks that fit


def plan_bytes(agents: int, steps: int, team: bool) -> int:
    """Bytes of the planner's arrays per episode and candidate plan, all its balloons: the plan
    (8 per step), the positions, winds and scores of a step (measured: ~700 per balloon) and, for
    the team objective, the distances to every teammate (24 per teammate)."""
    return agents * (8 * steps + 768 + (24 * agents if team else 0))


def plan_chunks(episodes: int, agents: int, plans: int, steps: int, team: bool) -> tuple[int, int]:
    """(episodes, plans) the planner takes at once so that its arrays stay within PLAN_MEMORY_BYTES:
    every plan of as many episodes as fit, else one episode's plans in slices (each with plan 0,
    the plan flown, which the team objective scores against). Results do not depend on it."""
    per = plan_bytes(agents, steps, team)
    cols = max(2, PLAN_MEMORY_BYTES // per)
    if cols >= plans:
        return max(1, min(episodes, PLAN_MEMORY_BYTES // (per * plans))), plans
    return 1, cols


def check_int(param: str, value: Any, lo: int, hi: int) -> int:
    """An integer argument in [lo, hi], or RlhabError naming the parameter (as the CLI's flag)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise RlhabError(f"{param} {shown(value)}: must be at least {lo:,} and at most {hi:,} (an integer)", param=param)
    return int(value)


def check_seed(seed: Any, param: str = "seed") -> int:
    """A seed in the one range every seed has (0 to 2**63 - 1, what numpy's generators take)."""
    return check_int(param, seed, 0, SEED_MAX)
