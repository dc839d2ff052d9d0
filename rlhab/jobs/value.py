"""`baseline.lookahead.value`: a training run's learned team value, checked against the baseline's profile.

The planner (`rlhab.controllers.value`) cannot import torch's networks (the controllers sit below
`rlhab.marl`), so the job that flies the baseline calls `load_value_run(profile)` before any
episode is flown and hands its `value` to `LookaheadController(profile, value=...)`. A run whose
network cannot read this profile's observations, or whose value means another task, is refused
with one line naming `baseline.lookahead.value`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rlhab.controllers.value import ValueRun
from rlhab.errors import RlhabError, StoreError, shown
from rlhab.layouts import layout_of
from rlhab.marl.actor import is_actor_file
from rlhab.jobs.evaluate import check_policy_fits
from rlhab.marl.policy import QMIXPolicy, load_checkpoint
from rlhab.marl.qmix import QLearner, QMIXConfig, set_torch_threads
from rlhab.profile.base import flat_settings
from rlhab.runs import existing_checkpoint, load_train_run, read_profile
from rlhab.store import sha256_file

KEY = "baseline.lookahead.value"
# what a value must have been trained on to mean the same task here (the observation: also what its network reads)
SAME_SECTIONS = ("observation", "region", "episode", "dynamics", "reward")


class QMIXTeamValue:
    """Q_tot(s, argmax_a Q_i(o_i, a)) of a QMIX or VDN checkpoint's online networks (a `TeamValue`)."""

    def __init__(self, sd: dict, fingerprint: str):
        spec, config = sd["spec"], sd["config"]
        cfg = QMIXConfig.from_dict({**config, "device": "cpu"})
        learner = QLearner(cfg, *(spec[k] for k in ("n_agents", "obs_size", "state_size", "n_actions")))  # seeded: draws nothing
        learner.load_state_dict(sd["learner"])
        self.agent, self.mixer = learner.agent.eval(), learner.mixer.eval()
        self.layout = layout_of(cfg.agent_net)
        self.n_agents, self.state_size = spec["n_agents"], spec["state_size"]
        self.gamma, self.reward_scale, self.decision_steps = float(cfg.gamma), float(cfg.reward_scale), int(cfg.decision_interval_steps)
        self.fingerprint = fingerprint

    def one_per_team(self) -> bool:
        """Whether the mixer gives one value per team (qmix, vdn), not one per balloon (none)."""
        with torch.no_grad():
            return self.mixer(torch.zeros(1, self.n_agents), torch.zeros(1, self.state_size)).shape[-1] == 1

    def __call__(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        """obs [B, A, D], state [B, S] -> Q_tot [B] (float64)."""
        with torch.no_grad():
            q = self.agent(torch.as_tensor(np.asarray(obs, dtype=np.float32)))  # [B, A, n_actions]
            q_tot = self.mixer(q.max(dim=-1).values, torch.as_tensor(np.asarray(state, dtype=np.float32)))  # [B, 1]
        return q_tot[:, 0].double().numpy()


def _bad(path, why: str) -> RlhabError:
    return RlhabError(f"{KEY} {shown(str(path))}: {why}", param=KEY)


def load_value_run(profile) -> ValueRun:
    """The value `profile`'s ``baseline.lookahead.value`` names, checked: a `rlhab train` run folder
    (its run.json) of rlhab's QMIX or VDN with a best.pt whose network reads this profile's
    observations, trained on the same observation, region, episode, dynamics and reward."""
    given = profile.baseline.lookahead.value
    if not profile.baseline.lookahead.valued():
        return ValueRun()
    path = Path(given).expanduser()
    if not path.is_dir():
        raise _bad(given, "no such folder (allowed: none, or a `rlhab train` run folder)")
    try:
        run = load_train_run(path)
        ck_path = existing_checkpoint(path, "best")
    except StoreError as err:
        raise _bad(given, f"not a training run with a best checkpoint ({err})") from None
    if is_actor_file(ck_path):
        raise _bad(given, f"a {run.controller} run's best.pt is an actor with no team value: use a run of rlhab's QMIX or VDN (qmix.mixer qmix or vdn)")
    try:
        sd = load_checkpoint(ck_path)
    except RlhabError as err:
        raise _bad(given, str(err)) from None
    trained = read_profile(path)
    differ = profile_differences(trained, profile)
    if differ:
        said = ", ".join(f"{k} ({a!r} there, {b!r} here)" for k, a, b in differ[:3]) + (f" and {len(differ) - 3} more" if len(differ) > 3 else "")
        raise _bad(given, f"trained on another task: {said}; its value is that task's return")
    try:  # the team size, and what its network reads (`rlhab evaluate`'s rules)
        check_policy_fits(QMIXPolicy.from_checkpoint(sd), sd, trained, profile, path)
    except RlhabError as err:
        raise _bad(given, str(err).removeprefix(f"train_dir {path}: ")) from None
    set_torch_threads(1)  # small batched forwards: more threads only contend with other processes
    sha = sha256_file(ck_path)
    value = QMIXTeamValue(sd, sha)
    if not value.one_per_team():
        raise _bad(given, f"a qmix.mixer {sd['config'].get('mixer')} run learns one value per balloon, no team value: use a run with qmix.mixer qmix or vdn")
    meta = {"value_run": str(path.resolve()), "value_checkpoint_sha256": sha, "value_weight": profile.baseline.lookahead.value_weight,
            "value_env_steps": int(sd["counters"]["env_steps"])}  # fmt: skip
    return ValueRun(value=value, meta=meta)


def profile_differences(trained, profile) -> list[tuple[str, object, object]]:
    """(key, trained's, profile's) of the SAME_SECTIONS keys that differ, and of the Lloyd
    iterations, which place the waypoint layout's waypoints."""
    keys = [*SAME_SECTIONS, *(["baseline.lloyd_iterations"] if profile.observation.kind == "waypoint" else [])]
    a, b = flat_settings({k: trained.value(k) for k in keys}), flat_settings({k: profile.value(k) for k in keys})
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
