"""Learning from a controller (`qmix.demonstrations`; docs/demonstrations.md).

Before a run's first environment step, the controller `qmix.demonstrations` names (greedy or
lookahead, with the profile's `baseline:` settings) flies `demonstration_episodes` episodes, all
at once, of the run's demonstration seed DEMO_SEED_OFFSET + seed: episodes of the training
distribution (the same winds, start sampler and noise) apart from the trainer's own episodes
(TRAIN_SEED_OFFSET + seed), its evaluation episodes (EVAL_SEED_OFFSET + seed) and the episodes
`rlhab baseline/evaluate --seed S` fly. They are flown in the trainer's own environment adaptor,
so their replay rows are the trainer's: one row per decision, the controller's action at the
decision's first step held for `decision_interval_steps` steps, as a policy's is (the controller
is asked once a decision; the profile refuses controller intervals that are not a multiple of
it). The rows are marked in the replay's `demo` column and kept for the whole run: the ring
wraps over the rest of the buffer.

With `demo_loss: margin` each update adds DQfD's large-margin loss (Hester et al., 2018)

    J_E = max_a [Q_i(o_i, a) + l(a_E, a)] - Q_i(o_i, a_E),   l = demo_margin where a != a_E, else 0,

per agent on its utility before mixing, averaged over the batch's agents (rows that are not
demonstrations count 0, so its pull fades as the trainer's own rows fill the buffer), times
`demo_loss_weight`. `bc_pretrain_updates` behaviour-cloning updates come before the first
environment step: the margin loss alone on batches of demonstration rows (DQfD pre-trains with
its TD loss too; on these rewards that TD loss diverged in pre-training and drowned the margin,
docs/demonstrations.md).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from rlhab.choices import DEMO_LOSSES
from rlhab.controllers import make_controller
from rlhab.errors import RlhabError
from rlhab.marl.numerics import flush_denormals
from rlhab.marl.replay import DEMO
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import DEMO_SEED_OFFSET

MARGIN_COLUMN = "losses/demo_margin"


def large_margin_loss(q_all: torch.Tensor, action: torch.Tensor, weight: torch.Tensor, margin: float) -> torch.Tensor:
    """sum over rows and agents of weight * J_E: q_all [B, N, A] utilities, action [B, N, 1] the
    demonstrated actions, weight [B, N] (`margin_weights`)."""
    q_demo = q_all.gather(-1, action).squeeze(-1)
    lifted = torch.full_like(q_all, margin).scatter(-1, action, 0.0)  # l(a_E, a): 0 on the demonstrated action
    return (((q_all + lifted).amax(dim=-1) - q_demo) * weight).sum()


def margin_weights(rows: dict[str, np.ndarray], n_agents: int) -> np.ndarray:
    """[B, N] float32: 1 / (agents present in the batch) for each present agent of a demonstration
    row, 0 elsewhere (a set layout's absent balloons are no agents)."""
    B = len(rows["reward"])
    present = np.ones((B, n_agents), dtype=bool) if "team_size" not in rows else np.arange(n_agents) < rows["team_size"][:, None]
    return (rows[DEMO][:, None] & present).astype(np.float32) / np.float32(max(int(present.sum()), 1))


def demo_diagnostics(trainer) -> dict:
    """A metrics row's mean margin loss since the last row (with `demo_loss: margin` only)."""
    if not DEMO_LOSSES.entry(trainer.cfg.demo_loss).on:
        return {}
    margins, trainer.learner.demo_margins = trainer.learner.demo_margins, []
    return {MARGIN_COLUMN: float(np.mean(margins)) if margins else None}


def _teams(env):
    """(team size, episodes, forecast view, profile) of each team of a coverage env (the set
    layout's sizes each have theirs)."""
    if hasattr(env, "groups"):
        for n, (idx, state) in env.groups.items():
            team = env.teams[n]
            yield n, idx, team.view.at(state), team.sim.profile
    else:
        yield env.n_agents, slice(None), env.view.at(env.state), env.sim.profile


def fly_demonstrations(trainer) -> dict:
    """The controller's episodes into the trainer's replay, kept; returns what was flown."""
    cfg, venv = trainer.cfg, trainer.venv
    sim = getattr(venv, "base", None) or getattr(venv, "sim", None)
    if sim is None or not hasattr(venv, "stats"):
        raise RlhabError("qmix.demonstrations: a controller flies rlhab's own coverage task only, not this environment",
                         param="demonstrations")  # fmt: skip
    rows = cfg.demonstration_rows(sim.steps)
    if rows >= trainer.replay.capacity - trainer.replay.size:
        raise RlhabError(f"qmix.demonstration_episodes {cfg.demonstration_episodes}: its {rows:,} transitions must leave room in "
                         f"qmix.buffer_size ({trainer.replay.capacity:,})", param="demonstration_episodes")  # fmt: skip
    t0 = time.perf_counter()
    seed = DEMO_SEED_OFFSET + cfg.seed
    env = coverage_vec_env(sim, cfg.demonstration_episodes, seed, cfg.decision_interval_steps, cfg.agent_net, cfg.train_agents)
    controllers: dict = {}
    finished: list[dict] = []
    for _ in range(sim.steps // cfg.decision_interval_steps):
        actions = np.zeros((env.n_envs, env.n_agents), dtype=np.int64)  # a set layout's absent balloons: 0, never learned from
        for n, idx, view, profile in _teams(env):
            if n not in controllers:
                controllers[n] = make_controller(cfg.demonstrations, profile)
                controllers[n].reset(view, None)  # greedy and lookahead read the forecast-only view alone
            actions[idx, :n] = controllers[n].act(view, None)  # the decision's first step; held for the decision
        out = env.step(actions)
        trainer.replay.add({**out.rows, DEMO: np.ones(env.n_envs, dtype=bool)})
        finished += out.finished
    kept = trainer.replay.keep()
    return {"controller": cfg.demonstrations, "episodes": cfg.demonstration_episodes, "seed": seed, "transitions": kept,
            "group_twr": float(np.mean([f["group_twr"] for f in finished])), "fly_wall_s": round(time.perf_counter() - t0, 2)}  # fmt: skip


def pretrain(trainer, updates: int) -> dict:
    """`updates` behaviour-cloning updates: the margin loss alone (no TD target, no mixer) on batches
    of the kept demonstration rows, with the learner's optimiser; the target networks then copy
    the agent network. Returns the mean margin loss of the last 100 updates."""
    learner, cfg = trainer.learner, trainer.cfg
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), device=learner.device)  # noqa: E731
    t0, margins = time.perf_counter(), []
    for _ in range(int(updates)):
        rows = trainer.replay.sample(cfg.batch_size, trainer.sample_rng, kept_only=True)
        q_all = learner.agent.net(learner.agent.inputs(t(trainer.venv.decode(rows)[0])))
        loss = large_margin_loss(q_all, t(rows["action"]).long().unsqueeze(-1), t(margin_weights(rows, trainer.venv.n_agents)), cfg.demo_margin)
        learner.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(learner.params, cfg.grad_clip)
        with flush_denormals(learner.device):
            learner.optimizer.step()
        margins = (margins + [float(loss.detach())])[-100:]
    learner.sync_target()
    return {"pretrain_updates": int(updates), "pretrain_wall_s": round(time.perf_counter() - t0, 2),
            "pretrain_demo_margin": float(np.mean(margins)) if margins else None}  # fmt: skip


def demonstrate(trainer) -> dict:
    """Fly the demonstrations and pre-train on them, once a run (recorded in `trainer.demonstrated`,
    which checkpoints carry); the time counts in the run's wall_s."""
    t0 = time.perf_counter()
    done = fly_demonstrations(trainer)
    if trainer.cfg.bc_pretrain_updates:
        done.update(pretrain(trainer, trainer.cfg.bc_pretrain_updates))
    trainer.demonstrated = done
    trainer.wall_s += time.perf_counter() - t0
    return done
