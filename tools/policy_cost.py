"""What a trained policy costs to fly against the planner, in episodes per CPU-minute (docs/results.md, "Not reached, and why").

Flies the same episodes of one seed, in one batch, with four controllers on the run's profile:
the run's best.pt as `rlhab evaluate` flies it (decentralised, its own observation and action
space), the lookahead planner and greedy with the profile's `baseline:` settings, and `hold`,
which maintains every balloon and decides nothing: the simulator, the per-step team observation
and the record alone, the bound on what any controller can cost. CPU seconds of this process
(time.process_time), so another process on the machine changes the figures little; one torch
thread. The episodes are shortened to `--steps` (the cost per step is flat over an episode) and
scaled to full episodes.

    RLHAB_HOME=... python tools/policy_cost.py RUN_DIR [--episodes 64] [--steps 576] [--seed 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rlhab.actions import policy_actions
from rlhab.controllers import QMIXController, make_controller
from rlhab.layouts import rollout_observation
from rlhab.marl.policy import QMIXPolicy, load_checkpoint
from rlhab.marl.qmix import set_torch_threads
from rlhab.profile import load_profile
from rlhab.rollout import rollout
from rlhab.runs import read_profile
from rlhab.store import Store
from rlhab.winds import load_winds


class Hold:
    """Maintain every balloon, decide nothing: what the flight costs without a controller."""

    name = "hold"

    def reset(self, view, observed) -> None:
        pass

    def act(self, view, observed) -> np.ndarray:
        return np.ones(view.x_km.shape, dtype=np.int64)

    def extras(self) -> dict:
        return {}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--steps", type=int, default=576)
    ap.add_argument("--seed", type=int, default=20)
    args = ap.parse_args()
    set_torch_threads(1)
    trained = read_profile(args.run_dir)
    full_steps = trained.episode.steps
    profile = load_profile(trained, {"episode.steps": args.steps})
    winds = load_winds(profile, Store.default())
    sd = load_checkpoint(f"{args.run_dir}/checkpoints/best.pt")
    config = sd["config"]
    controllers = {
        "policy": lambda: QMIXController(QMIXPolicy.from_checkpoint(sd, "cpu"), "policy_cost", int(config.get("decision_interval_steps", 1)),
                                         rollout_observation(config.get("agent_net", "mlp"), profile),
                                         policy_actions(profile, config.get("action", "move"), config.get("action_levels"))),  # fmt: skip
        "lookahead": lambda: make_controller("lookahead", load_profile(profile, {"baseline.controller": "lookahead"})),
        "greedy": lambda: make_controller("greedy", profile),
        "hold": Hold,
    }
    rates = {}
    for name, build in controllers.items():
        controller = build()
        t0 = time.process_time()
        rollout(profile, winds, controller, args.seed, range(args.episodes), batch_size=args.episodes)
        rates[name] = 60.0 * args.episodes * args.steps / full_steps / (time.process_time() - t0)
    for name, rate in rates.items():
        print(f"{name:<10} {rate:8.1f} episodes per CPU-minute  {rate / rates['lookahead']:5.2f} x the planner")


if __name__ == "__main__":
    main()
