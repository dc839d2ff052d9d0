"""The evaluate job (`rlhab evaluate`): a trained policy flown over the baseline's episodes.

Each balloon acts on its own local observation only (decentralised execution: the agent network
and the balloon's one-hot id, no mixer, no global state). Episodes are flown by `rlhab.rollout`
and scored by `rlhab.metrics`, then written by `rlhab.runs.write_run`, exactly as `rlhab baseline`
does, so episode i of seed S is the same episode in both runs and the files compare row by row.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rlhab.actions import policy_actions
from rlhab.choices import AGENT_NETS
from rlhab.controllers.learned import QMIXController
from rlhab.errors import RlhabError
from rlhab.layouts import rollout_observation
from rlhab.marl.actor import ActorPolicy, is_actor_file, load_actor
from rlhab.marl.policy import QMIXPolicy, load_checkpoint
from rlhab.marl.qmix import check_device, set_torch_threads
from rlhab.marl.set_networks import set_own_size
from rlhab.metrics import DEFAULT_GRID_KM, check_grid_km, episode_metrics, summarize_rows
from rlhab.observe_set import own_size
from rlhab.profile import DEFAULT_BATCH, DEFAULT_EPISODES, MAX_BATCH, MAX_EPISODES, check_int, check_seed, load_profile
from rlhab.rollout import rollout
from rlhab.runs import CHECKPOINTS, check_out_dir, existing_checkpoint, check_claim, owned_folder, partial_dir, profile_digest, read_profile, write_run
from rlhab.store import Store, sha256_file
from rlhab.winds import load_winds


@dataclass(frozen=True)
class EvaluateResult:
    """A finished evaluation run: its folder, per-episode metric rows and their summary."""

    run_dir: Path
    rows: list[dict]
    summary: dict[str, dict[str, float]]
    wall_s: float


def run_evaluate(
    *,
    train_dir: Path,
    checkpoint: str = "best",
    episodes: int = DEFAULT_EPISODES,
    seed: int | None = None,
    out_dir: Path | None = None,
    batch_size: int = DEFAULT_BATCH,
    grid_km: float = DEFAULT_GRID_KM,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    store: Store | None = None,
    overrides: dict | None = None,
    winds=None,
) -> EvaluateResult:
    """Episodes 0..episodes-1 of `seed` (default: the profile's) flown by a trained policy.

    `overrides` change the run's profile for this evaluation (dotted keys, e.g. {"agents": 11}):
    a set policy flies any team size; an mlp policy only the one it was trained with. `winds` (a
    loaded `WindPair` for the evaluated profile) saves loading them again."""
    train_dir = Path(train_dir).expanduser()
    if checkpoint not in CHECKPOINTS:
        raise RlhabError(f"checkpoint {checkpoint}: not allowed (allowed: {', '.join(CHECKPOINTS)})", param="checkpoint")
    check_int("episodes", episodes, 1, MAX_EPISODES)
    check_int("batch_size", batch_size, 1, MAX_BATCH)
    check_device(device)
    if seed is not None:
        check_seed(seed)
    out_dir = check_out_dir(out_dir)
    if not train_dir.is_dir():
        raise RlhabError(f"train_dir {train_dir}: no such folder", param="train_dir")
    ck_path = existing_checkpoint(train_dir, checkpoint)
    trained = read_profile(train_dir)
    profile = load_profile(trained, overrides) if overrides else trained
    check_grid_km(grid_km, profile.region.coverage_radius_km)
    set_torch_threads(1)  # small batched forwards: more threads only contend with other processes
    actor = is_actor_file(ck_path)  # an exported actor of another algorithm (`rlhab.marl.actor`), else QMIX's
    sd = load_actor(ck_path) if actor else load_checkpoint(ck_path)
    policy = ActorPolicy(sd) if actor else QMIXPolicy.from_checkpoint(sd, device)
    check_policy_fits(policy, sd, trained, profile, train_dir)
    actions = policy_actions(profile, sd["config"].get("action", "move"), sd["config"].get("action_levels"))
    if actions.n != policy.spec["n_actions"]:  # a config edited apart from its network
        raise RlhabError(f"train_dir {train_dir}: the checkpoint's qmix.action {actions.kind} gives {actions.n} actions but its network "
                         f"has {policy.spec['n_actions']} outputs", param="train_dir")  # fmt: skip
    seed = check_seed(profile.seed if seed is None else seed)
    ck_sha256 = sha256_file(ck_path)
    command = {"profile_sha256": profile_digest(profile), "checkpoint_sha256": ck_sha256, "seed": seed, "episodes": episodes,
               "grid_km": float(grid_km), "device": device}  # fmt: skip
    check_claim(out_dir, "evaluate", command, "out_dir")  # refused before the winds are read
    store = store or Store.default()
    if winds is None:
        winds = load_winds(profile, store)
    run_dir = out_dir if out_dir is not None else store.new_run_dir("evaluate", Path(profile.name).stem)
    with owned_folder(run_dir, "evaluate", command, "out_dir"):
        t0 = time.perf_counter()
        observe = rollout_observation(sd["config"].get("agent_net", "mlp"), profile)
        controller = QMIXController(policy, ck_sha256, int(sd["config"].get("decision_interval_steps", 1)), observe, actions)
        if actor:
            controller.name = sd["algorithm"]  # the report's name of the team's controller
        traj = rollout(profile, winds, controller, seed, range(episodes), batch_size, progress, checkpoint_dir=partial_dir(run_dir))
        rows = episode_metrics(traj, profile, grid_km)
        wall_s = time.perf_counter() - t0
        meta = {
            "train_run": str(train_dir),
            "checkpoint": checkpoint,
            "checkpoint_sha256": controller.fingerprint,
            "checkpoint_env_steps": int(sd["counters"]["env_steps"]),
            "mixer": sd["config"].get("mixer"),
            "agent_net": sd["config"].get("agent_net", "mlp"),
            "grid_km": float(grid_km),
            "wall_s": round(wall_s, 3),
        }
        write_run(run_dir, "evaluate", controller.name, profile, traj, rows, meta)
    return EvaluateResult(run_dir=run_dir, rows=rows, summary=summarize_rows(rows), wall_s=wall_s)


def check_policy_fits(policy: QMIXPolicy | ActorPolicy, sd: dict, trained, profile, train_dir: Path) -> None:
    """The checkpoint's network reads this profile's observations: a set policy any team size with
    the trained wind levels, an mlp policy only its own team size and observation."""
    if AGENT_NETS.entry(sd["config"].get("agent_net", "mlp")).any_team_size:
        if set_own_size(policy.spec["obs_size"], policy.spec["n_agents"]) != own_size(profile.observation.levels, profile.observation.kind):
            raise RlhabError(f"train_dir {train_dir}: the checkpoint's network does not fit the profile's observation.levels and kind",
                             param="train_dir")  # fmt: skip
        return
    if profile.agents != trained.agents:
        raise RlhabError(f"agents {profile.agents}: this mlp policy flies only the {trained.agents} balloons it was trained with "
                         "(train with qmix.agent_net=set for any team size)", param="override")  # fmt: skip
    if policy.spec["n_agents"] != profile.agents or policy.spec["obs_size"] != profile.obs_size():
        raise RlhabError(f"train_dir {train_dir}: the checkpoint's network does not fit the run's profile.yaml", param="train_dir")
