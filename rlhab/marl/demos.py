"""Learning from a controller (`qmix.demonstrations`; docs/demonstrations.md).

Before a run's first environment step, the controller `qmix.demonstrations` names (greedy or
lookahead, with the profile's `baseline:` settings) flies `demonstration_episodes` episodes, all
at once, of the run's demonstration seed DEMO_SEED_OFFSET + seed: episodes of the training
distribution (the same winds, start sampler and noise) apart from the trainer's own episodes
(TRAIN_SEED_OFFSET + seed), its evaluation episodes (EVAL_SEED_OFFSET + seed) and the episodes
`rlhab baseline/evaluate --seed S` fly. With `demonstration_winds: truth` the controller plans on
the truth winds (a privileged expert; the rows' observations are the forecast's as always). They
are flown in the trainer's own environment adaptor, so their replay rows are the trainer's: one
row per decision, the controller's action at the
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

`dagger_rounds` rounds of DAgger (Ross, Gordon and Bagnell, 2011) follow the pre-training. In each,
the policy flies the next `demonstration_episodes` episodes of the demonstration seed on its own
(greedy, decentralised), the controller says at every decision what it would do from the state
the policy reached, and `bc_pretrain_updates` more cloning updates run on everything labelled so
far. The labelled rows of those rounds live in the cloning set (`CloneSet`), not in the replay:
their actions are the controller's, not the ones flown, so a TD target on them would be wrong.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from rlhab.choices import DEMO_LOSSES, DEMO_WINDS
from rlhab.controllers import make_controller
from rlhab.errors import RlhabError
from rlhab.marl.numerics import flush_denormals
from rlhab.marl.replay import DEMO
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import DEMO_SEED_OFFSET

MARGIN_COLUMN = "losses/demo_margin"
CLONE_CACHE_BYTES = 2 << 30  # decoded observations the cloning set holds at most; past it each batch is decoded on its own (same numbers)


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


def _teams(env, truth: bool = False):
    """(team size, episodes, view, profile) of each team of a coverage env (the set layout's sizes
    each have theirs). The view is the forecast-only one, or where `truth` (`qmix.demonstration_winds:
    truth`) the same view with the truth winds in the forecast's place: a privileged expert's, for
    labels only; the policy's observation is built from the forecast as always."""
    if hasattr(env, "groups"):
        for n, (idx, state) in env.groups.items():
            team = env.teams[n]
            yield n, idx, _seen(team.view, team.sim, truth).at(state), team.sim.profile
    else:
        yield env.n_agents, slice(None), _seen(env.view, env.sim, truth).at(env.state), env.sim.profile


def _seen(view, sim, truth: bool):
    return replace(view, forecast=sim.winds.truth) if truth else view


def _labelled_flight(trainer, env, controller: str, policy_flies: bool):
    """One batch of episodes of `env` to their end, the controller asked at every decision; the
    controller's actions are flown, or the policy's greedy ones where `policy_flies` (DAgger).
    Returns the replay rows, each with the controller's action as `action`, the finished
    episodes' stats and the share of present balloons' decisions where the two agreed."""
    cfg, controllers = trainer.cfg, {}
    truth = DEMO_WINDS.entry(cfg.demonstration_winds).on
    rows, finished, agree, asked = [], [], 0, 0
    for _ in range(_sim(trainer).steps // cfg.decision_interval_steps):
        labels = np.zeros((env.n_envs, env.n_agents), dtype=np.int64)  # a set layout's absent balloons: 0, never learned from
        policy = trainer.learner.greedy(env.obs) if policy_flies else None
        for n, idx, view, profile in _teams(env, truth):
            if n not in controllers:
                controllers[n] = make_controller(controller, profile)
                controllers[n].reset(view, None)  # greedy and lookahead read the view alone (forecast-only unless `truth`)
            move = controllers[n].act(view, None)  # the decision's first step; held for the decision
            # qmix.action level: the action nearest the controller's target altitude (a move: the move)
            labels[idx, :n] = env.actions.label(controllers[n].extras().get("target_altitude_km"), view.alt_km, move)
            if policy_flies:
                agree += int((policy[idx, :n] == labels[idx, :n]).sum())
                asked += labels[idx, :n].size
        out = env.step(policy if policy_flies else labels)
        rows.append({**out.rows, "action": labels.astype(out.rows["action"].dtype), DEMO: np.ones(env.n_envs, dtype=bool)})
        finished += out.finished
    return rows, finished, (agree / asked if asked else None)


def _demo_env(trainer, sim):
    cfg = trainer.cfg
    return coverage_vec_env(sim, cfg.demonstration_episodes, DEMO_SEED_OFFSET + cfg.seed, cfg.decision_interval_steps,
                            cfg.agent_net, cfg.train_agents)  # fmt: skip


def _sim(trainer):
    venv = trainer.venv
    sim = getattr(venv, "base", None) or getattr(venv, "sim", None)
    if sim is None or not hasattr(venv, "stats"):
        raise RlhabError("qmix.demonstrations: a controller flies rlhab's own coverage task only, not this environment",
                         param="demonstrations")  # fmt: skip
    return sim


def fly_demonstrations(trainer, env=None) -> dict:
    """The controller's episodes into the trainer's replay, kept; returns what was flown. `env`:
    the demonstration seed's environment (`_demo_env`; a new one where None)."""
    cfg = trainer.cfg
    sim = _sim(trainer)
    rows = cfg.demonstration_rows(sim.steps)
    if rows >= trainer.replay.capacity - trainer.replay.size:
        raise RlhabError(f"qmix.demonstration_episodes {cfg.demonstration_episodes}: its {rows:,} transitions must leave room in "
                         f"qmix.buffer_size ({trainer.replay.capacity:,})", param="demonstration_episodes")  # fmt: skip
    t0 = time.perf_counter()
    env = env or _demo_env(trainer, sim)
    flown, finished, _ = _labelled_flight(trainer, env, cfg.demonstrations, policy_flies=False)
    for r in flown:
        trainer.replay.add(r)
    kept = trainer.replay.keep()
    winds = {"winds": cfg.demonstration_winds} if DEMO_WINDS.entry(cfg.demonstration_winds).on else {}  # the default is not written
    return {"controller": cfg.demonstrations, **winds, "episodes": cfg.demonstration_episodes, "seed": DEMO_SEED_OFFSET + cfg.seed,
            "transitions": kept, "group_twr": float(np.mean([f["group_twr"] for f in finished])),
            "fly_wall_s": round(time.perf_counter() - t0, 2)}  # fmt: skip


class CloneSet:
    """What behaviour cloning learns from: replay-format rows whose `action` is the controller's
    (the kept demonstrations, then DAgger's rows), and their observations decoded once, where they
    fit CLONE_CACHE_BYTES (a batch is otherwise decoded when drawn: the same numbers, slower)."""

    def __init__(self, trainer, cache_bytes: int = CLONE_CACHE_BYTES):
        self.decode, self.n_agents, self.cache_bytes = trainer.venv.decode, trainer.venv.n_agents, int(cache_bytes)
        self.row_obs_bytes = trainer.venv.n_agents * trainer.venv.obs_size * 4
        self.parts: list[dict] = [{k: a[: trainer.replay.kept] for k, a in trainer.replay.data.items()}]
        self.obs: list[np.ndarray] | None = []
        self._joined: tuple | None = None
        self._decode_part(self.parts[0])

    def __len__(self) -> int:
        return sum(len(p["reward"]) for p in self.parts)

    def _decode_part(self, part: dict, chunk: int = 2048) -> None:
        if self.obs is None or (len(self) * self.row_obs_bytes) > self.cache_bytes:
            self.obs = None  # past the cache: every batch decodes its rows
            return
        n = len(part["reward"])
        self.obs.append(np.concatenate([self.decode({k: a[i : i + chunk] for k, a in part.items()})[0] for i in range(0, n, chunk)]))

    def add(self, rows: list[dict]) -> None:
        part = {k: np.concatenate([r[k] for r in rows]).astype(a.dtype, copy=False) for k, a in self.parts[0].items()}  # the replay's dtypes
        self.parts.append(part)
        self._joined = None
        self._decode_part(part)

    def batch(self, idx: np.ndarray) -> tuple[np.ndarray, dict]:
        """Rows `idx` of the whole set: their observations [B, N, D] and their replay columns."""
        if self._joined is None:
            self._joined = ({k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]},
                            None if self.obs is None else np.concatenate(self.obs))  # fmt: skip
        rows, obs = self._joined
        rows = {k: a[idx] for k, a in rows.items()}
        return (obs[idx] if obs is not None else self.decode(rows)[0]), rows


def pretrain(trainer, updates: int, clones: CloneSet | None = None) -> dict:
    """`updates` behaviour-cloning updates: the margin loss alone (no TD target, no mixer) on batches
    of the cloning set (the kept demonstration rows where None), with the learner's optimiser; the
    target networks then copy the agent network. Returns the mean margin loss of the last 100 updates."""
    learner, cfg = trainer.learner, trainer.cfg
    clones = clones or CloneSet(trainer)
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), device=learner.device)  # noqa: E731
    t0, margins = time.perf_counter(), []
    for _ in range(int(updates)):
        obs, rows = clones.batch(trainer.sample_rng.integers(0, len(clones), cfg.batch_size))
        q_all = learner.agent.net(learner.agent.inputs(t(obs)))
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


def dagger(trainer, env, clones: CloneSet) -> list[dict]:
    """`qmix.dagger_rounds` rounds: the policy flies the demonstration seed's next episodes, the
    controller labels each decision, and cloning resumes on the grown set. Returns each round's
    record: the policy's group TWR on the episodes it flew (training episodes, not evaluation
    ones), how often it agreed with the controller, and the cloning's loss."""
    cfg, out = trainer.cfg, []
    for r in range(cfg.dagger_rounds):
        t0 = time.perf_counter()
        rows, finished, agreement = _labelled_flight(trainer, env, cfg.demonstrations, policy_flies=True)
        clones.add(rows)
        fly_s = time.perf_counter() - t0
        done = pretrain(trainer, cfg.bc_pretrain_updates, clones)
        out.append({"round": r + 1, "policy_group_twr": float(np.mean([f["group_twr"] for f in finished])), "agreement": agreement,
                    "rows": len(clones), "fly_wall_s": round(fly_s, 2), **done})  # fmt: skip
    return out


def demonstrate(trainer) -> dict:
    """Fly the demonstrations, pre-train on them and run the DAgger rounds, once a run (recorded in
    `trainer.demonstrated`, which checkpoints carry); the time counts in the run's wall_s."""
    t0, cfg = time.perf_counter(), trainer.cfg
    env = _demo_env(trainer, _sim(trainer))
    done = fly_demonstrations(trainer, env)
    if cfg.bc_pretrain_updates:
        clones = CloneSet(trainer)
        done.update(pretrain(trainer, cfg.bc_pretrain_updates, clones))
        if cfg.dagger_rounds:
            done["dagger"] = dagger(trainer, env, clones)
    trainer.demonstrated = done
    trainer.wall_s += time.perf_counter() - t0
    return done
