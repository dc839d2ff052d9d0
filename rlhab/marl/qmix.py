"""QMIX (and VDN, independent Q-learning) with centralised training, decentralised execution.

Read top to bottom: the config, the schedule, the learner (networks, double-Q targets, TD
update), the `Trainer` that owns every piece of a run's state, and the loop `train(cfg, ...)`.

One iteration of the loop:
  1. every agent of every parallel episode picks an action, epsilon-greedy on its own Q_i;
  2. the batched environment carries the decision out in all E episodes (E * k environment
     steps, with k = `decision_interval_steps` on rlhab's env, 1 elsewhere) and the transitions
     go into replay; episodes that hit the time limit restart (truncation, not termination);
  3. `updates_per_env_step` gradient updates are credited per environment step taken (fractions
     carry over), so the learning per environment step does not change with the number of
     parallel episodes or the decision interval. A helper process (or a second thread) decodes
     each update's batch from replay while the previous update runs (`Trainer(overlap=...)`);
     the process also computes the target networks' half of the batch's TD target
     (`rlhab.marl.targets`): results are identical.

An update samples B transitions and minimises (Q_tot(s, a) - y)^2 with the double-Q target

    y = r + gamma (1 - terminated) Q_tot^target(s', argmax_a Q_i^online(o'_i, a))

(the argmax from the online agent network at t + 1, its value from the target network at t + 1,
mixed by the target mixer on s'); gradients clipped to `grad_clip` in norm; the target copies
the online networks every `target_update_interval` updates, or softly by tau each update.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from dataclasses import dataclass
from typing import Callable, Literal, NamedTuple

import numpy as np
import torch
from pydantic import ValidationError
from torch import nn

from rlhab.choices import DEMO_LOSSES
from rlhab.errors import RlhabError
from rlhab.marl.decode_process import Decoding
from rlhab.marl.demos import demo_diagnostics, demonstrate, large_margin_loss, margin_weights
from rlhab.marl.diagnostics import mixer_diagnostics
from rlhab.marl.numerics import flush_denormals
from rlhab.marl.set_networks import build_networks
from rlhab.marl.stopping import StopFlag
from rlhab.marl.replay import ReplayBuffer
from rlhab.marl.schedules import linear_epsilon, linear_lr
from rlhab.marl.targets import AheadTargets, ahead_targets, double_q_targets
from rlhab.marl.vec import VecEnv
from rlhab.profile import QMIXSection, Seed


class QMIXConfig(QMIXSection):
    """A run's learner settings: a profile's `qmix:` section (where every default and bound is)
    plus the seed and the device. Keyword fields, frozen; a bad value raises one RlhabError."""

    seed: Seed = 0  # seeds networks, exploration, replay sampling and the training episodes
    device: Literal["cpu", "cuda"] = "cpu"

    def __init__(self, **settings):
        try:
            super().__init__(**settings)
        except ValidationError as err:
            first = err.errors()[0]
            name = ".".join(str(p) for p in first["loc"] if not isinstance(p, int))
            if first["type"] == "extra_forbidden":
                raise RlhabError(f"{name}: not a QMIXConfig setting (allowed: {', '.join(type(self).model_fields)})") from None
            value = settings.get(str(first["loc"][0]))
            raise RlhabError(f"{name} {value!r}: {first['msg'].removeprefix('Value error, ')}", param=name) from None

    def to_dict(self) -> dict:
        d = self.model_dump()
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_profile(cls, profile, **changes) -> "QMIXConfig":
        """A profile's `qmix:` section, its seed, and any changes that are not None."""
        d = {"seed": profile.seed, **profile.qmix.model_dump()}
        d.update({k: v for k, v in changes.items() if v is not None})
        return cls.from_dict(d)

    @classmethod
    def from_dict(cls, d: dict) -> "QMIXConfig":
        """The settings of `d` that QMIXConfig knows (a checkpoint's or run.json's `config`)."""
        return cls(**{k: v for k, v in d.items() if k in cls.model_fields})


def check_device(device: str) -> None:
    """A torch device this machine has: cpu, or cuda where CUDA is available."""
    if device not in ("cpu", "cuda"):
        raise RlhabError(f"device {device}: not allowed (allowed: cpu, cuda)", param="device")
    if device == "cuda" and not torch.cuda.is_available():
        raise RlhabError(f"device cuda: CUDA is not available here (torch {torch.__version__}); use the cpu device", param="device")


def set_torch_threads(threads: int | None = None) -> int:
    """Set torch's CPU threads for this process to `threads`, or 1 by default; returns the count.

    One thread by default because torch's own default (one per core) spins for the cores as soon
    as another process runs: beside one busy process a training slowed about 40x. Inter-op threads
    are set to 1 once per process (rlhab runs no parallel graphs; torch allows setting it only once).
    """
    if threads is not None and threads < 1:
        raise RlhabError(f"threads {threads}: must be at least 1", param="threads")
    torch.set_num_threads(threads or 1)
    with contextlib.suppress(RuntimeError):  # already set, or inter-op work has started
        if torch.get_num_interop_threads() != 1:
            torch.set_num_interop_threads(1)
    return torch.get_num_threads()


# ---------------------------------------------------------------------------------------------
class Batch(NamedTuple):
    """One update's inputs (see `QLearner.prepare`)."""

    x: torch.Tensor  # [B, N, D + N] agent inputs at t (observation and one-hot id)
    state: torch.Tensor  # [B, S]
    action: torch.Tensor  # [B, N, 1] int64
    reward: torch.Tensor  # [B] scaled by reward_scale
    x_next: torch.Tensor  # [B, N, D + N] agent inputs at t + 1
    next_state: torch.Tensor  # [B, S]
    terminated: torch.Tensor  # [B] bool
    demo: torch.Tensor | None = None  # [B, N] the margin loss's weight of each agent of each row (qmix.demo_loss margin)


class QLearner:
    """The online and target networks, the optimiser and one TD update."""

    def __init__(self, cfg: QMIXConfig, n_agents: int, obs_size: int, state_size: int, n_actions: int):
        self.cfg, self.n_agents, self.n_actions = cfg, n_agents, n_actions
        check_device(cfg.device)
        self.device = torch.device(cfg.device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            agent, mixer = build_networks(cfg, n_agents, obs_size, state_size, n_actions)  # qmix.agent_net's
            self.agent, self.mixer = agent.to(self.device), mixer.to(self.device)
        self.target_agent = copy.deepcopy(self.agent)
        self.target_mixer = copy.deepcopy(self.mixer)
        for p in (*self.target_agent.parameters(), *self.target_mixer.parameters()):
            p.requires_grad_(False)
        self.params = [*self.agent.parameters(), *self.mixer.parameters()]
        # fused: one kernel for all parameters (about 1.3x faster updates on CPU)
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.lr, fused=True)
        self.updates = 0
        self.demo_margins: list[float] = []  # the margin loss of each update that had one, for metrics.csv

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """obs [E, N, D] -> greedy actions [E, N]: each agent on its own observation."""
        with torch.no_grad():
            q = self.agent(torch.as_tensor(obs, device=self.device))
        return q.argmax(dim=-1).cpu().numpy()

    def act(self, obs: np.ndarray, epsilon: float, rng: np.random.Generator) -> np.ndarray:
        greedy = self.greedy(obs)
        # both draws happen whatever epsilon is, so the random stream never depends on it
        explore = rng.random(greedy.shape) < epsilon
        random_a = rng.integers(0, self.n_actions, greedy.shape)
        return np.where(explore, random_a, greedy)

    def prepare(self, obs, state, action, reward, next_obs, next_state, terminated, demo=None) -> Batch:
        """One update's inputs from a batch (tensors on the device): the agent inputs with their ids
        built once (s' serves the online and the target network), actions as indices, the scaled
        reward. Pure, so a second thread may prepare the next batch while `learn` runs."""
        return Batch(self.agent.inputs(obs), state, action.long().unsqueeze(-1), reward * self.cfg.reward_scale,
                     self.agent.inputs(next_obs), next_state, terminated, demo)  # fmt: skip

    def update(self, obs, state, action, reward, next_obs, next_state, terminated) -> tuple[float, float]:
        """One TD step on a batch (tensors on the device); returns (loss, mean Q_tot)."""
        return self.learn(self.prepare(obs, state, action, reward, next_obs, next_state, terminated))

    def learn(self, b: Batch, ahead: tuple | None = None) -> tuple[float, float]:
        """One TD step on a prepared batch; returns (loss, mean Q_tot). `ahead`: the target half of
        its TD target computed ahead (`rlhab.marl.targets`), the same numbers."""
        cfg = self.cfg
        if ahead is None:
            y = double_q_targets(self.agent.net, self.target_agent.net, self.target_mixer, b.x_next, b.next_state,
                                 b.reward, b.terminated, cfg.gamma)  # fmt: skip
        else:
            y = ahead_targets(self.agent.net, self.target_mixer, b.x_next, *ahead, b.reward, b.terminated, cfg.gamma)
        q_all = self.agent.net(b.x)  # [B, N, A]
        q_taken = q_all.gather(-1, b.action).squeeze(-1)  # [B, N]
        if hasattr(self.mixer, "observe_states"):  # qmix.state_norm: running learns the batch's states
            self.mixer.observe_states(b.state)
        q_tot = self.mixer(q_taken, b.state)  # [B, K]
        loss = td = nn.functional.mse_loss(q_tot, y)
        if b.demo is not None:  # DQfD's large-margin loss on the demonstration rows, per agent before mixing
            margin = large_margin_loss(q_all, b.action, b.demo, cfg.demo_margin)
            loss = td + cfg.demo_loss_weight * margin
            self.demo_margins.append(float(margin.detach()))
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.params, cfg.grad_clip)
        with flush_denormals(self.device):  # Adam's stuck subnormal moments: 6x slower steps otherwise
            self.optimizer.step()
        self.updates += 1
        if cfg.tau > 0:
            with torch.no_grad():
                for net, tgt in ((self.agent, self.target_agent), (self.mixer, self.target_mixer)):
                    for p, tp in zip(net.parameters(), tgt.parameters()):
                        tp.lerp_(p, cfg.tau)
                    for buf, tbuf in zip(net.buffers(), tgt.buffers()):  # statistics (RunningNorm) are copied
                        tbuf.copy_(buf)
        elif self.updates % cfg.target_update_interval == 0:
            self.sync_target()
        return float(td.detach()), float(q_tot.detach().mean())

    def set_lr(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def sync_target(self) -> None:
        self.target_agent.load_state_dict(self.agent.state_dict())
        self.target_mixer.load_state_dict(self.mixer.state_dict())

    def state_dict(self) -> dict:
        return {
            "agent": self.agent.state_dict(),
            "mixer": self.mixer.state_dict(),
            "target_agent": self.target_agent.state_dict(),
            "target_mixer": self.target_mixer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, sd: dict) -> None:
        self.agent.load_state_dict(sd["agent"])
        self.mixer.load_state_dict(sd["mixer"])
        self.target_agent.load_state_dict(sd["target_agent"])
        self.target_mixer.load_state_dict(sd["target_mixer"])
        self.optimizer.load_state_dict(sd["optimizer"])
        self.updates = int(sd["updates"])


# ---------------------------------------------------------------------------------------------
def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), stream])))


class Trainer:
    """Everything a run is: learner, replay, environments, counters, RNGs. `state_dict` is a checkpoint."""

    def __init__(self, cfg: QMIXConfig, venv: VecEnv, overlap: str | bool = "thread"):
        self.cfg, self.venv = cfg, venv
        # decode the next batch during an update: in a helper "process", a "thread", or "none" (same results)
        self.overlap = {True: "thread", False: "none"}.get(overlap, overlap)
        self.learner = QLearner(cfg, venv.n_agents, venv.obs_size, venv.state_size, venv.n_actions)
        # the helper process also computes the target networks' half of each batch's TD target
        self.ahead = AheadTargets(venv.decode, self.learner) if AheadTargets.eligible(self.learner) else None
        self.decoding = Decoding(venv.decode, self.overlap, helper=self.ahead)
        self.replay = ReplayBuffer(cfg.buffer_size, venv.replay_fields, venv.n_agents, demo_column=cfg.demonstrates())
        self.demonstrated: dict | None = None  # what `rlhab.marl.demos.demonstrate` flew and pre-trained, once a run
        self.act_rng, self.sample_rng = _rng(cfg.seed, 1), _rng(cfg.seed, 2)
        self.env_steps = 0
        self.episodes = 0
        self.update_credit = 0.0
        self.best_score = -math.inf
        self.wall_s = 0.0  # training time over all sessions of the run
        self.recent_losses: list[tuple[float, float]] = []
        self.recent_episodes: list[dict] = []  # the last finished episodes' stats, for the curves
        self.interrupted = False  # set by `train` when Ctrl-C stopped it

    @property
    def epsilon(self) -> float:
        return linear_epsilon(self.cfg, self.env_steps)

    def iterate(self) -> list[dict]:
        """One batched environment step and the updates it earns; returns the finished episodes."""
        cfg, venv = self.cfg, self.venv
        actions = self.learner.act(venv.obs, self.epsilon, self.act_rng)
        out = venv.step(actions)
        self.replay.add(out.rows)
        self.env_steps += out.env_steps
        self.episodes += len(out.finished)
        self.recent_episodes = (self.recent_episodes + out.finished)[-max(venv.n_envs, 10) :]
        if self.env_steps >= cfg.learning_starts and self.replay.size >= cfg.batch_size:
            self.update_credit += out.env_steps * cfg.updates_per_env_step
            n = int(self.update_credit)
            self.update_credit -= n
            if n:
                if cfg.lr_end is not None:  # without a schedule the optimiser is never touched
                    self.learner.set_lr(linear_lr(cfg, self.env_steps))
                self._updates(n)
        return out.finished

    def _updates(self, n: int) -> None:
        """n updates on n batches sampled together, each decoded on its own (small arrays stay in
        cache), batch k + 1 while update k runs where `overlap` says so (`Decoding`): the same
        rows, the same numbers, in every mode."""
        self._learn_rows(self.replay.sample(n * self.cfg.batch_size, self.sample_rng), n)

    def _learn_rows(self, rows: dict[str, np.ndarray], n: int) -> None:
        """n updates on n * batch_size sampled rows, batch by batch."""
        B = self.cfg.batch_size
        chunks = [{name: a[k * B : (k + 1) * B] for name, a in rows.items()} for k in range(n)]
        for chunk, decoded in self.decoding.each(chunks):
            self.recent_losses.append(self.learner.learn(*self._batch(chunk, decoded)))

    def _batch(self, rows: dict[str, np.ndarray], decoded: tuple[np.ndarray, ...]) -> tuple[Batch, tuple | None]:
        """The update's Batch, and the target half of its TD target where the helper computed it."""
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), device=self.learner.device)  # noqa: E731
        (obs, state, next_obs, next_state), ahead = self.ahead.split(decoded, t) if self.ahead else (decoded[:4], None)
        demo = t(margin_weights(rows, self.venv.n_agents)) if DEMO_LOSSES.entry(self.cfg.demo_loss).on else None
        batch = self.learner.prepare(t(obs), t(state), t(rows["action"]), t(rows["reward"]), t(next_obs), t(next_state), t(rows["terminated"]), demo)
        return batch, ahead

    def close(self) -> None:
        """Stop the decoding helper (process or thread); a later update starts a new one."""
        self.decoding.close()

    def pop_losses(self) -> tuple[float | None, float | None]:
        if not self.recent_losses:
            return None, None
        loss, q = np.mean(self.recent_losses, axis=0)
        self.recent_losses = []
        return float(loss), float(q)

    def state_dict(self, with_replay: bool = True) -> dict:
        sd = {
            "format": "rlhab-qmix",
            "version": 1,
            "config": self.cfg.to_dict(),
            "spec": policy_spec(self.venv),
            "learner": self.learner.state_dict(),
            "counters": {"env_steps": self.env_steps, "episodes": self.episodes, "update_credit": self.update_credit,
                         "best_score": self.best_score, "wall_s": self.wall_s, "epsilon": self.epsilon,
                         "recent_episodes": self.recent_episodes, "recent_losses": self.recent_losses},  # fmt: skip
            "rng": {"act": self.act_rng.bit_generator.state, "sample": self.sample_rng.bit_generator.state},
            "env": self.venv.state_dict(),
        }
        if self.demonstrated is not None:  # only runs with demonstrations: other checkpoints stay as they were
            sd["counters"].update(demonstrated=self.demonstrated, demo_margins=self.learner.demo_margins)
        if with_replay:
            sd["replay"] = self.replay.state_dict()
        return sd

    def load_state_dict(self, sd: dict) -> None:
        """Continue from a checkpoint (checked whole by `policy.load_checkpoint`); one made for
        other sizes than this run's profile gives, or whose episodes do not fit it, is refused."""
        mine, theirs = policy_spec(self.venv), dict(sd["spec"])
        if any(theirs.get(k) != mine[k] for k in ("n_agents", "obs_size", "state_size", "n_actions")):
            raise RlhabError(
                "checkpoint: made for {n_agents} agents, observations of {obs_size} and a state of {state_size} values; ".format_map(theirs)
                + "this run's profile.yaml gives {n_agents}, {obs_size} and {state_size}".format_map(mine)
            )
        self.decoding.close()  # a helper holds target networks of the state being replaced
        self.learner.load_state_dict(sd["learner"])
        c = sd["counters"]
        self.env_steps, self.episodes = int(c["env_steps"]), int(c["episodes"])
        self.update_credit, self.best_score, self.wall_s = float(c["update_credit"]), float(c["best_score"]), float(c["wall_s"])
        self.recent_episodes = [dict(e) for e in c["recent_episodes"]]
        self.recent_losses = [tuple(x) for x in c["recent_losses"]]
        self.demonstrated = dict(c["demonstrated"]) if c.get("demonstrated") is not None else None
        self.learner.demo_margins = [float(m) for m in c.get("demo_margins", [])]
        self.act_rng.bit_generator.state = sd["rng"]["act"]
        self.sample_rng.bit_generator.state = sd["rng"]["sample"]
        try:
            self.venv.load_state_dict(sd["env"])
            self.replay.load_state_dict(sd["replay"])
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError, AttributeError) as err:
            why = f"lacks {err.args[0]!r}" if isinstance(err, KeyError) else type(err).__name__
            raise RlhabError(f"checkpoint: its in-flight episodes or replay do not fit this run ({why})") from None


def policy_spec(venv: VecEnv) -> dict:
    return {"agent_names": list(venv.agent_names), "n_agents": venv.n_agents, "obs_size": venv.obs_size,
            "state_size": venv.state_size, "n_actions": venv.n_actions, **getattr(venv, "layout", {})}  # fmt: skip


# ---------------------------------------------------------------------------------------------
@dataclass
class Callbacks:
    """Hooks of a run (all optional): `on_log(trainer, row)` every log interval, `on_eval(trainer)`
    -> score (higher is better) every eval interval, `on_checkpoint(trainer, is_best)`."""

    on_log: Callable[["Trainer", dict], None] | None = None
    on_eval: Callable[["Trainer"], float] | None = None
    on_checkpoint: Callable[["Trainer", bool], None] | None = None
    on_progress: Callable[["Trainer", dict], None] | None = None


def _crossed(before: int, after: int, interval: int) -> bool:
    return after // interval > before // interval


def train(cfg: QMIXConfig, venv: VecEnv, callbacks: Callbacks | None = None, trainer: Trainer | None = None) -> Trainer:
    """Run (or continue, given a restored `trainer`) until cfg.total_steps environment steps.

    Returns the trainer; `trainer.interrupted` tells whether Ctrl-C stopped it early (a last
    checkpoint was written through `on_checkpoint` either way).
    """
    cb = callbacks or Callbacks()
    tr = trainer or Trainer(cfg, venv)
    tr.interrupted = False
    if cfg.demonstrates() and tr.demonstrated is None:
        demonstrate(tr)  # the controller's episodes into replay and the pre-training, before the first step
        if cfg.bc_pretrain_updates and cb.on_eval:  # the cloned policy: the learning curve's first point, and best.pt if nothing later beats it
            tr.best_score = cb.on_eval(tr)
            if cb.on_checkpoint:
                cb.on_checkpoint(tr, True)
    with StopFlag() as stop:
        t0, wall0 = time.perf_counter(), tr.wall_s
        while tr.env_steps < cfg.total_steps and not stop.set:
            before = tr.env_steps
            tr.iterate()
            recent = tr.recent_episodes
            tr.wall_s = wall0 + time.perf_counter() - t0
            last = tr.env_steps >= cfg.total_steps
            if cb.on_progress:
                cb.on_progress(tr, _episode_means(recent))
            if cb.on_log and (_crossed(before, tr.env_steps, cfg.log_interval_steps) or last):
                loss, q = tr.pop_losses()
                cb.on_log(tr, {**_episode_means(recent, "charts/"), "charts/epsilon": tr.epsilon,
                               "losses/td_loss": loss, "losses/q_mean": q, **mixer_diagnostics(tr), **demo_diagnostics(tr)})  # fmt: skip
            is_best = False
            if cb.on_eval and (_crossed(before, tr.env_steps, cfg.eval_interval_steps) or last):
                score = cb.on_eval(tr)
                if score > tr.best_score:
                    tr.best_score, is_best = score, True
            if cb.on_checkpoint and (_crossed(before, tr.env_steps, cfg.checkpoint_interval_steps) or last or is_best):
                cb.on_checkpoint(tr, is_best)
        if stop.set:
            tr.interrupted = True
            if cb.on_checkpoint:
                cb.on_checkpoint(tr, False)
    return tr


def _episode_means(recent: list[dict], prefix: str = "") -> dict:
    if not recent:
        return {}
    return {prefix + k: float(np.mean([r[k] for r in recent])) for k in recent[0]}
